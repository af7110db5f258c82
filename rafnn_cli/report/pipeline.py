"""The report pipeline as data: ``pipelines/<name>.toml`` with a ``[report]`` table → validated.

It says which cases, controllers and gain sets the report uses, which figure each case goes
to (with its zoom windows), the seed, where the run logs live, and the sample-rate study
(case, controller, gain sets, rates, duration). Every case and gain set named is loaded here,
so a typo fails before anything runs, as an :class:`InputError` naming file, key and reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from rafnn_cli._resources import resource_dir
from rafnn_cli._tables import Entries, NonNegative, Positive, Seed, Table, read_table
from rafnn_cli._toml import load_toml
from rafnn_cli.analysis.worlds import World, load_world
from rafnn_cli.config import Case, GainSet, known_gain_sets, load_case, load_gain_set
from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import CONTINUOUS, ArmParameters

DEFAULT_PIPELINE = "paper"


@dataclass(frozen=True)
class TrackingFigure:
    """One of the paper's tracking figures (6, 8, 9): a case and its zoom windows [s]."""

    number: int
    case: str
    zooms: tuple[tuple[float, float], ...]
    counterpart: bool = True  # the paper's figure ``number`` reproduced (False: a figure of a case report)


@dataclass(frozen=True)
class RateStudy:
    """The sample-rate study: one controller's gain sets on one case at several rates."""

    case: Case  # at its own rate; the study replaces the rate (and the duration)
    controller: str
    gain_sets: tuple[GainSet, ...]
    rates: tuple[float, ...]  # [Hz]; CONTINUOUS (inf) for the continuous time model
    duration: float  # [s]
    continuous_duration: float | None = None  # [s] of the continuous row (None: ``duration``)

    def duration_at(self, rate: float) -> float:
        """[s] the study's duration at ``rate`` (the continuous row may be shorter: it costs more)."""
        if math.isinf(rate) and self.continuous_duration is not None:
            return self.continuous_duration
        return self.duration


@dataclass(frozen=True)
class ReportPipeline:
    """A validated report pipeline."""

    name: str
    source: str
    title: str
    seed: int
    runs: Path
    cases: Mapping[str, Case]  # every case the figures and diagrams use, in first-use order
    gain_sets: Mapping[str, GainSet]  # controller → gain set, in legend order
    figures: tuple[TrackingFigure, ...]
    diagram_number: int
    diagram_cases: tuple[str, ...]
    adaptation_controller: str | None
    rate_study: RateStudy | None
    worlds: tuple[World, ...] = ()  # each drawn with its own Figs. 6-9 and claims verdicts
    duration: float | None = None  # [s] the [report] duration override, if any
    parameter_sets: tuple[GainSet, ...] = ()  # RAFNN gain sets of the parameters table (none: no table)
    proof: ProofStudy | None = None  # the stability argument's quantities, per world
    ablation: DeadzoneAblation | None = None  # the dead-zone compensation ablation, per world
    sweep: StiffnessSweep | None = None  # the comparator-stiffness sweep, per world
    population: PopulationStudy | None = None  # the claims over paired plants, per world


def pipeline_path(value: str) -> Path:
    """A pipeline by name (``pipelines/<name>.toml``) or as a file path."""
    if value.endswith(".toml") or "/" in value or "\\" in value:
        path = Path(value)
        if not path.is_file():
            raise InputError("--pipeline", f"pipeline file {value!r} not found")
        return path
    folder = resource_dir("pipelines")
    path = folder / f"{value}.toml"
    if not path.is_file():
        known = [p.stem for p in sorted(folder.glob("*.toml")) if "report" in load_toml(p)]
        raise InputError("--pipeline", f"unknown pipeline {value!r} (known: {', '.join(known) or 'none'})")
    return path


# --------------------------------------------------------------------------- declarations

Window = Annotated[tuple[NonNegative, NonNegative], Entries(2)]
"""A zoom window [start, stop] in seconds."""
Rate = Positive | Literal["continuous"]


