"""The batch kernels (sim/batch.py) on short runs: each summary number equals the frame path's
metric of the single run, every window edge and status shown; short enough to run with the
kernels interpreted (the mutation group of sim/batch.py; test_batch.py is the 3-s version).

The expectation is :func:`compute_available` on the single run's frame (polars, another module:
it is tested against plain-Python references in test_metrics_reference.py), so a wrong window
index, norm or reduction in the batch kernel shows as a difference.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.metrics import MetricsSettings
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.sim import batch
from rafnn_cli.sim.batch import BatchConfig, Windows
from rafnn_cli.sim.loop import run_closed_loop
from tests.batch_checks import assert_batch_matches_single_runs, assert_order_does_not_matter, headline_batch


def _onset_at(case, onset: float):  # type: ignore[no-untyped-def]
    terms = tuple(dataclasses.replace(t, onset=onset) if t.onset > 0 else t for t in case.spec.disturbances)
    return with_spec(case, disturbances=terms)


def _configs() -> tuple[list[BatchConfig], list[MetricsSettings]]:
    """Per controller: a 0.4-s disturbance run with the onset at 0.2 s and a steady window from
    0.1 s (before/after windows, a window inside the run), a 0.05-s run with the window beyond
    its end (the whole-run fallback), a 0.006-s one (no spectrum), a 12-sample one whose window
    holds exactly 2 samples (the least that is not the fallback); and two runs that diverge (a
    tight error bound) at different times; two seeds with sensor noise."""
    disturbance = _onset_at(load_case("disturbance", duration=0.4), 0.2)
    noisy = with_spec(disturbance, sensor=dataclasses.replace(disturbance.spec.sensor, position_noise=1e-4))
    short = load_case("simulation", duration=0.05)
    tiny = load_case("simulation", duration=0.006)
    edge = load_case("simulation", duration=0.012)  # with window_start 0.01 s: a window of exactly 2 samples
    two_left = MetricsSettings(window_start=0.01, convergence_threshold=0.05)
    inside = MetricsSettings(window_start=0.1, convergence_threshold=0.01, disturbance_onset=0.2)
    beyond = MetricsSettings(window_start=1.0, convergence_threshold=0.05)
    configs, settings = [], []
    for controller in ("rafnn", "nn", "pid"):
        built = runner.build_controller(load_gain_set(controller))
        runs = (
            (disturbance, inside, 0),
            (noisy, inside, 3),
            (short, beyond, 1),
            (tiny, beyond, 0),
            (edge, two_left, 0),
        )
        for case, setting, seed in runs:
            configs.append(BatchConfig(case.spec, built.kernel(3, case.spec.control_period, seed), seed))
            settings.append(setting)
        for bound in (0.004, 0.02):  # diverges within a few ms / later
            case = with_spec(short, max_position_error=bound)
            configs.append(BatchConfig(case.spec, built.kernel(3, case.spec.control_period, 0), 0))
            settings.append(beyond)
    return configs, settings


@pytest.fixture(scope="module")
def lean_batch():  # type: ignore[no-untyped-def]
    return headline_batch(*_configs())


def test_lean_batch_runs_match_single_runs(lean_batch) -> None:  # type: ignore[no-untyped-def]
    assert assert_batch_matches_single_runs(*lean_batch) == {"completed", "diverged"}


def test_lean_batch_does_not_depend_on_threads_chunks_or_order(lean_batch, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(batch, "CHUNK", 1)
    assert_order_does_not_matter(*lean_batch)


def _converged(error: np.ndarray, time: np.ndarray, threshold: float) -> float:
    """The time after which ‖e‖ stays below ``threshold``, the crossing interpolated linearly;
    0 if it never reaches it, NaN if the last sample is still at or above it."""
    above = [k for k, value in enumerate(error) if value >= threshold]
    if not above:
        return 0.0
    k = above[-1]
    if k == len(error) - 1:
        return math.nan
    fraction = (error[k] - threshold) / (error[k] - error[k + 1])
    return time[k] + fraction * (time[k + 1] - time[k]) - time[0]


def test_the_summary_numbers_by_hand() -> None:
    """One PID run of 200 samples: each summary column recomputed in plain numpy from the single
    run's arrays (‖e‖ and ‖τ‖ per sample, the steady window from index 10, the disturbance
    windows [5, 20) and [20, 35), three convergence thresholds: never reached, crossed, still
    above at the end)."""
    case = load_case("simulation", duration=0.2)
    kernel = runner.build_controller(load_gain_set("pid")).kernel(3, case.spec.control_period, 0)
    run = run_closed_loop(case.spec, kernel, 0)
    assert run.completed
    error = np.linalg.norm(run.ref_position - run.position, axis=1)
    torque = np.linalg.norm(run.applied, axis=1)
    peak_at = int(np.argmax(error))
    assert 0 < peak_at < len(error) - 1
    thresholds = (2.0 * error.max(), 0.5 * (error[peak_at] + error[-1]), min(error[-1], error.min()))
    windows = [Windows(window_first=10, before=(5, 20), after=(20, 35), threshold=t) for t in thresholds]
    result = batch.simulate_batch([BatchConfig(case.spec, kernel, 0)] * 3, windows, jobs=1)
    for row, threshold in enumerate(thresholds):
        summary = dict(zip(batch.SUMMARY_NAMES, result.summary[row], strict=True))
        steady = slice(10, None)
        np.testing.assert_allclose(summary["rms_error"], np.sqrt(np.mean(error[steady] ** 2)), rtol=1e-12)
        np.testing.assert_allclose(summary["max_error"], np.max(error[steady]), rtol=1e-12)
        np.testing.assert_allclose(summary["rms_torque"], np.sqrt(np.mean(torque[steady] ** 2)), rtol=1e-12)
        np.testing.assert_allclose(summary["peak_torque"], np.max(torque[steady]), rtol=1e-12)
        steps = np.linalg.norm(np.diff(run.applied[steady], axis=0), axis=1)
        variation = np.sum(steps) / (run.time[-1] - run.time[10])
        np.testing.assert_allclose(summary["torque_total_variation"], variation, rtol=1e-12)
        np.testing.assert_allclose(summary["peak_desired_torque"], np.max(np.abs(run.desired[steady])), rtol=1e-12)
        np.testing.assert_allclose(summary["rms_error_before"], np.sqrt(np.mean(error[5:20] ** 2)), rtol=1e-12)
        np.testing.assert_allclose(summary["rms_error_after"], np.sqrt(np.mean(error[20:35] ** 2)), rtol=1e-12)
        expected = _converged(error, run.time, threshold)
        if math.isnan(expected):
            assert math.isnan(summary["convergence_time"]), row
        else:
            assert summary["convergence_time"] == pytest.approx(expected, rel=1e-12, abs=1e-15), row
    assert [math.isnan(_converged(error, run.time, t)) for t in thresholds] == [False, False, True]
    assert _converged(error, run.time, thresholds[0]) == 0.0 < _converged(error, run.time, thresholds[1])


@pytest.mark.parametrize("start", [0.0, 5.0])
def test_the_convergence_time_counts_from_the_first_sample(start: float) -> None:
    """The kernel's convergence time is measured from the first sample's time (as the metrics'
    is), not from t = 0: ‖e‖ = 0.5, 0.3, 0.1, 0.05 at 10-ms steps crosses 0.2 half-way between
    the second and third samples, 15 ms after the first, wherever the run's clock starts (every
    run rafnn makes starts at t = 0, where a wrong sign of that offset cannot show)."""
    error = np.array([[0.5, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, 0.1], [0.05, 0.0, 0.0]])
    time = start + 0.01 * np.arange(4.0)
    assert batch._convergence_time(error, 4, 0.2, time) == pytest.approx(0.015, rel=1e-9)
