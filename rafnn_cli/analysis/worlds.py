"""Worlds: a time model plus gain sets, and the paper's claims judged in each.

A world (``data/worlds/<name>.toml``) sets keys of every case's ``[case]`` table (its time model:
``control_rate = 1000.0`` or ``"continuous"``), names RAFNN's gain set (the subject) and one or
more comparator sets (NN and PID gain sets: ``linear-part`` from RAFNN's own gains, ``tuned``). The
definitions were fixed before any numbers were looked at (docs/metrics.md, "Worlds and
comparator sets"). :func:`run_world` makes or reuses every log of a world and returns its
verdict: :func:`~rafnn_cli.analysis.claims.check_claims` once per comparator set, with each
comparator's gains relative to RAFNN's beside it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec

from rafnn_cli._resources import resource_dir
from rafnn_cli._tables import Table, read_table
from rafnn_cli._toml import load_toml
from rafnn_cli.analysis.claims import ClaimResult, check_claims
from rafnn_cli.config import Case, GainSet, load_case, load_gain_set
from rafnn_cli.errors import InputError, print_warning

if TYPE_CHECKING:
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.comparison import PendingRuns
    from rafnn_cli.runner import RunRequest

Progress = Callable[[str], None]


@dataclass(frozen=True)
class World:
    """A validated world: its time model (``[case]`` keys), RAFNN's gain set, the comparator sets."""

    name: str
    title: str
    description: str
    source: str
    time: Mapping[str, Any]
    subject: GainSet
    comparators: Mapping[str, Mapping[str, GainSet]]  # set name → controller → gain set

    @property
    def time_model(self) -> str:
        rate = self.time.get("control_rate")
        if isinstance(rate, str):
            return rate
        return f"{rate:g} Hz zero-order hold" if isinstance(rate, int | float) else "the cases' own"


def worlds_folder() -> Path:
    return resource_dir("data") / "worlds"


def known_worlds() -> list[str]:
    folder = worlds_folder()
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def world_path(value: str) -> Path:
    if value.endswith(".toml") or "/" in value or "\\" in value:
        path = Path(value)
        if not path.is_file():
            raise InputError("--world", f"world file {value!r} not found")
        return path
    path = worlds_folder() / f"{value}.toml"
    if not path.is_file():
        raise InputError("--world", f"unknown world {value!r} (known: {', '.join(known_worlds()) or 'none'})")
    return path


class ComparatorSet(Table, frozen=True, kw_only=True):
    """One ``[world.comparators.<set>]``: a gain set per rival controller."""

    nn: str
    pid: str


class SubjectTable(Table, frozen=True, kw_only=True):
    """``[world.subject]``: the controller the paper's claims are about, and its gain set."""

    rafnn: str


class WorldTable(Table, frozen=True, kw_only=True):
    """``[world]``."""

    name: str | None = None  # None: the file's name
    title: str | None = None  # None: the name
    description: str = ""
    time: dict[str, Any] = msgspec.field(
        default_factory=dict
    )  # set into every case's [case] table (parse_case validates them)
    subject: SubjectTable
    comparators: dict[str, ComparatorSet]  # set name → its gain sets


class WorldFile(Table, frozen=True, kw_only=True):
    """A world file (``data/worlds/<name>.toml``)."""

    world: WorldTable


SUBJECT = next(iter(SubjectTable.__struct_fields__))
RIVALS = ComparatorSet.__struct_fields__


def _gain_set(where: str, controller: str, name: str) -> GainSet:
    from rafnn_cli import controllers, runner

    try:
        controllers.controller_class(controller)
        gain_set = load_gain_set(controller, name)
        runner.build_controller(gain_set)
    except InputError as error:
        raise InputError(where, error.reason) from None
    return gain_set


def load_world(value: str) -> World:
    """A world by name (``data/worlds/<name>.toml``) or path; every gain set it names is validated."""
    path = world_path(value)
    source = f"data/worlds/{path.name}" if path.parent == worlds_folder() else str(path)
    head = read_table(load_toml(path), WorldFile, source).world
    where = f"{source}: world."
    subject = _gain_set(f"{where}subject.{SUBJECT}", SUBJECT, head.subject.rafnn)
    comparators = {
        set_name: {
            rival: _gain_set(f"{where}comparators.{set_name}.{rival}", rival, getattr(gain_sets, rival))
            for rival in RIVALS
        }
        for set_name, gain_sets in head.comparators.items()
    }
    if not comparators:
        raise InputError(f"{where}comparators", "names no comparator set")
    name = path.stem if head.name is None else head.name
    title = name if head.title is None else head.title
    return World(name, title, head.description, source, head.time, subject, comparators)