class FigureTable(Table, frozen=True, kw_only=True):
    """One ``[[report.figure]]``: a case and its zoom windows."""

    number: Annotated[int, Meta(ge=1)]
    case: str
    zooms: tuple[Window, ...] = ()


class BlockDiagramTable(Table, frozen=True, kw_only=True):
    """``[report.block_diagram]``: the simulated loop (Fig. 7) and the cases it lists."""

    number: Annotated[int, Meta(ge=1)] = 7
    cases: tuple[str, ...] | None = None  # None: the figures' cases


class AdaptationTable(Table, frozen=True, kw_only=True):
    """``[report.adaptation]``: whose dead-zone estimates and adaptation signals are drawn."""

    controller: str | None = None  # None: rafnn when the report runs it; "": none


class RateStudyTable(Table, frozen=True, kw_only=True):
    """``[report.rate_study]``: one controller's gain sets on one case at several rates."""

    case: str = "simulation"
    controller: str = "rafnn"
    gain_sets: Annotated[tuple[str, ...], Meta(min_length=1)] = ("default",)
    rates: Annotated[tuple[Rate, ...], Meta(min_length=1)] = (1000.0, 2000.0, 5000.0, 10000.0)  # [Hz]
    duration: Positive | None = None  # [s]; None: the report's duration, else 10
    continuous_duration: Positive | None = None  # [s] of the continuous row; None: ``duration``


class ProofTable(Table, frozen=True, kw_only=True):
    """``[report.proof]``: the stability argument's quantities per world, on one case, over the
    figures' run and over a long run of ``duration`` seconds."""

    case: str = "simulation"
    duration: Positive = 60.0  # [s]


@dataclass(frozen=True)
class ProofStudy:
    """The case (by name) and the long run's duration of ``[report.proof]``."""

    case: str
    duration: float  # [s]


class AblationTable(Table, frozen=True, kw_only=True):
    """``[report.deadzone_ablation]``: per world, RAFNN with the dead-zone compensation off, with
    D̂ fixed at the plant's dead zone, and with other leakages α_D, on one case."""

    case: str = "simulation"
    joint: Annotated[int, Meta(ge=1)] = 3  # the joint shown (1-based)
    leakages: tuple[Positive, ...] = (0.1, 0.5)  # α_D of the other variants: law (51) rests at 1/α_D


@dataclass(frozen=True)
class DeadzoneAblation:
    """``[report.deadzone_ablation]``, validated."""

    case: str
    joint: int  # 1-based
    leakages: tuple[float, ...]


class SweepTable(Table, frozen=True, kw_only=True):
    """``[report.sweep]``: per world, PID and NN scaled from RAFNN's linear part by each factor,
    on the nominal plant of the figures' cases (docs/metrics.md, "The comparator-stiffness sweep")."""

    factors: Annotated[tuple[Positive, ...], Meta(min_length=2)] = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0)
    smoothness: str = "window.excess_torque_variation"  # the smoothness measure drawn and tabled (claim 2's)


@dataclass(frozen=True)
class StiffnessSweep:
    """``[report.sweep]``, validated: the factors in increasing order, the smoothness metric."""

    factors: tuple[float, ...]
    smoothness: str


class ParametersTable(Table, frozen=True, kw_only=True):
    """``[report.parameters]``: the RAFNN gain sets whose values stand beside the paper's."""

    gain_sets: Annotated[tuple[str, ...], Meta(min_length=1)]


class PopulationTable(Table, frozen=True, kw_only=True):
    """``[report.population]``: each world's claims over this many paired plants (docs/metrics.md,
    "Verdicts over populations"), drawn with the report's seed unless ``seed`` is given."""

    size: Annotated[int, Meta(ge=2, le=1000)] = 30
    seed: Seed | None = None


@dataclass(frozen=True)
class PopulationStudy:
    size: int
    seed: int


