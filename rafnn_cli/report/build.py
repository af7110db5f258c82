"""``rafnn report``: the pipeline's runs → one self-contained HTML page and its metrics.json.

:func:`build_report` loads the pipeline (``pipelines/paper.toml`` by default), makes or reuses
every case × controller log through :func:`rafnn_cli.analysis.comparison.run_comparison`, runs (or
reads from its cache) the sample-rate study, optionally reads a tuning study, renders every
figure (:mod:`rafnn_cli.report.figures`, :mod:`rafnn_cli.report.blockdiagram`) and the page
(``templates/report.html.j2``) in memory, and only then writes ``metrics.json`` and
``index.html`` under ``--out``, each to a temporary name renamed into place: a failure at any
point leaves an existing report as it was.

The page is deterministic: the same inputs give the same bytes except for the one line that
says when it was generated (``SOURCE_DATE_EPOCH`` fixes that too).
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rafnn_cli._atomic import write_files
from rafnn_cli._resources import resource_dir
from rafnn_cli._workers import Workers
from rafnn_cli.analysis.text import column_title, format_number
from rafnn_cli.errors import InputError
from rafnn_cli.report import figures
from rafnn_cli.sim.specs import ArmParameters, planar_arm

if TYPE_CHECKING:
    import jinja2
    import polars as pl

    from rafnn_cli.analysis.comparison import Comparison, ComparisonRecord, PendingRuns
    from rafnn_cli.analysis.population import WorldPopulation
    from rafnn_cli.analysis.sweep import WorldSweep
    from rafnn_cli.analysis.worlds import World, WorldComparison
    from rafnn_cli.config import Case
    from rafnn_cli.report.pipeline import ReportPipeline, TrackingFigure
    from rafnn_cli.report.rate_study import PendingRates, RateResult
    from rafnn_cli.report.tuning_folder import TuningStudy
    from rafnn_cli.runner import Shard, ShardTally

Progress = Callable[[str], None]
INDEX_FILE = "index.html"
METRICS_FILE = "metrics.json"
SIZE_LIMIT = 5_000_000  # [bytes] the page must stay below this
TIMESTAMP_CLASS = "timestamp"
"""The class of the page's only varying line (``<p class="timestamp">``)."""
ADAPTATION_PANELS = (
    ("adaptation.weight_norm", "FNN weights ‖W‖"),
    ("adaptation.sliding_gain", "sliding gain β̂ᵀΩ0 [N m]"),
    ("adaptation.width_min", "smallest width min b_ik [scaled]"),
    ("adaptation.fnn_output_norm", "FNN output ‖ŷ‖ [N m]"),
)
ZOOM_ROWS = ("error", "torque")


@dataclass(frozen=True)
class ReportOptions:
    """What ``rafnn report`` was asked for; ``command`` is shown in the footer."""

    pipeline: str = "paper"
    out: Path = Path("report")
    tuned: str | None = None  # --tuned: a `rafnn tune` output folder
    force: bool = False
    runs: Path | None = None  # None: the pipeline's
    gains: tuple[str, ...] = ()  # --gains: gain-set names or files replacing the pipeline's
    rate: float | str | None = None  # --rate: the cases' control rate [Hz] or "continuous"
    command: str = "rafnn report"
    jobs: int | None = None  # processes drawing the figures (None: the cores; 1: this process)
    cases: tuple[str, ...] = ()  # --case: a report on these cases instead of the pipeline


@dataclass(frozen=True)
class ReportResult:
    """What was written, and what it took (for the CLI's output; none of it is in the page)."""

    out: Path
    index: Path
    metrics: Path
    size: int
    seconds: float
    runs: list[dict[str, Any]]
    claims: list[dict[str, Any]]
    rate_study: list[dict[str, Any]] = field(default_factory=list)
    worlds: list[dict[str, Any]] = field(default_factory=list)  # world, comparator set, claim statuses


# --------------------------------------------------------------------------------------------- figures

Draw = Callable[..., str]
"""``draw(name, *args, **kwargs)``: the SVG of ``figures.<name>(*args, **kwargs)`` (or its placeholder)."""


def draw_now(name: str, *args: Any, **kwargs: Any) -> str:
    """Draw ``figures.<name>(*args, **kwargs)`` here and now."""
    return getattr(figures, name)(*args, **kwargs)


def _draw_job(job: tuple[str, tuple[Any, ...], dict[str, Any]]) -> str:
    name, args, kwargs = job
    return draw_now(name, *args, **kwargs)


class FigureQueue:
    """The page's figures, handed to ``workers`` as the page is built; kept in ``cache``.

    :meth:`add` has the :data:`Draw` shape and returns a placeholder (an HTML comment) for the
    page; :meth:`fill` puts each figure's SVG in its placeholder's place. A figure found in
    ``cache`` under the hash of what it draws (:mod:`rafnn_cli.report.figure_cache`) is not drawn
    again; the others are handed to the worker processes when added (forked: matplotlib needs no
    start-up), so they are drawn while the rest of the page is built and rendered, and kept. Each
    figure's bytes depend only on its arguments (a fixed hash salt per figure), not on the process
    that draws it nor on whether it came from the cache.

    The same call added twice is one figure with one placeholder: the report adds each section's
    figures as soon as its runs are measured (while the workers still run the others), and again
    when it builds the page, which then finds them already drawing.
    """

    def __init__(self, workers: Workers | None = None, cache: Path | None = None) -> None:
        self.workers = workers or Workers(1)
        self.cache = cache
        self.pending: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []
        self._made: list[tuple[str, str | None, Future[str] | None]] = []  # key, kept SVG, drawing
        self._placeholders: dict[str, str] = {}  # key → the placeholder of the figure added first
        self.drawn = 0  # figures drawn (not found in the cache) by the last fill

    def add(self, name: str, *args: Any, **kwargs: Any) -> str:
        from rafnn_cli.report import figure_cache

        job = (name, args, kwargs)
        key = figure_cache.figure_key(*job)
        if key in self._placeholders:
            return self._placeholders[key]
        self.pending.append(job)
        kept = figure_cache.read_figure(self.cache, key) if self.cache is not None else None
        self._made.append((key, kept, None if kept is not None else self.workers.submit(_draw_job, job)))
        placeholder = self._placeholders[key] = f"<!--rafnn-figure-{len(self.pending) - 1}-->"
        return placeholder

    def draw_all(self) -> list[str]:
        """Every added figure's SVG, in the order added (each drawn one kept in the cache)."""
        from rafnn_cli.report import figure_cache

        result = []
        self.drawn = 0
        for key, kept, drawing in self._made:
            if drawing is not None:
                kept = drawing.result()
                if self.cache is not None:
                    figure_cache.write_figure(self.cache, key, kept)
                self.drawn += 1
            result.append(kept or "")
        return result

    def fill(self, page: str) -> str:
        """``page`` with every placeholder replaced by its figure."""
        drawn = self.draw_all()
        return re.sub(r"<!--rafnn-figure-(\d+)-->", lambda match: drawn[int(match.group(1))], page)


# --------------------------------------------------------------------------------------------- files


def generated_at(now: datetime | None = None) -> str:
    """The timestamp line's text: ``SOURCE_DATE_EPOCH`` if set, else the current UTC time."""
    if now is None:
        epoch = os.environ.get("SOURCE_DATE_EPOCH")
        now = datetime.fromtimestamp(int(epoch), UTC) if epoch and epoch.isdigit() else datetime.now(UTC)
    return now.strftime("%Y-%m-%d %H:%M:%S UTC")


# --------------------------------------------------------------------------------------------- numbers


