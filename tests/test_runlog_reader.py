"""The log reader on foreign and damaged files: every rejection path, joint order, a log without
a summary, and when the columnar copy is used (and when it must not be).

Each file here is built with mcap's own writer, so the expectations (the error, the columns,
the values) come from what the file holds, not from rafnn's writer.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer
from polars.testing import assert_frame_equal

from rafnn_cli.controllers.pid import PidController
from rafnn_cli.errors import InputError
from rafnn_cli.logs import ros2, runlog
from rafnn_cli.logs.columns import encode_columns
from rafnn_cli.logs.robot_model import arm_model
from rafnn_cli.sim import arm, loop, specs

PID_GAINS = {
    "controller": "pid",
    "proportional": [200, 150, 60],
    "integral": [40, 30, 10],
    "derivative": [15, 10, 4],
    "output_limit": 300,
    "integral_limit": 1.0,
}
METADATA = {"case": "unit", "controller": "pid", "seed": 0, "versions": {"numpy": "x"}, "git_commit": "abc"}


def _joint_state(position: Any, names: Any = ("a", "b"), **fields: Any) -> dict[str, Any]:
    return {"name": list(names), "position": position, **fields}


def _bare_writer(stream) -> Writer:  # type: ignore[no-untyped-def]
    """An mcap writer with no summary section, statistics, indexes, chunks or repeated records."""
    return Writer(
        stream,
        compression=CompressionType.NONE,
        index_types=IndexType.NONE,
        repeat_channels=False,
        repeat_schemas=False,
        use_chunking=False,
        use_statistics=False,
        use_summary_offsets=False,
    )


def _write(
    path: Path,
    channels: dict[str, tuple[str, str, bytes, list[tuple[int, bytes]]]],
    *,
    summary: bool = True,
    attachments: tuple[tuple[str, bytes], ...] = (),
) -> Path:
    """topic -> (message encoding, schema name, schema data, [(log time, payload)]), written in this order."""
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE) if summary else _bare_writer(stream)
        writer.start()
        for topic, (encoding, schema_name, schema_data, messages) in channels.items():
            schema_encoding = "ros2msg" if encoding == "cdr" else "jsonschema"
            schema = writer.register_schema(schema_name, schema_encoding, schema_data)
            channel = writer.register_channel(topic, encoding, schema)
            for time, payload in messages:
                writer.add_message(channel, time, payload, time)
        for name, data in attachments:
            writer.add_attachment(0, 0, name, "application/octet-stream", data)
        writer.finish()
    return path


def _json_channel(messages: list[Any], times: list[int] | None = None) -> tuple[str, str, bytes, list]:
    times = times if times is not None else [k * 1_000_000 for k in range(len(messages))]
    payloads = [m if isinstance(m, bytes) else orjson.dumps(m) for m in messages]
    return ("json", "JointState", b"{}", list(zip(times, payloads, strict=True)))


def _read(path: Path, **options: Any) -> runlog.RunLog:
    return runlog.read_run_log(path, **options)


# ---------------------------------------------------------------------------------------------- rejections

_GOOD = [_joint_state([0.0, 1.0]), _joint_state([0.5, 1.5])]


@pytest.mark.parametrize(
    ("channels", "message"),
    [
        ({"/joint_states": _json_channel([])}, r"channel '/joint_states' has no messages"),
        (
            {"/joint_states": ("protobuf", "JointState", b"", [(0, b"\x00")])},
            r"'/joint_states' has message encoding 'protobuf'; only JSON and ROS 2 CDR are read",
        ),
        (
            {"/joint_states": _json_channel([b'{"position": [1.0', b"{}"])},
            r"'/joint_states': a message is not valid JSON",
        ),
        ({"/joint_states": _json_channel([[1.0, 2.0]])}, r"'/joint_states': a message is not a JSON object"),
        ({"/joint_states": _json_channel([{"name": ["a"], "velocity": [1.0]}])}, r"messages have no 'position' array"),
        (
            {"/joint_states": _json_channel([_joint_state([0.0, 1.0]), _joint_state([0.0, 1.0], names=[])])},
            r"joint names change between messages",
        ),
        (
            {"/joint_states": _json_channel([_joint_state([0.0, 1.0]), _joint_state([0.0, 1.0], names=["a", "c"])])},
            r"channel '/joint_states': no joint 'b' \(its joints: a, c\)",
        ),
        (  # two joints missing: the first is named
            {"/joint_states": _json_channel([_joint_state([0.0, 1.0]), _joint_state([0.0, 1.0], names=["c", "d"])])},
            r"channel '/joint_states': no joint 'a' \(its joints: c, d\)",
        ),
        (
            {"/joint_states": _json_channel([_joint_state([0.0, 1.0]), _joint_state(2.0)])},
            r"field 'position' is not an array in every message",
        ),
        (
            {"/joint_states": _json_channel([_joint_state([0.0, 1.0], velocity=[0.0, "x"])])},
            r"field 'velocity' holds values that are not numbers",
        ),
        (
            {"/joint_states": _json_channel([_joint_state([0.0, 1.0], names=["a", "b", "c"])])},
            r"inconsistent array lengths \(3 names, 2 positions\)",
        ),
        (
            {"/joint_states": _json_channel(_GOOD), "/adaptation": _json_channel([{"w": 1.0, "s": 2.0}, {"w": 1.0}])},
            r"'/adaptation': the fields change between messages",
        ),
        (  # a later message whose field names sort after the first's, and one whose sort before
            {"/joint_states": _json_channel(_GOOD), "/adaptation": _json_channel([{"m": 1.0}, {"z": 1.0}])},
            r"'/adaptation': the fields change between messages",
        ),
        (
            {"/joint_states": _json_channel(_GOOD), "/adaptation": _json_channel([{"m": 1.0}, {"a": 1.0}])},
            r"'/adaptation': the fields change between messages",
        ),
        (
            {"/joint_states": _json_channel(_GOOD), "/adaptation": _json_channel([{"m": 1.0}, {"m": "x"}])},
            r"'/adaptation': values are not numbers",
        ),
        (
            {"/joint_states": _json_channel(_GOOD), "/reference": _json_channel([{"position": [1.0]}])},
            r"'/reference': inconsistent array lengths in 'position' \(1 values; expected 2\)",
        ),
    ],
    ids=[
        "no-messages",
        "protobuf",
        "invalid-json",
        "json-array",
        "no-position",
        "names-dropped",
        "names-changed",
        "two-missing",
        "position-not-array",
        "velocity-not-numbers",
        "more-names",
        "adaptation-field-dropped",
        "adaptation-field-greater",
        "adaptation-field-lesser",
        "adaptation-not-numbers",
        "reference-too-short",
    ],
)
def test_a_damaged_or_foreign_log_is_an_input_error_that_says_what(
    tmp_path: Path, channels: dict, message: str
) -> None:
    path = _write(tmp_path / "robot.mcap", channels)
    with pytest.raises(InputError, match=message) as error:
        _read(path)
    assert "robot.mcap" in str(error.value) and "\n" not in str(error.value)


def test_a_cdr_joint_state_that_does_not_decode_is_an_input_error(tmp_path: Path) -> None:
    definition = ros2.MESSAGE_DEFINITIONS[ros2.JOINT_STATE].encode()
    channels = {"/joint_states": ("cdr", ros2.JOINT_STATE, definition, [(0, b"\x00\x01")])}
    path = _write(tmp_path / "robot.mcap", channels)
    with pytest.raises(InputError, match=r"'/joint_states': a CDR message does not decode"):
        _read(path)


def test_metadata_that_is_not_json_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start()
        channel = writer.register_channel("/joint_states", "json", writer.register_schema("J", "jsonschema", b"{}"))
        writer.add_message(channel, 0, orjson.dumps(_joint_state([0.0, 1.0])), 0)
        writer.add_metadata(runlog.METADATA_NAME, {runlog.JSON_KEYS: '["gains"]', "gains": "{not json"})
        writer.finish()
    with pytest.raises(InputError, match=r"metadata 'rafnn.run' holds invalid JSON"):
        runlog.read_log_metadata(path)


def _with_metadata(path: Path, records: list[tuple[str, dict[str, str]]]) -> Path:
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start()
        channel = writer.register_channel("/joint_states", "json", writer.register_schema("J", "jsonschema", b"{}"))
        for time in (0, 1_000_000):
            writer.add_message(channel, time, orjson.dumps(_joint_state([0.0, 1.0])), time)
        for name, record in records:
            writer.add_metadata(name, record)
        writer.finish()
    return path


def test_only_the_rafnn_metadata_record_is_read(tmp_path: Path) -> None:
    """A log with another tool's metadata record after rafnn's (names read from the file, not
    the interned constant): the rafnn.run record is decoded; a log with only another record has
    no rafnn metadata."""
    ours = {runlog.JSON_KEYS: '["seed"]', "seed": "7", "case": "unit"}
    path = _with_metadata(tmp_path / "both.mcap", [(runlog.METADATA_NAME, ours), ("recorder", {"host": "rig"})])
    assert runlog.read_log_metadata(path) == {"seed": 7, "case": "unit"}
    assert _read(path).metadata == {"seed": 7, "case": "unit"}
    other = _with_metadata(tmp_path / "other.mcap", [("recorder", {"host": "rig"})])
    assert runlog.read_log_metadata(other) == {}


# ---------------------------------------------------------------------------------------------- chosen topics

_REFERENCE = [
    {"name": ["a", "b"], "position": [0.5, 0.25], "velocity": [1.0, 2.0], "acceleration": [0.0, 0.0]},
    {"name": ["a", "b"], "position": [0.75, 0.5], "velocity": [1.0, 2.0], "acceleration": [0.0, 0.0]},
]


@pytest.mark.parametrize("chosen", ["joint_states_topic", "reference_topic"])
def test_a_channel_chosen_by_a_topic_named_adaptation_is_read_as_chosen(tmp_path: Path, chosen: str) -> None:
    """A recorder's /adaptation topic (rafnn's name for its adaptation channel) chosen as the joint
    states or the reference (``--joint-states-topic`` / ``--reference-topic``, a string given at
    run time): it is read as the channel chosen, the same frame as the same messages on another
    topic, and not read a second time as adaptation values."""
    topic = "".join(["/adapt", "ation"])  # as the command line gives it: not the interned constant
    if chosen == "joint_states_topic":
        channels = {topic: _json_channel(_GOOD)}
        control = {"/js": _json_channel(_GOOD)}
        other = "/js"
    else:
        channels = {"/joint_states": _json_channel(_GOOD), topic: _json_channel(_REFERENCE)}
        control = {"/joint_states": _json_channel(_GOOD), "/ref2": _json_channel(_REFERENCE)}
        other = "/ref2"
    log = _read(_write(tmp_path / "chosen.mcap", channels), **{chosen: topic})
    expected = _read(_write(tmp_path / "control.mcap", control), **{chosen: other})
    assert_frame_equal(log.frame, expected.frame)
    assert not [c for c in log.frame.columns if c.startswith("adaptation.")]
    if chosen == "reference_topic":
        np.testing.assert_array_equal(log.frame["ref_position_2"].to_numpy(), [0.25, 0.5])


# ---------------------------------------------------------------------------------------------- joint order


def test_messages_that_name_the_joints_in_another_order_are_read_in_the_first_ones_order(tmp_path: Path) -> None:
    """Each message's arrays follow its own names; the frame's joints are the first message's."""
    messages = [
        _joint_state([1.0, 2.0], names=["a", "b"], velocity=[10.0, 20.0]),
        _joint_state([4.0, 3.0], names=["b", "a"], velocity=[40.0, 30.0]),
        _joint_state([5.0, 6.0], names=["a", "b"], velocity=[50.0, 60.0]),
    ]
    log = _read(_write(tmp_path / "robot.mcap", {"/joint_states": _json_channel(messages)}))
    assert log.joint_names == ("a", "b")
    np.testing.assert_array_equal(log.frame["position_1"].to_numpy(), [1.0, 3.0, 5.0])
    np.testing.assert_array_equal(log.frame["position_2"].to_numpy(), [2.0, 4.0, 6.0])
    np.testing.assert_array_equal(log.frame["velocity_1"].to_numpy(), [10.0, 30.0, 50.0])

    chosen = _read(tmp_path / "robot.mcap", joints=["b", "a"])
    assert chosen.joint_names == ("b", "a")
    np.testing.assert_array_equal(chosen.frame["position_1"].to_numpy(), [2.0, 4.0, 6.0])