class ReportTable(Table, frozen=True, kw_only=True):
    """``[report]``."""

    title: str = "RAFNN vs NN vs PID"
    seed: Seed = 0
    runs: str = "runs"
    duration: Positive | None = None  # [s] overrides every case's
    worlds: tuple[str, ...] = ()
    controllers: dict[str, str]  # controller → gain set, in legend order
    figure: tuple[FigureTable, ...] = ()
    block_diagram: BlockDiagramTable = msgspec.field(default_factory=BlockDiagramTable)
    adaptation: AdaptationTable = msgspec.field(default_factory=AdaptationTable)
    rate_study: RateStudyTable | None = None
    parameters: ParametersTable | None = None
    proof: ProofTable | None = None
    deadzone_ablation: AblationTable | None = None
    sweep: SweepTable | None = None
    population: PopulationTable | None = None


class PipelineFile(Table, frozen=True, kw_only=True):
    """A report pipeline (``pipelines/<name>.toml``)."""

    report: ReportTable


# --------------------------------------------------------------------------- loading


def _case(
    where: str,
    name: str,
    duration: float | None,
    loaded: dict[str, Case],
    control_rate: float | str | None = None,
) -> None:
    """Load the case ``name`` into ``loaded`` (once); its error is reported at ``where``."""
    if name in loaded:
        return
    try:
        loaded[name] = load_case(name, duration=duration, control_rate=control_rate)
    except InputError as error:
        raise InputError(where, error.reason) from None


def _gain_set(where: str, controller: str, name: str) -> GainSet:
    from rafnn_cli import controllers

    try:
        controllers.controller_class(controller)
        return load_gain_set(controller, name)
    except InputError as error:
        raise InputError(where, error.reason) from None


def load_pipeline(value: str = DEFAULT_PIPELINE, control_rate: float | str | None = None) -> ReportPipeline:
    """Read and validate the pipeline ``value`` (name or path); loads every case and gain set
    (the figures' cases at ``control_rate``, a rate [Hz] or ``continuous``, when given)."""
    path = pipeline_path(value)
    source = str(path) if "/" in value or value.endswith(".toml") else f"pipelines/{path.name}"
    document = load_toml(path)
    if "report" not in document:
        raise InputError(
            f"{source}: report", "missing: a report pipeline has a [report] table (a [case] file is not one)"
        )
    head = read_table(document, PipelineFile, source).report
    where = f"{source}: report."
    gain_sets = {
        controller: _gain_set(f"{where}controllers.{controller}", controller, name)
        for controller, name in head.controllers.items()
    }
    if not gain_sets:
        raise InputError(f"{where}controllers", "names no controller")
    cases: dict[str, Case] = {}
    figures = _figures(head, where, cases, control_rate)
    diagram_cases = head.block_diagram.cases if head.block_diagram.cases is not None else tuple(f.case for f in figures)
    for name in diagram_cases:
        _case(f"{where}block_diagram.cases", name, head.duration, cases, control_rate)
    return ReportPipeline(
        name=path.stem,
        source=source,
        title=head.title,
        seed=head.seed,
        runs=Path(head.runs),
        cases=cases,
        gain_sets=gain_sets,
        figures=figures,
        diagram_number=head.block_diagram.number,
        diagram_cases=diagram_cases,
        adaptation_controller=_adaptation_controller(head.adaptation, gain_sets, where),
        rate_study=None if head.rate_study is None else _rate_study(head.rate_study, head.duration, where),
        worlds=_worlds(head.worlds, where),
        duration=head.duration,
        proof=_proof(head, where),
        ablation=_ablation(head, where),
        sweep=_sweep(head, where),
        population=_population(head, where),
        parameter_sets=tuple(
            _gain_set(f"{where}parameters.gain_sets", "rafnn", name)
            for name in (head.parameters.gain_sets if head.parameters is not None else ())
        ),
    )


