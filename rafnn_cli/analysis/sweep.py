"""The comparator-stiffness sweep: PID and NN scaled from RAFNN's own linear part, per world.

A factor k scales RAFNN's linear part (λ, K of the world's RAFNN gain set; docs/metrics.md, "The
comparator-stiffness sweep"):

- PID_k: K_p = k (λK + 1), K_d = k K, K_i = K_p / :data:`INTEGRAL_TIME`, the output clamp and the
  anti-windup clamp of ``pid/default``;
- NN_k: K_NN = k K, λ_NN = λ, Γ = RAFNN's k_W (mean over the rules), the rest as ``nn/default``.

The derived gain sets live in memory (:func:`sweep_gain_sets`); each is a configuration of its
own, so its runs' configuration hash differs by k. Every point runs on the nominal plant of each
case in the world's time model through :func:`rafnn_cli.analysis.batch_metrics.batch_headline`
(the sampled batch kernel, or the single-run path for a continuous case), RAFNN's own set with
them, and each run's numbers are kept under the hash of its configuration, the metrics settings
and the code that measures it (:func:`start_sweep`), so a second report runs nothing.

Claim 1 over the sweep (:func:`holds_up_to`): at each k it holds when RAFNN converges faster than
both rivals on every case by more than :data:`CONVERGENCE_RESOLUTION`; the sweep states the
largest k up to which it holds at every factor.
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from rafnn_cli._kept_json import KeptJson, canonical_json_sha256
from rafnn_cli.config import Case, GainSet, load_gain_set

if TYPE_CHECKING:
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.worlds import World
    from rafnn_cli.runner import RunRequest

SWEEP_FACTORS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0)
"""The stiffness factors k relative to RAFNN's linear part (docs/metrics.md)."""
INTEGRAL_TIME = 0.25
"""[s] PID_k's integral time K_p / K_i (``pid/default``'s)."""
CONVERGENCE_RESOLUTION = 0.05
"""[s] a difference of convergence times within this is a tie (docs/metrics.md, claim 1)."""
SMOOTHNESS_METRIC = "window.excess_torque_variation"
"""The sweep's smoothness measure, claim 2's (``[report.sweep] smoothness`` chooses another headline metric)."""
CONVERGENCE_METRIC = "convergence_time"
ERROR_METRIC = "window.rms_error"
RIVALS = ("nn", "pid")
SUBJECT = "rafnn"
CACHE_FORMAT = "rafnn.sweep/1"
MEASURING_MODULES = ("rafnn_cli.analysis.batch_metrics", "rafnn_cli.analysis.metrics", "rafnn_cli.sim.batch")
"""The code a sweep run's kept numbers depend on besides the run's configuration (its hash)."""
BATCH_CHUNK = 8
"""Sampled runs per worker job (one compiled batch call each)."""

Outcome = Literal["win", "tie", "loss"]


# --------------------------------------------------------------------------- the derived gain sets


def factor_label(factor: float) -> str:
    """``1.5x``: a factor as a gain-set name part and a table heading."""
    return f"{factor:g}x"