def load_worlds(values: Sequence[str]) -> list[World]:
    """``--world`` values: names or files; ``all`` (every shipped world), ``none`` (no world)."""
    names: list[str] = []
    for value in values:
        if value == "none":
            continue
        names += known_worlds() if value == "all" else [value]
    return [load_world(name) for name in dict.fromkeys(names)]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise InputError("world.time", f"unsupported value {value!r}")


def world_overrides(world: World) -> list[str]:
    """``world``'s time model as ``--set`` overrides of every case (``case.control_rate=...``)."""
    return [f"case.{key}={_toml_value(value)}" for key, value in world.time.items()]


def world_cases(world: World, names: Sequence[str], overrides: Sequence[str] = ()) -> list[Case]:
    """The cases ``names`` in ``world``'s time model (then the user's ``--set`` overrides)."""
    time = world_overrides(world)
    cases = []
    for name in names:
        try:
            cases.append(load_case(name, [*time, *overrides]))
        except InputError as error:
            raise InputError(f"{world.source}: world.time", f"{error.where}: {error.reason}") from None
    return cases


# --------------------------------------------------------------------------- gains relative to RAFNN


def _ratios(numerator: Sequence[float], denominator: Sequence[float]) -> list[float]:
    return [n / d if d else math.inf for n, d in zip(numerator, denominator, strict=True)]


def relative_gains(subject: GainSet, comparator: GainSet) -> dict[str, float | list[float]]:
    """A comparator's gains relative to RAFNN's linear part (λ, K) and learning rate (k_W).

    PID: K_p / (λK + 1), K_d / K (per joint) and K_i [N m/(rad s)] (RAFNN's linear part has none);
    NN: Γ / k_W (k_W averaged over the rules), K_NN / K and λ_NN / λ (per joint).
    """
    from rafnn_cli import runner
    from rafnn_cli.controllers.nn import NnGains
    from rafnn_cli.controllers.pid import PidGains
    from rafnn_cli.controllers.rafnn import RafnnGains

    rafnn: RafnnGains = runner.build_controller(subject).gains
    rival = runner.build_controller(comparator).gains
    lambda1, lambda2 = rafnn.backstepping.lambda1, rafnn.backstepping.lambda2
    linear_position = [lam * k + 1.0 for lam, k in zip(lambda1, lambda2, strict=True)]
    if isinstance(rival, PidGains):
        return {
            "K_p / (lambda K + 1)": _ratios(rival.proportional, linear_position),
            "K_d / K": _ratios(rival.derivative, lambda2),
            "K_i": list(rival.integral),
        }
    if isinstance(rival, NnGains):
        weight_rate = rafnn.adaptation.weight_rate
        k_w = sum(weight_rate) / len(weight_rate)
        return {
            "Gamma / k_W": rival.adaptation.rate / k_w if k_w else math.inf,
            "K / K": _ratios(rival.backstepping.lambda2, lambda2),
            "lambda / lambda": _ratios(rival.backstepping.lambda1, lambda1),
        }
    raise InputError("world.comparators", f"no gain comparison for controller {comparator.controller!r}")


def relative_gains_text(values: Mapping[str, float | list[float]]) -> str:
    def number(value: float) -> str:
        return f"{value:.3g}"

    parts = []
    for name, value in values.items():
        shown = " / ".join(number(v) for v in value) if isinstance(value, list) else number(value)
        parts.append(f"{name} = {shown}")
    return ", ".join(parts)


# --------------------------------------------------------------------------- running a world


@dataclass(frozen=True)
class WorldVerdict:
    """The claims against one comparator set, with the comparators' gains relative to RAFNN's."""

    comparator_set: str
    gain_sets: dict[str, str]  # controller → gain-set name (rafnn: the subject's)
    relative_gains: dict[str, dict[str, float | list[float]]]  # rival → ratio name → value(s)
    claims: list[ClaimResult]


