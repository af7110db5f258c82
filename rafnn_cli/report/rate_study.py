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


def _cache_file(cache: Path, gain_set: GainSet, rate: float) -> Path:
    return cache / f"{gain_set.name}-{rate:g}hz.json"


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
    jobs: int | None = None,
) -> list[RateResult]:
    """Every gain set × rate of ``study``, in that order (cached under ``cache`` when given).

    The runs not in the cache are made in one batch (:mod:`rafnn_cli.sim.batch`, over ``jobs``
    threads). Their numbers are the batch kernel's summary over t ≥ the case's window start (the
    whole run when it stopped before): RMS ‖e‖, peak ‖τ‖ and peak finite |τ_d|, the formulas
    of the metrics code (tests/test_rate_study.py holds them to it).
    """
    from rafnn_cli.analysis.batch_metrics import batch_headline
    from rafnn_cli.analysis.metrics import MetricsSettings
    from rafnn_cli.provenance import config_hash
    from rafnn_cli.sim.batch import BatchConfig

    settings = MetricsSettings(window_start=float(study.case.metrics["window_start"] or 0.0))
    results: list[RateResult | None] = []
    missing = []  # (position, gain set, rate, request, digest, config)
    for gain_set in study.gain_sets:
        controller = runner.build_controller(gain_set)
        for rate in study.rates:
            case = with_spec(study.case, control_rate=rate, duration=study.duration)
            request = runner.RunRequest(case, gain_set, seed)
            digest = config_hash(request.configuration(controller))
            path = _cache_file(cache, gain_set, rate) if cache is not None else None
            cached = _read_cache(path, digest) if (path is not None and reuse) else None
            results.append(cached)
            if cached is None:
                spec = case.spec
                kernel = controller.kernel(len(spec.joint_names), spec.control_period, seed)
                missing.append((len(results) - 1, gain_set, rate, digest, path, BatchConfig(spec, kernel, seed)))
    runs = batch_headline([m[-1] for m in missing], [settings] * len(missing), jobs=jobs, headline=False)
    for (position, gain_set, rate, digest, path, _), run in zip(missing, runs, strict=True):
        result = RateResult(
            gain_set=gain_set.name,
            rate=rate,
            duration=study.duration,
            status=run.status,
            failure=run.failure,
            failure_time=run.failure_time,
            rms_error=run.summary["rms_error"],
            peak_torque=run.summary["peak_torque"],
            peak_desired_torque=run.summary["peak_desired_torque"],
            config_hash=digest,
        )
        if path is not None:
            _write_cache(path, result)
        if progress:
            state = run.status if run.status == "completed" else f"diverged at {run.failure_time:.3g} s"
            progress(f"rate study: {study.controller} {gain_set.name} at {rate:g} Hz: {state}")
        results[position] = result
    return [result for result in results if result is not None]