def sweep_gain_sets(
    subject: GainSet, factor: float, *, pid_base: GainSet | None = None, nn_base: GainSet | None = None
) -> dict[str, GainSet]:
    """PID_k and NN_k of ``subject`` (a RAFNN gain set) at ``factor`` k, as in-memory gain sets
    named ``stiffness-<k>x``; ``pid_base`` / ``nn_base`` (default ``pid/default``, ``nn/default``)
    give every value the definition does not scale."""
    from rafnn_cli import runner
    from rafnn_cli.controllers.rafnn import RafnnGains

    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"a stiffness factor must be a finite number > 0, got {factor!r}")
    rafnn: RafnnGains = runner.build_controller(subject).gains
    lam = [float(v) for v in rafnn.backstepping.lambda1]
    k = [float(v) for v in rafnn.backstepping.lambda2]
    weight_rate = [float(v) for v in rafnn.adaptation.weight_rate]
    pid_base = pid_base or load_gain_set("pid", "default")
    nn_base = nn_base or load_gain_set("nn", "default")
    proportional = [factor * (a * b + 1.0) for a, b in zip(lam, k, strict=True)]
    pid_table = {
        **pid_base.table,
        "description": f"PID at {factor:g} x RAFNN {subject.name}'s linear part (stiffness sweep)",
        "proportional": proportional,
        "derivative": [factor * b for b in k],
        "integral": [p / INTEGRAL_TIME for p in proportional],
    }
    nn_table = {
        **nn_base.table,
        "description": f"NN at {factor:g} x RAFNN {subject.name}'s linear part (stiffness sweep)",
        "backstepping": {**nn_base.table["backstepping"], "lambda1": lam, "lambda2": [factor * b for b in k]},
        "adaptation": {**nn_base.table["adaptation"], "rate": sum(weight_rate) / len(weight_rate)},
    }
    name = f"stiffness-{factor_label(factor)}"
    source = f"{subject.source} (stiffness sweep, k = {factor:g})"
    return {
        "nn": GainSet("nn", name, source, nn_table),
        "pid": GainSet("pid", name, source, pid_table),
    }


# --------------------------------------------------------------------------- claim 1 over the sweep


def convergence_outcome(subject: float, rival: float, resolution: float = CONVERGENCE_RESOLUTION) -> Outcome:
    """Whether ``subject`` converges faster than ``rival`` (NaN: never, slower than any time;
    two nevers tie; |Δ| ≤ ``resolution`` ties)."""
    if math.isnan(subject) and math.isnan(rival):
        return "tie"
    if math.isnan(subject):
        return "loss"
    if math.isnan(rival):
        return "win"
    difference = rival - subject
    if abs(difference) <= resolution:
        return "tie"
    return "win" if difference > 0 else "loss"


def claim_holds_at(subject: Mapping[str, float], rivals: Mapping[str, Mapping[str, float]]) -> bool:
    """Claim 1 at one factor: ``subject[case]`` (RAFNN's convergence time) wins against
    ``rivals[rival][case]`` on every case, for every rival."""
    return all(
        convergence_outcome(subject[case], times[case]) == "win" for times in rivals.values() for case in subject
    )


def holds_up_to(factors: Sequence[float], holds: Sequence[bool]) -> float | None:
    """The largest factor up to which the claim holds at every factor of the sweep (in increasing
    order); None when it does not hold at the first."""
    largest = None
    for factor, held in sorted(zip(factors, holds, strict=True)):
        if not held:
            break
        largest = factor
    return largest


def claim_statement(factors: Sequence[float], holds: Sequence[bool]) -> str:
    """Claim 1 as "holds against comparators up to k×" (the factors where it holds beyond that named)."""
    up_to = holds_up_to(factors, holds)
    beyond = [f for f, held in sorted(zip(factors, holds, strict=True)) if held and (up_to is None or f > up_to)]
    if up_to is None:
        text = f"does not hold, not even against comparators at {min(factors):g}× RAFNN's linear part"
    elif up_to == max(factors):
        text = f"holds against comparators up to {up_to:g}× RAFNN's linear part (every factor of the sweep)"
    else:
        text = f"holds against comparators up to {up_to:g}× RAFNN's linear part"
    if beyond:
        text += f" (and again at {', '.join(f'{f:g}×' for f in beyond)})"
    return text


# --------------------------------------------------------------------------- the runs


@dataclass(frozen=True)
class SweepRun:
    """One run of the sweep: a controller's set (RAFNN's own: ``factor`` None) on one case."""

    case: str
    controller: str
    gain_set: str
    factor: float | None
    status: str
    failure_time: float | None  # [s]
    metrics: dict[str, float]  # NaN: the run did not complete (or never converged)
    config_hash: str


