"""The report's comparator-stiffness sweep section: per world, the figure and the table.

The runs and claim 1 over the sweep are :mod:`rafnn_cli.analysis.sweep`'s; this module starts
them for the report (kept under ``<runs>/sweep/<world>/``, so a second report runs nothing) and
turns each world's :class:`~rafnn_cli.analysis.sweep.WorldSweep` into what ``report.html.j2``
shows: a figure of t_conv, RMS error and the smoothness measure against k (log x), RAFNN a star
at 1×, and the table of every point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rafnn_cli.analysis.sweep import (
    CONVERGENCE_METRIC,
    METRIC_LABELS,
    SUBJECT,
    PendingSweep,
    WorldSweep,
    factor_label,
    start_sweep,
    sweep_rows,
)
from rafnn_cli.report import figures

if TYPE_CHECKING:
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.worlds import World
    from rafnn_cli.report.pipeline import ReportPipeline

Draw = Callable[..., str]
FOLDER = "sweep"
"""Under the run store: the sweep's kept runs, one folder per world."""

PANEL_TITLES = {
    CONVERGENCE_METRIC: "convergence time t_conv [s]",
    "window.rms_error": "RMS tracking error ‖e‖ (t ≥ 1 s) [rad]",
    "window.torque_total_variation": "torque total variation TV(τ) [N m/s]",
    "window.excess_torque_variation": "excess torque variation TV(τ − τ*) [N m/s]",
}


def start_report_sweeps(
    pipeline: ReportPipeline,
    worlds: Sequence[World],
    case_names: Sequence[str],
    overrides: Sequence[str],
    runs: Path,
    *,
    reuse: bool,
    workers: Workers,
) -> list[PendingSweep]:
    """Each world's sweep of ``[report.sweep]`` on ``case_names``, handed to ``workers``."""
    from rafnn_cli.analysis.worlds import world_cases

    sweep = pipeline.sweep
    if sweep is None:
        return []
    return [
        start_sweep(
            world,
            world_cases(world, case_names, overrides),
            factors=sweep.factors,
            smoothness=sweep.smoothness,
            seed=pipeline.seed,
            cache=runs / FOLDER / world.name,
            reuse=reuse,
            workers=workers,
        )
        for world in worlds
    ]


def sweep_points(sweep: WorldSweep) -> list[figures.SweepPoint]:
    """The figure's points: RAFNN's at 1×, every rival's at its factor."""
    return [
        figures.SweepPoint(
            run.controller,
            1.0 if run.factor is None else run.factor,
            run.case,
            tuple(run.metrics[name] for name in sweep.metrics),
            run.status != "completed",
        )
        for run in sweep.runs
    ]


def sweep_sections(sweeps: Sequence[WorldSweep], durations: dict[str, float], draw: Draw) -> list[dict[str, Any]]:
    """One section per world: the statement of claim 1, the figure and the table."""
    sections = []
    for sweep in sweeps:
        panels = [PANEL_TITLES.get(name, METRIC_LABELS.get(name, name)) for name in sweep.metrics]
        never_at = durations.get(sweep.world, 10.0)
        title = (
            f"World {sweep.world}: NN and PID at k × RAFNN's linear part ({sweep.time_model}), nominal plant, "
            f"{', '.join(sweep.cases)}"
        )
        header, rows = sweep_rows(sweep)
        stopped = sorted(
            {
                f"{r.controller} {factor_label(r.factor or 1.0)} on {r.case}"
                for r in sweep.runs
                if r.status != "completed"
            }
        )
        sections.append(
            {
                "world": sweep.world,
                "id": f"sweep-{sweep.world}",
                "time_model": sweep.time_model,
                "sampled": sweep.time_model != "continuous",
                "statement": sweep.statement,
                "up_to": sweep.up_to,
                "factors": ", ".join(f"{f:g}" for f in sweep.factors),
                "header": header,
                "rows": rows,
                "stopped": stopped,
                "subject": next((r.gain_set for r in sweep.runs if r.controller == SUBJECT), ""),
                "svg": draw("sweep_figure", f"{sweep.world}-sweep", sweep_points(sweep), panels, never_at, title=title),
            }
        )
    return sections
