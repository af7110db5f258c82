"""``rafnn simulate``: one case's closed loops into the run store, a summary line per run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from rafnn_cli._output import OutputFormat, Progress, emit, warn, warning


def simulate(
    *,
    case: str,
    controller: str,
    gains: list[str] | None,
    duration: float | None,
    rate: str | None,
    seed: int,
    overrides: list[str] | None,
    runs: Path,
    force: bool,
    output_format: OutputFormat,
    quiet: bool,
) -> None:
    """Run the closed loops of one case and store one MCAP log per controller and configuration."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_case

    loaded = load_case(case, overrides or (), duration=duration, control_rate=rate)
    names = runner.resolve_controllers(controller)
    gain_sets = runner.resolve_gain_sets(names, gains or (), [loaded])
    for gain_set in gain_sets.values():
        runner.build_controller(gain_set)  # validate every gain set before any file is written
    runner.check_time_model([loaded], gain_sets)
    requests = runner.requests_for([loaded], gain_sets, seed)
    for request in requests:  # a store whose logs are all reused may be read-only
        if force or runner.stored_digest(request, runs) is None:
            runner.check_log_folder(request, runs)
    runner.check_resources(requests, runs, runner.STREAMED_MEMORY_PER_SAMPLE)
    window = float(loaded.metrics["window_start"] or 0.0)
    records = []
    progress = Progress(quiet)
    for request in requests:
        label = f"{request.case.name}/{request.controller_name}"
        with progress.counter(label, request.case.spec.n_samples) as update:
            outcome = runner.run_to_log(
                request,
                runs,
                reuse=not force,
                warn=warning,
                frame_columns=SUMMARY_COLUMNS,
                progress=lambda done, _total: update(done, "samples"),
            )
        record = _simulate_record(outcome, window)
        records.append(record)
        if output_format is OutputFormat.text:
            typer.echo(_simulate_line(record, window))
    if output_format is OutputFormat.json:
        emit(output_format, json=lambda: records)
    diverged = [r for r in records if r["status"] != "completed"]
    if diverged:
        for record in diverged:
            warn(
                f"diverged: {record['case']}/{record['controller']} at t = {record['failure_time']:.4f} s: "
                f"{record['failure']}; partial log kept at {record['log']}"
            )
        raise typer.Exit(1)


SUMMARY_COLUMNS = ("error_position_",)  # what simulate's summary line measures (the RMS error)


def _simulate_record(outcome: Any, window: float) -> dict[str, Any]:
    from rafnn_cli.analysis.metrics import MetricsSettings, metric_value_or_none
    from rafnn_cli.logs.runlog import read_run_log

    # the numbers are the log's: the columns kept while it was written, or (reused) read from it
    frame = outcome.frame if outcome.frame is not None else read_run_log(outcome.path).frame
    rms = metric_value_or_none(frame, "window.rms_error_joints", MetricsSettings(window_start=window))
    return {
        "case": outcome.request.case.name,
        "controller": outcome.request.controller_name,
        "gain_set": outcome.request.gain_set.name,
        "log": str(outcome.path),
        "reused": outcome.reused,
        "status": outcome.status,
        "failure": outcome.failure,
        "failure_time": outcome.failure_time,
        "config_hash": outcome.config_hash,
        "seconds": round(outcome.seconds, 4),
        "rms_error": rms,
        "rms_error_window_start": window,
    }


def _simulate_line(record: dict[str, Any], window: float) -> str:
    rms = "  ".join("–" if value is None else f"{value:.5f}" for value in record["rms_error"])
    state = "reused" if record["reused"] else record["status"]
    return (
        f"{record['case']:<12} {record['controller']:<6} {state:<9} "
        f"RMS error (t >= {window:g} s) [rad]: {rms}  -> {record['log']}"
    )
