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

from rafnn_cli._resources import resource_dir
from rafnn_cli._toml import TableReader, load_toml
from rafnn_cli.analysis.worlds import World, load_world
from rafnn_cli.config import Case, GainSet, load_case, load_gain_set
from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import CONTINUOUS

DEFAULT_PIPELINE = "paper"


@dataclass(frozen=True)
class TrackingFigure:
    """One of the paper's tracking figures (6, 8, 9): a case and its zoom windows [s]."""

    number: int
    case: str
    zooms: tuple[tuple[float, float], ...]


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


def _window(reader: TableReader, key: str, index: int, value: object) -> tuple[float, float]:
    where = f"{key}[{index}]"
    if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int | float) for v in value)):
        raise reader.error(where, f"must be [start, stop] in seconds (got {value!r})")
    start, stop = float(value[0]), float(value[1])
    if not 0.0 <= start < stop:
        raise reader.error(where, f"must satisfy 0 <= start < stop (got [{start:g}, {stop:g}])")
    return (start, stop)


def _raw(reader: TableReader, key: str, default: object) -> object:
    """A value of any type (TableReader has no list-of-anything getter); marks the key as read."""
    return reader._get(key, default)


def _case(
    reader: TableReader,
    key: str,
    name: str,
    duration: float | None,
    loaded: dict[str, Case],
    control_rate: float | str | None = None,
) -> None:
    if name in loaded:
        return
    try:
        loaded[name] = load_case(name, duration=duration, control_rate=control_rate)
    except InputError as error:
        raise reader.error(key, error.reason) from None


def _gain_set(reader: TableReader, key: str, controller: str, name: str) -> GainSet:
    from rafnn_cli import controllers

    try:
        controllers.controller_class(controller)
        return load_gain_set(controller, name)
    except InputError as error:
        raise reader.error(key, error.reason) from None


def load_pipeline(value: str = DEFAULT_PIPELINE, control_rate: float | str | None = None) -> ReportPipeline:
    """Read and validate the pipeline ``value`` (name or path); loads every case and gain set
    (the figures' cases at ``control_rate``, a rate [Hz] or ``continuous``, when given)."""
    path = pipeline_path(value)
    source = str(path) if "/" in value or value.endswith(".toml") else f"pipelines/{path.name}"
    document = load_toml(path)
    top = TableReader(document, source)
    if "report" not in document:
        raise top.error("report", "missing: a report pipeline has a [report] table (a [case] file is not one)")
    head = top.table("report", required=True)
    title = head.text("title", "RAFNN vs NN vs PID")
    seed = head.integer("seed", 0, minimum=0)
    runs = Path(head.text("runs", "runs"))
    duration = head.optional_number("duration", positive=True)

    controller_table = head.table("controllers", required=True)
    gain_sets: dict[str, GainSet] = {}
    for controller in list(controller_table.data):
        gain_name = controller_table.text(controller)
        gain_sets[controller] = _gain_set(controller_table, controller, controller, gain_name)
    controller_table.finish()
    if not gain_sets:
        raise head.error("controllers", "names no controller")

    cases: dict[str, Case] = {}
    figures = []
    for item in head.tables("figure"):
        number = item.integer("number", minimum=1)
        case_name = item.text("case")
        _case(item, "case", case_name, duration, cases, control_rate)
        raw_zooms = _raw(item, "zooms", [])
        if not isinstance(raw_zooms, list):
            raise item.error("zooms", "must be a list of [start, stop] windows")
        zooms = tuple(_window(item, "zooms", i, zoom) for i, zoom in enumerate(raw_zooms))
        item.finish()
        figures.append(TrackingFigure(number, case_name, zooms))
    if not figures:
        raise head.error("figure", "no [[report.figure]]: the report needs at least one tracking figure")

    diagram = head.table("block_diagram")
    diagram_number = diagram.integer("number", 7, minimum=1)
    diagram_cases_raw = _raw(diagram, "cases", [f.case for f in figures])
    if not (isinstance(diagram_cases_raw, list) and all(isinstance(c, str) for c in diagram_cases_raw)):
        raise diagram.error("cases", f"must be a list of case names (got {diagram_cases_raw!r})")
    for name in diagram_cases_raw:
        _case(diagram, "cases", name, duration, cases, control_rate)
    diagram.finish()

    adaptation = head.table("adaptation")
    adaptation_controller = adaptation.text("controller", "rafnn" if "rafnn" in gain_sets else "") or None
    if adaptation_controller is not None and adaptation_controller not in gain_sets:
        raise adaptation.error("controller", f"{adaptation_controller!r} is not in report.controllers")
    adaptation.finish()

    rate_study = _rate_study(head, duration, cases)
    world_names = _raw(head, "worlds", [])
    if not (isinstance(world_names, list) and all(isinstance(n, str) for n in world_names)):
        raise head.error("worlds", f"must be a list of world names (got {world_names!r})")
    worlds = []
    for name in world_names:
        try:
            worlds.append(load_world(name))
        except InputError as error:
            raise head.error("worlds", f"{error.where}: {error.reason}") from None
    head.finish()
    top.finish()
    return ReportPipeline(
        name=path.stem,
        source=source,
        title=title,
        seed=seed,
        runs=runs,
        cases=cases,
        gain_sets=gain_sets,
        figures=tuple(figures),
        diagram_number=diagram_number,
        diagram_cases=tuple(diagram_cases_raw),
        adaptation_controller=adaptation_controller,
        rate_study=rate_study,
        worlds=tuple(worlds),
        duration=duration,
    )


def _rate_study(head: TableReader, duration: float | None, cases: Mapping[str, Case]) -> RateStudy | None:
    if not head.has("rate_study"):
        head.table("rate_study")
        return None
    study = head.table("rate_study")
    case_name = study.text("case", "simulation")
    loaded: dict[str, Case] = {}
    _case(study, "case", case_name, None, loaded)
    controller = study.text("controller", "rafnn")
    names = _raw(study, "gain_sets", ["default"])
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise study.error("gain_sets", f"must be a non-empty list of gain-set names (got {names!r})")
    gain_sets = tuple(_gain_set(study, "gain_sets", controller, name) for name in names)
    raw_rates = _raw(study, "rates", [1000.0, 2000.0, 5000.0, 10000.0])

    def valid(rate: object) -> bool:
        return rate == "continuous" or (isinstance(rate, int | float) and not isinstance(rate, bool) and rate > 0)

    if not (isinstance(raw_rates, list) and raw_rates and all(valid(r) for r in raw_rates)):
        raise study.error("rates", f'must be a non-empty list of rates > 0 in Hz or "continuous" (got {raw_rates!r})')
    study_duration = study.number("duration", duration if duration is not None else 10.0, positive=True)
    continuous_duration = study.optional_number("continuous_duration", positive=True)
    if duration is not None and continuous_duration is not None:
        continuous_duration = min(continuous_duration, duration)
    study.finish()
    return RateStudy(
        case=loaded[case_name],
        controller=controller,
        gain_sets=gain_sets,
        rates=tuple(CONTINUOUS if r == "continuous" else float(r) for r in raw_rates),
        duration=study_duration,
        continuous_duration=continuous_duration,
    )