# ---------------------------------------------------------------------------------------------- summary, columnar copy


@pytest.fixture(scope="module")
def pid_spec() -> loop.SimulationSpec:
    plant = arm.ArmParameters(
        (5.4, 4.4, 2.0), (0.52, 0.42, 0.26), 9.8, (5, 5, 5), (0.3, 0.3, 0.3), (10, 10, 10), (-10, -10, -10)
    )
    return loop.SimulationSpec(
        arm=plant,
        reference=specs.SineReference((0.5,) * 3, (1.0,) * 3),
        duration=0.05,
        control_rate=1000.0,
        torque_limit=(300.0,) * 3,
        max_position_error=3.0,
        max_desired_torque=1e4,
    )


@pytest.fixture(scope="module")
def pid_run(pid_spec: loop.SimulationSpec) -> loop.Run:
    return loop.run_closed_loop(pid_spec, PidController.from_gains(PID_GAINS, "test").kernel(3, 1e-3, 0))


def _copy_without_summary(source: Path, target: Path) -> Path:
    """The same records (messages, attachments, metadata), no summary section, no statistics."""
    with source.open("rb") as stream:
        reader = make_reader(stream)
        messages = list(reader.iter_messages(log_time_order=False))
        attachments = list(reader.iter_attachments())
        metadata = list(reader.iter_metadata())
    with target.open("wb") as stream:
        writer = _bare_writer(stream)
        writer.start()
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, message in messages:
            if channel.id not in channel_ids:
                if schema.id not in schema_ids:
                    schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id], channel.metadata
                )
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        for attachment in attachments:
            writer.add_attachment(
                attachment.create_time, attachment.log_time, attachment.name, attachment.media_type, attachment.data
            )
        for record in metadata:
            writer.add_metadata(record.name, record.metadata)
        writer.finish()
    return target


