"""The sample-rate study: one controller's gain sets on one case at several control rates.

It answers "how does the literal paper law behave at 1, 2, 5, 10 kHz, and the default law?"
with a few numbers per run: steady RMS error, peak applied and desired torque, and whether
(and when) the run diverged. The runs are made in memory, like tuning's (a 30 s run at 10 kHz
would be a ~270 MB log); each result is cached as a small JSON file keyed by the hash of the
run's full configuration, so a warm report does not repeat them. A cached file is
``{"format", "config_hash", "sha256", "result"}``; it is used only when it parses, names the run's
hash and its result matches its sha256 (of the result's canonical JSON); anything else is run again.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rafnn_cli import runner
from rafnn_cli._kept_json import KeptJson, canonical_json_sha256
from rafnn_cli._workers import Workers
from rafnn_cli.config import GainSet, with_spec
from rafnn_cli.report.pipeline import RateStudy

CACHE_FORMAT = "rafnn.rate-study/3"


@dataclass(frozen=True)
class RateResult:
    """One run of the study. Torques and errors over t ≥ the case's window start [rad, N m]."""

    gain_set: str
    rate: float  # [Hz]
    duration: float  # [s]
    status: str
    failure: str | None
    failure_time: float | None  # [s]
    rms_error: float  # ‖e‖ RMS [rad]
    peak_torque: float  # max ‖τ‖ applied [N m]
    peak_desired_torque: float  # max |τ_d| over the joints [N m]
    torque_total_variation: float  # window.torque_total_variation [N m/s] (NaN: the run stopped before the window)
    convergence_time: float  # [s] ‖e‖ below the case's band from then on (NaN: never, or the run diverged)
    config_hash: str


@dataclass(frozen=True)
class StudyRun:
    """What the study measures of one run, reduced in the worker that made it (numpy only, no
    polars): the lean metrics frame's arrays and the peak desired torque, a fifth of the run's
    bytes to send back (a 60-s run's full record is ~20 MB to pickle, send and unpickle)."""

    time: np.ndarray  # [s]
    error: np.ndarray  # q_d − q (samples, joints) [rad], as the run's tracking_error
    applied: np.ndarray  # τ (samples, joints) [N m]
    peak_desired_torque: float  # max finite |τ_d| over t ≥ the window start (the whole run when shorter) [N m]
    status: str
    failure: str | None
    failure_time: float | None  # [s]

    @property
    def completed(self) -> bool:
        return self.status == "completed"


def study_run(run, window_start: float) -> StudyRun:  # run: Run
    """``run`` reduced to what :func:`_summary` reads."""
    steady = run.time >= window_start - 1e-9
    desired = np.abs(run.desired[steady] if steady.sum() >= 2 else run.desired)
    finite = desired[np.isfinite(desired)]
    return StudyRun(
        time=run.time,
        error=run.tracking_error,
        applied=run.applied,
        peak_desired_torque=float(finite.max()) if finite.size else math.nan,
        status=run.status,
        failure=run.failure,
        failure_time=run.failure_time,
    )


def _summary(run: StudyRun, settings) -> tuple[float, float, float, float, float]:  # settings: MetricsSettings
    """(RMS ‖e‖, peak ‖τ‖, peak |τ_d|, TV(τ), t_conv) over t ≥ the window start, or the whole run
    when it ended (diverged) before the window; all but |τ_d| by the metrics code, like every
    other number. TV is NaN for a run that did not reach the window, t_conv for one that diverged."""
    from rafnn_cli.analysis.metrics import metric_value, metrics_frame

    frame = metrics_frame(run.time, run.error, run.applied)
    variation = metric_value(frame, "window.torque_total_variation", settings)
    converged = metric_value(frame, "convergence_time", settings) if run.completed else None
    rms = metric_value(frame, "window.rms_error", settings)
    peak = metric_value(frame, "window.peak_torque", settings)
    if rms is None or peak is None:  # the run stopped before the window
        rms = metric_value(frame, "rms_error", settings)
        peak = metric_value(frame, "peak_torque", settings)
    return _or_nan(rms), _or_nan(peak), run.peak_desired_torque, _or_nan(variation), _or_nan(converged)


def _or_nan(value: object) -> float:
    return math.nan if value is None else float(value)  # type: ignore[arg-type]


def rate_label(rate: float) -> str:
    """``continuous`` or the rate in Hz (as a file-name part and in tables)."""
    return "continuous" if math.isinf(rate) else f"{rate:g}hz"


def _cache_file(cache: Path, gain_set: GainSet, rate: float, digest: str) -> Path:
    """One file per configuration: another duration or gain file never replaces a cached result."""
    return cache / f"{gain_set.name}-{rate_label(rate)}-{digest[:16]}.json"


_KEPT = KeptJson(
    CACHE_FORMAT, key_field="config_hash", body_field="result", body_type=dict, digest=canonical_json_sha256, indent=1
)


