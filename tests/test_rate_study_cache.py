"""The sample-rate study's cache: a file is used only when its result matches its checksum."""

from __future__ import annotations

import json
import math
from pathlib import Path

from rafnn_cli.report import rate_study
from rafnn_cli.report.rate_study import RateResult


def _result(**changes: object) -> RateResult:
    values: dict[str, object] = dict(
        gain_set="paper",
        rate=2000.0,
        duration=10.0,
        status="completed",
        failure=None,
        failure_time=None,
        rms_error=0.0123,
        peak_torque=41.5,
        peak_desired_torque=55.0,
        torque_total_variation=math.nan,
        convergence_time=1.25,
        config_hash="ab" * 32,
    )
    values.update(changes)
    return RateResult(**values)  # type: ignore[arg-type]


def _same(a: RateResult | None, b: RateResult) -> bool:
    assert a is not None
    return all(
        (x == y) or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
        for x, y in zip(a.__dict__.values(), b.__dict__.values(), strict=True)
    )


def test_a_written_result_reads_back_equal(tmp_path: Path) -> None:
    for result in (_result(), _result(rate=math.inf, status="diverged", failure="non-finite", failure_time=3.5)):
        path = tmp_path / f"{result.rate}.json"
        rate_study._write_cache(path, result)
        assert _same(rate_study._read_cache(path, result.config_hash), result)


def test_an_edited_result_is_not_used(tmp_path: Path) -> None:
    result = _result()
    path = tmp_path / "cached.json"
    rate_study._write_cache(path, result)
    document = json.loads(path.read_text(encoding="utf-8"))
    document["result"]["rms_error"] = 0.0001  # still valid JSON, still the run's hash: only the checksum tells
    path.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    assert rate_study._read_cache(path, result.config_hash) is None


def test_another_configuration_or_format_is_not_used(tmp_path: Path) -> None:
    result = _result()
    path = tmp_path / "cached.json"
    rate_study._write_cache(path, result)
    assert rate_study._read_cache(path, "cd" * 32) is None
    document = json.loads(path.read_text(encoding="utf-8"))
    document["format"] = "rafnn.rate-study/2"
    path.write_text(json.dumps(document), encoding="utf-8")
    assert rate_study._read_cache(path, result.config_hash) is None


def test_a_damaged_file_is_not_used(tmp_path: Path) -> None:
    path = tmp_path / "cached.json"
    rate_study._write_cache(path, _result())
    path.write_bytes(path.read_bytes()[:-40])
    assert rate_study._read_cache(path, _result().config_hash) is None
