"""The Typer face of rafnn: each command's options and one call. No numerics.

What a command does between its options and its output is in :mod:`rafnn_cli.commands`, one
module per command; ``report``, ``bench``, ``plot`` and ``export`` call their engine from here,
and ``report`` and ``bench`` render through a function beside it.

Conventions (DESIGN.md): exit 0 on success, 1 when a gate fails or a run diverges, 2 on bad
usage or input with one line ``error: <where>: <what>`` on stderr and no traceback. Click's
usage errors are shown the same way (:mod:`rafnn_cli._usage_errors`). ``--format`` (one enum,
:mod:`rafnn_cli._output`) chooses the rendering on stdout; progress goes to stderr (Rich on a
terminal; ``--quiet``). Heavy libraries are imported inside the commands so
that ``rafnn --help`` stays light.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, ParamSpec, TypeVar

import typer

from rafnn_cli._output import OutputFormat, Progress, emit, format_option
from rafnn_cli._tables import SEED_MAX
from rafnn_cli._usage_errors import OneLineErrorsGroup
from rafnn_cli.case_tables import METRICS_DEFAULTS
from rafnn_cli.errors import InputError

app = typer.Typer(
    name="rafnn",
    help="Reproduce, check and extend the RAFNN robot-control result (Vu et al.): simulate, compare, tune, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help as plain text: units like [s] and [rad] are not Rich markup
    cls=OneLineErrorsGroup,
)

P = ParamSpec("P")
R = TypeVar("R")


def _print_version(value: bool) -> None:
    if value:
        from rafnn_cli import __version__

        typer.echo(f"rafnn {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_print_version, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """Reproduce, check and extend the RAFNN robot-control result (Vu et al.): simulate, compare, tune, report."""


def fail(message: str, code: int = 2) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def handles_input_errors(command: Callable[P, R]) -> Callable[P, R]:
    """Turn :class:`InputError` (and an interrupt) into one line on stderr and an exit code."""

    @functools.wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return command(*args, **kwargs)
        except InputError as error:
            raise fail(str(error)) from None
        except KeyboardInterrupt:
            typer.echo("interrupted: finished work is kept", err=True)
            raise typer.Exit(130) from None

    return wrapper


CaseOption = Annotated[str, typer.Option("--case", help="Case name (pipelines/<name>.toml) or a case file.")]
ControllerOption = Annotated[str, typer.Option("--controller", help="rafnn, nn, pid, all, or a comma-separated list.")]
GainsOption = Annotated[
    list[str] | None,
    typer.Option(
        "--gains",
        help="Gain set NAME (data/gains/<controller>/NAME.toml) for every controller run (each must have it), "
        "CONTROLLER=NAME for one controller, or a gain file (for the controller it names); repeatable. "
        "Default: the one named after the cases' robot (e.g. panda) where there is one, else default.",
    ),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a case value: section.key=value (TOML value), repeatable."),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr.")]
ShardOption = Annotated[
    str | None,
    typer.Option(
        "--shard",
        metavar="K/N",
        help="Make only shard K of N of the runs (by configuration hash) into the run store, and no "
        "results: copy the shards' stores into one, then run without --shard.",
    ),
]


def seed_option(help: str) -> Any:
    """The ``--seed`` option of every command: one range, 0 … 2³²−1 (:data:`rafnn_cli._tables.SEED_MAX`)."""
    return typer.Option("--seed", min=0, max=SEED_MAX, help=f"{help} 0 to 2^32-1.")


SeedOption = Annotated[int, seed_option("Seed of everything random (sensor noise, NN centres).")]
RunsOption = Annotated[
    Path,
    typer.Option("--runs", help="The run store: RUNS/<case>/<controller>/<hash16>.mcap, one log per configuration."),
]
TextOrJson = Annotated[OutputFormat, format_option(OutputFormat.text, OutputFormat.json)]
ReferenceTopicOption = Annotated[
    str, typer.Option("--reference-topic", help="The desired trajectory's topic (JointState or controller state).")
]
RateOption = Annotated[
    str | None,
    typer.Option(
        "--rate",
        help="Controller sample rate [Hz], or 'continuous' (controller and plant integrated as one ODE). "
        "Default: the case's.",
    ),
]


@app.command()
@handles_input_errors
def simulate(
    case: CaseOption = "simulation",
    controller: ControllerOption = "all",
    gains: GainsOption = None,
    duration: Annotated[float | None, typer.Option("--duration", help="Simulated time [s].")] = None,
    rate: RateOption = None,
    seed: SeedOption = 0,
    overrides: SetOption = None,
    runs: RunsOption = Path("runs"),
    force: Annotated[
        bool, typer.Option("--force", help="Re-run and replace the log of this same configuration.")
    ] = False,
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """Run one case's closed loops, log each run.

    One MCAP log per controller and configuration in the run store (--runs); the log of a
    configuration already run is reused (--force runs it again).
    """
    from rafnn_cli.commands.simulate import simulate as run_simulate

    run_simulate(
        case=case,
        controller=controller,
        gains=gains,
        duration=duration,
        rate=rate,
        seed=seed,
        overrides=overrides,
        runs=runs,
        force=force,
        output_format=output_format,
        quiet=quiet,
    )


TableFormat = Annotated[
    OutputFormat, format_option(OutputFormat.text, OutputFormat.json, OutputFormat.csv, OutputFormat.markdown)
]


_FROM_LOG = " Default: the log's case, else "


@app.command()
@handles_input_errors
def compare(
    cases: Annotated[
        list[str] | None, typer.Option("--case", help="Case name or file; repeatable. Default: the three paper cases.")
    ] = None,
    controller: ControllerOption = "all",
    gains: GainsOption = None,
    rate: RateOption = None,
    seed: SeedOption = 0,
    overrides: SetOption = None,
    runs: RunsOption = Path("runs"),
    out: Annotated[
        Path | None, typer.Option("--out", help="Also write metrics.json and metrics.csv into this folder.")
    ] = None,
    output_format: TableFormat = OutputFormat.text,
    require_claims: Annotated[
        bool, typer.Option("--require-claims", help="Exit 1 unless every claim of the paper holds.")
    ] = False,
    baseline: Annotated[
        Path | None, typer.Option("--baseline", help="Gate: exit 1 when a metric is worse than this baseline.")
    ] = None,
    tolerance: Annotated[
        str, typer.Option("--tolerance", help="Allowed worsening: a percentage (5%) or a fraction up to 1 (0.05).")
    ] = "5%",
    gate_metrics: Annotated[
        list[str] | None, typer.Option("--metric", help="Gate only these metrics (repeatable). Default: all.")
    ] = None,
    save_baseline: Annotated[
        Path | None, typer.Option("--save-baseline", help="Write the current metrics as a baseline file.")
    ] = None,
    samples: Annotated[
        int,
        typer.Option(
            "--samples",
            min=0,
            help=(
                "Perturbed plants per case x controller (0: off): the robustness table, and each world's "
                "claims over these paired plants."
            ),
        ),
    ] = 0,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs", min=1, help="Processes making the runs, threads for --samples (default: cores; same numbers)."
        ),
    ] = None,
    allow_missing: Annotated[
        bool,
        typer.Option(
            "--allow-missing",
            help="Gate: pass although the baseline and this comparison do not cover the same case x controller x "
            "metric set (what is missing is still listed).",
        ),
    ] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Re-run, replacing the logs of these same configurations; let --save-baseline replace a file.",
        ),
    ] = False,
    worlds: Annotated[
        list[str] | None,
        typer.Option(
            "--world",
            help="World name (data/worlds) or file, repeatable; 'all' (default): every shipped world; 'none'.",
        ),
    ] = None,
    tuned: Annotated[
        Path | None,
        typer.Option("--tuned", help="A `rafnn tune --controller all` folder: run each controller's best.toml."),
    ] = None,
    shard: ShardOption = None,
    quiet: QuietOption = False,
    sweep: Annotated[
        bool,
        typer.Option(
            "--sweep", help="Also run each world's comparator-stiffness sweep (PID, NN at 1-12 x RAFNN's linear part)."
        ),
    ] = False,
) -> None:
    """Compare the controllers: metrics and claims.

    Metrics of every case x controller, the paper's claims (in each world), the robustness table
    (--samples) and a regression gate (--baseline).
    """
    _end_without_teardown()
    from rafnn_cli.commands.compare import compare as run_compare

    run_compare(
        cases=cases,
        controller=controller,
        gains=gains,
        rate=rate,
        seed=seed,
        overrides=overrides,
        runs=runs,
        out=out,
        output_format=output_format,
        require_claims=require_claims,
        baseline=baseline,
        tolerance=tolerance,
        gate_metrics=gate_metrics,
        save_baseline=save_baseline,
        samples=samples,
        jobs=jobs,
        allow_missing=allow_missing,
        force=force,
        worlds=worlds,
        tuned=tuned,
        quiet=quiet,
        sweep=sweep,
        shard=shard,
    )


@app.command()
@handles_input_errors
def metrics(
    logs: Annotated[
        list[Path],
        typer.Argument(
            help="MCAP logs (this tool's or any with a JointState channel), or RUNS/<case>/<controller> (its latest)."
        ),
    ],
    joint_states_topic: Annotated[str, typer.Option("--joint-states-topic")] = "/joint_states",
    reference_topic: Annotated[str, typer.Option("--reference-topic")] = "/reference",
    joints: Annotated[
        str | None, typer.Option("--joints", help="Joint names to use, in this order (matched by name), e.g. a,b,c.")
    ] = None,
    window_start: Annotated[
        float | None,
        typer.Option(
            "--window-start", help=f"[s] start of the steady window.{_FROM_LOG}{METRICS_DEFAULTS.window_start:g}."
        ),
    ] = None,
    threshold: Annotated[
        float | None,
        typer.Option(
            "--threshold", help=f"[rad] convergence band.{_FROM_LOG}{METRICS_DEFAULTS.convergence_threshold:g}."
        ),
    ] = None,
    cutoff: Annotated[
        float | None,
        typer.Option(
            "--cutoff", help=f"[Hz] chattering cut-off frequency.{_FROM_LOG}{METRICS_DEFAULTS.cutoff_frequency:g}."
        ),
    ] = None,
    onset: Annotated[
        float | None, typer.Option("--onset", help="[s] disturbance onset (before/after metrics). Default: the log's.")
    ] = None,
    names: Annotated[list[str] | None, typer.Option("--metric", help="Only these metrics (repeatable).")] = None,
    output_format: TableFormat = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """Metrics of any run log, rafnn's or another's.

    Any MCAP log with a JointState channel, including one this tool did not write. A rafnn log
    is measured with its case's settings (stored in the log); an option overrides one.
    """
    from rafnn_cli.commands.metrics import metrics as measure_logs

    measure_logs(
        logs=logs,
        joint_states_topic=joint_states_topic,
        reference_topic=reference_topic,
        joints=joints,
        window_start=window_start,
        threshold=threshold,
        cutoff=cutoff,
        onset=onset,
        names=names,
        output_format=output_format,
        quiet=quiet,
    )


@app.command()
@handles_input_errors
def bench(
    controller: ControllerOption = "all",
    repeat: Annotated[int, typer.Option("--repeat", min=1, help="Warm runs per controller (median).")] = 10,
    duration: Annotated[float, typer.Option("--duration", help="Simulated time per run [s].")] = 10.0,
    rate: Annotated[float, typer.Option("--rate", help="Controller sample rate [Hz].")] = 1000.0,
    cold: Annotated[bool, typer.Option("--cold/--no-cold", help="Also time a fresh process.")] = True,
    continuous: Annotated[
        bool, typer.Option("--continuous/--no-continuous", help="Also time the continuous time model.")
    ] = True,
    pipeline: Annotated[
        bool, typer.Option("--pipeline/--no-pipeline", help="Also time start-up, metrics, a figure, the batch.")
    ] = True,
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """Time the compiled closed loop.

    ms per run (warm median) and steps/s; also a cold start, the continuous time model and the
    pipeline's stages (each can be turned off).
    """
    from rafnn_cli.bench import bench_text, benchmark

    result = benchmark(
        controller,
        repeat=repeat,
        duration=duration,
        rate=rate,
        cold=cold,
        progress=Progress(quiet),
        continuous=continuous,
        pipeline=pipeline,
    )
    emit(output_format, json=lambda: result, text=lambda: bench_text(result, duration, rate, repeat))


@app.command()
@handles_input_errors
def tune(
    controller: ControllerOption = "rafnn",
    cases: Annotated[
        list[str] | None,
        typer.Option(
            "--case",
            help="Case name or file; repeatable (the objective averages them). "
            "Default: payload; with --controller all: simulation, payload, disturbance.",
        ),
    ] = None,
    space: Annotated[
        list[str] | None,
        typer.Option("--space", help="Search space name or file (data/search-spaces/<controller>.toml); repeatable."),
    ] = None,
    trials: Annotated[int, typer.Option("--trials", help="Complete trials the study should hold.")] = 200,
    timeout: Annotated[float | None, typer.Option("--timeout", help="Stop asking for trials after this [s].")] = None,
    seed: Annotated[int, seed_option("Sampler seed: the same seed and --jobs give the same trials.")] = 0,
    jobs: Annotated[
        int, typer.Option("--jobs", help="Trials evaluated in parallel, one process each, on this machine.")
    ] = 1,
    storage: Annotated[
        str | None,
        typer.Option(
            "--storage",
            help="postgresql://..., sqlite:///FILE or a journal FILE.log. Default: OUT/optuna-journal.log.",
        ),
    ] = None,
    study: Annotated[
        str | None,
        typer.Option("--study", help="Study name (default <controller>-<cases>; with all: NAME-<controller>)."),
    ] = None,
    objective: Annotated[
        str, typer.Option("--objective", help="Metric to optimise (a name of the metrics registry).")
    ] = "window.rms_error",
    multi_objective: Annotated[
        bool, typer.Option("--multi-objective", help="Pareto front of the objective and torque total variation.")
    ] = False,
    prune: Annotated[
        bool,
        typer.Option(
            "--prune/--no-prune",
            help="Stop trials whose running objective (after half the run) is worse than the median. "
            "Default off: every trial then costs one full simulation per case, for every controller.",
        ),
    ] = False,
    torque_limit: Annotated[
        str | None,
        typer.Option(
            "--torque-limit",
            help="own: no rougher than the controller's defaults; budget: on each case 1.5 × the torque "
            "variation of the perfect tracker's torque τ*; shared: per case, the roughest shipped default. "
            "Default: own; with several controllers: budget.",
        ),
    ] = None,
    rate: RateOption = None,
    overrides: SetOption = None,
    out: Annotated[Path, typer.Option("--out", help="Folder of the outputs: OUT/<controller>/...")] = Path("tune"),
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """Search a controller's gains with Optuna.

    Resumable; many workers, on one machine or many, may share one study (--storage).
    """
    from rafnn_cli.commands.tune import tune as run_tune

    run_tune(
        controller=controller,
        cases=cases,
        space=space,
        trials=trials,
        timeout=timeout,
        seed=seed,
        jobs=jobs,
        storage=storage,
        study=study,
        objective=objective,
        multi_objective=multi_objective,
        prune=prune,
        torque_limit=torque_limit,
        rate=rate,
        overrides=overrides,
        out=out,
        output_format=output_format,
        quiet=quiet,
    )


@app.command("runs")
@handles_input_errors
def runs_command(
    runs: RunsOption = Path("runs"),
    cases: Annotated[list[str] | None, typer.Option("--case", help="Only this case (repeatable).")] = None,
    controllers: Annotated[
        list[str] | None, typer.Option("--controller", help="Only this controller (repeatable).")
    ] = None,
    hashes: Annotated[
        list[str] | None, typer.Option("--hash", help="Only logs whose configuration hash starts so (>= 8 hex).")
    ] = None,
    not_latest: Annotated[
        bool, typer.Option("--not-latest", help="Only logs that are not the latest of their case x controller.")
    ] = False,
    damaged: Annotated[bool, typer.Option("--damaged", help="Only logs that fail verification.")] = False,
    prune: Annotated[
        bool,
        typer.Option("--prune", help="Delete the logs selected by the options above (a dry run without --yes)."),
    ] = False,
    yes: Annotated[bool, typer.Option("--yes", help="With --prune: really delete.")] = False,
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """List the run store's logs, or prune some.

    --prune deletes exactly the logs the other options select (a dry run without --yes).
    """
    from rafnn_cli.commands.runs import runs as list_runs

    list_runs(
        runs=runs,
        cases=cases,
        controllers=controllers,
        hashes=hashes,
        not_latest=not_latest,
        damaged=damaged,
        prune=prune,
        yes=yes,
        output_format=output_format,
        quiet=quiet,
    )


@app.command()
@handles_input_errors
def report(
    pipeline: Annotated[
        str, typer.Option("--pipeline", help="Report pipeline name (pipelines/<name>.toml) or file.")
    ] = "paper",
    cases: Annotated[
        list[str] | None,
        typer.Option(
            "--case",
            help="Instead of a pipeline: a report on these cases (repeatable, one robot), with RAFNN, NN and PID "
            "at the robot's gain sets.",
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Folder of the report: OUT/index.html, OUT/metrics.json.")] = Path(
        "report"
    ),
    tuned: Annotated[
        str | None, typer.Option("--tuned", help="A `rafnn tune` output folder (or its summary.json): tuning section.")
    ] = None,
    runs: Annotated[
        Path | None, typer.Option("--runs", help="Folder of the run logs (default: the pipeline's, runs/).")
    ] = None,
    gains: GainsOption = None,
    rate: RateOption = None,
    force: Annotated[bool, typer.Option("--force", help="Re-run even when matching logs exist.")] = False,
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs", min=1, help="Processes making the runs and drawing the figures (default: cores; same bytes)."
        ),
    ] = None,
    shard: ShardOption = None,
) -> None:
    """Run what is missing, write the HTML report.

    A self-contained HTML report reproducing Figs. 6–9 of the paper, with its metrics.json.
    """
    from rafnn_cli.report.build import ReportOptions, build_report, report_text, run_report_shard
    from rafnn_cli.runner import parse_shard

    _end_without_teardown()
    share = parse_shard(shard)

    parts = ["rafnn report"]
    if cases and pipeline != "paper":
        raise InputError("--case", "a report is on a pipeline or on cases, not both (--pipeline given)")
    if pipeline != "paper":
        parts.append(f"--pipeline {pipeline}")
    parts += [f"--case {value}" for value in cases or ()]
    if out != Path("report"):
        parts.append(f"--out {out}")
    if tuned:
        parts.append(f"--tuned {tuned}")
    if runs is not None:
        parts.append(f"--runs {runs}")
    parts += [f"--gains {value}" for value in gains or ()]
    if rate is not None:
        parts.append(f"--rate {rate}")
    options = ReportOptions(
        rate=rate,
        pipeline=pipeline,
        out=out,
        tuned=tuned,
        force=force,
        runs=runs,
        gains=tuple(gains or ()),
        command=" ".join(parts),
        jobs=jobs,
        cases=tuple(cases or ()),
    )
    if share is not None:
        tally = run_report_shard(options, share, progress=Progress(quiet))
        emit(output_format, json=tally.summary, text=tally.text)
        return
    result = build_report(options, progress=Progress(quiet))
    summary = {
        "index": str(result.index),
        "metrics": str(result.metrics),
        "bytes": result.size,
        "seconds": round(result.seconds, 3),
        "runs": result.runs,
        "claims": result.claims,
        "worlds": result.worlds,
        "rate_study": result.rate_study,
    }
    emit(output_format, json=lambda: summary, text=lambda: report_text(result))


@app.command("sampled-limit")
@handles_input_errors
def sampled_limit(
    robot: Annotated[str, typer.Option("--robot", help="Robot name (data/robots) or file: the nominal model.")] = (
        "paper-3link"
    ),
    rate: Annotated[float, typer.Option("--rate", help="Controller sample rate [Hz] (zero-order hold).")] = 1000.0,
    shape: Annotated[
        str | None, typer.Option("--shape", help="Per-joint gain shape, e.g. 100,110,100 (default: uniform).")
    ] = None,
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """Largest z2 gain a sampled loop tolerates.

    The largest total z2 gain a sampled loop of the robot tolerates at the rate (a designer's
    number for a gain file).
    """
    from rafnn_cli.commands.sampled_limit import sampled_limit as find_limit

    find_limit(
        robot=robot,
        rate=rate,
        shape=shape,
        output_format=output_format,
        quiet=quiet,
    )


@app.command()
@handles_input_errors
def plot(
    log: Annotated[
        Path, typer.Argument(help="An MCAP run log (any with a JointState channel), or RUNS/<case>/<controller>.")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="Output file, .svg or .png. Default: LOG with .svg.")
    ] = None,
    reference_topic: ReferenceTopicOption = "/reference",
    quiet: QuietOption = False,
) -> None:
    """Draw one run as the report does.

    q with q_d, the tracking error e and the torque τ, per joint, as SVG or PNG.
    """
    from rafnn_cli.logs.store import log_argument
    from rafnn_cli.report.run_plot import plot_log

    log = log_argument(log)
    target = out or log.with_suffix(".svg")
    Progress(quiet)(f"plot: drawing {log}")
    plot_log(log, target, reference_topic=reference_topic)
    typer.echo(f"plot: {target}")


class ExportFormat(StrEnum):
    csv = "csv"
    parquet = "parquet"


@app.command()
@handles_input_errors
def export(
    log: Annotated[Path, typer.Argument(help="An MCAP run log, or RUNS/<case>/<controller> (its latest log).")],
    urdf: Annotated[Path | None, typer.Option("--urdf", help="Write the arm's URDF (stored in the log) here.")] = None,
    ros2: Annotated[
        Path | None, typer.Option("--ros2", help="Write a ROS 2 (CDR, ros2 profile) MCAP copy here.")
    ] = None,
    table_format: Annotated[
        ExportFormat | None, typer.Option("--format", help="Time series as csv or parquet (with --out).")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Where --format writes the time series.")] = None,
    reference_topic: ReferenceTopicOption = "/reference",
    quiet: QuietOption = False,
) -> None:
    """Export a log: URDF, ROS 2 copy, time series.

    What a log holds: the arm's URDF, a ROS 2 (CDR) copy, the time series (one row per sample)
    as CSV or Parquet.
    """
    from rafnn_cli.logs import export as exporting
    from rafnn_cli.logs.store import log_argument

    log = log_argument(log)

    if (table_format is None) != (out is None):
        raise InputError("--format" if table_format is None else "--out", "--format and --out go together")
    if urdf is None and ros2 is None and out is None:
        raise InputError(
            "export", "nothing to export: give --urdf FILE, --ros2 FILE or --format csv|parquet --out FILE"
        )
    progress = Progress(quiet)
    if urdf is not None:
        exporting.export_urdf(log, urdf)
        typer.echo(f"export: {urdf}")
    if ros2 is not None:
        progress(f"export: writing the ROS 2 copy of {log}")
        exporting.export_ros2(log, ros2, reference_topic=reference_topic)
        typer.echo(f"export: {ros2}")
    if table_format is not None and out is not None:
        progress(f"export: writing the time series of {log}")
        exporting.export_table(log, out, table_format.value, reference_topic=reference_topic)
        typer.echo(f"export: {out}")


_ENDS_WITHOUT_TEARDOWN: list[bool] = [False]
"""Set by a command whose process may end without the interpreter's teardown (see :func:`main`)."""


def _end_without_teardown() -> None:
    """Let this process end, once the command returns, without the interpreter's teardown: every
    file the command wrote is closed (atomic writes) and its worker processes have ended."""
    _ENDS_WITHOUT_TEARDOWN[0] = True


def main() -> None:
    """Console-script entry point.

    After ``compare`` and ``report`` (which say so through :func:`_end_without_teardown`), stdout
    and stderr are flushed and the process ends with ``os._exit``: the interpreter's teardown
    (every module's objects freed one by one; numpy's and polars' thread pools joined) cost
    0.2-0.5 s of a command that takes 1-2 s. An exception other than an exit still goes the usual way
    (its traceback)."""
    import contextlib
    import os
    import sys

    try:
        app(prog_name="rafnn")
    except SystemExit as ending:
        if not _ENDS_WITHOUT_TEARDOWN[0] or not isinstance(ending.code, int | None):
            raise
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing more to say
                stream.flush()
        os._exit(ending.code or 0)


if __name__ == "__main__":  # pragma: no cover
    main()
