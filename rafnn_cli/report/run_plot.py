"""``rafnn plot``: one run log drawn as the report draws a run (q with q_d, e, τ per joint)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rafnn_cli._atomic import write_bytes, write_text
from rafnn_cli.errors import InputError

PLOT_SUFFIXES = (".svg", ".png")


def plot_log(log: Path, out: Path, *, reference_topic: str = "/reference") -> None:
    """Draw the log at ``log`` into ``out`` (SVG or PNG by its suffix), atomically; the desired
    trajectory is read from ``reference_topic``."""
    from rafnn_cli.logs.runlog import read_run_log
    from rafnn_cli.report import figures
    from rafnn_cli.report.build import controller_trace

    suffix = out.suffix.lower()
    if suffix not in PLOT_SUFFIXES:
        raise InputError("--out", f"{out}: the file name must end in .svg or .png")
    run_log = read_run_log(log, reference_topic=reference_topic)
    missing = [c for c in ("ref_position_1", "error_position_1") if c not in run_log.frame.columns]
    if missing:
        raise InputError(str(log), "has no reference channel to plot the tracking against (see --reference-topic)")
    controller = str(run_log.metadata.get("controller") or "run")
    trace = controller_trace(controller, _with_torque(run_log.frame), run_log.metadata.get("failure_time"))
    figure_id = f"plot-{controller}"
    if suffix == ".svg":
        text = figures.tracking_figure(figure_id, [trace])
        write_text(out, '<?xml version="1.0" encoding="utf-8"?>\n' + text, where="--out")
    else:
        write_bytes(out, figures.tracking_figure_png(figure_id, [trace]), where="--out")


def _with_torque(frame: Any) -> Any:
    """``frame`` with NaN ``effort_j`` columns when it has no torque at all (a JointState log
    without efforts): its torque panel is drawn empty, the tracking panels as they are."""
    import polars as pl

    if "control_applied_1" in frame.columns or "effort_1" in frame.columns:
        return frame
    joints = sum(1 for column in frame.columns if column.startswith("position_"))
    return frame.with_columns(pl.lit(float("nan")).alias(f"effort_{j}") for j in range(1, joints + 1))
