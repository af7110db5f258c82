"""The rate study's numbers (made by the batch kernel) equal the metrics code on each single run.

Reference: the run of :func:`rafnn_cli.runner.execute`, its ``window.rms_error`` and
``window.peak_torque`` by :func:`compute_available` on the lean frame (the whole run when it
stopped before the window), and the peak of finite |τ_d| over the same samples. Relative 1e-12
(the kernel sums in another order than polars). One run diverges, so a partial run is covered.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.metrics import MetricsSettings, compute_available, run_metrics_frame
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.report.pipeline import RateStudy
from rafnn_cli.report.rate_study import run_rate_study


def _reference(run, window_start: float) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    values = compute_available(
        run_metrics_frame(run), MetricsSettings(window_start=window_start), ["window.rms_error", "window.peak_torque"]
    )
    steady = run.time >= window_start - 1e-9
    desired = np.abs(run.desired[steady] if steady.sum() >= 2 else run.desired)
    finite = desired[np.isfinite(desired)]
    return float(values["window.rms_error"]), float(values["window.peak_torque"]), float(finite.max())  # type: ignore[arg-type]


def test_rate_study_numbers_equal_the_single_run_path(tmp_path: Path) -> None:
    case = with_spec(load_case("simulation"), max_desired_torque=600.0)  # the literal law at 1 kHz trips it
    study = RateStudy(
        case=case,
        controller="rafnn",
        gain_sets=(load_gain_set("rafnn"), load_gain_set("rafnn", "paper-literal")),
        rates=(1000.0, 2000.0),
        duration=2.5,
    )
    results = run_rate_study(study, seed=0, cache=tmp_path, jobs=2)
    assert [(r.gain_set, r.rate) for r in results] == [(g.name, rate) for g in study.gain_sets for rate in study.rates]
    window_start = float(case.metrics["window_start"] or 0.0)
    statuses = set()
    for result, gain_set, rate in [
        (r, g, rate)
        for r, (g, rate) in zip(results, [(g, x) for g in study.gain_sets for x in study.rates], strict=True)
    ]:
        run = runner.execute(runner.RunRequest(with_spec(case, control_rate=rate, duration=2.5), gain_set, 0))
        statuses.add(run.status)
        assert (result.status, result.failure, result.failure_time) == (run.status, run.failure, run.failure_time)
        expected = _reference(run, window_start)
        got = (result.rms_error, result.peak_torque, result.peak_desired_torque)
        for value, want in zip(got, expected, strict=True):
            assert math.isfinite(want)
            assert value == pytest.approx(want, rel=1e-12, abs=0)
    assert statuses == {"completed", "diverged"}
    again = run_rate_study(study, seed=0, cache=tmp_path, jobs=1)  # from the cache
    assert again == results