@dataclass(frozen=True)
class WorldSweep:
    """A world's sweep: every run, claim 1 at each factor and its statement."""

    world: str
    time_model: str
    factors: tuple[float, ...]
    cases: tuple[str, ...]
    metrics: tuple[str, ...]  # convergence, RMS error, smoothness
    runs: list[SweepRun]
    holds: tuple[bool, ...]  # claim 1 at each factor
    up_to: float | None
    statement: str

    def value(self, controller: str, factor: float | None, case: str, metric: str) -> float:
        for run in self.runs:
            if (run.controller, run.factor, run.case) == (controller, factor, case):
                return run.metrics[metric]
        raise KeyError((controller, factor, case))


@functools.cache
def code_version() -> str:
    """What a sweep run's numbers depend on besides its configuration and settings: the measuring
    code's sources, read without importing them (the batch kernel compiles when imported)."""
    from importlib.util import find_spec

    from rafnn_cli import __version__

    sources = hashlib.sha256()
    for module in MEASURING_MODULES:
        spec = find_spec(module)
        assert spec is not None and spec.origin is not None, module
        sources.update(Path(spec.origin).read_bytes())
    return f"{CACHE_FORMAT} rafnn {__version__} sources {sources.hexdigest()}"


def run_key(request: RunRequest, names: Sequence[str]) -> str:
    """The hash of a run's configuration, its case's metrics settings, the metric names and the code."""
    import dataclasses

    from rafnn_cli import runner
    from rafnn_cli.analysis.comparison import metrics_settings
    from rafnn_cli.provenance import config_hash

    settings = dataclasses.asdict(metrics_settings(request.case))
    configuration = request.configuration(runner.build_controller(request.gain_set))
    return config_hash({"code": code_version(), "run": configuration, "settings": settings, "names": list(names)})


_KEPT = KeptJson(CACHE_FORMAT, key_field="key", body_field="run", body_type=dict, digest=canonical_json_sha256)


def _cache_file(cache: Path, request: RunRequest, key: str) -> Path:
    return cache / f"{request.gain_set.controller}-{request.gain_set.name}-{request.case.name}-{key[:16]}.json"


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else value


def _read(path: Path, key: str) -> dict[str, Any] | None:
    kept = _KEPT.read(path, key)
    if kept is None:
        return None
    try:
        metrics = {str(n): math.nan if v is None else float(v) for n, v in kept["metrics"].items()}
        failure_time = None if kept["failure_time"] is None else float(kept["failure_time"])
        return {"status": str(kept["status"]), "failure_time": failure_time, "metrics": metrics}
    except (KeyError, TypeError, ValueError, AttributeError):
        return None


def _write(path: Path, key: str, made: Mapping[str, Any]) -> None:
    body = {
        "status": made["status"],
        "failure_time": _finite_or_none(made["failure_time"]),
        "metrics": {name: _finite_or_none(value) for name, value in made["metrics"].items()},
    }
    _KEPT.write(path, key, body)