CASE_REPORT_CONTROLLERS = ("rafnn", "nn", "pid")
"""The controllers of a report on given cases (``rafnn report --case``), in legend order."""


def pipeline_for_cases(values: tuple[str, ...], control_rate: float | str | None = None) -> ReportPipeline:
    """The report on the cases ``values`` (names or files, one robot): a tracking figure per
    case (the first second, and the 0.4 s after an injected disturbance's onset), RAFNN, NN and
    PID each with the gain set named after the robot (``data/gains/<controller>/<robot>.toml``)
    where there is one, else ``default``; the block diagram for the paper's planar arm only (it
    is drawn from its parameters), no worlds and none of the paper's studies."""
    from rafnn_cli.runner import robot_name

    cases: dict[str, Case] = {}
    figures: list[TrackingFigure] = []
    for value in values:
        case = load_case(value, control_rate=control_rate)
        if case.name in cases:
            raise InputError("--case", f"{case.name!r} is named twice")
        cases[case.name] = case
        zooms = [(0.0, min(1.0, case.spec.duration))]
        onset = case.disturbance_onset
        if onset is not None and onset + 0.4 <= case.spec.duration:
            zooms.append((max(0.0, onset - 0.1), onset + 0.3))
        figures.append(TrackingFigure(len(figures) + 1, case.name, tuple(zooms), counterpart=False))
    if not cases:
        raise InputError("--case", "names no case")
    robots = sorted({robot_name(case) for case in cases.values()})
    if len(robots) > 1:
        raise InputError("--case", f"the cases run different robots ({', '.join(robots)}): one report per robot")
    robot = robots[0]
    gain_sets = {
        controller: load_gain_set(controller, robot if robot in known_gain_sets(controller) else "default")
        for controller in CASE_REPORT_CONTROLLERS
    }
    planar = [name for name, case in cases.items() if isinstance(case.unloaded_arm, ArmParameters)]
    return ReportPipeline(
        name=f"cases-{robot}",
        source="--case " + " --case ".join(values),
        title=f"RAFNN vs NN vs PID on {robot}: {', '.join(cases)}",
        seed=0,
        runs=Path("runs"),
        cases=cases,
        gain_sets=gain_sets,
        figures=tuple(figures),
        diagram_number=len(figures) + 1,
        diagram_cases=tuple(planar),
        adaptation_controller="rafnn",
        rate_study=None,
    )


def _figures(
    head: ReportTable, where: str, cases: dict[str, Case], control_rate: float | str | None
) -> tuple[TrackingFigure, ...]:
    """The ``[[report.figure]]`` tables, each case loaded into ``cases``."""
    figures = []
    for index, item in enumerate(head.figure):
        at = f"{where}figure[{index}]."
        _case(f"{at}case", item.case, head.duration, cases, control_rate)
        run_length = cases[item.case].spec.duration
        for number, (start, stop) in enumerate(item.zooms):
            if not start < stop:
                raise InputError(f"{at}zooms[{number}]", f"must satisfy 0 <= start < stop (got [{start:g}, {stop:g}])")
            if stop > run_length:
                raise InputError(
                    f"{at}zooms[{number}]",
                    f"ends at {stop:g} s, after the end of the {run_length:g}-s run of {item.case!r}",
                )
        figures.append(TrackingFigure(item.number, item.case, item.zooms))
    if not figures:
        raise InputError(f"{where}figure", "no [[report.figure]]: the report needs at least one tracking figure")
    return tuple(figures)


def _proof(head: ReportTable, where: str) -> ProofStudy | None:
    """``[report.proof]``: its case must be one of the figures' (the worlds run those)."""
    if head.proof is None:
        return None
    names = [f.case for f in head.figure]
    if head.proof.case not in names:
        raise InputError(f"{where}proof.case", f"{head.proof.case!r} is not a figure's case ({', '.join(names)})")
    if not head.worlds:
        raise InputError(f"{where}proof", "needs worlds (report.worlds): it is drawn per world")
    duration = head.proof.duration if head.duration is None else min(head.proof.duration, 4 * head.duration)
    return ProofStudy(head.proof.case, duration)


