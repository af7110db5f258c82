"""A world's claims over a paired population of plants (docs/metrics.md, "Verdicts over populations").

Plant i of a case is drawn from the case's ``[perturbation]`` ranges with child i of
``numpy.random.SeedSequence(seed)`` (:func:`population_plants`), so it is the same plant for
every controller and every comparator set, and the same when drawn again. Every plant × gain set
of a world runs in the world's own time model (a sampled world in compiled batches, a
continuous one run by run over the workers) with seed ``seed + i``, measured without a log
(:func:`rafnn_cli.analysis.batch_metrics.batch_headline`). The claims are then judged per
comparator set by :func:`rafnn_cli.analysis.claims.check_population_claims`, beside each
metric's summary over the plants.

The per-plant metrics are kept by the hash of what they depend on (every run's configuration,
the metric settings and the sources of the simulation, the controllers and the metrics), under
``<store>/population/<key>.json``: a report run again with nothing changed measures nothing.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rafnn_cli._kept_json import KeptJson, compact_json_sha256
from rafnn_cli.analysis.claims import PopulationClaim, check_population_claims
from rafnn_cli.analysis.comparison import claim_settings, metrics_settings, perturbed_case, plant_seeds
from rafnn_cli.analysis.metrics import headline_names
from rafnn_cli.analysis.paired import Summary, summarize
from rafnn_cli.config import Case, GainSet

if TYPE_CHECKING:
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.worlds import World, WorldComparison

Progress = Callable[[str], None]
CACHE_FORMAT = "rafnn.population-cache/1"
FOLDER = "population"
DEFAULT_SIZE = 30


def population_plants(case: Case, size: int, seed: int) -> list[Case]:
    """``size`` plants of ``case`` drawn from its ``[perturbation]`` ranges (plant i: child i)."""
    return [perturbed_case(case, case.perturbation, np.random.default_rng(s)) for s in plant_seeds(seed, size)]


@dataclass(frozen=True)
class PlantRuns:
    """One case × gain set over the plants: each plant's status and metrics (NaN when stopped)."""

    case: str
    controller: str
    gain_set: str
    statuses: list[str]
    metrics: list[dict[str, float]]

    @property
    def stopped(self) -> int:
        return sum(status != "completed" for status in self.statuses)


@dataclass(frozen=True)
class PopulationVerdict:
    """The claims over the plants against one comparator set."""

    comparator_set: str
    gain_sets: dict[str, str]  # controller → gain-set name
    claims: list[PopulationClaim]


@dataclass(frozen=True)
class WorldPopulation:
    """A world's population: its size and seed, every case × gain set's runs, each metric's
    summary over the plants, and the verdict per comparator set."""

    world: str
    size: int
    seed: int
    runs: list[PlantRuns]
    summaries: dict[tuple[str, str, str], dict[str, Summary]]  # (case, controller, gain set) → metric → summary
    verdicts: list[PopulationVerdict]
    reused: bool


def _world_gain_sets(world: World) -> list[GainSet]:
    """RAFNN's set, then each comparator set's NN and PID, each once."""
    gain_sets: list[GainSet] = [world.subject]
    for rivals in world.comparators.values():
        for gain_set in rivals.values():
            if all((g.controller, g.name) != (gain_set.controller, gain_set.name) for g in gain_sets):
                gain_sets.append(gain_set)
    return gain_sets


@functools.cache
def code_version() -> str:
    """What a plant's metrics depend on besides its configuration: the simulation, controller and
    metric sources (read as files: nothing is imported or compiled here), rafnn's and numpy's versions."""
    from rafnn_cli import __version__

    package = Path(__file__).resolve().parents[1]
    files = [package / "analysis" / "metrics.py", package / "analysis" / "batch_metrics.py"]
    for folder in ("sim", "controllers"):
        files += sorted((package / folder).glob("*.py"))
    sources = hashlib.sha256()
    for path in files:
        sources.update(f"{path.parent.name}/{path.name}".encode() + b"\0" + path.read_bytes())
    return f"{CACHE_FORMAT} rafnn {__version__} numpy {np.__version__} sources {sources.hexdigest()}"