def _json_number(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


REPORT_COLUMNS: Mapping[str, tuple[str, str]] = {
    "ratio.rms_error": (
        "RMS e after / before d_e",
        "each run's own RMS error after the disturbance onset over its RMS error before it: how much the"
        " run changes, not who is affected least (claim 3 compares the error at the disturbance's frequency"
        " across controllers); not ranked",
    ),
}
"""Columns the report names for what they hold (label, what it is); they are not marked best."""


def column_heading(name: str) -> dict[str, str]:
    """A metric column: its name, unit and formula (for the tooltip)."""
    from rafnn_cli.analysis.metrics import metric_spec

    spec = metric_spec(name)
    label, meaning = REPORT_COLUMNS.get(name, (column_title(name), ""))
    title = f"{name} ({spec.window}): {spec.formula}" + (f" — {meaning}" if meaning else "")
    return {"name": name, "label": label, "title": title}


def metrics_table(rows: Sequence[tuple[str, Mapping[str, float]]], columns: Sequence[str]) -> dict[str, Any]:
    """A table of ``rows`` (label, metric → value) with the best (lowest) value per column marked."""
    from rafnn_cli.analysis.metrics import metric_spec

    best: dict[str, float] = {}
    for name in columns:
        finite = [float(values[name]) for _, values in rows if name in values and math.isfinite(values[name])]
        if len(finite) >= 2 and name not in REPORT_COLUMNS:
            best[name] = min(finite) if metric_spec(name).lower_is_better else max(finite)
    body = []
    for label, values in rows:
        cells = []
        for name in columns:
            value = values.get(name, math.nan)
            cells.append({"text": format_number(value), "best": name in best and value == best[name]})
        body.append({"label": label, "cells": cells})
    return {"columns": [column_heading(name) for name in columns], "rows": body}


# --------------------------------------------------------------------------------------------- traces


def _joint_count(frame: pl.DataFrame) -> int:
    return sum(1 for name in frame.columns if name.startswith("error_position_"))


def _stack(frame: pl.DataFrame, prefix: str, joints: int) -> np.ndarray:
    return np.column_stack([frame.get_column(f"{prefix}{j + 1}").to_numpy() for j in range(joints)])


def controller_trace(controller: str, frame: pl.DataFrame, failure_time: float | None) -> figures.ControllerTrace:
    joints = _joint_count(frame)
    torque_prefix = "control_applied_" if "control_applied_1" in frame.columns else "effort_"
    return figures.ControllerTrace(
        controller=controller,
        label=figures.controller_label(controller),
        time=frame.get_column("time").to_numpy(),
        reference=_stack(frame, "ref_position_", joints),
        position=_stack(frame, "position_", joints),
        error=_stack(frame, "error_position_", joints),
        torque=_stack(frame, torque_prefix, joints),
        failure_time=failure_time,
    )


# --------------------------------------------------------------------------------------------- sections


def _case_settings(case: Case):  # -> MetricsSettings
    from rafnn_cli.analysis.comparison import metrics_settings

    return metrics_settings(case)


def figure_title(number: int, case: Case, where: str, counterpart: bool = True) -> str:
    """What a tracking figure is: the paper's simulation (Fig. 6) reproduced, or the simulated
    counterpart of one of its experiments (Figs. 8, 9), in ``where`` (a world and comparator set);
    without ``counterpart``, a figure of a case report (``rafnn report --case``)."""
    name = re.sub(r"\s*\(Fig\. ?\d+\)\s*$", "", case.title)
    if not counterpart:
        what = f"Fig. {number} ({name})"
    elif number == 6:
        what = f"Fig. {number} ({name}) simulated"
    else:
        what = f"Simulated counterpart of Fig. {number} ({name})"
    return f"{what}{' — ' + where if where else ''}"


def _tracking_figures(
    draw: Draw,
    figure_id: str,
    traces: Sequence[figures.ControllerTrace],
    zooms: Sequence[Any],
    case: Case,
    title: str,
    short_title: str,
) -> tuple[str, list[dict[str, Any]]]:
    """A tracking figure (6, 8 or 9) and its start-up views, with the disturbance onset marked:
    the SVG of the whole run (``figures.paper_figure``) and one ``{"window", "svg"}`` per zoom."""
    onset = case.disturbance_onset
    markers = [(onset, f"d_e starts at {onset:g} s")] if onset is not None else []
    steady_start = float(case.metrics.get("window_start") or 1.0)
    main = draw("paper_figure", figure_id, traces, title=title, markers=markers, steady_start=steady_start)
    views = [
        {
            "window": zoom,
            "svg": draw(
                "tracking_figure",
                f"{figure_id}-zoom{i + 1}",
                traces,
                rows=("position", *ZOOM_ROWS) if i == 0 else ZOOM_ROWS,
                window=zoom,
                markers=markers,
                height_per_row=2.0,
                buckets=figures.PANEL_BUCKETS,
                title=f"{short_title}: {zoom[0]:g}–{zoom[1]:g} s, full scale",
            ),
        }
        for i, zoom in enumerate(zooms)
    ]
    return main, views


def tracking_section(
    pipeline: ReportPipeline,
    comparison: Comparison,
    frames: Mapping[tuple[str, str], pl.DataFrame],
    index: int,
    draw: Draw | None = None,
) -> dict[str, Any]:
    """One tracking figure (6, 8 or 9): the full run, its zooms and the case's metrics table."""

    spec = pipeline.figures[index]
    case = pipeline.cases[spec.case]
    records = [r for r in comparison.records if r.case == spec.case]
    traces = [controller_trace(r.controller, frames[(r.case, r.controller)], r.failure_time) for r in records]
    entry = _tracking_entry(
        f"fig{spec.number}",
        spec,
        case,
        records,
        [("", "", "", traces)],
        lambda r: figures.controller_label(r.controller),
        draw or draw_now,
    )
    # the hash each drawn log holds (read from the file, as compare's records are)
    entry["sources"] = [
        {"controller": figures.controller_label(r.controller), "config_hash": r.config_hash} for r in records
    ]
    return entry


def _tracking_entry(
    figure_id: str,
    spec: TrackingFigure,
    case: Case,
    records: Sequence[ComparisonRecord],
    views: Sequence[tuple[str, str, str, Sequence[figures.ControllerTrace]]],
    label: Callable[[ComparisonRecord], str],
    draw: Draw,
) -> dict[str, Any]:
    """A tracking figure's page entry: per view (id suffix, what it shows, the same in brief, its
    traces) the figure
    and its start-up zooms, the case's metrics table (a row per record, named by ``label``) and
    the records that did not complete."""
    from rafnn_cli.analysis.metrics import headline_names

    drawn = []
    for suffix, where, brief, traces in views:
        title = figure_title(spec.number, case, where, spec.counterpart)
        short = f"Fig. {spec.number}{' (' + brief + ')' if brief else ''}"
        main, zooms = _tracking_figures(draw, figure_id + suffix, traces, spec.zooms, case, title, short)
        drawn.append({"id": figure_id + suffix, "where": where, "title": title, "svg": main, "zooms": zooms})
    rows = [(label(r), r.headline) for r in records]
    return {
        "id": figure_id,
        "number": spec.number,
        "counterpart": spec.counterpart,
        "case": case,
        "title": re.sub(r"\s*\(Fig\. ?\d+\)\s*$", "", case.title),
        "views": drawn,
        "onset": case.disturbance_onset,
        "steady_start": float(case.metrics.get("window_start") or 1.0),
        "table": metrics_table(rows, list(headline_names(_case_settings(case)))),
        "diverged": [
            {
                "controller": label(r),
                "gain_set": r.gain_set,
                "status": r.status,
                "failure": r.failure,
                "failure_time": r.failure_time,
            }
            for r in records
            if r.status != "completed"
        ],
    }


def _world_trace(record: Any, label: str) -> figures.ControllerTrace:
    return replace(controller_trace(record.controller, record.frame, record.failure_time), label=label)


def world_section(pipeline: ReportPipeline, result: WorldComparison, draw: Draw = draw_now) -> dict[str, Any]:
    """One world: its definition, Figs. 6, 8, 9 with RAFNN's runs and every comparator set's,
    each figure's metrics table, and the verdict per comparator set (with relative gains)."""
    world = result.world
    labels = _world_labels(world)
    cases = {case.name: case for case in result.cases}
    sections = [
        _world_figure(world, spec, cases[spec.case], result.records, labels, draw)
        for spec in pipeline.figures
        if spec.case in cases
    ]
    verdicts = _world_verdicts(result)
    by_set = {}  # each comparator set's claim verdicts over the plants, beside the nominal (None: no population)
    if result.population is not None:
        by_set = {v.comparator_set: [claim.verdict for claim in v.claims] for v in result.population.verdicts}
    for verdict in verdicts:
        verdict["population"] = by_set.get(verdict["comparator_set"])
    return {
        "name": world.name,
        "id": f"world-{world.name}",
        "title": world.title,
        "description": world.description,
        "source": world.source,
        "time_model": world.time_model,
        "subject": world.subject.name,
        "figures": sections,
        "verdicts": verdicts,
        "population": population_view(result.population) if result.population is not None else None,
    }


def population_view(population: WorldPopulation) -> dict[str, Any]:
    """A world's claims over its paired plants: per comparator set each claim's verdict with the
    numbers that decide it, and each metric over the plants (mean [95 % CI] and 2.5–97.5 %)."""
    from rafnn_cli.analysis.text import population_rows

    header, rows = population_rows(population)
    verdicts = []
    for verdict in population.verdicts:
        claims = []
        for claim in verdict.claims:
            parts = [f"{p.label}: {p.text()}" for p in claim.proportions]
            parts += [f"{c.label}: {c.text()}" for c in claim.comparisons]
            pooled = [f"{c.label}: {c.text()}" for c in claim.pooled]
            claims.append(
                {
                    "name": claim.name,
                    "verdict": claim.verdict,
                    "parts": parts or ([claim.detail] if claim.detail else []),
                    "pooled": pooled,
                }
            )
        held = sum(1 for claim in verdict.claims if claim.verdict == "holds")
        verdicts.append({"comparator_set": verdict.comparator_set, "held": held, "claims": claims})
    return {"size": population.size, "seed": population.seed, "header": header, "rows": rows, "verdicts": verdicts}


def _world_labels(world: World) -> dict[tuple[str, str], str]:
    """(controller, gain set) → its legend label (``RAFNN paper``, ``NN linear-part`` …)."""
    labels: dict[tuple[str, str], str] = {("rafnn", world.subject.name): f"RAFNN {world.subject.name}"}
    for set_name, rivals in world.comparators.items():
        for rival, gain_set in rivals.items():
            labels.setdefault((rival, gain_set.name), f"{figures.controller_label(rival)} {set_name}")
    return labels


def _world_figure(
    world: World,
    spec: TrackingFigure,
    case: Case,
    all_records: Sequence[ComparisonRecord],
    labels: Mapping[tuple[str, str], str],
    draw: Draw,
) -> dict[str, Any]:
    """One tracking figure of a world (the runs of its case): one view per comparator set (RAFNN
    and that set's rivals, each controller in its own colour), the metrics table and failures."""
    records = [r for r in all_records if r.case == spec.case]
    by_run = {(r.controller, r.gain_set): r for r in records}
    subject = by_run.get(("rafnn", world.subject.name))
    views = []
    for set_name, rivals in world.comparators.items():
        chosen = ([subject] if subject is not None else []) + [
            by_run[(rival, gain_set.name)] for rival, gain_set in rivals.items() if (rival, gain_set.name) in by_run
        ]
        traces = [_world_trace(r, labels[(r.controller, r.gain_set)]) for r in chosen]
        if traces:
            where = f"world {world.name}, RAFNN {world.subject.name} against the {set_name} comparators"
            views.append((f"-{set_name}", where, f"{world.name}, {set_name} comparators", traces))
    return _tracking_entry(
        f"{world.name}-fig{spec.number}",
        spec,
        case,
        records,
        views,
        lambda r: labels[(r.controller, r.gain_set)],
        draw,
    )


def _world_verdicts(result: WorldComparison) -> list[dict[str, Any]]:
    """The claims per comparator set, with the comparators' gains relative to RAFNN's."""
    from rafnn_cli.analysis.worlds import relative_gains_text

    return [
        {
            "comparator_set": verdict.comparator_set,
            "gain_sets": verdict.gain_sets,
            "relative_gains": [
                (figures.controller_label(rival), relative_gains_text(ratios))
                for rival, ratios in verdict.relative_gains.items()
            ],
            "held": sum(1 for claim in verdict.claims if claim.holds is True),
            "claims": _claims_view(verdict.claims),
        }
        for verdict in result.verdicts
    ]


def adaptation_section(
    pipeline: ReportPipeline, frames: Mapping[tuple[str, str], pl.DataFrame], draw: Draw | None = None
) -> dict[str, Any] | None:
    """The dead-zone estimates against the true dead zone, and the adaptation signals."""
    controller = pipeline.adaptation_controller
    if controller is None:
        return None
    case_names = list(dict.fromkeys(f.case for f in pipeline.figures))
    dead_traces, signal_traces = [], []
    for name in case_names:
        frame = frames.get((name, controller))
        if frame is None:
            continue
        case = pipeline.cases[name]
        time_values = frame.get_column("time").to_numpy()
        joints = _joint_count(frame)
        if "adaptation.deadzone_right_1" in frame.columns:
            dead_traces.append(
                figures.DeadZoneTrace(
                    title=name,
                    time=time_values,
                    right=_stack(frame, "adaptation.deadzone_right_", joints),
                    left=_stack(frame, "adaptation.deadzone_left_", joints),
                    true_right=case.spec.arm.deadzone_right,
                    true_left=case.spec.arm.deadzone_left,
                )
            )
        signals = {key: frame.get_column(key).to_numpy() for key, _ in ADAPTATION_PANELS if key in frame.columns}
        if signals:
            signal_traces.append(figures.SignalTrace(name, time_values, signals))
    if not dead_traces and not signal_traces:
        return None
    panels = [(key, label) for key, label in ADAPTATION_PANELS if signal_traces and key in signal_traces[0].signals]
    final = []
    for trace in dead_traces:
        final.append(
            {
                "case": trace.title,
                "right": [format_number(v) for v in trace.right[-1]],
                "left": [format_number(v) for v in trace.left[-1]],
                "true_right": [format_number(v) for v in trace.true_right],
                "true_left": [format_number(v) for v in trace.true_left],
            }
        )
    draw = draw or draw_now
    return {
        "controller": figures.controller_label(controller),
        "deadzone_svg": draw("deadzone_figure", "deadzone", dead_traces) if dead_traces else None,
        "signals_svg": draw("signals_figure", "adaptation", signal_traces, panels) if panels else None,
        "final": final,
    }


def _proof_trace(frame: pl.DataFrame, lambda1: np.ndarray, case: Case) -> figures.ProofTrace:
    from rafnn_cli.report.proof import lyapunov_v1, rising_share

    joints = _joint_count(frame)
    time_values = frame.get_column("time").to_numpy()
    lyapunov = lyapunov_v1(
        time_values,
        _stack(frame, "position_", joints),
        _stack(frame, "error_position_", joints),
        _stack(frame, "error_velocity_", joints),
        lambda1,
        planar_arm(case.spec.arm, "the Lyapunov function V1"),
    )
    share_time, share = rising_share(lyapunov, max(0.5, float(time_values[-1] - time_values[0]) / 60))
    from rafnn_cli.report.proof import ADAPTATION_PANELS as panels

    keys = (key for fields, _ in panels for key in fields)
    signals = {key: frame.get_column(key).to_numpy() for key in keys if key in frame.columns}
    return figures.ProofTrace(time_values, signals, lyapunov.value, share_time, share, lyapunov.rising_fraction)


def proof_section(
    pipeline: ReportPipeline,
    world_results: Sequence[WorldComparison],
    long_runs: Mapping[str, Any],
    draw: Draw | None = None,
) -> list[dict[str, Any]]:
    """Per world: RAFNN's adaptive estimates and V1 over the figures' run and the long run, and
    its dead-zone estimates against the truth with the 1/α_D bound of law (51)."""
    from rafnn_cli import runner
    from rafnn_cli.report.proof import ADAPTATION_PANELS, deadzone_bound

    proof = pipeline.proof
    if proof is None:
        return []
    draw = draw or draw_now
    sections = []
    for result in world_results:
        world = result.world
        short = next(
            (
                r
                for r in result.records
                if r.case == proof.case and (r.controller, r.gain_set) == ("rafnn", world.subject.name)
            ),
            None,
        )
        long = long_runs.get(world.name)
        if short is None or short.frame is None:
            continue
        gains = runner.build_controller(world.subject).gains
        lambda1 = np.asarray(gains.backstepping.lambda1, dtype=float)
        leakage = float(gains.deadzone.leakage)
        case = next(c for c in result.cases if c.name == proof.case)
        runs = [("figures' run", short)] + ([("long run", long)] if long is not None and long.frame is not None else [])
        views, dead = [], []
        for name, record in runs:
            trace = _proof_trace(record.frame, lambda1, case)
            span = f"0–{trace.time[-1]:.3g} s"
            figure_id = f"{world.name}-proof-{'long' if name == 'long run' else 'short'}"
            title = f"World {world.name}: RAFNN {world.subject.name} on the {case.name} case, {span} ({name})"
            views.append(
                {
                    "id": figure_id,
                    "title": title,
                    "rising_fraction": trace.rising_fraction,
                    "status": record.status,
                    "svg": draw("proof_figure", figure_id, trace, ADAPTATION_PANELS, title=title),
                }
            )
            joints = _joint_count(record.frame)
            dead.append(
                figures.DeadZoneTrace(
                    title=f"{name}, {span}",
                    time=trace.time,
                    right=_stack(record.frame, "adaptation.deadzone_right_", joints),
                    left=_stack(record.frame, "adaptation.deadzone_left_", joints),
                    true_right=case.spec.arm.deadzone_right,
                    true_left=case.spec.arm.deadzone_left,
                    bound=deadzone_bound(leakage),
                )
            )
        dead_title = (
            f"World {world.name}: RAFNN {world.subject.name}'s dead-zone estimates against the truth ({case.name})"
        )
        final = [
            {
                "run": trace.title,
                "right": [format_number(v) for v in trace.right[-1]],
                "left": [format_number(v) for v in trace.left[-1]],
            }
            for trace in dead
        ]
        sections.append(
            {
                "world": world.name,
                "id": f"proof-{world.name}",
                "subject": world.subject.name,
                "case": case.name,
                "views": views,
                "leakage": leakage,
                "bound": deadzone_bound(leakage),
                "true_right": [format_number(v) for v in case.spec.arm.deadzone_right],
                "final": final,
                "deadzone_svg": draw("deadzone_figure", f"{world.name}-deadzone", dead, title=dead_title),
            }
        )
    return sections


def ablation_section(
    pipeline: ReportPipeline,
    world_results: Sequence[WorldComparison],
    ablation: Mapping[str, Sequence[tuple[Any, Any]]],
    draw: Draw | None = None,
) -> list[dict[str, Any]]:
    """Per world: RAFNN's own run against its dead-zone variants (figure and joint table)."""
    from rafnn_cli import runner
    from rafnn_cli.report.ablation import joint_summary

    study = pipeline.ablation
    if study is None:
        return []
    draw = draw or draw_now
    sections = []
    for result in world_results:
        world = result.world
        made = ablation.get(world.name)
        base = next(
            (
                r
                for r in result.records
                if r.case == study.case and (r.controller, r.gain_set) == ("rafnn", world.subject.name)
            ),
            None,
        )
        if not made or base is None or base.frame is None:
            continue
        case = next(c for c in result.cases if c.name == study.case)
        own = runner.build_controller(world.subject).gains.deadzone
        own_label = f"RAFNN {world.subject.name} (the world's own, k_D = {own.rate:g}, α_D = {own.leakage:g})"
        runs = [(own_label, "rafnn", base)] + [
            (f"RAFNN {variant.label}", variant.key, record) for variant, record in made
        ]
        traces = [
            replace(controller_trace(controller, record.frame, record.failure_time), label=label)
            for label, controller, record in runs
            if record.frame is not None
        ]
        joint = study.joint - 1
        window_start = float(case.metrics.get("window_start") or 1.0)
        rows = []
        for (label, _, record), trace in zip(runs, traces, strict=True):
            frame = record.frame
            summary = joint_summary(
                trace.time,
                trace.error[:, joint],
                frame.get_column(f"control_desired_{study.joint}").to_numpy(),
                trace.torque[:, joint],
                window_start,
                float(case.spec.arm.deadzone_right[joint]),
            )
            rows.append(
                {
                    "label": label,
                    "status": record.status,
                    "rms_error": format_number(record.headline.get("window.rms_error", math.nan)),
                    "joint_rms": format_number(summary["rms"]),
                    "joint_peak": format_number(summary["peak"]),
                    "joint_tv": format_number(summary["tv"]),
                    "inside": f"{summary['inside']:.0%}",
                    "right": format_number(float(frame.get_column(f"adaptation.deadzone_right_{study.joint}")[-1])),
                    "left": format_number(float(frame.get_column(f"adaptation.deadzone_left_{study.joint}")[-1])),
                }
            )
        figure_id = f"{world.name}-ablation"
        title = f"World {world.name}: RAFNN {world.subject.name} and its dead-zone variants, {case.name} case"
        sections.append(
            {
                "world": world.name,
                "id": f"ablation-{world.name}",
                "subject": world.subject.name,
                "case": case.name,
                "joint": study.joint,
                "window_start": window_start,
                "rows": rows,
                "svg": draw("paper_figure", figure_id, traces, title=title, steady_start=window_start),
            }
        )
    return sections


def rate_section(
    pipeline: ReportPipeline, results: Sequence[RateResult], draw: Draw | None = None
) -> dict[str, Any] | None:
    study = pipeline.rate_study
    if study is None or not results:
        return None
    points = [
        figures.RatePoint(
            r.gain_set,
            r.rate,
            r.rms_error,
            r.peak_desired_torque,
            r.failure_time,
            r.torque_total_variation,
            r.convergence_time,
        )
        for r in results
    ]
    durations = sorted({r.duration for r in results})
    span = " and ".join(f"{d:g}" for d in durations)
    title = f"{figures.controller_label(study.controller)} on the {study.case.name} case: runs of {span} s at each rate"
    rows = [
        {
            "gain_set": r.gain_set,
            "rate": "continuous" if math.isinf(r.rate) else f"{r.rate / 1000:g} kHz",
            "duration": f"{r.duration:g} s",
            "status": "completed" if r.status == "completed" else f"diverged at t = {r.failure_time:.4g} s",
            "failure": r.failure or "",
            "rms_error": format_number(r.rms_error),
            "peak_torque": format_number(r.peak_torque),
            "peak_desired_torque": format_number(r.peak_desired_torque),
            "torque_total_variation": format_number(r.torque_total_variation),
            "convergence_time": format_number(r.convergence_time),
            "diverged": r.status != "completed",
        }
        for r in results
    ]
    return {
        "svg": (draw or draw_now)("rate_study_figure", "rates", points, study.duration, title=title),
        "equal_windows": len(durations) == 1,
        "smooth": _smooth_rates(results),
        "rows": rows,
        "case": study.case,
        "controller": figures.controller_label(study.controller),
        "duration": study.duration,
        "window_start": float(study.case.metrics["window_start"] or 0.0),
    }


SMOOTH_FACTOR = 2.0
"""A sampled run is "smooth" when its torque variation is within this factor of the same gain
set's continuous-time run (the time model the paper's smooth figures point to)."""


def _smooth_rates(results: Sequence[RateResult]) -> list[dict[str, str]]:
    """Per gain set with a continuous row: the lowest sample rate whose run completed with a torque
    variation within :data:`SMOOTH_FACTOR` of the continuous run's (or none of the rates)."""
    rows = []
    for gain_set in dict.fromkeys(r.gain_set for r in results):
        mine = sorted((r for r in results if r.gain_set == gain_set), key=lambda r: r.rate)
        continuous = next((r for r in mine if math.isinf(r.rate)), None)
        if continuous is None or not math.isfinite(continuous.torque_total_variation):
            continue
        limit = SMOOTH_FACTOR * continuous.torque_total_variation
        smooth = [
            r for r in mine if math.isfinite(r.rate) and r.status == "completed" and r.torque_total_variation <= limit
        ]
        fastest = max((r.rate for r in mine if math.isfinite(r.rate)), default=math.nan)
        rows.append(
            {
                "gain_set": gain_set,
                "continuous_tv": format_number(continuous.torque_total_variation),
                "smooth_at": f"{smooth[0].rate / 1000:g} kHz" if smooth else f"none up to {fastest / 1000:g} kHz",
            }
        )
    return rows


def _spearman(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    from scipy.stats import spearmanr

    x_values, y_values = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x_values) & np.isfinite(y_values)
    if keep.sum() < 3 or np.ptp(x_values[keep]) == 0 or np.ptp(y_values[keep]) == 0:
        return 0.0
    return float(abs(spearmanr(x_values[keep], y_values[keep]).statistic))


def tuning_section(
    study: TuningStudy,
    pipeline: ReportPipeline,
    comparison: Comparison,
    tuned: Comparison | None,
    draw: Draw | None = None,
) -> dict[str, Any]:
    draw = draw or draw_now
    values = np.asarray(study.values, dtype=float)
    history = pareto = importance = None
    if values.size:
        history = draw(
            "history_figure",
            "tuning-history",
            np.asarray(study.numbers),
            values[:, 0],
            minimise=study.minimise[0],
            objective=study.objectives[0],
        )
        if values.shape[1] >= 2:
            pareto = draw("pareto_figure", "tuning-pareto", values[:, :2], study.objectives[:2], study.minimise[:2])
        if study.parameters and len(values) >= 5:
            names = sorted(study.parameters)
            scores = [_spearman(study.parameters[name], values[:, 0]) for name in names]
            importance = draw("importance_figure", "tuning-importance", names, scores)
    comparisons = []
    if tuned is not None:
        from rafnn_cli.analysis.metrics import headline_names

        for case_name, case in tuned.cases.items():
            columns = list(headline_names(_case_settings(case)))
            rows = []
            for record in comparison.records:
                if record.case == case_name and record.controller in {r.controller for r in tuned.records}:
                    rows.append((f"{figures.controller_label(record.controller)} {record.gain_set}", record.headline))
            rows += [
                (f"{figures.controller_label(r.controller)} tuned ({r.gain_set})", r.headline)
                for r in tuned.records
                if r.case == case_name
            ]
            comparisons.append({"case": case, "table": metrics_table(rows, columns)})
    return {
        "folder": study.folder.name,
        "scalars": study.scalars,
        "trials": len(study.values),
        "objectives": study.objectives,
        "history_svg": history,
        "pareto_svg": pareto,
        "importance_svg": importance,
        "best_gains": study.best_gains.source if study.best_gains else None,
        "comparisons": comparisons,
    }


def _equal_budget(
    folder: str,
    pipeline: ReportPipeline,
    comparison: Comparison,
    runs: Path,
    force: bool,
    progress: Any,
    world_results: Sequence[WorldComparison] = (),
    world_case_names: Sequence[str] = (),
    world_overrides: Sequence[str] = (),
) -> dict[str, Any]:
    """The fair comparison (report/equal_budget.py) of a ``rafnn tune --controller all`` folder,
    with the tuned trio's verdict in each world beside the world's own."""
    from rafnn_cli.analysis.metrics import headline_names
    from rafnn_cli.report.equal_budget import equal_budget_section, run_equal_budget, run_world_verdicts, world_rows

    tuned, tuned_comparison = run_equal_budget(
        folder, list(pipeline.cases.values()), list(pipeline.gain_sets), pipeline.seed, runs, not force, progress
    )
    trio = run_world_verdicts(
        tuned,
        world_results,
        world_case_names,
        seed=pipeline.seed,
        runs=runs,
        overrides=world_overrides,
        reuse=not force,
        progress=progress,
    )
    return equal_budget_section(
        tuned,
        tuned_comparison,
        comparison,
        claims_section,
        metrics_table,
        lambda case: list(headline_names(_case_settings(case))),
        world_rows(tuned, world_results, trio),
    )


def claims_section(comparison: Comparison) -> list[dict[str, Any]]:
    return _claims_view(comparison.claims)


def _claims_view(claim_results: Sequence[Any]) -> list[dict[str, Any]]:
    claims = []
    for claim in claim_results:
        evidence = [
            {
                "case": item.case,
                "metric": item.metric,
                "numbers": [(figures.controller_label(k), format_number(v)) for k, v in item.values.items()],
            }
            for item in claim.evidence
        ]
        claims.append(
            {
                "name": claim.name,
                "statement": claim.statement,
                "status": claim.status,
                "holds": claim.holds,
                "detail": claim.detail,
                "evidence": evidence,
            }
        )
    return claims


def _parameters(pipeline: ReportPipeline) -> dict[str, Any] | None:
    """The parameters side by side (``report/parameters.py``), when the pipeline asks for them."""
    from rafnn_cli.report.parameters import parameter_tables

    return parameter_tables(pipeline.parameter_sets) if pipeline.parameter_sets else None


def reading_of_the_paper(paper_arm: bool = True) -> list[dict[str, str]]:
    """``data/reading-of-the-paper.toml``: every interpretation and modification, with reasons;
    without ``paper_arm`` (a report on another robot), only those about any robot."""
    from rafnn_cli._tables import as_plain
    from rafnn_cli.config import reading_of_the_paper as entries

    return [as_plain(entry) for entry in entries() if paper_arm or entry.scope == "any robot"]


def on_the_paper_arm(pipeline: ReportPipeline) -> bool:
    """Whether every case of ``pipeline`` runs the paper's arm (not a robot read from a URDF)."""
    return all(isinstance(case.spec.arm, ArmParameters) for case in pipeline.cases.values())


# --------------------------------------------------------------------------------------------- page


def template_environment() -> jinja2.Environment:
    """Jinja over ``resource_dir("templates")``: autoescaped, strict about undefined names."""
    import jinja2

    environment = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(resource_dir("templates"))),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    environment.filters["number"] = format_number
    return environment


