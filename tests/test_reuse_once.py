"""A reused log is verified and read once (not once by the store's lookup and again by the reader),
and a file that does not verify or holds another configuration is still never reused."""

from __future__ import annotations

from pathlib import Path

import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.comparison import run_comparison
from rafnn_cli.config import load_case
from rafnn_cli.logs import integrity, runlog
from rafnn_cli.logs.runlog import read_log_metadata, read_run_log


def request(seed: int = 0, controller: str = "pid") -> runner.RunRequest:
    case = load_case("simulation", duration=0.2)
    (gain_set,) = runner.resolve_gain_sets([controller], ()).values()
    return runner.RunRequest(case, gain_set, seed)


def _numbers(metrics: dict) -> dict:
    """Metrics as exact text (NaN equal to NaN): kept values are new float objects, and a NaN
    equals another only when it is the same object."""
    return {
        k: [float.hex(float(x)) for x in v] if isinstance(v, list) else float.hex(float(v)) for k, v in metrics.items()
    }


@pytest.fixture
def scans(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """Every file :func:`integrity.scan_log` verifies, in order."""
    seen: list[Path] = []
    original = integrity.scan_log

    def counted(path: Path, **kwargs):
        seen.append(Path(path))
        return original(path, **kwargs)

    monkeypatch.setattr(runlog, "scan_log", counted)
    return seen


def test_a_stored_log_is_verified_once_and_read_as_the_reader_reads_it(tmp_path: Path, scans: list[Path]) -> None:
    made = runner.run_to_log(request(), tmp_path)
    scans.clear()
    found = runner.read_stored_log(request(), tmp_path)
    assert found is not None
    outcome, log = found
    assert scans == [made.path]  # one pass: verified and read
    assert outcome.reused and outcome.path == made.path and outcome.config_hash == made.config_hash
    assert (outcome.status, outcome.failure, outcome.failure_time) == (made.status, made.failure, made.failure_time)
    assert log.frame.equals(read_run_log(made.path).frame)
    assert runner.read_stored_log(request(seed=3), tmp_path) is None  # nothing stored for that one


def test_a_damaged_or_foreign_file_is_not_read_as_the_stored_log(tmp_path: Path) -> None:
    made = runner.run_to_log(request(), tmp_path)
    data = bytearray(made.path.read_bytes())
    data[len(data) // 2] ^= 0x10
    made.path.write_bytes(bytes(data))
    assert runner.read_stored_log(request(), tmp_path) is None
    assert made.path.read_bytes() == bytes(data)  # left as it is
    other = runner.run_to_log(request(seed=5), tmp_path / "other")
    made.path.write_bytes(other.path.read_bytes())  # a seed-5 log under seed 0's name: verifies, wrong hash
    assert runner.read_stored_log(request(), tmp_path) is None
    assert read_log_metadata(made.path)["seed"] == 5


def test_a_reused_comparison_reads_each_log_once_with_the_same_numbers(tmp_path: Path, scans: list[Path]) -> None:
    case = load_case("simulation", duration=0.2)
    gain_sets = runner.resolve_gain_sets(["pid", "rafnn"], ())
    fresh = run_comparison([case], gain_sets, seed=0, out=tmp_path)
    scans.clear()
    reused = run_comparison([case], gain_sets, seed=0, out=tmp_path)
    assert sorted(scans) == sorted(r.log for r in fresh.records)  # each once
    assert all(r.reused for r in reused.records)
    assert [(r.log, _numbers(r.metrics), r.status, r.config_hash) for r in reused.records] == [
        (r.log, _numbers(r.metrics), r.status, r.config_hash) for r in fresh.records
    ]


def test_a_damaged_log_met_by_a_comparison_is_reported_kept_and_made_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    case = load_case("simulation", duration=0.2)
    gain_sets = runner.resolve_gain_sets(["pid"], ())
    first = run_comparison([case], gain_sets, seed=0, out=tmp_path).records[0]
    data = bytearray(first.log.read_bytes())
    data[len(data) // 2] ^= 0x10
    first.log.write_bytes(bytes(data))
    messages: list[str] = []
    capsys.readouterr()
    again = run_comparison([case], gain_sets, seed=0, out=tmp_path, progress=messages.append).records[0]
    assert not again.reused and again.log == first.log.with_name(f"{first.config_hash[:16]}-1.mcap")
    assert _numbers(again.metrics) == _numbers(first.metrics) and first.log.read_bytes() == bytes(data)
    warnings = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 1 and str(first.log) in warnings[0]  # output on stderr, not progress
    assert not any("warning" in m for m in messages)
