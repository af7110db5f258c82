"""The log writer's bulk message layout is the per-message JSON and MCAP records, byte for byte.

``runlog.piece_records`` writes every channel's messages from templates in one compiled loop
(``logs/_record_layout.py``); these tests hold it to what one ``orjson.dumps`` of each message's
dict gives (non-finite numbers, negative zero, tiny and huge values included) and to the records
``McapStream.add_messages`` lays out from those payloads (itself checked against mcap's Writer).
"""

from __future__ import annotations

import dataclasses
import io
import math

import numpy as np
import orjson
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs import _mcap_bulk as mcap_bulk
from rafnn_cli.logs import _record_layout as layout
from rafnn_cli.logs import runlog
from rafnn_cli.logs.robot_model import arm_model, frame_transforms
from rafnn_cli.runner import RunRequest, execute


@pytest.fixture(scope="module")
def case_and_run():
    case = load_case("disturbance", duration=0.06)
    run = execute(RunRequest(case, load_gain_set("rafnn"), 0))
    odd = [math.nan, math.inf, -math.inf, -0.0, 1e-300, 1.5e300, 5e-324]
    position, commanded, adaptation = run.position.copy(), run.commanded.copy(), run.adaptation.copy()
    position[1:3, :] = np.reshape(odd[:6], (2, 3))
    commanded[4, :] = odd[4:]
    adaptation[5, : len(odd)] = odd
    return case, dataclasses.replace(run, position=position, commanded=commanded, adaptation=adaptation)


def _message_dicts(run, log_time: np.ndarray, model) -> dict[str, list[dict]]:
    def floats(row: np.ndarray) -> list[float]:
        return [float(v) for v in row]

    seconds, nanos = np.divmod(log_time, 1_000_000_000)
    stamps = list(zip(seconds.tolist(), nanos.tolist(), strict=True))
    rows = range(len(log_time))
    tf_every = runlog._tf_decimation(run.time, runlog.TF_RATE)
    return {
        "/joint_states": [
            {
                "header": {"stamp": {"sec": sec, "nsec": nsec}, "frame_id": ""},
                "name": list(run.joint_names),
                "position": floats(run.position[k]),
                "velocity": floats(run.velocity[k]),
                "effort": floats(run.applied[k]),
            }
            for k, (sec, nsec) in zip(rows, stamps, strict=True)
        ],
        "/reference": [
            {
                "position": floats(run.ref_position[k]),
                "velocity": floats(run.ref_velocity[k]),
                "acceleration": floats(run.ref_acceleration[k]),
            }
            for k in rows
        ],
        "/control": [{"desired": floats(run.desired[k]), "commanded": floats(run.commanded[k])} for k in rows],
        "/disturbance": [{"torque": floats(run.disturbance[k])} for k in rows],
        "/adaptation": [dict(zip(run.adaptation_names, floats(run.adaptation[k]), strict=True)) for k in rows],
        "/tf": [frame_transforms(model, *stamps[k], floats(run.position[k])) for k in rows[::tf_every]],
    }


def test_every_channels_payloads_are_the_json_of_the_message_dicts(case_and_run) -> None:
    case, run = case_and_run
    model = arm_model(case.spec)
    log_time = runlog.DEFAULT_START_EPOCH_NS + runlog.nanoseconds(run.time)

    payloads = runlog.piece_payloads(run, log_time, model)
    expected = {topic: [orjson.dumps(m) for m in ms] for topic, ms in _message_dicts(run, log_time, model).items()}

    assert list(payloads) == list(expected)
    for topic, messages in expected.items():
        assert payloads[topic] == messages, topic
    assert b"null" in payloads["/joint_states"][1] and b"-0.0" in payloads["/adaptation"][5]


def test_laid_out_records_are_the_records_of_add_messages(case_and_run) -> None:
    case, run = case_and_run
    model = arm_model(case.spec)
    log_time = runlog.DEFAULT_START_EPOCH_NS + runlog.nanoseconds(run.time)
    topics = runlog._piece_topics(run, model)
    ids = {topic: index + 1 for index, topic in enumerate(topics)}
    channels = [mcap_bulk.ChannelDefinition(topic, "s", b"{}") for topic in topics]
    records = runlog.piece_records(run, log_time, 17, ids, model, tf_every=4)

    def file(fill) -> bytes:
        out = io.BytesIO()
        stream = mcap_bulk.McapStream(out, channels, library="test", chunk_size=10_000)  # several chunks
        fill(stream)
        stream.finish()
        return out.getvalue()

    channel_ids = np.array([ids[t] for t in topics])[records.template]
    laid_out = file(lambda s: s.add_message_records(records.data, channel_ids, log_time[records.sample], records.size))
    one_by_one = file(
        lambda s: s.add_messages(channel_ids, 17 + records.sample, log_time[records.sample], records.payloads())
    )
    assert laid_out == one_by_one
    tf = records.sample[records.template == topics.index("/tf")]
    np.testing.assert_array_equal(tf, np.arange(3, len(run.time), 4))  # run samples 20, 24, ... (17 + 3)


def test_a_template_that_takes_more_numbers_than_its_stream_has_is_refused() -> None:
    streams = layout.Streams()
    numbers = streams.numbers(np.array([[1.0, 2.0]]))
    template = layout.MessageTemplate(1).text(b"[").numbers(numbers, 3).text(b"]")

    with pytest.raises(ValueError, match="more numbers"):
        layout.lay_out([template], streams, np.array([0]), 0)
    two = layout.MessageTemplate(1).text(b"[").numbers(numbers, 2).text(b"]")
    assert layout.lay_out([two], streams, np.array([5]), 0).payloads() == [b"[1.0,2.0]"]


def test_a_layout_that_fails_on_the_worker_fails_the_write_and_leaves_nothing(
    tmp_path, case_and_run, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading

    case, run = case_and_run
    calls = []

    def failing(*arguments):
        calls.append(threading.current_thread().name)
        if len(calls) > 1:
            raise ValueError("a message template takes more numbers than its stream holds")
        return real(*arguments)

    real = layout.lay_out
    monkeypatch.setattr(layout, "lay_out", failing)
    with pytest.raises(ValueError, match="more numbers"):
        runlog.write_run_log_stream(tmp_path / "run.mcap", runlog.run_pieces(run, 20), {}, arm=arm_model(case.spec))
    assert calls[0].startswith("mcap-compress")  # laid out on the writer's worker thread
    assert not [t for t in threading.enumerate() if t.name.startswith("mcap-compress")]
    assert list(tmp_path.iterdir()) == []