def _markup(value: str | None):  # -> markupsafe.Markup | None
    from markupsafe import Markup

    return None if value is None else Markup(value)


def _svg_fields(value: Any) -> Any:
    """Mark every ``*svg`` string of a nested context as safe HTML."""
    if isinstance(value, dict):
        return {
            k: (_markup(v) if k.endswith("svg") and isinstance(v, str | None) else _svg_fields(v))
            for k, v in value.items()
        }
    if isinstance(value, list):
        return [_svg_fields(v) for v in value]
    return value


def _runs_table(comparisons: Sequence[Comparison]) -> list[dict[str, Any]]:
    return [_run_row(r, r.case) for comparison in comparisons for r in comparison.records]


def _run_row(record: Any, case: str) -> dict[str, Any]:
    """One row of the page's table of runs: a comparison's or a world's record (``case`` as shown)."""
    return {
        "case": case,
        "controller": record.controller,
        "gain_set": record.gain_set,
        "status": record.status,
        "config_hash": record.config_hash,
        "log": str(record.log),
    }


def render_page(context: Mapping[str, Any]) -> str:
    return template_environment().get_template("report.html.j2").render(**_svg_fields(dict(context)))


def metrics_document(
    pipeline: ReportPipeline,
    comparison: Comparison,
    rates: Sequence[RateResult],
    tuned: Comparison | None,
    worlds: Sequence[WorldComparison] = (),
) -> dict[str, Any]:
    """``metrics.json``: the comparison's documented shape, plus the report's own parts."""
    from dataclasses import asdict

    from rafnn_cli.analysis.comparison import comparison_json
    from rafnn_cli.analysis.worlds import world_json

    document = comparison_json(comparison)
    if worlds:
        document["worlds"] = [world_json(result) for result in worlds]
    document["report"] = {"pipeline": pipeline.source, "seed": pipeline.seed}
    document["rate_study"] = [{k: _json_number(v) for k, v in asdict(r).items()} for r in rates]
    if tuned is not None:
        document["tuned"] = comparison_json(tuned)
    return document


