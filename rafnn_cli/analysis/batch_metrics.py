"""Headline metrics of many in-memory runs at once (:mod:`rafnn_cli.sim.batch`), without frames.

:func:`batch_headline` gives, per configuration, the same headline numbers as
:func:`rafnn_cli.analysis.metrics.compute_available` on the run's lean frame (the windows and
the short-run fallback are chosen by the same rules; the spectrum is the same function on the
same samples); the sums are the kernel's, so the numbers agree to rounding (relative 1e-12,
tests/test_batch.py). A run that did not complete gives NaN for every metric, as ``compare
--samples`` has always counted it. The claims' metrics are numpy on arrays the batch returns:
the excess torque variation from the steady window's applied torques and τ* of the
configuration's own plant (:mod:`rafnn_cli.sim.ideal_torque`), the disturbance's error
amplitude from the tracking error after the onset, by the frame path's own function. A
configuration in the continuous time model goes through the single-run path (the batch kernel
is the sampled loop's).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rafnn_cli.analysis.metrics import (
    AMPLITUDE_MIN_SAMPLES,
    DISTURBANCE_SETTLING,
    EDGE_TOLERANCE,
    EXCESS_METRIC,
    HEADLINE_AMPLITUDE_METRIC,
    HEADLINE_DISTURBANCE_METRIC,
    WELCH_MIN_SEGMENT,
    MetricsSettings,
    after_before_ratio,
    error_amplitude,
    headline_names,
    high_frequency_fraction,
)
from rafnn_cli.sim.batch import SUMMARY_NAMES, BatchConfig, Windows, simulate_batch
from rafnn_cli.sim.ideal_torque import ideal_torque
from rafnn_cli.sim.specs import STATUS_COMPLETED, SimulationSpec

_FROM_SUMMARY = {
    "window.rms_error": "rms_error",
    "window.max_error": "max_error",
    "convergence_time": "convergence_time",
    "window.rms_torque": "rms_torque",
    "window.peak_torque": "peak_torque",
    "window.torque_total_variation": "torque_total_variation",
}
SPECTRUM_METRIC = "window.torque_high_frequency_fraction"


@dataclass(frozen=True)
class BatchRun:
    """One configuration's outcome: status text, failure time [s], headline metrics (NaN for a
    run that did not complete), and the kernel's summary numbers (:data:`SUMMARY_NAMES`, over the
    samples it recorded, a stopped run's too; the steady window as the metrics' fallback)."""

    status: str
    failure: str | None
    failure_time: float | None
    metrics: dict[str, float]
    summary: dict[str, float]

    @property
    def peak_desired_torque(self) -> float:
        return self.summary["peak_desired_torque"]


def _index(times: np.ndarray, edge: float) -> int:
    return int(np.searchsorted(times, edge - EDGE_TOLERANCE, side="left"))


def windows_for(settings: MetricsSettings, times: np.ndarray) -> tuple[Windows, MetricsSettings, bool]:
    """The index windows of ``settings`` over a complete run's ``times``; the settings actually
    used (the fallback of :func:`compute_available`) and whether the disturbance windows hold."""
    import dataclasses

    used = settings
    before = after = (0, 0)
    disturbed = False
    onset = settings.disturbance_onset
    if onset is not None:
        length = settings.comparison_window if settings.comparison_window is not None else onset - times[0]
        period = float(np.median(np.diff(times)))
        fits = (
            length > 0
            and onset - length >= times[0] - EDGE_TOLERANCE
            and onset + length - period <= times[-1] + EDGE_TOLERANCE
        )
        before = (_index(times, onset - length), _index(times, onset))
        after = (_index(times, onset), _index(times, onset + length))
        disturbed = fits and before[1] - before[0] >= 2 and after[1] - after[0] >= 2
        if not disturbed:
            before = after = (0, 0)
            used = dataclasses.replace(used, disturbance_onset=None)
    first = _index(times, settings.window_start)
    error_first = None
    if len(times) - first < 2:
        first, disturbed, before, after = 0, False, (0, 0), (0, 0)
        used = dataclasses.replace(used, disturbance_onset=None, window_start=0.0)
    elif onset is not None and settings.amplitude_applies:
        error_first = _index(times, onset + DISTURBANCE_SETTLING)
        if len(times) - error_first < AMPLITUDE_MIN_SAMPLES:
            error_first = None
    return Windows(first, before, after, settings.convergence_threshold, error_first), used, disturbed


@functools.lru_cache(maxsize=64)
def _ideal_torque(spec: SimulationSpec, first: int, count: int) -> np.ndarray:
    """τ* of ``spec``'s samples ``first`` .. ``first + count - 1``, kept (read-only) for the other
    controllers run on the same plant: a population is paired, plant i is every controller's."""
    ideal = ideal_torque(spec, first, count)
    ideal.flags.writeable = False
    return ideal


