"""``rafnn metrics``: the metrics of any run log, each measured with its own case's settings."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rafnn_cli._output import OutputFormat, Progress, emit, plain, table
from rafnn_cli.errors import InputError


def metrics(
    *,
    logs: list[Path],
    joint_states_topic: str,
    reference_topic: str,
    joints: str | None,
    window_start: float | None,
    threshold: float | None,
    cutoff: float | None,
    onset: float | None,
    names: list[str] | None,
    output_format: OutputFormat,
    quiet: bool,
) -> None:
    """Metrics of any run log, including one this tool did not write."""
    from rafnn_cli.logs.store import log_argument

    _check_metric_names(names or ())
    joint_list = _joint_list(joints)
    overrides = {
        "window_start": window_start,
        "convergence_threshold": threshold,
        "cutoff_frequency": cutoff,
        "disturbance_onset": onset,
    }
    paths = [log_argument(log) for log in logs]
    results = []
    with Progress(quiet).counter("metrics", len(paths)) as update:
        for done, path in enumerate(paths, 1):
            results.append(
                _measure_log(path, joint_states_topic, reference_topic, joint_list, overrides, names or None)
            )
            update(done, path.name)
    emit(
        output_format,
        json=lambda: [{**r, "metrics": plain(r["metrics"])} for r in results],
        csv=lambda: _metrics_per_log(results),
        text=lambda: _metrics_per_metric(OutputFormat.text, results),
        markdown=lambda: _metrics_per_metric(OutputFormat.markdown, results),
    )


def _check_metric_names(names: Sequence[str]) -> None:
    from rafnn_cli.analysis.metrics import metric_spec

    for name in names:
        try:
            metric_spec(name)
        except InputError as error:
            raise InputError("--metric", error.reason) from None


def _joint_list(joints: str | None) -> list[str] | None:
    """``--joints a,b,c`` → the names (None: the log's own order)."""
    if joints is None:
        return None
    joint_list = [name.strip() for name in joints.split(",") if name.strip()]
    if not joint_list or len(set(joint_list)) != len(joint_list):
        raise InputError("--joints", f"{joints!r}: give distinct joint names separated by commas")
    return joint_list


def _measure_log(
    path: Path,
    joint_states_topic: str,
    reference_topic: str,
    joints: list[str] | None,
    overrides: dict[str, float | None],
    names: list[str] | None,
) -> dict[str, Any]:
    """One log's metrics with its own settings (``overrides`` replace those that are not None)."""
    from rafnn_cli.analysis.metrics import compute_metrics, needs_ideal_torque, settings_for_log
    from rafnn_cli.logs.runlog import read_run_log

    log = read_run_log(path, joint_states_topic=joint_states_topic, reference_topic=reference_topic, joints=joints)
    try:
        settings = settings_for_log(log.metadata, **overrides)
        run_metrics = compute_metrics(log.frame, settings, names)
    except InputError as error:
        raise InputError(str(path), error.reason) from None
    problems = {
        key: why
        for key, why in run_metrics.unavailable.items()
        if names is not None or not needs_ideal_torque(key)  # a log holds no τ*: those are left out unless asked for
    }
    if problems:  # the settings given do not fit this log
        raise InputError(str(path), "; ".join(dict.fromkeys(problems.values())))
    return {
        "log": str(path),
        "metadata": {k: log.metadata.get(k) for k in ("case", "controller")},
        "settings": dataclasses.asdict(settings),
        "metrics": run_metrics.as_dict(),
    }


def _scalar_names(results: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(n for r in results for n in r["metrics"] if not n.endswith("_joints")))


def _metrics_per_log(results: list[dict[str, Any]]) -> str:
    """CSV, one row per log, full precision."""
    names = _scalar_names(results)
    rows = [[r["log"], *(repr(float(r["metrics"].get(n, math.nan))) for n in names)] for r in results]
    return table(OutputFormat.csv, ["log", *names], rows)


def _metrics_per_metric(table_format: OutputFormat, results: list[dict[str, Any]]) -> str:
    """Text or Markdown, one row per metric, one column per log."""
    from rafnn_cli.analysis import text as tabulate
    from rafnn_cli.analysis.metrics import metric_spec

    header = ["metric", "unit", *(Path(r["log"]).name for r in results)]
    rows = [
        [name, metric_spec(name).unit, *(tabulate.format_number(r["metrics"].get(name, math.nan)) for r in results)]
        for name in _scalar_names(results)
    ]
    return table(table_format, header, rows)
