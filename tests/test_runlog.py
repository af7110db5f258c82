"""Run ⇄ MCAP log and log → frame: round trip, file layout, foreign logs, errors, atomicity."""

from __future__ import annotations

import dataclasses
import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from polars.testing import assert_frame_equal

from rafnn_cli.controllers.pid import PidController
from rafnn_cli.errors import InputError
from rafnn_cli.logs import _mcap_bulk as mcap_bulk
from rafnn_cli.logs import runlog
from rafnn_cli.sim import arm, loop, specs
from tests.test_log_integrity import PID_GAINS  # the same small PID run

METADATA = {
    "case": "unit",
    "controller": "pid",
    "gains": PID_GAINS,
    "seed": 7,
    "config_hash": "0" * 64,
    "versions": {"numpy": "x"},
    "git_commit": "abc",
}


def _spec(duration: float = 0.5) -> loop.SimulationSpec:
    plant = arm.ArmParameters(
        (5.4, 4.4, 2.0), (0.52, 0.42, 0.26), 9.8, (5, 5, 5), (0.3, 0.3, 0.3), (10, 10, 10), (-10, -10, -10)
    )
    return loop.SimulationSpec(
        arm=plant,
        reference=specs.SineReference((0.5,) * 3, (1.0,) * 3),
        duration=duration,
        control_rate=1000.0,
        torque_limit=(300.0,) * 3,
        disturbances=(specs.Disturbance("tau0", (3.0, 3.0, 3.0), np.pi),),
        max_position_error=3.0,
        max_desired_torque=1e4,
    )


@pytest.fixture(scope="module")
def run() -> loop.Run:
    kernel = PidController.from_gains(PID_GAINS, "test").kernel(3, 1e-3, 0)
    return loop.run_closed_loop(_spec(), kernel)


@pytest.fixture
def log_path(tmp_path: Path, run: loop.Run) -> Path:
    return runlog.write_run_log(tmp_path / "logs" / "run.mcap", run, METADATA)


def _expected_columns(run: loop.Run) -> dict[str, np.ndarray]:
    arrays = {
        "position": run.position,
        "velocity": run.velocity,
        "effort": run.applied,
        "ref_position": run.ref_position,
        "ref_velocity": run.ref_velocity,
        "ref_acceleration": run.ref_acceleration,
        "error_position": run.tracking_error,
        "error_velocity": run.tracking_error_velocity,
        "control_desired": run.desired,
        "control_commanded": run.commanded,
        "control_applied": run.applied,
        "disturbance": run.disturbance,
    }
    expected = {f"{name}_{j + 1}": values[:, j] for name, values in arrays.items() for j in range(3)}
    expected.update({f"adaptation.{name}": run.adaptation[:, i] for i, name in enumerate(run.adaptation_names)})
    return expected


# ---------------------------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("use_columnar", [True, False])
def test_round_trip_gives_the_arrays_written(log_path: Path, run: loop.Run, use_columnar: bool) -> None:
    log = runlog.read_run_log(log_path, use_columnar=use_columnar)

    expected = _expected_columns(run)
    assert log.frame.columns == ["time", *expected]
    assert log.frame.height == len(run.time) == 500
    for name, values in expected.items():
        np.testing.assert_array_equal(log.frame[name].to_numpy(), values, err_msg=name)
    nanoseconds = np.rint(run.time * 1e9).astype(np.int64)
    np.testing.assert_array_equal(log.frame["time"].to_numpy(), (nanoseconds - nanoseconds[0]) / 1e9)
    np.testing.assert_allclose(log.frame["time"].to_numpy(), run.time, rtol=0, atol=1e-12)
    assert log.joint_names == ("joint1", "joint2", "joint3")
    assert log.topics == ("/adaptation", "/control", "/disturbance", "/joint_states", "/reference")


def test_metadata_round_trips_with_types(log_path: Path, run: loop.Run) -> None:
    metadata = runlog.read_run_log(log_path).metadata

    for key, value in METADATA.items():
        assert metadata[key] == value, key
    assert metadata["seed"] == 7 and isinstance(metadata["seed"], int)
    assert metadata["status"] == "completed"
    assert metadata["failure"] is None and metadata["failure_time"] is None
    assert metadata["joint_names"] == ["joint1", "joint2", "joint3"]
    assert metadata["adaptation_names"] == list(run.adaptation_names)
    assert metadata["log_format"] == runlog.LOG_FORMAT
    assert runlog.read_log_metadata(log_path) == metadata