def _read_cache(path: Path, digest: str) -> RateResult | None:
    kept = _KEPT.read(path, digest)  # None when edited or damaged: run again
    if kept is None:
        return None
    try:
        values: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in kept.items()}
        values["failure"] = kept["failure"]
        values["failure_time"] = kept["failure_time"]
        values["rate"] = math.inf if values["rate"] == "continuous" else float(values["rate"])
        return RateResult(**values)
    except (ValueError, KeyError, TypeError):
        return None


def _write_cache(path: Path, result: RateResult) -> None:
    values = {
        key: (None if isinstance(value, float) and not math.isfinite(value) else value)
        for key, value in asdict(result).items()
    }
    values["rate"] = "continuous" if math.isinf(result.rate) else result.rate
    _KEPT.write(path, result.config_hash, values)


def _execute(request: runner.RunRequest, window_start: float) -> StudyRun:  # a worker job (no polars)
    return study_run(runner.execute(request), window_start)


@dataclass(frozen=True)
class _RateEntry:
    """One gain set at one rate: its request and hash, its cache file, and its cached result or run."""

    request: runner.RunRequest
    rate: float
    duration: float
    digest: str
    path: Path | None
    made: RateResult | Future[StudyRun]


@dataclass
class PendingRates:
    """The study's runs: each cached result, or the run a worker is making; :meth:`results` measures."""

    study: RateStudy
    entries: list[_RateEntry]
    elsewhere: int = 0  # runs left to the other shards (``start_rate_study(shard=...)``)

    def reused(self) -> int:
        """How many results came from the cache."""
        return sum(isinstance(entry.made, RateResult) for entry in self.entries)

    def results(self, progress: Callable[[str], None] | None = None) -> list[RateResult]:
        """Every gain set × rate, in that order; each new result written to the cache."""
        settings = study_settings(self.study)
        results = []
        for entry in self.entries:
            if isinstance(entry.made, RateResult):
                results.append(entry.made)
                continue
            run = entry.made.result()
            rms, peak, peak_desired, variation, converged = _summary(run, settings)
            result = RateResult(
                gain_set=entry.request.gain_set.name,
                rate=entry.rate,
                duration=entry.duration,
                status=run.status,
                failure=run.failure,
                failure_time=run.failure_time,
                rms_error=rms,
                peak_torque=peak,
                peak_desired_torque=peak_desired,
                torque_total_variation=variation,
                convergence_time=converged,
                config_hash=entry.digest,
            )
            if entry.path is not None:
                _write_cache(entry.path, result)
            if progress:
                state = run.status if run.completed else f"diverged at {run.failure_time:.3g} s"
                label = rate_label(entry.rate)
                progress(f"rate study: {self.study.controller} {entry.request.gain_set.name} at {label}: {state}")
            results.append(result)
        return results


def study_settings(study: RateStudy):  # -> MetricsSettings
    """The metrics settings of the study's runs: its case's, without a disturbance onset."""
    from rafnn_cli.analysis.comparison import metrics_settings

    return dataclasses.replace(metrics_settings(study.case), disturbance_onset=None)


def start_rate_study(
    study: RateStudy,
    *,
    seed: int,
    cache: Path | None,
    reuse: bool = True,
    workers: Workers | None = None,
    shard: runner.Shard | None = None,
) -> PendingRates:
    """Every gain set × rate of ``study``: read from ``cache`` when there, else handed to ``workers``
    (None: run here, one after the other, when the results are asked for); with ``shard``, only
    that shard's runs."""
    from rafnn_cli.provenance import config_hash

    workers = workers or Workers(1)
    window_start = study_settings(study).window_start
    planned = []
    elsewhere = 0
    for gain_set in study.gain_sets:
        controller = runner.build_controller(gain_set)
        for rate in study.rates:
            duration = study.duration_at(rate)
            case = with_spec(study.case, control_rate=rate, duration=duration)
            request = runner.RunRequest(case, gain_set, seed)
            digest = config_hash(request.configuration(controller))
            if shard is not None and not shard.owns(digest):
                elsewhere += 1
                continue
            path = _cache_file(cache, gain_set, rate, digest) if cache is not None else None
            cached = _read_cache(path, digest) if (path is not None and reuse) else None
            planned.append((request, rate, duration, digest, path, cached))
    # the continuous runs (the longest) are handed out first, so the workers finish together
    made: dict[int, RateResult | Future[StudyRun]] = {}
    for index in sorted(range(len(planned)), key=lambda i: not math.isinf(planned[i][1])):
        cached = planned[index][5]
        made[index] = cached if cached is not None else workers.submit(_execute, planned[index][0], window_start)
    entries = [_RateEntry(*plan[:5], made[index]) for index, plan in enumerate(planned)]
    return PendingRates(study, entries, elsewhere)


def run_rate_study(
    study: RateStudy,
    *,
    seed: int,
    cache: Path | None,
    reuse: bool = True,
    progress: Callable[[str], None] | None = None,
    workers: Workers | None = None,
) -> list[RateResult]:
    """Every gain set × rate of ``study``, in that order (cached under ``cache`` when given)."""
    return start_rate_study(study, seed=seed, cache=cache, reuse=reuse, workers=workers).results(progress)
