"""The sample-rate study measures each run from what its worker sends back (the lean metrics
frame's arrays and the peak desired torque): the same numbers, bit for bit, as measured from the
run's full frame."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.comparison import metrics_settings
from rafnn_cli.analysis.metrics import metric_value
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.logs.channels import run_frame
from rafnn_cli.report import rate_study


def _from_the_full_run(run, settings) -> tuple[float, ...]:
    """The study's numbers as they were computed from the whole run (its full frame)."""
    frame = run_frame(run)
    values = [metric_value(frame, name, settings) for name in ("window.rms_error", "window.peak_torque")]
    if None in values:
        values = [metric_value(frame, name, settings) for name in ("rms_error", "peak_torque")]
    steady = run.time >= settings.window_start - 1e-9
    desired = np.abs(run.desired[steady] if steady.sum() >= 2 else run.desired)
    finite = desired[np.isfinite(desired)]
    variation = metric_value(frame, "window.torque_total_variation", settings)
    converged = metric_value(frame, "convergence_time", settings) if run.completed else None
    return tuple(
        math.nan if v is None else float(v)
        for v in (*values, float(finite.max()) if finite.size else None, variation, converged)
    )


@pytest.mark.parametrize(("gain_set", "rate", "duration"), [("default", 2000.0, 3.0), ("paper", 1000.0, 12.0)])
def test_the_reduced_run_gives_the_full_runs_numbers(gain_set: str, rate: float, duration: float) -> None:
    case = load_case("simulation")
    settings = dataclasses.replace(metrics_settings(case), disturbance_onset=None)
    if gain_set == "paper":  # diverges at ~9.8 s: a window from 11 s is never reached
        settings = dataclasses.replace(settings, window_start=11.0)
    request = runner.RunRequest(
        with_spec(case, control_rate=rate, duration=duration), load_gain_set("rafnn", gain_set), 0
    )
    run = runner.execute(request)
    reduced = rate_study.study_run(run, settings.window_start)
    assert reduced.status == run.status and reduced.failure_time == run.failure_time
    got = rate_study._summary(reduced, settings)
    want = _from_the_full_run(run, settings)
    assert [float.hex(v) for v in got] == [float.hex(v) for v in want]
    if gain_set == "paper":  # diverged before the window: the whole-run fallback, no convergence time
        assert not run.completed and math.isnan(got[4])