def test_provenance_is_added_when_the_caller_gives_none(tmp_path: Path, run: loop.Run) -> None:
    path = runlog.write_run_log(tmp_path / "run.mcap", run, {"case": "unit"})

    metadata = runlog.read_log_metadata(path)

    assert metadata["versions"]["mcap"] == "1.6.0"
    assert "python" in metadata["versions"]
    assert "git_commit" in metadata  # a commit string, or None outside a checkout


def test_string_values_that_look_like_json_stay_strings(tmp_path: Path, run: loop.Run) -> None:
    path = runlog.write_run_log(tmp_path / "run.mcap", run, {"config_hash": "123e4", "note": "null", "n": 3})

    metadata = runlog.read_log_metadata(path)

    assert metadata["config_hash"] == "123e4" and metadata["note"] == "null" and metadata["n"] == 3


def test_diverged_run_keeps_status_and_writes_non_finite_as_nan(tmp_path: Path, run: loop.Run) -> None:
    commanded = run.commanded.copy()
    commanded[-1, 0] = np.nan
    commanded[-1, 1] = np.inf
    diverged = dataclasses.replace(
        run, commanded=commanded, status="diverged", failure="a value became non-finite", failure_time=0.499
    )
    path = runlog.write_run_log(tmp_path / "run.mcap", diverged, METADATA)

    for use_columnar in (True, False):
        log = runlog.read_run_log(path, use_columnar=use_columnar)
        assert np.isnan(log.frame["control_commanded_1"][-1]) and np.isnan(log.frame["control_commanded_2"][-1])
        np.testing.assert_array_equal(log.frame["control_commanded_3"].to_numpy(), commanded[:, 2])
        assert (log.metadata["status"], log.metadata["failure_time"]) == ("diverged", 0.499)


def test_columnar_copy_and_messages_give_the_identical_frame(log_path: Path) -> None:
    assert_frame_equal(
        runlog.read_run_log(log_path, use_columnar=True).frame,
        runlog.read_run_log(log_path, use_columnar=False).frame,
        check_exact=True,
    )


def test_same_run_and_metadata_give_byte_identical_logs(tmp_path: Path, run: loop.Run) -> None:
    first = runlog.write_run_log(tmp_path / "a.mcap", run, METADATA)
    second = runlog.write_run_log(tmp_path / "b.mcap", run, METADATA)

    assert first.read_bytes() == second.read_bytes()


# ---------------------------------------------------------------------------------------------- the file


def test_file_has_summary_schemas_and_message_counts(log_path: Path, run: loop.Run) -> None:
    with log_path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {channel.topic: channel for channel in summary.channels.values()}
        assert set(topics) == {"/joint_states", "/reference", "/control", "/disturbance", "/adaptation"}
        for channel in topics.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            assert orjson.loads(schema.data)["type"] == "object"
            assert summary.statistics.channel_message_counts[channel.id] == len(run.time)
        assert summary.schemas[topics["/joint_states"].schema_id].name == "sensor_msgs/msg/JointState"
        messages = list(reader.iter_messages(log_time_order=True))
        metadata = [record.name for record in reader.iter_metadata()]
    assert len(messages) == 5 * len(run.time) == summary.statistics.message_count
    assert metadata == ["rafnn.run"]
    _schema, channel, message = messages[5]  # sample 1, first channel
    assert channel.topic == "/joint_states"
    epoch = 1_735_689_600  # 2025-01-01T00:00:00Z, the default start epoch [s]
    assert message.log_time == message.publish_time == epoch * 1_000_000_000 + 1_000_000
    joint_state = orjson.loads(message.data)
    assert joint_state["header"] == {"stamp": {"sec": epoch, "nsec": 1_000_000}, "frame_id": ""}
    assert joint_state["name"] == ["joint1", "joint2", "joint3"]
    assert joint_state["position"] == run.position[1].tolist()
    assert joint_state["effort"] == run.applied[1].tolist()


