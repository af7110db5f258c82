"""A run log written piece by piece (the loop's chunks) is the log of the whole run, byte for byte.

``write_run_log`` cuts an in-memory run into pieces (``runlog.PIECE_SAMPLES``) only to bound
memory; ``write_run_log_stream`` takes the loop's chunks. Neither the piece size nor where the
pieces start may show in the file: message sequence numbers, ``/tf`` decimation and the robot
description at the first sample are the whole run's. Also: ``/tf`` at about its rate, and
pieces of one run must name the same joints.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs import runlog
from rafnn_cli.logs.robot_model import arm_model
from rafnn_cli.runner import RunRequest, execute

METADATA = {"case": "unit", "controller": "pid", "seed": 0, "versions": {"numpy": "x"}, "git_commit": "abc"}


@pytest.fixture(scope="module")
def case_and_run():
    case = load_case("disturbance", duration=0.25)
    return case, execute(RunRequest(case, load_gain_set("pid"), 0))


@pytest.mark.parametrize("piece", [1, 7, 100])
def test_a_log_written_in_pieces_is_the_whole_runs_log(tmp_path: Path, case_and_run, piece: int) -> None:
    case, run = case_and_run
    model = arm_model(case.spec)
    whole = runlog.write_run_log(tmp_path / "whole.mcap", run, METADATA, arm=model)
    pieces = runlog.write_run_log_stream(
        tmp_path / "pieces.mcap", runlog.run_pieces(run, piece), METADATA, arm=model, tf_rate=runlog.TF_RATE
    )
    assert whole.read_bytes() == pieces.read_bytes()


@pytest.mark.parametrize(("tf_rate", "every"), [(100.0, 10), (250.0, 4), (1000.0, 1), (5000.0, 1)])
def test_tf_is_written_at_about_its_rate(tmp_path: Path, case_and_run, tf_rate: float, every: int) -> None:
    """A 1-kHz log of 250 samples: /tf on every ``every``-th sample (1 kHz / tf_rate, at least every sample)."""
    case, run = case_and_run
    path = runlog.write_run_log_stream(
        tmp_path / "run.mcap", runlog.run_pieces(run), METADATA, arm=arm_model(case.spec), tf_rate=tf_rate
    )
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
    assert counts["/tf"] == -(-len(run.time) // every)
    assert counts["/joint_states"] == len(run.time)


@pytest.mark.parametrize("names", [("a", "b", "c"), ("joint1", "joint2", "zz")])
def test_pieces_with_other_joint_names_are_refused(tmp_path: Path, case_and_run, names: tuple[str, ...]) -> None:
    _case, run = case_and_run
    first, second = list(runlog.run_pieces(run, 100))[:2]
    with pytest.raises(ValueError, match="same joint and adaptation names"):
        runlog.write_run_log_stream(tmp_path / "run.mcap", [first, dataclasses.replace(second, joint_names=names)], {})
    assert not (tmp_path / "run.mcap").exists()


@pytest.mark.parametrize("piece", [1, 100, 1000])
def test_a_columnar_copy_in_several_parts_holds_every_row(
    tmp_path: Path, case_and_run, monkeypatch: pytest.MonkeyPatch, piece: int
) -> None:
    """A run longer than one columnar part (FRAME_PART_ROWS, 16 384 rows: runs over ~16 s at 1 kHz)
    is stored as several parts; parts of 64 rows here, so that 250 rows leave a remainder after
    each full part: the parts read back give the messages' frame, row for row, and there are
    ceil(250 / 64) of them, named 00000, 00001, … in row order (docs/log-schema.md)."""
    _case, run = case_and_run
    monkeypatch.setattr(runlog, "FRAME_PART_ROWS", 64)
    path = runlog.write_run_log_stream(tmp_path / "run.mcap", runlog.run_pieces(run, piece), METADATA)
    with path.open("rb") as stream:
        parts = [a for a in make_reader(stream).iter_attachments() if runlog.is_frame_part(a.name)]
    assert [a.name for a in parts] == [f"rafnn.frame/{k:05d}.cols" for k in range(-(-len(run.time) // 64))]
    columnar = runlog.read_run_log(path, use_columnar=True).frame
    messages = runlog.read_run_log(path, use_columnar=False).frame
    assert columnar.height == messages.height == len(run.time)
    assert columnar.equals(messages)


def test_a_columnar_copy_that_lacks_a_row_is_not_used(
    tmp_path: Path, case_and_run, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The reader uses the columnar copy only when its row count equals the /joint_states message
    count (docs/log-schema.md): a copy one row short (written so by a broken writer) is ignored,
    and the frame is the messages' frame."""
    _case, run = case_and_run
    whole = runlog.read_run_log(runlog.write_run_log(tmp_path / "good.mcap", run, METADATA), use_columnar=False)
    columns_of = runlog.piece_frame_columns
    monkeypatch.setattr(
        runlog, "piece_frame_columns", lambda piece, start: {k: v[:-1] for k, v in columns_of(piece, start).items()}
    )
    path = runlog.write_run_log(tmp_path / "short.mcap", run, METADATA)
    monkeypatch.undo()
    assert runlog.read_run_log(path).frame.equals(whole.frame)