@pytest.mark.slow
def test_a_log_without_summary_or_statistics_reads_from_its_messages(tmp_path: Path, pid_run: loop.Run) -> None:
    """A streaming recorder's file: no summary, so no message counts to check the columnar copy
    against; the messages are read, the same frame as the complete log's."""
    whole = runlog.write_run_log(tmp_path / "whole.mcap", pid_run, METADATA)
    bare = _copy_without_summary(whole, tmp_path / "bare.mcap")
    with bare.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is None or summary.statistics is None
    assert_frame_equal(_read(bare).frame, _read(whole, use_columnar=False).frame)


@pytest.mark.parametrize("samples", [1, 2, 50])
def test_a_rafnn_log_is_read_from_its_columnar_copy_without_decoding_messages(
    tmp_path: Path, pid_run: loop.Run, monkeypatch: pytest.MonkeyPatch, samples: int
) -> None:
    """Whatever its length (one sample: a run that failed at once), the columnar copy is used."""
    run = runlog._slice_run(pid_run, slice(0, samples))
    path = runlog.write_run_log(tmp_path / "run.mcap", run, METADATA)
    expected = _read(path, use_columnar=False).frame
    assert expected.height == samples

    def no_messages(*_args: Any, **_kwargs: Any) -> None:
        raise AssertionError("the messages were decoded")

    monkeypatch.setattr(runlog, "_collect_messages", no_messages)
    assert_frame_equal(_read(path).frame, expected)