def _slowly(data: bytes) -> bytes:
    import time

    time.sleep(0.2)  # the chunks closed after it are compressed first; it must still come first
    return data


@pytest.mark.parametrize(("attachment_on_a_worker", "ended_early"), [(False, False), (True, False), (True, True)])
def test_stream_layout_equals_the_mcap_writer(attachment_on_a_worker: bool, ended_early: bool) -> None:
    channels = [
        mcap_bulk.ChannelDefinition("/a", "A", b'{"type": "object"}'),
        mcap_bulk.ChannelDefinition("/b", "B", b"{}"),
    ]
    rng = np.random.default_rng(0)
    messages = [(1 + k % 2, k, 1_000 * k + 7, orjson.dumps({"x": rng.normal(size=3).tolist()})) for k in range(2_000)]
    chunk_size = 20_000  # several chunks

    ours = io.BytesIO()
    # the mcap writer compresses at zstd's default level 3; one bulk call, then single messages
    stream = mcap_bulk.McapStream(ours, channels, library="test", chunk_size=chunk_size, compression_level=3)
    columns = [np.array(column) for column in list(zip(*messages[:1_000], strict=True))[:3]]
    stream.add_messages(*columns, [payload for *_, payload in messages[:1_000]])
    attachment = stream.submit(_slowly, b"\x00" * 100) if attachment_on_a_worker else b"\x00" * 100
    stream.add_attachment("part", "application/octet-stream", attachment, log_time=5)
    for channel_id, sequence, time, payload in messages[1_000:]:
        stream.add_message(channel_id, sequence, time, payload)
    if ended_early:  # the last chunk compresses from here on; it is still written after the metadata
        stream.end_messages()
        with pytest.raises(ValueError, match="end_messages"):
            stream.add_message(1, 0, 10**9, b"{}")
    stream.add_metadata("meta", {"k": "v"})
    stream.finish()

    reference = io.BytesIO()
    writer = Writer(reference, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True)
    writer.start(profile="", library="test")
    ids = [
        writer.register_channel(c.topic, "json", writer.register_schema(c.schema_name, "jsonschema", c.schema))
        for c in channels
    ]
    for channel_id, sequence, time, payload in messages[:1_000]:
        writer.add_message(ids[channel_id - 1], time, payload, time, sequence)
    writer.add_attachment(0, 5, "part", "application/octet-stream", b"\x00" * 100)
    for channel_id, sequence, time, payload in messages[1_000:]:
        writer.add_message(ids[channel_id - 1], time, payload, time, sequence)
    writer.add_metadata("meta", {"k": "v"})
    writer.finish()

    assert ours.getvalue() == reference.getvalue()


# ---------------------------------------------------------------------------------------------- foreign logs


def _write_foreign_log(
    path: Path, joint_states: list[dict[str, Any]], times: list[int], reference: dict[int, Any]
) -> None:
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start()
        schema = writer.register_schema("sensor_msgs/msg/JointState", "jsonschema", b"{}")
        joints = writer.register_channel("/joint_states", "json", schema)
        desired = writer.register_channel("/desired", "json", writer.register_schema("Desired", "jsonschema", b"{}"))
        image = writer.register_channel("/camera", "cdr", writer.register_schema("Image", "ros2msg", b""))
        for time, message in zip(times, joint_states, strict=True):
            writer.add_message(joints, time, orjson.dumps(message), time)
        for time, message in reference.items():
            writer.add_message(desired, time, orjson.dumps(message), time)
        writer.add_message(image, times[0], b"\x00\x01", times[0])
        writer.finish()


def _joint_state(position: list[float], velocity: list[float] | None = None) -> dict[str, Any]:
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
        "name": ["shoulder", "elbow"],
        "position": position,
        "velocity": velocity or [],
        "effort": [],
    }


