"""The sample-rate study: one controller's gain sets on one case at several control rates.

It answers "how does the literal paper law behave at 1, 2, 5, 10 kHz, and the default law?"
with a few numbers per run: steady RMS error, peak applied and desired torque, and whether
(and when) the run diverged. The runs are made in memory, like tuning's (a 30 s run at 10 kHz
would be a ~270 MB log); each result is cached as a small JSON file keyed by the hash of the
run's full configuration, so a warm report does not repeat them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rafnn_cli import runner
from rafnn_cli._atomic import write_text
from rafnn_cli.config import GainSet, with_spec
from rafnn_cli.report.pipeline import RateStudy

CACHE_FORMAT = "rafnn.rate-study/1"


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
    config_hash: str


def _summary(run, window_start: float) -> tuple[float, float, float]:  # run: simulate.Run
    """(RMS ‖e‖, peak ‖τ‖, peak |τ_d|) over t ≥ ``window_start``, or the whole run when it ended
    (diverged) before the window; the first two by the metrics code, like every other number."""
    from rafnn_cli.analysis.metrics import MetricsSettings, metric_value
    from rafnn_cli.logs.channels import run_frame

    frame = run_frame(run)
    settings = MetricsSettings(window_start=window_start)
    rms = metric_value(frame, "window.rms_error", settings)
    peak = metric_value(frame, "window.peak_torque", settings)
    if rms is None or peak is None:  # the run stopped before the window
        rms = metric_value(frame, "rms_error", settings)
        peak = metric_value(frame, "peak_torque", settings)
    steady = run.time >= window_start - 1e-9
    desired = np.abs(run.desired[steady] if steady.sum() >= 2 else run.desired)
    finite = desired[np.isfinite(desired)]
    peak_desired = float(finite.max()) if finite.size else math.nan
    return (math.nan if rms is None else rms), (math.nan if peak is None else peak), peak_desired


def _cache_file(cache: Path, gain_set: GainSet, rate: float, digest: str) -> Path:
    """One file per configuration: another duration or gain file never replaces a cached result."""
    return cache / f"{gain_set.name}-{rate:g}hz-{digest[:16]}.json"


def _read_cache(path: Path, digest: str) -> RateResult | None:
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
        if document.get("format") != CACHE_FORMAT or document.get("config_hash") != digest:
            return None
        values: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in document["result"].items()}
        values["failure"] = document["result"]["failure"]
        values["failure_time"] = document["result"]["failure_time"]
        return RateResult(**values)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _write_cache(path: Path, result: RateResult) -> None:
    values = {
        key: (None if isinstance(value, float) and not math.isfinite(value) else value)
        for key, value in asdict(result).items()
    }
    text = json.dumps({"format": CACHE_FORMAT, "config_hash": result.config_hash, "result": values}, indent=1)
    write_text(path, text + "\n", where="--runs")


def run_rate_study(
    study: RateStudy,
    *,
    seed: int,
    cache: Path | None,
    reuse: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[RateResult]:
    """Every gain set × rate of ``study``, in that order (cached under ``cache`` when given)."""
    from rafnn_cli.provenance import config_hash

    window_start = float(study.case.metrics["window_start"] or 0.0)
    results = []
    for gain_set in study.gain_sets:
        controller = runner.build_controller(gain_set)
        for rate in study.rates:
            case = with_spec(study.case, control_rate=rate, duration=study.duration)
            request = runner.RunRequest(case, gain_set, seed)
            digest = config_hash(request.configuration(controller))
            path = _cache_file(cache, gain_set, rate, digest) if cache is not None else None
            cached = _read_cache(path, digest) if (path is not None and reuse) else None
            if cached is not None:
                results.append(cached)
                continue
            run = runner.execute(request, controller)
            rms, peak, peak_desired = _summary(run, window_start)
            result = RateResult(
                gain_set=gain_set.name,
                rate=rate,
                duration=study.duration,
                status=run.status,
                failure=run.failure,
                failure_time=run.failure_time,
                rms_error=rms,
                peak_torque=peak,
                peak_desired_torque=peak_desired,
                config_hash=digest,
            )
            if path is not None:
                _write_cache(path, result)
            if progress:
                state = run.status if run.completed else f"diverged at {run.failure_time:.3g} s"
                progress(f"rate study: {study.controller} {gain_set.name} at {rate:g} Hz: {state}")
            results.append(result)
    return results