FIGURES_FOLDER = "figures"
"""Under the run store: the drawn figures, by the hash of what they draw (``figure_cache``)."""


@dataclass(frozen=True)
class _ReportInputs:
    """The pipeline and study a report is made of, loaded and checked before anything runs."""

    pipeline: ReportPipeline
    study: TuningStudy | None  # --tuned: a tuning study folder
    equal_budget_folder: str | None  # --tuned: a `rafnn tune --controller all` folder
    runs: Path  # the run store
    tuned_worlds: list[dict[str, Any]] | None = None  # --tuned: the results of python -m rafnn_cli.tuning.worlds
    tuned_folder: str | None = None  # --tuned as given


@dataclass(frozen=True)
class _ReportRuns:
    """Everything the page shows that comes from runs."""

    comparison: Comparison
    world_results: list[WorldComparison]
    rates: list[RateResult]
    tuned: Comparison | None
    equal_budget: dict[str, Any] | None
    long_runs: dict[str, Any] = field(default_factory=dict)  # world → its RAFNN record of the long run
    ablation: dict[str, list[tuple[Any, Any]]] = field(default_factory=dict)  # world → (variant, record)
    sweeps: list[WorldSweep] = field(default_factory=list)  # each world's comparator-stiffness sweep


def build_report(options: ReportOptions, progress: Progress | None = None) -> ReportResult:
    """Run what is missing, render the page in memory, then write it (see the module docstring)."""
    started = time.perf_counter()
    inputs = _report_inputs(options)
    with Workers(options.jobs) as workers:
        queue = FigureQueue(workers, None if options.force else inputs.runs / FIGURES_FOLDER)
        made = _report_runs(inputs, options.force, workers, progress, queue.add)
        if progress:
            progress("rendering the report")
        context = page_context(
            inputs.pipeline,
            made.comparison,
            made.rates,
            inputs.study,
            made.tuned,
            made.world_results,
            made.equal_budget,
            options.command,
            queue.add,
            made.long_runs,
            made.ablation,
            made.sweeps,
        )
        page = queue.fill(render_page(context)).encode("utf-8")
    if progress:
        progress(f"{len(queue.pending)} figures, {queue.drawn} drawn, {len(queue.pending) - queue.drawn} kept")
    document = metrics_document(inputs.pipeline, made.comparison, made.rates, made.tuned, made.world_results)
    if made.sweeps:
        from rafnn_cli.analysis.sweep import sweep_json

        document["sweep"] = [sweep_json(sweep) for sweep in made.sweeps]
    metrics_text = json.dumps(document, indent=2, allow_nan=False) + "\n"
    write_files(options.out, {METRICS_FILE: metrics_text.encode("utf-8"), INDEX_FILE: page}, where="--out")
    seconds = time.perf_counter() - started
    return _report_result(options, len(page), seconds, made.comparison, made.rates, made.tuned, made.world_results)