def test_foreign_log_reads_into_the_frame(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    start = 5_000_000_000  # a robot clock, not zero
    times = [start + k * 10_000_000 for k in range(4)]  # 100 Hz
    joint_states = [_joint_state([0.1 * k, -0.1 * k], [1.0, 2.0]) for k in range(4)]
    # the reference arrives at 50 Hz, 1 ms before each joint state it precedes
    reference = {start - 1_000_000: {"position": [0.0, 0.0]}, start + 19_000_000: {"position": [0.5, -0.5]}}
    _write_foreign_log(path, joint_states, times, reference)

    log = runlog.read_run_log(path, reference_topic="/desired")

    assert log.frame.columns == [
        "time",
        "position_1",
        "position_2",
        "velocity_1",
        "velocity_2",
        "ref_position_1",
        "ref_position_2",
        "error_position_1",
        "error_position_2",
    ]
    np.testing.assert_array_equal(log.frame["time"].to_numpy(), [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_array_equal(log.frame["position_1"].to_numpy(), [0.0, 0.1, 0.2, 0.30000000000000004])
    np.testing.assert_array_equal(log.frame["ref_position_1"].to_numpy(), [0.0, 0.0, 0.5, 0.5])
    np.testing.assert_allclose(log.frame["error_position_2"].to_numpy(), [0.0, 0.1, -0.3, -0.2])
    assert log.joint_names == ("shoulder", "elbow")
    assert log.metadata == {}
    assert log.topics == ("/camera", "/desired", "/joint_states")


def test_foreign_log_with_unsorted_messages_is_sorted_by_time(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    times = [30, 10, 20]
    _write_foreign_log(path, [_joint_state([float(t), 0.0]) for t in times], times, {0: {"position": [1.0, 1.0]}})

    frame = runlog.read_run_log(path, reference_topic="/desired").frame

    np.testing.assert_array_equal(frame["position_1"].to_numpy(), [10.0, 20.0, 30.0])
    np.testing.assert_array_equal(frame["time"].to_numpy(), [0.0, 1e-8, 2e-8])


def test_inconsistent_array_lengths_are_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    _write_foreign_log(path, [_joint_state([0.0, 0.0]), _joint_state([0.0, 0.0, 0.0])], [0, 1], {})

    with pytest.raises(InputError, match=r"inconsistent array lengths"):
        runlog.read_run_log(path, reference_topic="/desired")


def test_velocity_of_the_wrong_length_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    _write_foreign_log(path, [_joint_state([0.0, 0.0], [1.0])], [0], {})

    with pytest.raises(InputError, match=r"'velocity'.*expected 2"):
        runlog.read_run_log(path, reference_topic="/desired")


def test_a_cdr_channel_of_another_type_that_is_read_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    _write_foreign_log(path, [_joint_state([0.0, 0.0])], [0], {})

    with pytest.raises(InputError, match=r"'/camera' is CDR of type 'Image'; only sensor_msgs/msg/JointState or"):
        runlog.read_run_log(path, joint_states_topic="/joint_states", reference_topic="/camera")


# ---------------------------------------------------------------------------------------------- errors


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"missing\.mcap: no such file"):
        runlog.read_run_log(tmp_path / "missing.mcap")


def test_garbage_bytes(tmp_path: Path) -> None:
    path = tmp_path / "garbage.mcap"
    path.write_bytes(b"this is not an mcap file at all" * 10)

    with pytest.raises(InputError, match=r"garbage\.mcap: not an MCAP file"):
        runlog.read_run_log(path)


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")

    with pytest.raises(InputError, match=r"not an MCAP file"):
        runlog.read_log_metadata(path)


@pytest.mark.parametrize("cut", [1, 100, 10_000])
def test_truncated_file(log_path: Path, cut: int) -> None:
    log_path.write_bytes(log_path.read_bytes()[:-cut])

    with pytest.raises(InputError, match=r"run\.mcap: truncated MCAP file .*`mcap recover") as error:
        runlog.read_run_log(log_path)
    assert "\n" not in str(error.value)


def test_log_without_joint_states_names_its_topics(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start()
        channel = writer.register_channel("/odom", "json", writer.register_schema("Odom", "jsonschema", b"{}"))
        writer.add_message(channel, 0, b"{}", 0)
        writer.finish()

    with pytest.raises(InputError, match=r"no '/joint_states' channel \(topics: /odom\)"):
        runlog.read_run_log(path)


# ---------------------------------------------------------------------------------------------- atomic writing


def test_a_write_that_fails_midway_leaves_nothing(
    tmp_path: Path, run: loop.Run, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fail(*_args: Any, **_kwargs: Any) -> None:
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(mcap_bulk.McapStream, "add_metadata", fail)  # after the chunks were written
    target = tmp_path / "out" / "run.mcap"

    with pytest.raises(RuntimeError, match="disk on fire"):
        runlog.write_run_log(target, run, METADATA)
    assert os.listdir(tmp_path / "out") == []


def test_a_failed_write_keeps_the_previous_log(log_path: Path, run: loop.Run, monkeypatch: pytest.MonkeyPatch) -> None:
    before = log_path.read_bytes()
    monkeypatch.setattr(runlog._RunLogEncoder, "write", lambda *_: (_ for _ in ()).throw(RuntimeError("boom")))

    with pytest.raises(RuntimeError):
        runlog.write_run_log(log_path, run, METADATA)
    assert log_path.read_bytes() == before
    assert sorted(os.listdir(log_path.parent)) == ["run.mcap"]


def test_unwritable_location_is_an_input_error(tmp_path: Path, run: loop.Run) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")

    with pytest.raises(InputError, match=r"file/run\.mcap: cannot write"):
        runlog.write_run_log(blocker / "run.mcap", run, METADATA)


def test_reserved_metadata_key_is_refused(tmp_path: Path, run: loop.Run) -> None:
    with pytest.raises(ValueError, match="reserved"):
        runlog.write_run_log(tmp_path / "run.mcap", run, {runlog.JSON_KEYS: "x"})
    assert not list(tmp_path.iterdir())


def test_frame_dtypes_are_float64(log_path: Path) -> None:
    frame = runlog.read_run_log(log_path, use_columnar=False).frame

    assert set(frame.schema.values()) == {pl.Float64}


def test_a_log_without_samples_is_an_input_error_on_both_paths(tmp_path: Path, run: loop.Run) -> None:
    empty = dataclasses.replace(run, **{f.name: getattr(run, f.name)[:0] for f in _ARRAY_FIELDS})
    path = runlog.write_run_log(tmp_path / "empty.mcap", empty, METADATA)

    assert runlog.read_log_metadata(path)["samples"] == 0
    for use_columnar in (True, False):
        with pytest.raises(InputError, match=r"'/joint_states' has no messages"):
            runlog.read_run_log(path, use_columnar=use_columnar)


_ARRAY_FIELDS = [f for f in dataclasses.fields(loop.Run) if f.type == "np.ndarray"]


def test_a_writer_that_fails_midway_leaves_no_compression_thread_and_no_file(tmp_path: Path, run: loop.Run) -> None:
    import threading

    def failing():
        yield from runlog.run_pieces(run, 100)
        raise RuntimeError("the loop failed")

    with pytest.raises(RuntimeError, match="the loop failed"):
        runlog.write_run_log_stream(tmp_path / "run.mcap", failing(), METADATA)
    assert not [t for t in threading.enumerate() if t.name.startswith("mcap-compress")]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("topic", ["/a_joint_states", "/robot/joint_states"])
def test_a_joint_states_topic_the_log_lacks_is_an_input_error_despite_the_columnar_copy(
    log_path: Path, topic: str
) -> None:
    """The columnar copy holds the default channels only: asked for another joint-states topic
    (one sorting before ``/joint_states``, one after), the reader must look for that channel, and
    a rafnn log has none."""
    with pytest.raises(InputError, match=rf"no '{topic}' channel"):
        runlog.read_run_log(log_path, joint_states_topic=topic)


def test_a_reference_topic_the_log_lacks_leaves_the_reference_out(log_path: Path) -> None:
    """Another reference topic than ``/reference`` (absent here): the frame has no reference columns."""
    frame = runlog.read_run_log(log_path, reference_topic="/zz_reference").frame
    assert "position_1" in frame.columns and "ref_position_1" not in frame.columns


def test_a_foreign_log_without_joint_names_numbers_them_from_one(tmp_path: Path) -> None:
    path = tmp_path / "robot.mcap"
    joint_states = [{**_joint_state([0.1 * k, 0.2 * k, 0.3 * k]), "name": []} for k in range(3)]
    _write_foreign_log(path, joint_states, [0, 10, 20], {})
    assert runlog.read_run_log(path, reference_topic="/desired").joint_names == ("joint1", "joint2", "joint3")