def _ablation(head: ReportTable, where: str) -> DeadzoneAblation | None:
    table = head.deadzone_ablation
    if table is None:
        return None
    names = [f.case for f in head.figure]
    if table.case not in names:
        raise InputError(
            f"{where}deadzone_ablation.case", f"{table.case!r} is not a figure's case ({', '.join(names)})"
        )
    if not head.worlds:
        raise InputError(f"{where}deadzone_ablation", "needs worlds (report.worlds): it is run per world")
    if table.joint > 3:
        raise InputError(f"{where}deadzone_ablation.joint", f"the arm has 3 joints, got {table.joint}")
    return DeadzoneAblation(table.case, table.joint, tuple(table.leakages))


def _sweep(head: ReportTable, where: str) -> StiffnessSweep | None:
    from rafnn_cli.analysis.metrics import HEADLINE_METRICS

    table = head.sweep
    if table is None:
        return None
    if not head.worlds:
        raise InputError(f"{where}sweep", "needs worlds (report.worlds): it is run per world")
    factors = table.factors
    if any(not math.isfinite(f) for f in factors):
        raise InputError(f"{where}sweep.factors", "must be finite numbers > 0")
    if list(factors) != sorted(set(factors)):
        raise InputError(
            f"{where}sweep.factors", f"must increase, each once (got {', '.join(f'{f:g}' for f in factors)})"
        )
    if table.smoothness not in HEADLINE_METRICS:  # the batch path measures the headline metrics
        raise InputError(
            f"{where}sweep.smoothness",
            f"{table.smoothness!r} is not a headline metric ({', '.join(HEADLINE_METRICS)})",
        )
    return StiffnessSweep(tuple(float(f) for f in factors), table.smoothness)


def _population(head: ReportTable, where: str) -> PopulationStudy | None:
    """``[report.population]``: judged per world, so it needs worlds."""
    if head.population is None:
        return None
    if not head.worlds:
        raise InputError(f"{where}population", "needs worlds (report.worlds): the claims are judged per world")
    seed = head.seed if head.population.seed is None else head.population.seed
    return PopulationStudy(head.population.size, seed)


def _adaptation_controller(table: AdaptationTable, gain_sets: Mapping[str, GainSet], where: str) -> str | None:
    controller = table.controller
    if controller is None:
        controller = "rafnn" if "rafnn" in gain_sets else ""
    if controller and controller not in gain_sets:
        raise InputError(f"{where}adaptation.controller", f"{controller!r} is not in report.controllers")
    return controller or None


def _worlds(names: tuple[str, ...], where: str) -> tuple[World, ...]:
    worlds = []
    for name in names:
        try:
            worlds.append(load_world(name))
        except InputError as error:
            raise InputError(f"{where}worlds", f"{error.where}: {error.reason}") from None
    return tuple(worlds)


def _rate_study(study: RateStudyTable, duration: float | None, where: str) -> RateStudy:
    at = f"{where}rate_study."
    loaded: dict[str, Case] = {}
    _case(f"{at}case", study.case, None, loaded)
    gain_sets = tuple(_gain_set(f"{at}gain_sets", study.controller, name) for name in study.gain_sets)
    continuous_duration = study.continuous_duration
    if duration is not None and continuous_duration is not None:
        continuous_duration = min(continuous_duration, duration)
    study_duration = study.duration if study.duration is not None else duration if duration is not None else 10.0
    return RateStudy(
        case=loaded[study.case],
        controller=study.controller,
        gain_sets=gain_sets,
        rates=tuple(CONTINUOUS if r == "continuous" else float(r) for r in study.rates),
        duration=study_duration,
        continuous_duration=continuous_duration,
    )