@dataclass(frozen=True)
class WorldComparison:
    world: World
    cases: list[Case]
    records: list[Any]  # comparison.ComparisonRecord: the subject's, then each comparator set's
    verdicts: list[WorldVerdict]
    headline_columns: tuple[str, ...]
    population: Any = None  # population.WorldPopulation: the claims over paired plants (None: not run)


def verdicts_from_results(
    world: World, results: Mapping[tuple[str, str, str], Mapping[str, float]], cases: Sequence[Case]
) -> list[WorldVerdict]:
    """One verdict per comparator set from ``results[(case, controller, gain set)]`` → metrics."""
    from rafnn_cli.analysis.comparison import claim_settings

    settings = claim_settings(cases)
    verdicts = []
    for set_name, rivals in world.comparators.items():
        chosen = {SUBJECT: world.subject.name, **{rival: gain_set.name for rival, gain_set in rivals.items()}}
        per_controller = {
            (case.name, controller): results[(case.name, controller, gain_name)]
            for case in cases
            for controller, gain_name in chosen.items()
            if (case.name, controller, gain_name) in results
        }
        verdicts.append(
            WorldVerdict(
                comparator_set=set_name,
                gain_sets=chosen,
                relative_gains={rival: relative_gains(world.subject, gs) for rival, gs in rivals.items()},
                claims=check_claims(per_controller, settings),
            )
        )
    return verdicts


def world_requests(
    world: World, case_names: Sequence[str], *, seed: int, out: Path, overrides: Sequence[str] = ()
) -> tuple[list[Case], list[RunRequest], list[Path]]:
    """``world``'s cases, and every case × (RAFNN's set, each comparator set's NN and PID) as a
    request with the run store it goes to (``out/<world>/<gain set>``)."""
    from rafnn_cli import runner

    cases = world_cases(world, case_names, overrides)
    runs: list[GainSet] = [world.subject]
    for rivals in world.comparators.values():
        for gain_set in rivals.values():
            if all((g.controller, g.name) != (gain_set.controller, gain_set.name) for g in runs):
                runs.append(gain_set)
    requests = [runner.RunRequest(case, gain_set, seed) for gain_set in runs for case in cases]
    roots = [out / world.name / request.gain_set.name for request in requests]
    return cases, requests, roots


def finish_world(
    world: World, cases: Sequence[Case], pending: PendingRuns, progress: Progress | None = None
) -> WorldComparison:
    """The world's comparison from its runs (``comparison.PendingRuns`` of :func:`world_requests`)."""
    from rafnn_cli.analysis.comparison import headline_columns

    total = len(pending.requests)

    def describe(index: int, request: RunRequest) -> str:
        gain_set = request.gain_set
        return f"[{world.name} {index}/{total}] {request.case.name}/{gain_set.controller} {gain_set.name}"

    records = pending.records(progress=progress, describe=describe)
    results: dict[tuple[str, str, str], Mapping[str, Any]] = {
        (r.case, r.controller, r.gain_set): {**r.metrics} for r in records
    }
    verdicts = verdicts_from_results(world, results, cases)
    return WorldComparison(world, list(cases), records, verdicts, headline_columns(cases))


def run_world(
    world: World,
    case_names: Sequence[str],
    *,
    seed: int,
    out: Path,
    overrides: Sequence[str] = (),
    reuse: bool = True,
    progress: Progress | None = None,
    workers: Workers | None = None,  # None: one run after the other, here
) -> WorldComparison:
    """Every case × (RAFNN's set, each comparator set's NN and PID) of ``world``, logs under
    ``out/<world>/<gain set>/<case>/<controller>.mcap``; then the verdict per comparator set."""
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.comparison import start_runs

    cases, requests, roots = world_requests(world, case_names, seed=seed, out=out, overrides=overrides)
    pending = start_runs(requests, roots, reuse=reuse, workers=workers or Workers(1))
    return finish_world(world, cases, pending, progress)