def _report_inputs(options: ReportOptions) -> _ReportInputs:
    """The pipeline (with ``--gains``/``--rate``), the ``--tuned`` folder, every gain table and
    target folder checked."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.tuned_worlds import is_results_folder, read_results
    from rafnn_cli.report.equal_budget import is_equal_budget_folder
    from rafnn_cli.report.pipeline import load_pipeline, pipeline_for_cases
    from rafnn_cli.report.tuning_folder import read_tuning_folder

    if options.cases:
        pipeline = pipeline_for_cases(options.cases, control_rate=options.rate)
    else:
        pipeline = load_pipeline(options.pipeline, control_rate=options.rate)
    if options.gains:
        pipeline = replace(pipeline, gain_sets=runner.override_gain_sets(pipeline.gain_sets, options.gains))
    runner.check_time_model(list(pipeline.cases.values()), pipeline.gain_sets)
    tuned_worlds = read_results(options.tuned) if options.tuned and is_results_folder(options.tuned) else None
    equal_budget_folder = options.tuned if options.tuned and is_equal_budget_folder(options.tuned) else None
    known = tuned_worlds is not None or equal_budget_folder is not None
    study = read_tuning_folder(options.tuned) if options.tuned and not known else None
    runs = options.runs if options.runs is not None else pipeline.runs
    runner.check_writable(options.out)  # the run store: where a log must be written (it may be read-only)
    for gain_set in pipeline.gain_sets.values():
        runner.build_controller(gain_set)  # every gain table valid before anything runs
    return _ReportInputs(pipeline, study, equal_budget_folder, runs, tuned_worlds, options.tuned)


def _report_runs(
    inputs: _ReportInputs, force: bool, workers: Workers, progress: Progress | None, draw: Draw | None = None
) -> _ReportRuns:
    """Every run of the report handed to ``workers`` first (the sample-rate study, whose
    continuous rows are the longest, then the comparison's and each world's logs); then each
    log read and measured here, in order, while the workers make the next ones. With ``draw``
    (a :class:`FigureQueue`'s ``add``) and runs being made by the workers, each section's figures
    are handed out as soon as its runs are measured, so the workers draw them while this process
    reads the rest (the page, built later, adds the same figures again and finds them drawing;
    when every log was reused there is nothing to overlap, and the figures are most likely kept)."""
    from rafnn_cli.analysis.comparison import finish_comparison
    from rafnn_cli.analysis.worlds import finish_world
    from rafnn_cli.report.sweep import sweep_sections

    pipeline, runs = inputs.pipeline, inputs.runs
    started = _start_report_runs(inputs, force, workers)
    rate_study, cases, pending = started.rate_study, started.cases, started.pending
    world_pending, long_pending, ablation_pending = started.worlds, started.long_runs, started.ablation
    world_case_names, world_overrides = started.world_case_names, started.world_overrides
    sweep_pending = started.sweeps

    comparison = finish_comparison(cases, pending, progress=progress)
    if not workers.started:
        draw = None
    if draw is not None:
        _prefetch_figures(pipeline, comparison, draw, worlds=bool(world_pending))
    world_results = []
    for world, world_cases, made in world_pending:
        world_results.append(finish_world(world, world_cases, made, progress))
        if draw is not None:
            world_section(pipeline, world_results[-1], draw)
    if pipeline.population is not None:
        from rafnn_cli.analysis.population import with_populations

        world_results = with_populations(
            world_results,
            size=pipeline.population.size,
            seed=pipeline.population.seed,
            runs=runs,
            workers=workers,
            progress=progress,
        )
    long_runs = {name: made.records(progress=progress)[0] for name, made in long_pending.items()}
    if draw is not None:
        proof_section(pipeline, world_results, long_runs, draw)
    ablation = {
        name: list(zip(variants, made.records(progress=progress), strict=True))
        for name, (variants, made) in ablation_pending.items()
    }
    if draw is not None:
        ablation_section(pipeline, world_results, ablation, draw)
    sweeps = [pending.result(progress) for pending in sweep_pending]
    if draw is not None:
        sweep_sections(sweeps, _world_durations(world_results), draw)
    rates = rate_study.results(progress) if rate_study is not None else []
    if draw is not None:
        rate_section(pipeline, rates, draw)
    study = inputs.study
    tuned = _run_tuned(study, pipeline, runs, force, progress, workers) if study is not None else None
    equal_budget = None
    if inputs.tuned_worlds is not None:  # read from the results folder: nothing to run
        from rafnn_cli.report.equal_budget import world_budget_section

        equal_budget = world_budget_section(inputs.tuned_worlds, str(inputs.tuned_folder))
    if inputs.equal_budget_folder is not None:
        equal_budget = _equal_budget(
            inputs.equal_budget_folder,
            pipeline,
            comparison,
            runs,
            force,
            progress,
            world_results,
            world_case_names,
            world_overrides,
        )
    return _ReportRuns(comparison, world_results, rates, tuned, equal_budget, long_runs, ablation, sweeps)


def _world_durations(world_results: Sequence[WorldComparison]) -> dict[str, float]:
    """[s] each world's longest case: where a sweep figure draws "never converges"."""
    return {r.world.name: max((c.spec.duration for c in r.cases), default=10.0) for r in world_results}


@dataclass
class _StartedRuns:
    """Every run of the report's pipeline handed to the workers (or found), not yet measured."""

    rate_study: PendingRates | None
    cases: list[Case]
    pending: PendingRuns  # the comparison's
    worlds: list[tuple[World, list[Case], PendingRuns]]
    long_runs: dict[str, Any]
    ablation: dict[str, Any]
    world_case_names: list[str]
    world_overrides: list[str]
    sweeps: list[Any]  # each world's stiffness sweep (kept results, not logs: shard 1's share)

    def tally(self, shard: Shard, store: Path) -> ShardTally:
        """What a shard made of these runs (waits for each one; the rate study's results cached)."""
        from rafnn_cli import runner

        parts = [self.pending, *(made for _, _, made in self.worlds), *self.long_runs.values()]
        parts += [made for _, made in self.ablation.values()]
        in_shard = sum(len(part.requests) for part in parts)
        total = in_shard + sum(part.elsewhere for part in parts)
        reused = sum(part.reused() for part in parts)
        if self.rate_study is not None:
            self.rate_study.results()  # each new result into the study's cache
            in_shard += len(self.rate_study.entries)
            total += len(self.rate_study.entries) + self.rate_study.elsewhere
            reused += self.rate_study.reused()
        return runner.ShardTally(shard, total, in_shard, reused, store)


def _start_report_runs(
    inputs: _ReportInputs, force: bool, workers: Workers, shard: Shard | None = None
) -> _StartedRuns:
    """Hand every run of the pipeline to ``workers`` (with ``shard``, that shard's only): the
    sample-rate study's first (its continuous rows are the longest), then the comparison's and
    each world's logs, the long runs, the ablation and the stiffness sweeps (whose kept results
    are not logs a configuration hash assigns: a sharded report makes them in shard 1)."""
    from rafnn_cli.analysis.comparison import comparison_requests, start_runs
    from rafnn_cli.analysis.worlds import world_requests
    from rafnn_cli.report.rate_study import start_rate_study
    from rafnn_cli.report.sweep import start_report_sweeps

    pipeline, runs, reuse = inputs.pipeline, inputs.runs, not force
    rate_study = (
        start_rate_study(
            pipeline.rate_study,
            seed=pipeline.seed,
            cache=runs / "rate-study",
            reuse=reuse,
            workers=workers,
            shard=shard,
        )
        if pipeline.rate_study is not None
        else None
    )
    cases = list(pipeline.cases.values())
    requests = comparison_requests(cases, pipeline.gain_sets, seed=pipeline.seed, out=runs)
    pending = start_runs(requests, runs, reuse=reuse, workers=workers, shard=shard)
    world_case_names = list(dict.fromkeys(f.case for f in pipeline.figures))
    world_overrides = [f"case.duration={pipeline.duration!r}"] if pipeline.duration is not None else []
    world_pending = []
    for world in pipeline.worlds:
        world_cases, world_runs, roots = world_requests(
            world, world_case_names, seed=pipeline.seed, out=runs / "worlds", overrides=world_overrides
        )
        made = start_runs(world_runs, roots, reuse=reuse, workers=workers, shard=shard)
        world_pending.append((world, world_cases, made))
    long_pending = _start_long_runs(pipeline, runs, world_overrides, reuse, workers, shard)
    ablation_pending = _start_ablation(pipeline, runs, world_overrides, reuse, workers, shard)
    sweeps: list[Any] = []
    if shard is None or shard.index == 1:
        sweeps = start_report_sweeps(
            pipeline, pipeline.worlds, world_case_names, world_overrides, runs, reuse=reuse, workers=workers
        )
    return _StartedRuns(
        rate_study,
        cases,
        pending,
        world_pending,
        long_pending,
        ablation_pending,
        world_case_names,
        world_overrides,
        sweeps,
    )


def run_report_shard(options: ReportOptions, shard: Shard, progress: Progress | None = None) -> ShardTally:
    """``report --shard k/N``: make (or find) that shard's share of the pipeline's runs in the run
    store and write nothing else (no page, no figures: a page needs every run). Returns the
    :class:`~rafnn_cli.runner.ShardTally`."""
    if options.tuned:
        raise InputError("--shard", "not with --tuned (its runs follow from the whole comparison)")
    inputs = _report_inputs(options)
    with Workers(options.jobs) as workers:
        started = _start_report_runs(inputs, options.force, workers, shard)
        if progress:
            progress(f"shard {shard}: waiting for its runs")
        return started.tally(shard, inputs.runs)


def _start_ablation(
    pipeline: ReportPipeline,
    runs: Path,
    overrides: Sequence[str],
    reuse: bool,
    workers: Workers,
    shard: Shard | None = None,
) -> dict[str, Any]:
    """Each world's dead-zone ablation runs (world → (variants, pending runs)), in its run store."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.comparison import start_runs
    from rafnn_cli.analysis.worlds import world_cases
    from rafnn_cli.report.ablation import ablation_variants

    study = pipeline.ablation
    if study is None:
        return {}
    pending = {}
    for world in pipeline.worlds:
        (case,) = world_cases(world, [study.case], overrides)
        variants = ablation_variants(world.subject, case, study.leakages)
        requests = [runner.RunRequest(case, v.gain_set, pipeline.seed) for v in variants]
        roots = [runs / "worlds" / world.name / v.gain_set.name for v in variants]
        pending[world.name] = (variants, start_runs(requests, roots, reuse=reuse, workers=workers, shard=shard))
    return pending


def _start_long_runs(
    pipeline: ReportPipeline,
    runs: Path,
    overrides: Sequence[str],
    reuse: bool,
    workers: Workers,
    shard: Shard | None = None,
) -> dict[str, Any]:
    """Each world's RAFNN on the ``[report.proof]`` case for its long duration (world → pending run),
    in the world's run store."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.comparison import start_runs
    from rafnn_cli.analysis.worlds import world_cases

    proof = pipeline.proof
    if proof is None:
        return {}
    pending = {}
    for world in pipeline.worlds:
        (case,) = world_cases(world, [proof.case], [*overrides, f"case.duration={proof.duration!r}"])
        request = runner.RunRequest(case, world.subject, pipeline.seed)
        root = runs / "worlds" / world.name / world.subject.name
        pending[world.name] = start_runs([request], [root], reuse=reuse, workers=workers, shard=shard)
    return pending


def _prefetch_figures(pipeline: ReportPipeline, comparison: Comparison, draw: Draw, worlds: bool) -> None:
    """Hand out the figures drawn from ``comparison``'s runs, as :func:`page_context` will ask for them."""
    frames = {(r.case, r.controller): r.frame for r in comparison.records}
    if not worlds:  # with worlds, each world's figures and proof section replace those of report.controllers
        for index in range(len(pipeline.figures)):
            tracking_section(pipeline, comparison, frames, index, draw)
        adaptation_section(pipeline, frames, draw)


def _run_tuned(
    study: TuningStudy,
    pipeline: ReportPipeline,
    runs: Path,
    force: bool,
    progress: Progress | None,
    workers: Workers | None = None,
) -> Comparison | None:
    """The study's best gains on the figure cases (None when the study holds no best gains)."""
    from rafnn_cli.analysis.comparison import run_comparison

    if study.best_gains is None:
        return None
    if study.best_gains.controller not in pipeline.gain_sets:
        tuned_name = study.best_gains.controller
        raise InputError("--tuned", f"the study tuned {tuned_name!r}, which the report does not run")
    figure_cases = [pipeline.cases[name] for name in dict.fromkeys(f.case for f in pipeline.figures)]
    return run_comparison(
        figure_cases,
        {study.best_gains.controller: study.best_gains},
        seed=pipeline.seed,
        out=runs,  # the store keys logs by configuration: tuned gains never meet the defaults' logs
        reuse=not force,
        progress=progress,
        workers=workers,
    )


def page_context(
    pipeline: ReportPipeline,
    comparison: Comparison,
    rates: list[RateResult],
    study: TuningStudy | None,
    tuned: Comparison | None,
    world_results: list[WorldComparison],
    equal_budget: dict[str, Any] | None,
    command: str,
    draw: Draw = draw_now,
    long_runs: Mapping[str, Any] | None = None,
    ablation: Mapping[str, Sequence[tuple[Any, Any]]] | None = None,
    sweeps: Sequence[WorldSweep] = (),
) -> dict[str, Any]:
    """Everything ``report.html.j2`` shows: sections, figures (through ``draw``), diagrams, worlds,
    provenance."""
    from rafnn_cli.provenance import git_commit, package_versions
    from rafnn_cli.report.sweep import sweep_sections

    frames = {(r.case, r.controller): r.frame for r in comparison.records}  # read once, by run_comparison
    long_runs = long_runs or {}
    environment = template_environment()
    controller_names = [figures.controller_label(name) for name in pipeline.gain_sets]
    diagrams = _block_diagrams(environment, pipeline.cases, pipeline.diagram_cases, controller_names, "fig7")
    paper_arm = on_the_paper_arm(pipeline)
    # with worlds, each world's figures replace the single set drawn from report.controllers
    sections = (
        []
        if world_results
        else [tracking_section(pipeline, comparison, frames, i, draw) for i in range(len(pipeline.figures))]
    )
    worlds_view = [world_section(pipeline, result, draw) for result in world_results]
    for view, result in zip(worlds_view, world_results, strict=True):  # Fig. 7: one loop per world
        view["diagrams"] = _world_block_diagram(environment, result, pipeline.diagram_cases)
    return {
        "title": pipeline.title,
        "pipeline": pipeline,
        "controllers": _controllers_view(pipeline),
        "claims": claims_section(comparison),
        "worlds": worlds_view,
        "before_diagram": [s for s in sections if s["number"] < pipeline.diagram_number],
        "after_diagram": [s for s in sections if s["number"] >= pipeline.diagram_number],
        "diagram_number": pipeline.diagram_number,
        "diagrams": diagrams,
        "adaptation": None if world_results else adaptation_section(pipeline, frames, draw),
        "proof": proof_section(pipeline, world_results, long_runs, draw),
        "ablation": ablation_section(pipeline, world_results, ablation or {}, draw),
        "rates": rate_section(pipeline, rates, draw),
        "sweeps": sweep_sections(sweeps, _world_durations(world_results), draw),
        "smooth_factor": SMOOTH_FACTOR,
        "tuning": tuning_section(study, pipeline, comparison, tuned, draw) if study is not None else None,
        "equal_budget": equal_budget,
        "paper_arm": paper_arm,
        "reading": reading_of_the_paper(paper_arm),
        "parameters": _parameters(pipeline),
        "versions": package_versions(),
        "git_commit": git_commit() or "not a git checkout",
        "runs_table": _all_runs_table(comparison, tuned, world_results),
        "rate_hashes": [
            (r.gain_set, "continuous" if math.isinf(r.rate) else f"{r.rate:g} Hz", r.config_hash) for r in rates
        ],
        "command": command,
        "generated": generated_at(),
        "timestamp_class": TIMESTAMP_CLASS,
    }


def _block_diagrams(
    environment: jinja2.Environment,
    cases: Mapping[str, Case],
    names: Sequence[str],
    controller_names: list[str],
    id_prefix: str,
) -> list[dict[str, Any]]:
    """Fig. 7, the simulated loop, for each of ``names`` among ``cases`` (ids ``<id_prefix>-<case>``)."""
    from rafnn_cli.report.blockdiagram import block_labels, render_block_diagram

    return [
        {
            "case": cases[name],
            "svg": render_block_diagram(
                environment, block_labels(cases[name], controller_names, f"{id_prefix}-{name}")
            ),
        }
        for name in names
        if name in cases
    ]


def _world_block_diagram(
    environment: jinja2.Environment, result: WorldComparison, names: Sequence[str]
) -> list[dict[str, Any]]:
    """Fig. 7 of a world: one diagram of the loop its runs go through, every case of ``names`` in it."""
    from rafnn_cli.report.blockdiagram import render_block_diagram, world_block_labels

    world = result.world
    cases = [case for name in names for case in result.cases if case.name == name]
    if not cases:
        return []
    pairs = {(rival, g.name): None for rivals in world.comparators.values() for rival, g in rivals.items()}
    controllers = [f"RAFNN {world.subject.name}"] + [
        f"{figures.controller_label(rival)} {name}" for rival, name in pairs
    ]
    labels = world_block_labels(cases, ["RAFNN", "NN", "PID"], f"{world.name}-fig7")
    svg = render_block_diagram(environment, labels)
    return [{"cases": [case.name for case in cases], "controllers": controllers, "svg": svg}]


def _controllers_view(pipeline: ReportPipeline) -> list[dict[str, str]]:
    """The report's controllers, in legend order, with their gain sets."""
    return [
        {
            "name": name,
            "label": figures.controller_label(name),
            "gain_set": gain_set.name,
            "description": str(gain_set.table.get("description", "")),
            "colour": figures.controller_colour(name),
        }
        for name, gain_set in pipeline.gain_sets.items()
    ]


def _all_runs_table(
    comparison: Comparison, tuned: Comparison | None, world_results: Sequence[WorldComparison]
) -> list[dict[str, Any]]:
    """Every run the page shows (the comparison's, the tuned ones', each world's), with its hash and log."""
    return _runs_table([comparison] + ([tuned] if tuned is not None else [])) + [
        _run_row(r, f"{result.world.name}: {r.case}") for result in world_results for r in result.records
    ]


def _result_run(record: Any, **where: str) -> dict[str, Any]:
    """One run as ``rafnn report --format json`` lists it: ``where`` (a world's name) first."""
    return {
        **where,
        "case": record.case,
        "controller": record.controller,
        "gain_set": record.gain_set,
        "status": record.status,
        "reused": record.reused,
        "log": str(record.log),
    }


def _report_result(
    options: ReportOptions,
    size: int,
    seconds: float,
    comparison: Comparison,
    rates: list[RateResult],
    tuned: Comparison | None,
    world_results: list[WorldComparison],
) -> ReportResult:
    """What ``rafnn report`` prints: where the page is, and every run, claim, world and rate-study row."""
    return ReportResult(
        out=options.out,
        index=options.out / INDEX_FILE,
        metrics=options.out / METRICS_FILE,
        size=size,
        seconds=seconds,
        runs=[
            _result_run(r)
            for comparison_ in [comparison] + ([tuned] if tuned is not None else [])
            for r in comparison_.records
        ]
        + [_result_run(r, world=result.world.name) for result in world_results for r in result.records],
        claims=[{"name": c.name, "status": c.status, "detail": c.detail} for c in comparison.claims],
        worlds=[
            {
                "world": result.world.name,
                "comparators": verdict.comparator_set,
                "claims": [{"name": c.name, "status": c.status, "detail": c.detail} for c in verdict.claims],
                **_population_result(result, verdict.comparator_set),
            }
            for result in world_results
            for verdict in result.verdicts
        ],
        rate_study=[
            {"gain_set": r.gain_set, "rate": _json_number(r.rate), "status": r.status, "failure_time": r.failure_time}
            for r in rates
        ],
    )


def _population_result(result: WorldComparison, comparator_set: str) -> dict[str, Any]:
    """The comparator set's claim verdicts over the world's plants (nothing without a population)."""
    if result.population is None:
        return {}
    for verdict in result.population.verdicts:
        if verdict.comparator_set == comparator_set:
            claims = [{"name": c.name, "status": c.verdict, "detail": c.detail} for c in verdict.claims]
            return {"population": {"size": result.population.size, "claims": claims}}
    return {}


def report_text(result: Any) -> str:
    """What ``rafnn report`` prints: the page, its runs, and every claim in each world."""
    reused = sum(1 for run in result.runs if run["reused"])
    lines = [
        f"report: {result.index} ({result.size / 1e6:.2f} MB), {len(result.runs)} runs ({reused} reused), "
        f"{result.seconds:.1f} s"
    ]
    lines += [f"  {claim['status']:<13} {claim['name']}" for claim in result.claims]
    for verdict in result.worlds:
        lines.append(f"  world {verdict['world']} against the {verdict['comparators']} comparators:")
        lines += [f"    {claim['status']:<13} {claim['name']}" for claim in verdict["claims"]]
        if "population" in verdict:
            population = verdict["population"]
            lines.append(f"    over {population['size']} paired plants:")
            lines += [f"      {claim['status']:<13} {claim['name']}" for claim in population["claims"]]
    return "\n".join(lines)