def measure_runs(requests: Sequence[RunRequest], names: Sequence[str]) -> list[dict[str, Any]]:
    """Run ``requests`` in memory through the batch entry point and measure ``names`` (a worker
    job): each run's status, failure time and metrics (NaN where unavailable)."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.batch_metrics import batch_headline
    from rafnn_cli.analysis.comparison import metrics_settings
    from rafnn_cli.sim.batch import BatchConfig

    configs = []
    for request in requests:
        controller = runner.build_controller(request.gain_set)
        configs.append(BatchConfig(request.case.spec, runner.controller_kernel(request, controller), request.seed))
    settings = [metrics_settings(request.case) for request in requests]
    runs = batch_headline(configs, settings, jobs=1)
    return [
        {
            "status": run.status,
            "failure_time": run.failure_time,
            "metrics": {name: float(run.metrics.get(name, math.nan)) for name in names},
        }
        for run in runs
    ]


@dataclass(frozen=True)
class _Planned:
    request: RunRequest
    controller: str
    factor: float | None
    key: str
    path: Path | None


@dataclass
class PendingSweep:
    """A world's sweep runs: each kept result or the worker job making it; :meth:`result` finishes."""

    world: World
    factors: tuple[float, ...]
    cases: tuple[str, ...]
    names: tuple[str, ...]
    planned: list[_Planned]
    made: dict[int, dict[str, Any] | tuple[Future[list[dict[str, Any]]], int]]
    progress_label: str

    @property
    def to_run(self) -> int:
        return sum(1 for value in self.made.values() if not isinstance(value, dict))

    def result(self, progress: Callable[[str], None] | None = None) -> WorldSweep:
        runs = []
        for index, plan in enumerate(self.planned):
            value = self.made[index]
            if not isinstance(value, dict):
                future, position = value
                value = future.result()[position]
                if plan.path is not None:
                    _write(plan.path, plan.key, value)
            runs.append(
                SweepRun(
                    case=plan.request.case.name,
                    controller=plan.controller,
                    gain_set=plan.request.gain_set.name,
                    factor=plan.factor,
                    status=value["status"],
                    failure_time=value["failure_time"],
                    metrics=dict(value["metrics"]),
                    config_hash=plan.key,
                )
            )
        if progress:
            progress(f"{self.progress_label}: {len(runs)} runs, {self.to_run} made")
        return finish_sweep(self.world.name, self.world.time_model, self.factors, self.cases, self.names, runs)


def finish_sweep(
    world: str,
    time_model: str,
    factors: Sequence[float],
    cases: Sequence[str],
    names: Sequence[str],
    runs: Sequence[SweepRun],
) -> WorldSweep:
    """Claim 1 at each factor from ``runs`` and the sweep's statement."""
    convergence = names[0]
    subject = {r.case: r.metrics[convergence] for r in runs if r.controller == SUBJECT}
    holds = []
    for factor in factors:
        rivals: dict[str, dict[str, float]] = {}
        for run in runs:
            if run.factor == factor:
                rivals.setdefault(run.controller, {})[run.case] = run.metrics[convergence]
        holds.append(claim_holds_at(subject, rivals))
    return WorldSweep(
        world=world,
        time_model=time_model,
        factors=tuple(factors),
        cases=tuple(cases),
        metrics=tuple(names),
        runs=list(runs),
        holds=tuple(holds),
        up_to=holds_up_to(factors, holds),
        statement=claim_statement(factors, holds),
    )


def start_sweep(
    world: World,
    cases: Sequence[Case],
    *,
    factors: Sequence[float] = SWEEP_FACTORS,
    smoothness: str = SMOOTHNESS_METRIC,
    seed: int = 0,
    cache: Path | None = None,
    reuse: bool = True,
    workers: Workers | None = None,
) -> PendingSweep:
    """Every (RAFNN's set, PID_k, NN_k for each factor) × case of ``world``: each read from ``cache``
    when kept there, else handed to ``workers`` (continuous runs one per job, sampled ones in
    batches of :data:`BATCH_CHUNK`; None: run here when the result is asked for)."""
    from rafnn_cli._workers import Workers
    from rafnn_cli.runner import RunRequest

    workers = workers or Workers(1)
    names = (CONVERGENCE_METRIC, ERROR_METRIC, smoothness)
    sets: list[tuple[str, float | None, GainSet]] = [(SUBJECT, None, world.subject)]
    pid_base, nn_base = load_gain_set("pid", "default"), load_gain_set("nn", "default")
    for factor in factors:
        derived = sweep_gain_sets(world.subject, factor, pid_base=pid_base, nn_base=nn_base)
        sets += [(rival, factor, derived[rival]) for rival in RIVALS]
    planned: list[_Planned] = []
    made: dict[int, dict[str, Any] | tuple[Future[list[dict[str, Any]]], int]] = {}
    for controller, at, gain_set in sets:
        for case in cases:
            request = RunRequest(case, gain_set, seed)
            key = run_key(request, names)
            path = _cache_file(cache, request, key) if cache is not None else None
            kept = _read(path, key) if (path is not None and reuse) else None
            if kept is not None:
                made[len(planned)] = kept
            planned.append(_Planned(request, controller, at, key, path))
    todo = [i for i in range(len(planned)) if i not in made]
    continuous = [i for i in todo if planned[i].request.case.spec.continuous]
    sampled = [i for i in todo if not planned[i].request.case.spec.continuous]
    jobs = [[i] for i in continuous] + [sampled[s : s + BATCH_CHUNK] for s in range(0, len(sampled), BATCH_CHUNK)]
    for job in jobs:
        future = workers.submit(measure_runs, [planned[i].request for i in job], names)
        for position, index in enumerate(job):
            made[index] = (future, position)
    return PendingSweep(
        world, tuple(factors), tuple(c.name for c in cases), names, planned, made, f"sweep {world.name}"
    )