def population_key(plants: Sequence[Case], gain_set: GainSet, seed: int, names: Sequence[str]) -> str:
    """The sha256 of the code version, every plant run's configuration hash, the settings and names."""
    from rafnn_cli import runner

    controller = runner.build_controller(gain_set)
    from rafnn_cli.provenance import config_hash

    described = {
        "runs": [
            config_hash(runner.RunRequest(plant, gain_set, seed + i).configuration(controller))
            for i, plant in enumerate(plants)
        ],
        "settings": repr(metrics_settings(plants[0])) if plants else None,
        "names": list(names),
    }
    text = code_version() + "\n" + json.dumps(described, sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


_KEPT = KeptJson(CACHE_FORMAT, key_field="key", body_field="runs", body_type=list, digest=compact_json_sha256)


def _encode(runs: PlantRuns) -> list[Any]:
    return [
        [status, [[name, float.hex(value)] for name, value in metrics.items()]]
        for status, metrics in zip(runs.statuses, runs.metrics, strict=True)
    ]


def _decode(body: list[Any], case: str, gain_set: GainSet) -> PlantRuns | None:
    try:
        statuses = [str(status) for status, _ in body]
        metrics = [{str(name): float.fromhex(value) for name, value in pairs} for _, pairs in body]
    except (ValueError, TypeError):
        return None
    return PlantRuns(case, gain_set.controller, gain_set.name, statuses, metrics)


def _kept(runs: PlantRuns) -> PlantRuns:
    return runs


def _simulate_plant(plant: Case, gain_set: GainSet, seed: int) -> Any:
    """One continuous plant run in a worker: the simulation only (no polars in a forked worker)."""
    from rafnn_cli import runner
    from rafnn_cli.sim.loop import run_closed_loop

    request = runner.RunRequest(plant, gain_set, seed)
    return run_closed_loop(plant.spec, runner.controller_kernel(request, runner.build_controller(gain_set)), seed)


def _measure_run(run: Any, plant: Case) -> tuple[str, dict[str, float]]:
    """A continuous run's headline metrics, here (as the single-run path of ``batch_headline``)."""
    from rafnn_cli.analysis.metrics import compute_available, run_metrics_frame

    settings = metrics_settings(plant)
    names = headline_names(settings)
    values = compute_available(run_metrics_frame(run, plant.spec), settings, names) if run.completed else {}
    return run.status, {name: float(values.get(name, math.nan)) for name in names}  # type: ignore[arg-type]


def _measure(plants: Sequence[Case], gain_set: GainSet, seed: int, *, jobs: int | None) -> PlantRuns:
    """Every plant with ``gain_set`` (plant i with seed ``seed + i``), measured in memory."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.batch_metrics import batch_headline
    from rafnn_cli.sim.batch import BatchConfig

    controller = runner.build_controller(gain_set)
    configs = [
        BatchConfig(
            plant.spec, runner.controller_kernel(runner.RunRequest(plant, gain_set, seed + i), controller), seed + i
        )
        for i, plant in enumerate(plants)
    ]
    settings = [metrics_settings(plant) for plant in plants]
    runs = batch_headline(configs, settings, jobs=jobs)
    return PlantRuns(
        plants[0].name if plants else "",
        gain_set.controller,
        gain_set.name,
        [run.status for run in runs],
        [dict(run.metrics) for run in runs],
    )


def _continuous_runs(plants: Sequence[Case], gain_set: GainSet, seed: int, workers: Workers) -> Callable[[], PlantRuns]:
    """Hand every continuous plant run to ``workers``; the returned call collects them in order and
    measures each here (polars is never used in a worker)."""
    futures = [workers.submit(_simulate_plant, plant, gain_set, seed + i) for i, plant in enumerate(plants)]

    def collect() -> PlantRuns:
        done = [_measure_run(future.result(), plant) for future, plant in zip(futures, plants, strict=True)]
        return PlantRuns(plants[0].name, gain_set.controller, gain_set.name, [d[0] for d in done], [d[1] for d in done])

    return collect


def run_population(
    world: World,
    cases: Sequence[Case],
    *,
    size: int,
    seed: int,
    store: Path | None,
    workers: Workers,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> WorldPopulation:
    """Every case × gain set of ``world`` on ``size`` plants (``cases``: in the world's time model),
    the metric summaries and the claims per comparator set. ``store`` None: nothing kept."""
    cache = store / FOLDER if store is not None else None
    pending: list[tuple[Case, GainSet, str | None, Callable[[], PlantRuns]]] = []
    reused_all = True
    for case in cases:
        plants = population_plants(case, size, seed)
        names = headline_names(metrics_settings(case))
        for gain_set in _world_gain_sets(world):
            key = population_key(plants, gain_set, seed, names) if cache is not None else None
            kept = _KEPT.read(cache / f"{key}.json", key) if cache is not None and key is not None else None
            found = _decode(kept, case.name, gain_set) if kept is not None else None
            if found is not None and len(found.statuses) == size:
                pending.append((case, gain_set, None, functools.partial(_kept, found)))
                continue
            reused_all = False
            if case.spec.continuous and workers.parallel:
                pending.append((case, gain_set, key, _continuous_runs(plants, gain_set, seed, workers)))
            else:
                made = functools.partial(_measure, plants, gain_set, seed, jobs=jobs)
                pending.append((case, gain_set, key, made))
    runs = []
    for case, gain_set, key, collect in pending:
        result = collect()
        if cache is not None and key is not None:
            _KEPT.write(cache / f"{key}.json", key, _encode(result))
        if progress:
            state = "reused" if key is None else f"{size} plants, {result.stopped} stopped"
            progress(f"[{world.name} population] {case.name}/{gain_set.controller} {gain_set.name}: {state}")
        runs.append(result)
    return _judge(world, cases, size, seed, runs, reused_all)


def _judge(
    world: World, cases: Sequence[Case], size: int, seed: int, runs: Sequence[PlantRuns], reused: bool
) -> WorldPopulation:
    from rafnn_cli.analysis.worlds import SUBJECT

    by_run = {(r.case, r.controller, r.gain_set): r for r in runs}
    settings = claim_settings(cases)
    summaries = {
        key: {name: summarize([m.get(name, math.nan) for m in r.metrics]) for name in r.metrics[0]} if r.metrics else {}
        for key, r in by_run.items()
    }
    verdicts = []
    for set_name, rivals in world.comparators.items():
        chosen = {SUBJECT: world.subject.name, **{rival: gs.name for rival, gs in rivals.items()}}
        population = {
            (case.name, controller): by_run[(case.name, controller, name)].metrics
            for case in cases
            for controller, name in chosen.items()
            if (case.name, controller, name) in by_run
        }
        verdicts.append(PopulationVerdict(set_name, chosen, check_population_claims(population, settings, seed=seed)))
    return WorldPopulation(world.name, size, seed, list(runs), summaries, verdicts, reused)


# --------------------------------------------------------------------------- JSON


def _number(value: float | None) -> float | str | None:
    from rafnn_cli.analysis.comparison import _json_number

    return None if value is None else _json_number(value)


def summary_json(summary: Summary) -> dict[str, Any]:
    return {
        "mean": _number(summary.mean),
        "mean_ci": [_number(summary.mean_low), _number(summary.mean_high)],
        "interval": [_number(summary.low), _number(summary.high)],
        "count": summary.count,
        "stopped": summary.stopped,
    }


def comparison_json(comparison: Any) -> dict[str, Any]:
    """A :class:`~rafnn_cli.analysis.paired.PairedComparison` with every number."""
    return {
        "label": comparison.label,
        "verdict": comparison.verdict,
        "text": comparison.text(),
        "plants": comparison.plants,
        "wins": comparison.wins,
        "ties": comparison.ties,
        "losses": comparison.losses,
        "win_rate": _number(comparison.win_rate),
        "win_rate_ci": [_number(comparison.win_rate_low), _number(comparison.win_rate_high)],
        "p_value": _number(comparison.p_value),
        "p_holm": _number(comparison.p_adjusted),
        "resolution": {"kind": comparison.resolution.kind, "value": comparison.resolution.value},
    }


def population_claim_json(claim: PopulationClaim) -> dict[str, Any]:
    return {
        "name": claim.name,
        "statement": claim.statement,
        "verdict": claim.verdict,
        "detail": claim.detail,
        "comparisons": [comparison_json(c) for c in claim.comparisons],
        "pooled": [comparison_json(c) for c in claim.pooled],
        "proportions": [
            {
                "label": p.label,
                "verdict": p.verdict,
                "text": p.text(),
                "count": p.count,
                "plants": p.plants,
                "share": _number(p.share),
                "wilson_ci": [_number(p.low), _number(p.high)],
            }
            for p in claim.proportions
        ],
    }


def population_json(result: WorldPopulation) -> dict[str, Any]:
    """A world's population in ``compare --format json``: every plant's numbers, the summaries
    and the verdict per comparator set."""
    return {
        "size": result.size,
        "seed": result.seed,
        "runs": [
            {
                "case": r.case,
                "controller": r.controller,
                "gain_set": r.gain_set,
                "stopped": r.stopped,
                "statuses": r.statuses,
                "plants": [{name: _number(value) for name, value in m.items()} for m in r.metrics],
                "summary": {
                    name: summary_json(s) for name, s in result.summaries[(r.case, r.controller, r.gain_set)].items()
                },
            }
            for r in result.runs
        ],
        "verdict": {
            v.comparator_set: {
                "gain_sets": v.gain_sets,
                "holds": sum(1 for claim in v.claims if claim.verdict == "holds"),
                "claims": [population_claim_json(claim) for claim in v.claims],
            }
            for v in result.verdicts
        },
    }


def verdict_counts(claims: Sequence[PopulationClaim]) -> Mapping[str, int]:
    counts: dict[str, int] = {}
    for claim in claims:
        counts[claim.verdict] = counts.get(claim.verdict, 0) + 1
    return counts


def with_populations(
    world_results: Sequence[WorldComparison],
    *,
    size: int,
    seed: int,
    runs: Path,
    workers: Workers,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> list[WorldComparison]:
    """Each world with its claims over ``size`` paired plants (kept under ``runs/worlds/population``)."""
    from rafnn_cli.analysis.worlds import with_population

    return [
        with_population(
            result,
            run_population(
                result.world,
                result.cases,
                size=size,
                seed=seed,
                store=runs / "worlds",
                workers=workers,
                jobs=jobs,
                progress=progress,
            ),
        )
        for result in world_results
    ]
