"""Headline metrics of many in-memory runs at once (:mod:`rafnn_cli.sim.batch`), without frames.

:func:`batch_headline` gives, per configuration, the same headline numbers as
:func:`rafnn_cli.analysis.metrics.compute_available` on the run's lean frame (the windows and
the short-run fallback are chosen by the same rules; the spectrum is the same function on the
same samples); the sums are the kernel's, so the numbers agree to rounding (relative 1e-12,
tests/test_batch.py). A run that did not complete gives NaN for every metric, as ``compare
--samples`` has always counted it. The claims' metrics are numpy on arrays the runs return:
the excess torque variation from the steady window's applied torques and τ* of the
configuration's own plant (:mod:`rafnn_cli.sim.ideal_torque`), the disturbance's error
amplitude from the tracking error after the onset, by the frame path's own function.
Configurations in the continuous time model run in the lanes of
:func:`rafnn_cli.sim.lockstep.simulate_lockstep` (one member a lane by default: each its single
run's steps, so its numbers are the single run's, summed as the batch kernel sums them).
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
from rafnn_cli.sim.specs import STATUS_COMPLETED, STATUS_TEXT, SimulationSpec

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
    from rafnn_cli.sim.lockstep import simulate_lockstep

    plans = {}
    for index, config in enumerate(configs):
        times = config.spec.sample_times(0, config.spec.n_samples)
        plans[index] = (times, *windows_for(settings[index], times))
    sampled = [i for i, config in enumerate(configs) if not config.spec.continuous]
    continuous = [i for i, config in enumerate(configs) if config.spec.continuous]
    outcomes: dict[int, _Outcome] = {}
    if sampled:
        result = simulate_batch([configs[i] for i in sampled], [plans[i][1] for i in sampled], jobs=jobs)
        for row, index in enumerate(sampled):
            period = configs[index].spec.control_period
            completed = int(result.status[row]) == STATUS_COMPLETED
            outcomes[index] = _Outcome(
                int(result.status[row]),
                None if completed else float(int(result.last_period[row]) * period),
                result.summary[row],
                result.steady_torque[row],
                result.error[row],
            )
    if continuous:  # the continuous time model: its lanes (sim/lockstep.py)
        lanes = simulate_lockstep([configs[i] for i in continuous], [plans[i][1] for i in continuous], jobs=jobs)
        for row, index in enumerate(continuous):
            completed = int(lanes.status[row]) == STATUS_COMPLETED
            outcomes[index] = _Outcome(
                int(lanes.status[row]),
                None if completed else float(lanes.failure_time[row]),
                lanes.summary[row],
                lanes.steady_torque[row],
                lanes.error[row],
            )
    return [
        _measured(configs[index], outcomes[index], plans[index], setting, headline)
        for index, setting in enumerate(settings)
    ]


@dataclass(frozen=True)
class _Outcome:
    """A configuration's run as the kernels return it: status code, failure time, summary, torques."""

    status: int
    failure_time: float | None
    summary: np.ndarray
    steady_torque: np.ndarray | None
    error: np.ndarray | None  # q_d − q from Windows.error_first on (None: not asked for, or stopped)


def _measured(
    config: BatchConfig, outcome: _Outcome, plan: tuple, setting: MetricsSettings, headline: bool
) -> BatchRun:
    """The run's headline metrics from its summary numbers, steady torques and tracking error (NaN
    when it did not complete)."""
    names = headline_names(setting)
    times, windows, used, disturbed = plan
    summary = dict(zip(SUMMARY_NAMES, outcome.summary, strict=True))
    completed = outcome.status == STATUS_COMPLETED
    if not headline:
        metrics = {}
    elif not completed:
        metrics = {name: math.nan for name in names}
    else:
        values = {name: float(summary[key]) for name, key in _FROM_SUMMARY.items()}
        torque = outcome.steady_torque
        assert torque is not None
        if len(torque) >= WELCH_MIN_SEGMENT:  # else unavailable (NaN), as compute_available leaves it out
            values[SPECTRUM_METRIC] = high_frequency_fraction(times[windows.window_first :], torque, used).vector
        if disturbed:
            values[HEADLINE_DISTURBANCE_METRIC] = after_before_ratio(
                summary["rms_error_after"], summary["rms_error_before"]
            )
        steady_times = times[windows.window_first :]
        ideal = _ideal_torque(config.spec, windows.window_first, len(steady_times))
        values[EXCESS_METRIC] = excess_torque_variation(steady_times, torque, ideal)
        if outcome.error is not None and setting.disturbance_frequency is not None:
            values[HEADLINE_AMPLITUDE_METRIC] = error_amplitude(
                times[windows.error_first :], outcome.error, setting.disturbance_frequency
            ).vector
        metrics = {name: values.get(name, math.nan) for name in names}
    return BatchRun(
        "completed" if completed else "diverged",
        None if completed else STATUS_TEXT[outcome.status],
        outcome.failure_time,
        metrics,
        {key: float(value) for key, value in summary.items()},
    )
