"""Kept metrics: used only for the same log bytes, settings and names, and only when they verify."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from rafnn_cli import runner
from rafnn_cli.analysis import comparison, metric_cache
from rafnn_cli.analysis.comparison import run_comparison
from rafnn_cli.analysis.metrics import compute_available, with_ideal_torque
from rafnn_cli.config import load_case
from rafnn_cli.logs.runlog import read_run_log


@pytest.fixture
def measured(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The logs measured (not taken from the cache), by file name."""
    seen: list[str] = []
    original = comparison.compute_available

    def counted(frame, settings, names=None):
        seen.append("measured")
        return original(frame, settings, names)

    monkeypatch.setattr(comparison, "compute_available", counted)
    return seen


def _compare(root: Path, **kwargs):
    case = load_case("disturbance", duration=1.2)
    gain_sets = runner.resolve_gain_sets(["pid"], ())
    return run_comparison([case], gain_sets, seed=0, out=root, **kwargs).records[0]


def _same(a: dict, b: dict) -> bool:
    """Equal bit for bit (NaN equal to NaN)."""
    if list(a) != list(b):
        return False
    for name in a:
        x, y = a[name], b[name]
        xs, ys = (x, y) if isinstance(x, list) else ([x], [y])
        if type(x) is not type(y) or [float.hex(float(v)) for v in xs] != [float.hex(float(v)) for v in ys]:
            return False
    return True


def test_a_reused_log_takes_its_metrics_from_the_cache_bit_for_bit(tmp_path: Path, measured: list[str]) -> None:
    first = _compare(tmp_path)
    assert measured == ["measured"] and len(list((tmp_path / metric_cache.FOLDER).glob("*.json"))) == 1
    again = _compare(tmp_path)
    assert measured == ["measured"]  # not measured again
    case = load_case("disturbance", duration=1.2)
    fresh = compute_available(
        with_ideal_torque(read_run_log(first.log).frame, case.spec), comparison.metrics_settings(case)
    )
    assert _same(again.metrics, fresh) and _same(first.metrics, fresh)
    assert any(isinstance(v, list) for v in fresh.values())  # per-joint lists kept as lists
    assert "window.excess_torque_variation" in fresh  # τ* of the run's spec reached the frame


def test_other_names_settings_or_bytes_are_measured_again(tmp_path: Path, measured: list[str]) -> None:
    record = _compare(tmp_path)
    _compare(tmp_path, metric_names=["rms_error"])  # the headline set and one name: another key
    assert len(measured) == 2
    settings = comparison.metrics_settings(load_case("disturbance", duration=1.2))
    digest = metric_cache.file_sha256(record.log)
    keys = {
        metric_cache.metrics_key(digest, settings, None),
        metric_cache.metrics_key(digest, dataclasses.replace(settings, window_start=0.5), None),
        metric_cache.metrics_key(digest, settings, ["rms_error"]),
        metric_cache.metrics_key("0" * 64, settings, None),
    }
    assert len(keys) == 4


def test_a_changed_or_damaged_cache_file_is_measured_again_and_rewritten(tmp_path: Path, measured: list[str]) -> None:
    record = _compare(tmp_path)
    (kept,) = (tmp_path / metric_cache.FOLDER).glob("*.json")
    document = json.loads(kept.read_text())
    name, value = document["metrics"][0]
    document["metrics"][0] = [name, ["f", float.hex(123.0)]]  # an edited value, the old sha256
    kept.write_text(json.dumps(document))
    again = _compare(tmp_path)
    assert len(measured) == 2 and _same(again.metrics, record.metrics)
    assert json.loads(kept.read_text())["metrics"][0] == [name, value]  # rewritten with what was measured
    kept.write_text("{not json")
    assert _same(_compare(tmp_path).metrics, record.metrics) and len(measured) == 3