@pytest.mark.parametrize("rows", [1, 0])
def test_a_columnar_part_without_joint_state_messages_is_not_used(tmp_path: Path, rows: int) -> None:
    """A /joint_states channel with no messages (so no count in the statistics) and a columnar
    part of one row (it does not agree with the count) or of none (it agrees, but a log of no
    rows is no frame): the messages are read (none)."""
    part = encode_columns({"_log_time": np.zeros(rows, dtype=np.int64), "position_1": np.ones(rows)})
    channels = {"/joint_states": _json_channel([]), "/other": _json_channel([{"x": 1}])}
    path = _write(tmp_path / "robot.mcap", channels, attachments=((f"{runlog.FRAME_PART_PREFIX}00000.cols", part),))
    with pytest.raises(InputError, match=r"channel '/joint_states' has no messages"):
        _read(path)


# ---------------------------------------------------------------------------------------------- FrameTap


def _pieces(run: loop.Run, sizes: list[int]) -> list[loop.Run]:
    pieces, start = [], 0
    for size in sizes:
        pieces.append(runlog._slice_run(run, slice(start, start + size)))
        start += size
    assert start == len(run.time)
    return pieces


@pytest.mark.parametrize("rows", [0, 1, 7, 50, 200])
def test_the_frame_tap_keeps_the_readers_columns_whatever_its_starting_rows(
    tmp_path: Path, pid_run: loop.Run, rows: int
) -> None:
    """The tap's frame is the frame the reader gives for the written log (time from the first
    sample, the derived tracking error), whether its arrays start too small (they grow), exact or
    too large, with pieces of uneven sizes."""
    sizes = [1, 3, 20, 2, 24]  # 50 samples
    tap = runlog.FrameTap(("error_position_", "position_"), rows=rows)
    path = runlog.write_run_log_stream(tmp_path / "run.mcap", tap.pieces(_pieces(pid_run, sizes)), METADATA)
    read = _read(path, use_columnar=False).frame
    got = tap.frame()
    assert got.columns == [
        "time",
        "position_1",
        "position_2",
        "position_3",
        *[f"error_position_{j}" for j in (1, 2, 3)],
    ]
    assert_frame_equal(got, read.select(got.columns))
    np.testing.assert_allclose(got["time"].to_numpy(), pid_run.time - pid_run.time[0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got["error_position_2"].to_numpy(), pid_run.tracking_error[:, 1])


def test_the_frame_tap_grows_its_arrays_by_doubling(pid_run: loop.Run) -> None:
    """50 one-sample pieces into a tap sized for 1 row: the capacity doubles (1, 2, 4, ... 64), so
    the rows are copied O(log n) times, not once per piece."""
    tap = runlog.FrameTap(("position_",), rows=1)
    capacities = []
    for _piece in tap.pieces(_pieces(pid_run, [1] * len(pid_run.time))):
        capacities.append(tap.capacity)
    assert sorted(set(capacities)) == [1, 2, 4, 8, 16, 32, 64]
    np.testing.assert_array_equal(tap.frame()["position_3"].to_numpy(), pid_run.position[:, 2])


# ---------------------------------------------------------------------------------------------- writer, /tf


def test_pieces_with_equal_names_in_new_objects_are_one_run(tmp_path: Path, pid_run: loop.Run) -> None:
    """The names are compared by value: pieces that carry equal (not identical) name tuples, as
    chunks built one by one do, are written like the whole run."""
    pieces = [
        dataclasses.replace(
            piece,
            joint_names=tuple(list(piece.joint_names)),
            adaptation_names=tuple(name + "" for name in list(piece.adaptation_names)),
        )
        for piece in _pieces(pid_run, [10, 40])
    ]
    assert pieces[1].joint_names is not pieces[0].joint_names
    assert pieces[1].adaptation_names is not pieces[0].adaptation_names
    streamed = runlog.write_run_log_stream(tmp_path / "pieces.mcap", pieces, METADATA)
    whole = runlog.write_run_log(tmp_path / "whole.mcap", pid_run, METADATA)
    assert streamed.read_bytes() == whole.read_bytes()


def test_the_written_control_channel_holds_the_desired_and_commanded_torque_only(
    tmp_path: Path, pid_run: loop.Run
) -> None:
    """/control's applied torque is /joint_states' effort: it is not stored twice."""
    path = runlog.write_run_log(tmp_path / "run.mcap", pid_run, METADATA)
    with path.open("rb") as stream:
        (_schema, _channel, message), *_ = make_reader(stream).iter_messages(topics=["/control"])
    fields = set(orjson.loads(message.data)) - {"header"}
    assert fields == {"desired", "commanded"}


def _tf_messages(path: Path) -> int:
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
    return counts["/tf"]


@pytest.fixture(scope="module")
def long_run(pid_spec: loop.SimulationSpec) -> loop.Run:
    """101 samples: enough for /tf decimations of 20 and 21, or 50 and 51, to differ in count."""
    spec = dataclasses.replace(pid_spec, duration=0.101)
    return loop.run_closed_loop(spec, PidController.from_gains(PID_GAINS, "test").kernel(3, 1e-3, 0))


@pytest.mark.parametrize(("rate", "every"), [(1000.0, 10), (2040.0, 20), (5060.0, 51)])
def test_tf_is_written_at_100_hz_by_default(
    tmp_path: Path, pid_spec: loop.SimulationSpec, long_run: loop.Run, rate: float, every: int
) -> None:
    """Logs at other rates than 1 kHz: /tf on every round(rate / 100 Hz)-th sample (2040 Hz: 20.4 -> 20,
    5060 Hz: 50.6 -> 51; a rate of 99 or 101 Hz would round one of them the other way)."""
    samples = len(long_run.time)
    assert samples == 101
    run = dataclasses.replace(long_run, time=np.arange(samples) / rate)
    path = runlog.write_run_log(tmp_path / "run.mcap", run, METADATA, arm=arm_model(pid_spec))
    assert _tf_messages(path) == -(-samples // every)
    with path.open("rb") as stream:
        times = [message.log_time for _s, _c, message in make_reader(stream).iter_messages(topics=["/tf"])]
    first = runlog.DEFAULT_START_EPOCH_NS
    expected = [first + round(k * every / rate * 1e9) for k in range(len(times))]
    np.testing.assert_allclose(times, expected, rtol=0, atol=2)


@pytest.mark.parametrize(
    ("samples", "tf_rate", "expected"), [(50, 0.5, 1), (50, 0.0, 50), (2, 100.0, 1), (1, 100.0, 1)]
)
def test_tf_at_a_slow_rate_a_zero_rate_and_in_a_short_log(
    tmp_path: Path, pid_spec: loop.SimulationSpec, pid_run: loop.Run, samples: int, tf_rate: float, expected: int
) -> None:
    """0.5 Hz on a 50-ms log at 1 kHz: /tf at the first sample only (every 2000th); a rate of 0
    (no decimation asked): every sample; two samples 1 ms apart at 100 Hz: the first only; one
    sample: that one."""
    run = runlog._slice_run(pid_run, slice(0, samples))
    path = runlog.write_run_log_stream(tmp_path / "run.mcap", [run], METADATA, arm=arm_model(pid_spec), tf_rate=tf_rate)
    assert _tf_messages(path) == expected


def test_the_joints_follow_the_first_row_of_an_unsorted_log(tmp_path: Path) -> None:
    """The frame is sorted by time, and its joints are in the order of its first row: the
    earliest message, not the first one in the file."""
    messages = [
        _joint_state([20.0, 21.0], names=["b", "a"]),  # first in the file, t = 20 ns
        _joint_state([1.0, 2.0], names=["a", "b"]),  # the earliest, t = 10 ns
        _joint_state([31.0, 30.0], names=["b", "a"]),
    ]
    channels = {"/joint_states": _json_channel(messages, times=[20, 10, 30])}
    log = _read(_write(tmp_path / "robot.mcap", channels))
    assert log.joint_names == ("a", "b")
    np.testing.assert_array_equal(log.frame["position_1"].to_numpy(), [1.0, 21.0, 30.0])
    np.testing.assert_array_equal(log.frame["position_2"].to_numpy(), [2.0, 20.0, 31.0])


@pytest.mark.parametrize("names", [("integral_1", "integral_2", "zz"), ("a", "b", "c"), ("integral_1",)])
def test_pieces_with_other_adaptation_names_are_refused(tmp_path: Path, pid_run: loop.Run, names: tuple) -> None:
    """Names that sort after, before, or a shorter list: one run's pieces log the same adaptation."""
    first, second = _pieces(pid_run, [10, 40])
    with pytest.raises(ValueError, match="same joint and adaptation names"):
        runlog.write_run_log_stream(
            tmp_path / "run.mcap", [first, dataclasses.replace(second, adaptation_names=names)], {}
        )
    assert not (tmp_path / "run.mcap").exists()


def test_the_robot_description_is_stamped_with_the_first_sample(
    tmp_path: Path, pid_spec: loop.SimulationSpec, pid_run: loop.Run
) -> None:
    """A run whose first sample is at t = 0.25 s (a later piece of a longer run, or a shifted
    clock): the URDF message and attachment carry the start epoch + 0.25 s, as the joint states."""
    shifted = dataclasses.replace(pid_run, time=pid_run.time + 0.25)
    path = runlog.write_run_log(tmp_path / "run.mcap", shifted, METADATA, arm=arm_model(pid_spec))
    expected = runlog.DEFAULT_START_EPOCH_NS + 250_000_000
    with path.open("rb") as stream:
        reader = make_reader(stream)
        (_s, _c, description), *_ = reader.iter_messages(topics=["/robot_description"])
        (_s, _c, joint_state), *_ = reader.iter_messages(topics=["/joint_states"])
        (urdf,) = [a for a in reader.iter_attachments() if a.name == runlog.URDF_ATTACHMENT]
    assert description.log_time == urdf.log_time == joint_state.log_time == expected
    assert description.sequence == joint_state.sequence == 0  # each channel's messages are numbered from 0


def test_a_long_rafnn_log_is_read_from_its_columnar_copy(
    tmp_path: Path, pid_spec: loop.SimulationSpec, monkeypatch: pytest.MonkeyPatch
) -> None:
    """300 rows (row counts beyond CPython's cached small integers): the columnar copy agrees with
    the statistics' count and is used, no message decoded."""
    spec = dataclasses.replace(pid_spec, duration=0.3)
    run = loop.run_closed_loop(spec, PidController.from_gains(PID_GAINS, "test").kernel(3, 1e-3, 0))
    path = runlog.write_run_log(tmp_path / "run.mcap", run, METADATA)
    expected = _read(path, use_columnar=False).frame

    def no_messages(*_args: Any, **_kwargs: Any) -> None:
        raise AssertionError("the messages were decoded")

    monkeypatch.setattr(runlog, "_collect_messages", no_messages)
    frame = _read(path).frame
    assert frame.height == 300
    assert_frame_equal(frame, expected)


def test_a_cdr_channel_whose_schema_is_not_ros2msg_is_an_input_error(tmp_path: Path) -> None:
    """A CDR channel with a JSON schema (its encoding sorts before "ros2msg"): refused, named."""
    path = tmp_path / "robot.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start()
        schema = writer.register_schema(ros2.JOINT_STATE, "jsonschema", b"{}")
        channel = writer.register_channel("/joint_states", "cdr", schema)
        writer.add_message(channel, 0, b"\x00\x01\x00\x00", 0)
        writer.finish()
    with pytest.raises(InputError, match=r"'/joint_states' is CDR of type 'sensor_msgs/msg/JointState'; only"):
        _read(path)