def world_json(result: WorldComparison) -> dict[str, Any]:
    """One world in ``compare --format json``: its definition, runs and its verdict (one entry per
    comparator set: the claims and the comparators' gains relative to RAFNN's), and its population
    (every plant's numbers, the summaries and the claims over the plants; None without one)."""
    from rafnn_cli.analysis.comparison import _json_number, claim_json
    from rafnn_cli.analysis.population import population_json

    world = result.world
    return {
        "name": world.name,
        "title": world.title,
        "description": world.description,
        "source": world.source,
        "time": dict(world.time),
        "subject": {"controller": SUBJECT, "gain_set": world.subject.name},
        "comparators": {
            name: {rival: gain_set.name for rival, gain_set in rivals.items()}
            for name, rivals in world.comparators.items()
        },
        "records": [
            {
                "case": r.case,
                "controller": r.controller,
                "gain_set": r.gain_set,
                "status": r.status,
                "failure": r.failure,
                "failure_time": r.failure_time,
                "log": str(r.log),
                "config_hash": r.config_hash,
                "headline": {name: _json_number(value) for name, value in r.headline.items()},
            }
            for r in result.records
        ],
        "verdict": {
            verdict.comparator_set: {
                "gain_sets": verdict.gain_sets,
                "relative_gains": {
                    rival: {
                        name: ([_json_number(v) for v in value] if isinstance(value, list) else _json_number(value))
                        for name, value in ratios.items()
                    }
                    for rival, ratios in verdict.relative_gains.items()
                },
                "holds": sum(1 for claim in verdict.claims if claim.holds is True),
                "claims": [claim_json(claim) for claim in verdict.claims],
            }
            for verdict in result.verdicts
        },
        "population": None if result.population is None else population_json(result.population),
    }


# --------------------------------------------------------------------------- the equal-budget trio in a world

EQUAL_BUDGET = "equal budget"
"""The comparator set of :func:`run_equal_budget`: RAFNN, NN and PID all tuned by ``rafnn tune
--controller all`` (one budget, one limit), so no controller is favoured by who chose its gains."""


# The keywords of run_world (where and how the runs are made), for the world's third verdict: two
# entry points that callers name option by option, each with its types and defaults stated.
def run_equal_budget(
    world: World,
    gain_sets: Mapping[str, GainSet],
    case_names: Sequence[str],
    *,
    seed: int,
    out: Path,
    overrides: Sequence[str] = (),
    reuse: bool = True,
    progress: Progress | None = None,
) -> tuple[list[Any], WorldVerdict]:
    """The tuned trio (``gain_sets``: rafnn, nn and pid) run in ``world``'s time model, and the
    claims judged on them: the world's third verdict, beside its comparator sets' (where RAFNN
    runs the world's own gain set). Logs under ``out/<world>/equal-budget/<case>/<controller>.mcap``
    (the store keys them by configuration). Returns the records and the verdict."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.comparison import _record, claim_settings

    missing = [name for name in (SUBJECT, *RIVALS) if name not in gain_sets]
    if missing:
        raise InputError("--tuned", f"no tuned gains for {', '.join(missing)} (the equal budget needs all three)")
    cases = world_cases(world, case_names, overrides)
    records: list[Any] = []
    total = len(cases) * (1 + len(RIVALS))
    for controller in (SUBJECT, *RIVALS):
        for case in cases:
            request = runner.RunRequest(case, gain_sets[controller], seed)
            outcome = runner.run_to_log(request, out / world.name / "equal-budget", reuse=reuse, warn=print_warning)
            if progress:
                state = "reused" if outcome.reused else f"{outcome.status} in {outcome.seconds:.2f} s"
                progress(f"[{world.name} equal budget {len(records) + 1}/{total}] {case.name}/{controller}: {state}")
            records.append(_record(outcome))
    per_controller = {(r.case, r.controller): {**r.metrics} for r in records}
    verdict = WorldVerdict(
        comparator_set=EQUAL_BUDGET,
        gain_sets={controller: gain_sets[controller].name for controller in (SUBJECT, *RIVALS)},
        relative_gains={rival: relative_gains(gain_sets[SUBJECT], gain_sets[rival]) for rival in RIVALS},
        claims=check_claims(per_controller, claim_settings(cases)),
    )
    return records, verdict


def with_population(result: WorldComparison, population: Any) -> WorldComparison:
    """``result`` with its claims over a paired population of plants (``population.WorldPopulation``)."""
    import dataclasses

    return dataclasses.replace(result, population=population)


def with_equal_budget(result: WorldComparison, records: Sequence[Any], verdict: WorldVerdict) -> WorldComparison:
    """``result`` with the tuned trio's runs and verdict after its own (for ``compare --tuned``)."""
    import dataclasses

    return dataclasses.replace(result, records=[*result.records, *records], verdicts=[*result.verdicts, verdict])