def excess_torque_variation(times: np.ndarray, torque: np.ndarray, ideal: np.ndarray) -> float:
    """``excess_torque_variation`` (the vector value) of ``torque`` − ``ideal`` (samples, n) at ``times``."""
    steps = np.diff(torque - ideal, axis=0)
    return float(np.sqrt((steps * steps).sum(axis=1)).sum() / (times[-1] - times[0]))


def batch_headline(
    configs: Sequence[BatchConfig],
    settings: Sequence[MetricsSettings],
    *,
    jobs: int | None = None,
    headline: bool = True,
) -> list[BatchRun]:
    """Simulate every configuration (in ``jobs`` threads) and measure it with its ``settings``
    (``headline`` False: the summary numbers only, no spectrum)."""
    sampled = [i for i, config in enumerate(configs) if not config.spec.continuous]
    plans = {}
    for index in sampled:
        times = configs[index].spec.sample_times(0, configs[index].spec.n_samples)
        plans[index] = (times, *windows_for(settings[index], times))
    result = simulate_batch([configs[i] for i in sampled], [plans[i][1] for i in sampled], jobs=jobs)
    row_of = {index: row for row, index in enumerate(sampled)}
    runs = []
    for index, setting in enumerate(settings):
        if index not in row_of:  # the continuous time model: the single-run path
            runs.append(_single(configs[index], setting, headline))
            continue
        row = row_of[index]
        names = headline_names(setting)
        times, windows, used, disturbed = plans[index]
        summary = dict(zip(SUMMARY_NAMES, result.summary[row], strict=True))
        completed = int(result.status[row]) == STATUS_COMPLETED
        period = configs[index].spec.control_period
        failure_time = None if completed else float(int(result.last_period[row]) * period)
        if not headline:
            metrics = {}
        elif not completed:
            metrics = {name: math.nan for name in names}
        else:
            values = {name: float(summary[key]) for name, key in _FROM_SUMMARY.items()}
            torque = result.steady_torque[row]
            assert torque is not None
            if len(torque) >= WELCH_MIN_SEGMENT:  # else unavailable (NaN), as compute_available leaves it out
                values[SPECTRUM_METRIC] = high_frequency_fraction(times[windows.window_first :], torque, used).vector
            if disturbed:
                values[HEADLINE_DISTURBANCE_METRIC] = after_before_ratio(
                    summary["rms_error_after"], summary["rms_error_before"]
                )
            steady_times = times[windows.window_first :]
            ideal = _ideal_torque(configs[index].spec, windows.window_first, len(steady_times))
            values[EXCESS_METRIC] = excess_torque_variation(steady_times, torque, ideal)
            error = result.error[row]
            if error is not None and setting.disturbance_frequency is not None:
                values[HEADLINE_AMPLITUDE_METRIC] = error_amplitude(
                    times[windows.error_first :], error, setting.disturbance_frequency
                ).vector
            metrics = {name: values.get(name, math.nan) for name in names}
        runs.append(
            BatchRun(
                "completed" if completed else "diverged",
                result.failure(row),
                failure_time,
                metrics,
                {key: float(value) for key, value in summary.items()},
            )
        )
    return runs


def _single(config: BatchConfig, settings: MetricsSettings, headline: bool) -> BatchRun:
    """One configuration through :func:`run_closed_loop` and the lean frame (no summary numbers)."""
    from rafnn_cli.analysis.metrics import compute_available, run_metrics_frame
    from rafnn_cli.sim.loop import run_closed_loop

    run = run_closed_loop(config.spec, config.controller, config.seed)
    names = headline_names(settings)
    metrics: dict[str, float] = {}
    if headline:
        values = compute_available(run_metrics_frame(run, config.spec), settings, names) if run.completed else {}
        metrics = {name: float(values.get(name, math.nan)) for name in names}  # type: ignore[arg-type]
    return BatchRun(run.status, run.failure, run.failure_time, metrics, dict.fromkeys(SUMMARY_NAMES, math.nan))