# --------------------------------------------------------------------------- tables and JSON

METRIC_LABELS = {
    CONVERGENCE_METRIC: "t_conv [s]",
    ERROR_METRIC: "RMS e [rad]",
    "window.torque_total_variation": "TV(τ) [N m/s]",
    "window.excess_torque_variation": "TV(τ − τ*) [N m/s]",
}


def _shown(value: float, metric: str) -> str:
    from rafnn_cli.analysis.text import format_number

    if math.isnan(value):
        return "never" if metric == CONVERGENCE_METRIC else "–"
    return format_number(value)


def sweep_rows(sweep: WorldSweep) -> tuple[list[str], list[list[str]]]:
    """One row per (factor, controller), RAFNN's first; each metric's cell holds the cases'
    values in case order (``a / b / c``); the last column says whether claim 1 holds there."""
    header = ["k", "controller", *(f"{METRIC_LABELS.get(m, m)} ({' / '.join(sweep.cases)})" for m in sweep.metrics)]
    header.append("claim 1")
    by_key = {(r.controller, r.factor, r.case): r for r in sweep.runs}

    def cells(controller: str, factor: float | None) -> list[str]:
        return [
            " / ".join(_shown(by_key[(controller, factor, case)].metrics[metric], metric) for case in sweep.cases)
            for metric in sweep.metrics
        ]

    rows = [["RAFNN", SUBJECT, *cells(SUBJECT, None), ""]]
    for factor, held in zip(sweep.factors, sweep.holds, strict=True):
        for rival in RIVALS:
            verdict = ("holds" if held else "does not hold") if rival == RIVALS[0] else ""
            rows.append([f"{factor:g}×", rival, *cells(rival, factor), verdict])
    return header, rows


def sweep_json(sweep: WorldSweep) -> dict[str, Any]:
    """A world's sweep in ``compare --format json`` and the report's metrics.json (null: NaN)."""
    return {
        "world": sweep.world,
        "time_model": sweep.time_model,
        "factors": list(sweep.factors),
        "cases": list(sweep.cases),
        "metrics": list(sweep.metrics),
        "convergence_resolution": CONVERGENCE_RESOLUTION,
        "claim": {
            "name": "faster_convergence",
            "holds": list(sweep.holds),
            "holds_up_to": sweep.up_to,
            "statement": sweep.statement,
        },
        "runs": [
            {
                "case": run.case,
                "controller": run.controller,
                "gain_set": run.gain_set,
                "factor": run.factor,
                "status": run.status,
                "failure_time": run.failure_time,
                "config_hash": run.config_hash,
                "metrics": {name: _finite_or_none(value) for name, value in run.metrics.items()},
            }
            for run in sweep.runs
        ],
    }
