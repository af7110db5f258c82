"""The Typer face of rafnn: parse, call one function per command, print. No numerics.

Conventions (DESIGN.md): exit 0 on success, 1 when a gate fails or a run diverges, 2 on bad
usage or input with one line ``error: <where>: <what>`` on stderr and no traceback.
``--format json`` prints machine-readable output on stdout; progress goes to stderr. Heavy
libraries are imported inside the commands so that ``rafnn --help`` stays light.
"""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from rafnn_cli.errors import InputError

app = typer.Typer(
    name="rafnn",
    help="Reproduce, check and extend the RAFNN robot-control result (Vu et al.): simulate, compare, tune, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

F = TypeVar("F", bound=Callable[..., Any])


class TextOrJson(StrEnum):
    text = "text"
    json = "json"


def fail(message: str, code: int = 2) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def handles_input_errors(command: F) -> F:
    """Turn :class:`InputError` (and an interrupt) into one line on stderr and an exit code."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except InputError as error:
            raise fail(str(error)) from None
        except KeyboardInterrupt:
            typer.echo("interrupted: finished work is kept", err=True)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def progress(message: str) -> None:
    """A progress line on stderr."""
    typer.echo(message, err=True)


def print_json(value: Any) -> None:
    typer.echo(json.dumps(value, indent=2, allow_nan=False, default=str))


CaseOption = Annotated[str, typer.Option("--case", help="Case name (pipelines/<name>.toml) or a case file.")]
ControllerOption = Annotated[str, typer.Option("--controller", help="rafnn, nn, pid, all, or a comma-separated list.")]
GainsOption = Annotated[
    list[str] | None,
    typer.Option(
        "--gains",
        help="Gain set name (data/gains/<controller>/<name>.toml) or a gain file; repeatable. Default: default.",
    ),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a case value: section.key=value (TOML value), repeatable."),
]
SeedOption = Annotated[int, typer.Option("--seed", help="Seed of everything random (sensor noise, NN centres).")]


@app.command()
@handles_input_errors
def simulate(
    case: CaseOption = "simulation",
    controller: ControllerOption = "all",
    gains: GainsOption = None,
    duration: Annotated[float | None, typer.Option("--duration", help="Simulated time [s].")] = None,
    rate: Annotated[float | None, typer.Option("--rate", help="Controller sample rate [Hz].")] = None,
    seed: SeedOption = 0,
    overrides: SetOption = None,
    out: Annotated[Path, typer.Option("--out", help="Folder of the logs: OUT/<case>/<controller>.mcap.")] = Path(
        "runs"
    ),
    force: Annotated[bool, typer.Option("--force", help="Re-run even when a matching log exists.")] = False,
    output_format: Annotated[TextOrJson, typer.Option("--format", help="text or json.")] = TextOrJson.text,
) -> None:
    """Run the closed loops of one case and write one MCAP log per controller."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_case

    loaded = load_case(case, overrides or (), duration=duration, control_rate=rate)
    names = runner.resolve_controllers(controller)
    gain_sets = runner.resolve_gain_sets(names, gains or ())
    for gain_set in gain_sets.values():
        runner.build_controller(gain_set)  # validate every gain set before any file is written
    runner.check_writable(out)
    window = float(loaded.metrics["window_start"] or 0.0)
    records = []
    for request in runner.requests_for([loaded], gain_sets, seed):
        outcome = runner.run_to_log(request, out, reuse=not force)
        record = _simulate_record(outcome, window)
        records.append(record)
        if output_format is TextOrJson.text:
            typer.echo(_simulate_line(record, window))
    if output_format is TextOrJson.json:
        print_json({"case": loaded.name, "runs": records})
    diverged = [r for r in records if r["status"] != "completed"]
    if diverged:
        for record in diverged:
            progress(
                f"diverged: {record['case']}/{record['controller']} at t = {record['failure_time']:.4f} s: "
                f"{record['failure']}; partial log kept at {record['log']}"
            )
        raise typer.Exit(1)


def _simulate_record(outcome: Any, window: float) -> dict[str, Any]:
    import numpy as np

    run = outcome.run
    if run is None:  # reused: read the numbers back from the log
        from rafnn_cli.runlog import read_run_log

        frame = read_run_log(outcome.path).frame
        time = frame["time"].to_numpy()
        errors = np.column_stack([frame[f"error_position_{j + 1}"].to_numpy() for j in range(3)])
    else:
        time, errors = run.time, run.tracking_error
    steady = errors[time >= window]
    rms = np.sqrt(np.mean(steady**2, axis=0)).tolist() if len(steady) else [float("nan")] * errors.shape[1]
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
    rms = "  ".join(f"{value:.5f}" for value in record["rms_error"])
    state = "reused" if record["reused"] else record["status"]
    return (
        f"{record['case']:<12} {record['controller']:<6} {state:<9} "
        f"RMS error (t >= {window:g} s) [rad]: {rms}  -> {record['log']}"
    )


@app.command()
@handles_input_errors
def bench(
    controller: ControllerOption = "all",
    repeat: Annotated[int, typer.Option("--repeat", min=1, help="Warm runs per controller (median).")] = 10,
    duration: Annotated[float, typer.Option("--duration", help="Simulated time per run [s].")] = 10.0,
    rate: Annotated[float, typer.Option("--rate", help="Controller sample rate [Hz].")] = 1000.0,
    cold: Annotated[bool, typer.Option("--cold/--no-cold", help="Also time a fresh process.")] = True,
    output_format: Annotated[TextOrJson, typer.Option("--format", help="text or json.")] = TextOrJson.text,
) -> None:
    """Time the compiled closed loop: ms per run (warm median), steps/s, cold-start cost."""
    from rafnn_cli.bench import benchmark

    result = benchmark(controller, repeat=repeat, duration=duration, rate=rate, cold=cold, progress=progress)
    if output_format is TextOrJson.json:
        print_json(result)
        return
    typer.echo(f"closed loop, {duration:g} s at {rate:g} Hz ({result['steps']} steps), median of {repeat} warm runs")
    for name, row in result["controllers"].items():
        typer.echo(f"  {name:<6} {row['ms_per_run']:8.2f} ms/run  {row['steps_per_second']:12,.0f} steps/s")
    for name, row in result.get("logs", {}).items():
        typer.echo(f"  log {name:<6} write {row['write_ms']:7.1f} ms  read {row['read_ms']:7.1f} ms")
    if "cold_start" in result:
        cold_row = result["cold_start"]
        typer.echo(
            f"  cold start (new process, cached kernels): import {cold_row['import_s']:.2f} s, "
            f"first run {cold_row['first_run_s']:.2f} s"
        )


def main() -> None:
    """Console-script entry point."""
    app(prog_name="rafnn")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
