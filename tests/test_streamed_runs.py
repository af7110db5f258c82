"""run_to_log streams the loop into the log (no whole run in memory) and keeps, on the way, frame
columns equal to those the written log reads back into; a diverged run the same."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.logs import runlog
from rafnn_cli.sim.specs import Run


def _request(case: str, controller: str, duration: float, gains: tuple[str, ...] = ()) -> runner.RunRequest:
    (gain_set,) = runner.resolve_gain_sets([controller], gains).values()
    return runner.RunRequest(load_case(case, duration=duration), gain_set, 0)


def _root_samples(piece: Run) -> float:
    """How many samples the allocation behind a piece's position holds (the loop writes a chunk's
    outputs into one block: its size over the bytes one sample takes in all the piece's arrays)."""
    array = piece.position
    while array.base is not None and isinstance(array.base, np.ndarray):
        array = array.base
    outputs = [value for value in vars(piece).values() if isinstance(value, np.ndarray) and value.ndim == 2]
    bytes_per_sample = sum(value.nbytes / len(value) for value in outputs if len(value))
    return array.nbytes / bytes_per_sample


def test_the_log_is_written_from_pieces_that_are_not_windows_of_a_whole_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[tuple[int, float]] = []
    encode = runlog.encode_run_log_stream

    def recording(stream, pieces, metadata, **options):
        def watched():
            for piece in pieces:
                seen.append((len(piece.time), _root_samples(piece)))
                yield piece

        return encode(stream, watched(), metadata, **options)

    monkeypatch.setattr(runlog, "encode_run_log_stream", recording)
    request = _request("simulation", "pid", 5.0)  # 5000 samples: three pieces
    outcome = runner.run_to_log(request, tmp_path)
    assert sum(rows for rows, _ in seen) == request.case.spec.n_samples == 5000
    assert len(seen) > 1
    # every piece's arrays are its own (at most a chunk), never a view into the whole run's
    assert max(root for _, root in seen) <= runner.STREAM_SAMPLES
    assert runlog.read_log_metadata(outcome.path)["samples"] == 5000


@pytest.mark.parametrize(
    ("case", "controller", "duration", "gains", "status"),
    [
        ("payload", "rafnn", 5.0, (), "completed"),
        ("disturbance", "rafnn", 30.0, ("paper-literal",), "diverged"),
    ],
)
def test_the_kept_columns_equal_the_logs_frame_bit_for_bit(
    tmp_path: Path, case: str, controller: str, duration: float, gains: tuple[str, ...], status: str
) -> None:
    request = _request(case, controller, duration, gains)
    outcome = runner.run_to_log(request, tmp_path, frame_columns=("error_position_", "effort_"))
    assert outcome.status == status and outcome.frame is not None
    read = runlog.read_run_log(outcome.path).frame
    expected = ["time", *(f"effort_{j}" for j in (1, 2, 3)), *(f"error_position_{j}" for j in (1, 2, 3))]
    assert outcome.frame.columns == expected
    for column in expected:
        np.testing.assert_array_equal(outcome.frame[column].to_numpy(), read[column].to_numpy(), err_msg=column)
    # and the messages (not only the columnar copy) hold the same numbers
    decoded = runlog.read_run_log(outcome.path, use_columnar=False).frame
    np.testing.assert_array_equal(outcome.frame["error_position_2"].to_numpy(), decoded["error_position_2"].to_numpy())
    reused = runner.run_to_log(request, tmp_path, frame_columns=("error_position_",))
    assert reused.reused and reused.frame is None and reused.status == status


def test_no_columns_asked_none_kept(tmp_path: Path) -> None:
    outcome = runner.run_to_log(_request("simulation", "pid", 0.5), tmp_path)
    assert outcome.frame is None and outcome.status == "completed"


def test_progress_is_reported_after_each_chunk_with_the_samples_written_so_far(tmp_path: Path) -> None:
    request = _request("simulation", "pid", 5.0)
    calls: list[tuple[int, int]] = []
    outcome = runner.run_to_log(request, tmp_path, progress=lambda done, total: calls.append((done, total)))

    total = request.case.spec.n_samples
    done = [d for d, _ in calls]
    assert {t for _, t in calls} == {total} and done[-1] == total == 5000
    assert done == sorted(set(done)) and len(done) == -(-total // runner.STREAM_SAMPLES)  # one per chunk
    assert runlog.read_log_metadata(outcome.path)["samples"] == total
    calls.clear()
    runner.run_to_log(request, tmp_path, progress=lambda done, total: calls.append((done, total)))
    assert calls == []  # reused: nothing run
