"""The Typer face of rafnn: parse, call one function per command, print. No numerics.

Conventions (DESIGN.md): exit 0 on success, 1 when a gate fails or a run diverges, 2 on bad
usage or input with one line ``error: <where>: <what>`` on stderr and no traceback.
Click's usage errors are shown the same way. ``--format`` (one enum, :mod:`rafnn_cli._output`)
chooses the rendering on stdout; progress goes to stderr (Rich on a terminal; ``--quiet``). Heavy
libraries are imported inside the commands so that ``rafnn --help`` stays light.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable, Sequence
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ParamSpec, TypeVar

import typer
from typer._click import exceptions as click_exceptions
from typer.core import TyperGroup

from rafnn_cli._output import OutputFormat, Progress, emit, format_option, plain, table
from rafnn_cli._tables import SEED_MAX
from rafnn_cli.case_tables import METRICS_DEFAULTS
from rafnn_cli.errors import InputError

if TYPE_CHECKING:
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.baseline import GateResult
    from rafnn_cli.analysis.comparison import Comparison, RobustnessRecord
    from rafnn_cli.analysis.worlds import WorldComparison


class OneLineUsageError(click_exceptions.UsageError):
    """A usage error shown as rafnn shows every bad input: one line ``error: <option>: <what>``."""

    def __init__(self, error: click_exceptions.UsageError, command: str = "rafnn") -> None:
        super().__init__(usage_error_line(error, command), error.ctx)

    def show(self, file: Any = None) -> None:
        typer.echo(f"error: {self.message}", err=True)


def usage_error_line(error: click_exceptions.UsageError, command: str) -> str:
    """``<option or argument>: <what is wrong>`` from Click's error, pointing at ``--help``."""
    command = error.ctx.command_path if error.ctx is not None else command
    see = f" (see '{command} --help')"
    if isinstance(error, click_exceptions.BadParameter) and error.param is not None:
        where = error.param.get_error_hint().replace("'", "")
        if isinstance(error, click_exceptions.MissingParameter):
            return f"{where}: missing {getattr(error.param, 'param_type_name', 'value')}{see}"
        return f"{where}: {error.message}"
    if isinstance(error, click_exceptions.NoSuchOption):
        maybe = f"; did you mean {', '.join(sorted(error.possibilities))}?" if error.possibilities else ""
        return f"{error.option_name}: no such option{maybe}{see}"
    if isinstance(error, click_exceptions.BadOptionUsage):
        reason = error.message.removeprefix(f"Option '{error.option_name}' ").rstrip(".")
        return f"{error.option_name}: {reason}{see}"
    return f"{command}: {error.format_message().rstrip('.')}{see}"


class OneLineErrorsGroup(TyperGroup):
    """Click's usage errors (unknown option, bad value, missing argument) as one line, exit 2."""

    def make_context(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().make_context(*args, **kwargs)
        except click_exceptions.NoArgsIsHelpError:
            raise
        except click_exceptions.UsageError as error:
            raise OneLineUsageError(error) from None

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        name, command, rest = super().resolve_command(ctx, args)
        ctx.meta["rafnn.command"] = f"{ctx.command_path} {name}"  # for errors that carry no context
        return name, command, rest

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except OneLineUsageError:
            raise
        except click_exceptions.UsageError as error:
            raise OneLineUsageError(error, ctx.meta.get("rafnn.command", ctx.command_path)) from None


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


def warn(message: str) -> None:
    """A line on stderr that ``--quiet`` does not silence (why a command exits 1)."""
    typer.echo(message, err=True)


def warning(message: str) -> None:
    """A ``warning:`` line on stderr that ``--quiet`` does not silence (the command goes on)."""
    warn(f"warning: {message}")


CaseOption = Annotated[str, typer.Option("--case", help="Case name (pipelines/<name>.toml) or a case file.")]
ControllerOption = Annotated[str, typer.Option("--controller", help="rafnn, nn, pid, all, or a comma-separated list.")]
GainsOption = Annotated[
    list[str] | None,
    typer.Option(
        "--gains",
        help="Gain set NAME (data/gains/<controller>/NAME.toml) for every controller run (each must have it), "
        "CONTROLLER=NAME for one controller, or a gain file (for the controller it names); repeatable. "
        "Default: default.",
    ),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a case value: section.key=value (TOML value), repeatable."),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr.")]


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
    """Run the closed loops of one case and store one MCAP log per controller and configuration."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_case

    loaded = load_case(case, overrides or (), duration=duration, control_rate=rate)
    names = runner.resolve_controllers(controller)
    gain_sets = runner.resolve_gain_sets(names, gains or ())
    for gain_set in gain_sets.values():
        runner.build_controller(gain_set)  # validate every gain set before any file is written
    runner.check_time_model([loaded], gain_sets)
    runner.check_writable(runs, where="--runs")
    requests = runner.requests_for([loaded], gain_sets, seed)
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


TableFormat = Annotated[
    OutputFormat, format_option(OutputFormat.text, OutputFormat.json, OutputFormat.csv, OutputFormat.markdown)
]


def parse_tolerance(text: str) -> float:
    """``5%`` or ``0.05`` → 0.05; a bare number above 1 is refused (``5`` is not 500 %)."""
    raw = text.strip()
    try:
        value = float(raw[:-1]) / 100 if raw.endswith("%") else float(raw)
    except ValueError:
        raise InputError("--tolerance", f"expected a fraction or a percentage like 5%, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise InputError("--tolerance", f"must be >= 0, got {text!r}")
    if not raw.endswith("%") and value > 1:
        raise InputError("--tolerance", f"a bare number is a fraction (at most 1): write {raw}% or {value / 100:g}")
    return value


_FROM_LOG = " Default: the log's case, else "
DEFAULT_CASES = ["simulation", "payload", "disturbance"]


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
        int, typer.Option("--samples", min=0, help="Monte-Carlo samples per case x controller (0: off).")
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
    quiet: QuietOption = False,
) -> None:
    """Metrics of every case x controller, the paper's claims (in each world), and a regression gate."""
    from rafnn_cli._workers import Workers

    _end_without_teardown()
    from rafnn_cli.analysis import text as tabulate

    tolerance_value = parse_tolerance(tolerance)
    inputs = _compare_inputs(cases, controller, gains, rate, overrides, tuned, baseline, gate_metrics, worlds)
    if save_baseline is not None:
        from rafnn_cli.analysis import baseline as gate

        gate.check_baseline_target(save_baseline, replace=force)
    _check_compare_targets(out)
    # every metric where the output holds them (metrics.json, a baseline, the whole gate); else the
    # headline set (the table and the claims) and the gated metrics only
    whole = output_format is OutputFormat.json or out is not None or save_baseline is not None
    wanted = None if whole or (inputs.reference is not None and not gate_metrics) else list(gate_metrics or ())
    progress = Progress(quiet)
    with Workers(jobs) as workers:
        comparison, world_results = _compare_runs(
            inputs, seed=seed, runs=runs, reuse=not force, metric_names=wanted, workers=workers, progress=progress
        )
    if inputs.tuned_folder is not None:  # the tuned trio in each world, its verdict beside the world's own
        world_results = _with_equal_budget(
            inputs.tuned_folder, world_results, inputs.case_names, seed, runs, inputs.overrides, force, progress
        )
    gate_result = _compare_gate(inputs, comparison, tolerance_value, gate_metrics, allow_missing)
    robustness = []
    if samples > 0:
        from rafnn_cli.analysis.comparison import run_robustness

        robustness = run_robustness(
            inputs.cases, inputs.gain_sets, samples=samples, seed=seed, jobs=jobs, progress=progress
        )
    document = _compare_document(comparison, inputs, gate_result, world_results, robustness)

    _write_compare_files(document, comparison, out, save_baseline, replace=force)
    preface = _tuned_header(inputs.tuned_folder.budget) if inputs.tuned_folder is not None else None
    emit(
        output_format,
        json=lambda: document,
        csv=lambda: tabulate.comparison_csv(comparison),
        text=lambda: _compare_text(
            OutputFormat.text, comparison, robustness, samples, gate_result, preface, world_results
        ),
        markdown=lambda: _compare_text(
            OutputFormat.markdown, comparison, robustness, samples, gate_result, preface, world_results
        ),
    )
    if _compare_failed(comparison, gate_result, require_claims, output_format):
        raise typer.Exit(1)


@dataclasses.dataclass(frozen=True)
class _CompareInputs:
    """What ``compare`` was asked for, loaded and checked before anything runs."""

    case_names: list[str]
    cases: list[Any]  # config.Case
    gain_sets: dict[str, Any]  # controller → config.GainSet
    worlds: list[Any]  # analysis.worlds.World
    overrides: tuple[str, ...]
    tuned_folder: Any  # report.tuned_folder.TunedFolder | None
    reference: Any  # the --baseline records, or None


def _compare_inputs(
    cases: list[str] | None,
    controller: str,
    gains: list[str] | None,
    rate: str | None,
    overrides: list[str] | None,
    tuned: Path | None,
    baseline: Path | None,
    gate_metrics: list[str] | None,
    worlds: list[str] | None,
) -> _CompareInputs:
    """Every case, world, gain set (with a tuned folder's), gated metric and baseline loaded and checked."""
    from rafnn_cli import runner
    from rafnn_cli.analysis import baseline as gate
    from rafnn_cli.analysis.metrics import metric_spec
    from rafnn_cli.analysis.worlds import load_worlds
    from rafnn_cli.config import load_case

    for name in gate_metrics or ():
        try:
            metric_spec(name)
        except InputError as error:
            raise InputError("--metric", error.reason) from None
    case_names = cases or DEFAULT_CASES
    loaded = [load_case(name, overrides or (), control_rate=rate) for name in case_names]
    chosen_worlds = load_worlds(worlds or ["all"])
    names = runner.resolve_controllers(controller)
    tuned_folder = None
    if tuned is not None:
        from rafnn_cli.report.tuned_folder import read_tuned_folder

        tuned_folder = read_tuned_folder(tuned)
        gains = [*(gains or ()), *(str(p) for c, p in tuned_folder.gain_files.items() if c in names)]
    gain_sets = runner.resolve_gain_sets(names, gains or ())
    for gain_set in gain_sets.values():
        runner.build_controller(gain_set)
    runner.check_time_model(loaded, gain_sets)
    reference = gate.parse_baseline(baseline) if baseline is not None else None
    return _CompareInputs(
        list(case_names), loaded, gain_sets, chosen_worlds, tuple(overrides or ()), tuned_folder, reference
    )


def _check_compare_targets(out: Path | None) -> None:
    """``--out`` can take files (the run store is checked where a log must go: one whose logs are
    all reused may be read-only)."""
    from rafnn_cli import runner

    if out is not None:
        runner.check_writable(out)


def _compare_runs(
    inputs: _CompareInputs,
    *,
    seed: int,
    runs: Path,
    reuse: bool,
    metric_names: list[str] | None,
    workers: Workers,
    progress: Progress,
) -> tuple[Comparison, list[WorldComparison]]:
    """The comparison and each world's: every log handed to ``workers`` first, then each read and
    measured here in order (a world's runs are made while the comparison's logs are read)."""
    from rafnn_cli.analysis.comparison import comparison_requests, finish_comparison, start_runs
    from rafnn_cli.analysis.worlds import finish_world, world_requests

    requests = comparison_requests(inputs.cases, inputs.gain_sets, seed=seed, out=runs)
    pending = start_runs(requests, runs, reuse=reuse, workers=workers)
    world_pending = []
    for world in inputs.worlds:
        world_cases, world_runs, roots = world_requests(
            world, inputs.case_names, seed=seed, out=runs / "worlds", overrides=inputs.overrides
        )
        world_pending.append((world, world_cases, start_runs(world_runs, roots, reuse=reuse, workers=workers)))
    comparison = finish_comparison(
        inputs.cases, pending, progress=progress, metric_names=metric_names, keep_frames=False
    )
    world_results = [finish_world(world, cases, made, progress) for world, cases, made in world_pending]
    return comparison, world_results


def _compare_gate(
    inputs: _CompareInputs,
    comparison: Comparison,
    tolerance: float,
    gate_metrics: list[str] | None,
    allow_missing: bool,
) -> GateResult | None:
    """The regression gate against ``--baseline`` (None without one)."""
    if inputs.reference is None:
        return None
    from rafnn_cli.analysis import baseline as gate

    return gate.compare_to_baseline(
        comparison.baseline_records(),
        inputs.reference,
        tolerance,
        list(gate_metrics) if gate_metrics else None,
        allow_missing=allow_missing,
    )


def _compare_document(
    comparison: Comparison,
    inputs: _CompareInputs,
    gate_result: GateResult | None,
    world_results: list[WorldComparison],
    robustness: list[RobustnessRecord],
) -> dict[str, Any]:
    """``compare --format json`` (and ``--out``'s metrics.json): schema ``rafnn.metrics/1`` and more."""
    from rafnn_cli.analysis.comparison import comparison_json, gate_json, robustness_json
    from rafnn_cli.analysis.worlds import world_json

    document = comparison_json(comparison)
    if inputs.tuned_folder is not None:  # the equal budget the tuned gains came from
        folder = inputs.tuned_folder
        document["tuned"] = {"folder": str(folder.folder), "equal_budget": folder.budget}
    if gate_result is not None:
        document["gate"] = gate_json(gate_result)
    if world_results:
        document["worlds"] = [world_json(result) for result in world_results]
    if robustness:
        document["robustness"] = robustness_json(robustness)
    return document


def _write_compare_files(
    document: dict[str, Any], comparison: Comparison, out: Path | None, baseline: Path | None, *, replace: bool
) -> None:
    """``--out``: metrics.json and metrics.csv; ``--save-baseline``: the baseline file (replaced with ``replace``)."""
    from rafnn_cli._atomic import write_files
    from rafnn_cli.analysis import baseline as gate
    from rafnn_cli.analysis import text as tabulate

    if out is not None:
        metrics_json = json.dumps(document, indent=2, allow_nan=False) + "\n"
        metrics_csv = tabulate.comparison_csv(comparison)
        write_files(out, {"metrics.json": metrics_json.encode(), "metrics.csv": metrics_csv.encode()}, where="--out")
    if baseline is not None:
        gate.write_baseline(baseline, comparison.baseline_records(), replace=replace)


def _compare_text(
    table_format: OutputFormat,
    comparison: Comparison,
    robustness: list[RobustnessRecord],
    samples: int,
    gate_result: GateResult | None,
    preface: str | None = None,
    world_results: Sequence[WorldComparison] = (),
) -> str:
    """The metrics table, the claims, each world's runs and verdicts, the robustness table and the
    gate, as text or Markdown (after ``preface``, e.g. what a tuned folder's budget was)."""
    from rafnn_cli.analysis import text as tabulate

    header, rows = tabulate.table_rows(comparison)
    parts = [
        *([preface] if preface is not None else []),
        table(table_format, header, rows),
        f"\n{tabulate.BEST_MARK} best in its case. Claims of the paper:",
        tabulate.claims_text(comparison.claims, markdown_style=table_format is OutputFormat.markdown),
    ]
    parts += [
        "\n" + tabulate.world_text(result, markdown_style=table_format is OutputFormat.markdown)
        for result in world_results
    ]
    if robustness:
        header, rows = tabulate.robustness_rows(robustness)
        parts.append(f"\nRobustness over {samples} perturbed plants per row (mean [2.5 %, 97.5 %]):")
        parts.append(table(table_format, header, rows))
    if gate_result is not None:
        parts.append("\n" + tabulate.gate_text(gate_result))
    return "\n".join(parts)


def _compare_failed(
    comparison: Comparison, gate_result: GateResult | None, require_claims: bool, output_format: OutputFormat
) -> bool:
    """Whether compare exits 1 (a gate regression, or a claim that fails under --require-claims),
    saying why on stderr (the text and Markdown renderings already show the gate)."""
    from rafnn_cli.analysis import text as tabulate

    failed = False
    if gate_result is not None and not gate_result.passed:
        if output_format in (OutputFormat.json, OutputFormat.csv):
            warn(tabulate.gate_text(gate_result))
        failed = True
    if require_claims and not all(claim.holds is True for claim in comparison.claims):
        warn("claims: not every claim of the paper holds (--require-claims)")
        failed = True
    return failed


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
    """Metrics of any run log, including one this tool did not write.

    A rafnn log is measured with its case's settings (stored in the log); an option overrides one.
    """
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
    from rafnn_cli.analysis.metrics import compute_metrics, settings_for_log
    from rafnn_cli.logs.runlog import read_run_log

    log = read_run_log(path, joint_states_topic=joint_states_topic, reference_topic=reference_topic, joints=joints)
    try:
        settings = settings_for_log(log.metadata, **overrides)
        run_metrics = compute_metrics(log.frame, settings, names)
    except InputError as error:
        raise InputError(str(path), error.reason) from None
    if run_metrics.unavailable:  # the settings given do not fit this log
        raise InputError(str(path), "; ".join(dict.fromkeys(run_metrics.unavailable.values())))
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
    """Time the compiled closed loop: ms per run (warm median), steps/s, cold-start cost."""
    from rafnn_cli.bench import benchmark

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
    emit(output_format, json=lambda: result, text=lambda: _bench_text(result, duration, rate, repeat))


def _bench_text(result: dict[str, Any], duration: float, rate: float, repeat: int) -> str:
    lines = [f"closed loop, {duration:g} s at {rate:g} Hz ({result['steps']} steps), median of {repeat} warm runs"]
    for name, row in result["controllers"].items():
        lines.append(
            f"  {name:<6} {row['ms_per_run']:8.2f} ms/run  {row['steps_per_second']:12,.0f} steps/s"
            f"  (loop {row['loop_ms']:.2f} ms + set-up {row['setup_ms']:.2f} ms;"
            f" in a run: compiled {row['loop_in_run_ms']:.2f} ms + Python {row['python_ms']:.2f} ms)"
        )
    for name, row in result.get("logs", {}).items():
        lines.append(
            f"  log {name:<6} {row['bytes'] / 1e6:5.2f} MB  write {row['write_ms']:7.1f} ms"
            f" (caller's thread {row['write_thread_ms']:.1f} ms)  read {row['read_ms']:7.1f} ms"
        )
    for name, row in result.get("store", {}).items():
        lines.append(
            f"  store {name:<6} run + store {row['run_and_store_ms']:7.1f} ms  "
            f"reuse (verified) {row['reuse_ms']:7.1f} ms  reuse + read (one pass) {row['reuse_and_read_ms']:7.1f} ms  "
            f"kept metrics {row['metrics_kept_ms']:5.1f} ms"
        )
    for name, row in result.get("continuous", {}).items():
        lines.append(
            f"  continuous {name:<26} {row['ms_per_run']:9.1f} ms/run  steps {row['steps_accepted']:,} accepted, "
            f"{row['steps_rejected']:,} rejected, {row['rhs_evaluations']:,} evaluations "
            f"({row['method']}, rtol {row['rtol']:g}, median of {row['repeat']})"
        )
    if "pipeline" in result:
        stages = result["pipeline"]
        lines.append(
            f"  start-up: rafnn --version {stages['startup_version_s']:.2f} s, "
            f"compare's imports {stages['startup_compare_imports_s']:.2f} s (fresh processes)"
        )
        for name, row in stages["per_run"].items():
            lines.append(
                f"  metrics {name:<6} headline (lean) {row['metrics_headline_lean_ms']:6.1f} ms  "
                f"all (log frame) {row['metrics_all_from_log_ms']:6.1f} ms"
            )
        figure_ms = stages["figure_tracking_ms"]
        lines.append(f"  figure: one tracking figure {'failed' if figure_ms is None else f'{figure_ms:.0f} ms'}")
        batch = stages["batch"]
        lines.append(
            f"  batch: {batch['sims_per_second']:.0f} {batch['controller']} sims/s "
            f"(B = {batch['size']}, headline metrics, no logs)"
        )
    if "cold_start" in result:
        cold_row = result["cold_start"]
        lines.append(
            f"  cold start (new process, cached kernels): import {cold_row['import_s']:.2f} s, "
            f"first run {cold_row['first_run_s']:.2f} s"
        )
    return "\n".join(lines)


def _with_equal_budget(
    tuned_folder: Any,
    world_results: list[WorldComparison],
    case_names: Sequence[str],
    seed: int,
    runs: Path,
    overrides: Sequence[str] | None,
    force: bool,
    progress: Any,
) -> list[WorldComparison]:
    """Each world with a third verdict: the ``--tuned`` folder's three controllers in its time model."""
    from rafnn_cli.analysis.worlds import run_equal_budget, with_equal_budget
    from rafnn_cli.config import load_gain_set

    gain_sets = {name: load_gain_set(name, str(path)) for name, path in tuned_folder.gain_files.items()}
    joined = []
    for result in world_results:
        records, verdict = run_equal_budget(
            result.world,
            gain_sets,
            case_names,
            seed=seed,
            out=runs / "worlds",
            overrides=overrides or (),
            reuse=not force,
            progress=progress,
        )
        joined.append(with_equal_budget(result, records, verdict))
    return joined


def _tuned_header(budget: dict[str, Any]) -> str:
    from rafnn_cli.analysis.worlds import EQUAL_BUDGET

    tuned_in = budget.get("time_model", "a time model the summary does not record")
    return (
        f"Tuned gains, equal budget: {budget['trials_requested']} complete trials each on "
        f"{', '.join(budget['cases'])}, seed {budget['seed']}, the same torque limit, tuned in {tuned_in}; "
        f"each world's verdict {EQUAL_BUDGET!r} runs these three in that world's time model.\n"
    )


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
            help="own: no rougher than the controller's defaults; shared: the same limit for every "
            "controller (per case, the roughest default). Default: own; with several controllers: shared.",
        ),
    ] = None,
    rate: RateOption = None,
    overrides: SetOption = None,
    out: Annotated[Path, typer.Option("--out", help="Folder of the outputs: OUT/<controller>/...")] = Path("tune"),
    output_format: TextOrJson = OutputFormat.text,
    quiet: QuietOption = False,
) -> None:
    """Search a controller's gains with Optuna (resumable; many workers may share one study)."""
    from rafnn_cli import runner, tuning
    from rafnn_cli.config import parse_rate_option
    from rafnn_cli.tuning.space import space_controller

    tuning.check_budget(trials, jobs, timeout)
    if rate is not None:  # --rate is the case key case.control_rate, applied as the last override
        overrides = [*(overrides or ()), f"case.control_rate={parse_rate_option(rate)}"]
    names = runner.resolve_controllers(controller)
    several = len(names) > 1
    mode = tuning.check_torque_limit(torque_limit or ("shared" if several else "own"))
    chosen_cases = tuple(cases or (tuning.ALL_CASES if several else ["payload"]))
    limits = tuning.shared_torque_limits(chosen_cases, tuple(overrides or ())) if mode == "shared" else ()
    chosen_spaces = {space_controller(value): value for value in space or ()}
    requests = [
        tuning.TuneRequest(
            controller=name,
            space=chosen_spaces.get(name, name),
            cases=chosen_cases,
            overrides=tuple(overrides or ()),
            torque_limits=limits,
            objective=objective,
            multi_objective=multi_objective,
            prune=prune,
            trials=trials,
            timeout=timeout,
            seed=seed,
            jobs=jobs,
            storage=storage,
            study=(f"{study}-{name}" if study and several else study),
            out=out,
        )
        for name in names
    ]
    objectives = [tuning.validate(request) for request in requests]  # every input checked before any write
    runner.check_writable(out)
    summaries = []
    progress = Progress(quiet)
    for request, scorer in zip(requests, objectives, strict=True):
        with progress.counter(request.controller, trials) as update:
            result = tuning.tune(request, scorer, tuning.ProgressPrinter(update))
        summaries.append(result.summary)
        if output_format is OutputFormat.text:
            typer.echo(_tune_text(result.summary))
    if several:
        combined = tuning.write_combined_summary(out, summaries)  # OUT/summary.json
        if output_format is OutputFormat.text:
            typer.echo(tuning.combined_text(combined))
    if output_format is OutputFormat.json:
        emit(output_format, json=lambda: summaries)  # always a list, one summary per controller


def _tune_text(summary: dict[str, Any]) -> str:
    counts, default, best = summary["counts"], summary["default"], summary["best"]
    change = "" if best["improvement"] is None else f" ({100 * best['improvement']:+.1f} %)"
    return "\n".join(
        [
            f"{summary['controller']}: study {summary['study']!r} on {summary['storage']}, "
            f"{summary['wall_time_s']:.1f} s",
            f"  trials: {counts['complete']} complete, {counts['pruned']} pruned, {counts['failed']} failed "
            f"({counts['diverged']} diverged); {counts['run_now']} run now",
            f"  {summary['objective']}: default {default['objective']:.6g}, best {best['objective']:.6g}{change}"
            f" (trial {best['trial']})",
            f"  best gains -> {summary['files']['best_gains']}",
        ]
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
    """List the run store's logs, or (--prune) delete exactly the ones selected."""
    from rafnn_cli.logs import store

    selection = store.PruneSelection(
        hashes=tuple(hashes or ()),
        cases=tuple(cases or ()),
        controllers=tuple(controllers or ()),
        not_latest=not_latest,
        damaged=damaged,
    )
    if prune:
        selection.check()
    elif yes:
        raise InputError("--yes", "only means something with --prune")
    if runs.exists() and not runs.is_dir():
        raise InputError("--runs", f"{runs} is not a folder")
    Progress(quiet)(f"runs: verifying the logs in {runs}")
    logs = store.list_logs(runs)
    chosen = store.select_for_pruning(logs, selection) if prune else [log for log in logs if selection.selects(log)]
    removed = store.prune(chosen) if prune and yes else []
    for log in chosen:
        if log.damage:
            warning(f"{log.path}: damaged: {log.damage}")
    emit(
        output_format,
        json=lambda: {
            "runs": str(runs),
            "logs": [_stored_log_json(log) for log in chosen],
            "pruned": [str(path) for path in removed],
            "dry_run": prune and not yes,
        },
        text=lambda: _runs_text(runs, chosen, removed, prune=prune, yes=yes),
    )


def _runs_text(runs: Path, chosen: list[Any], removed: list[Path], *, prune: bool, yes: bool) -> str:
    from rafnn_cli.logs.store import HASH_DIGITS

    if not chosen:
        return f"{runs}: no logs selected"
    header = ["case", "controller", "gain set", "seed", "status", "hash", "MB", "latest", "log"]
    rows = [
        [
            log.case,
            log.controller,
            str(log.metadata.get("gain_set", "?")),
            str(log.metadata.get("seed", "?")),
            log.status,
            (log.config_hash or "?")[:HASH_DIGITS],
            f"{log.size / 1e6:.2f}",
            "*" if log.latest else "",
            str(log.path),
        ]
        for log in chosen
    ]
    lines = [table(OutputFormat.text, header, rows)]
    if prune and yes:
        lines.append(f"pruned {len(removed)} log(s), {sum(log.size for log in chosen) / 1e6:.2f} MB")
    elif prune:
        lines.append(f"dry run: these {len(chosen)} log(s) would be deleted; add --yes to delete them")
    return "\n".join(lines)


def _stored_log_json(log: Any) -> dict[str, Any]:
    return {
        "log": str(log.path),
        "case": log.case,
        "controller": log.controller,
        "gain_set": log.metadata.get("gain_set"),
        "seed": log.metadata.get("seed"),
        "status": log.status,
        "config_hash": log.config_hash,
        "bytes": log.size,
        "latest": log.latest,
        "damage": log.damage,
    }


@app.command()
@handles_input_errors
def report(
    pipeline: Annotated[
        str, typer.Option("--pipeline", help="Report pipeline name (pipelines/<name>.toml) or file.")
    ] = "paper",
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
) -> None:
    """Run what is missing and write a self-contained HTML report reproducing Figs. 6–9."""
    from rafnn_cli.report.build import ReportOptions, build_report

    _end_without_teardown()

    parts = ["rafnn report"]
    if pipeline != "paper":
        parts.append(f"--pipeline {pipeline}")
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
    )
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
    emit(output_format, json=lambda: summary, text=lambda: _report_text(result))


def _report_text(result: Any) -> str:
    reused = sum(1 for run in result.runs if run["reused"])
    lines = [
        f"report: {result.index} ({result.size / 1e6:.2f} MB), {len(result.runs)} runs ({reused} reused), "
        f"{result.seconds:.1f} s"
    ]
    lines += [f"  {claim['status']:<13} {claim['name']}" for claim in result.claims]
    for verdict in result.worlds:
        lines.append(f"  world {verdict['world']} against the {verdict['comparators']} comparators:")
        lines += [f"    {claim['status']:<13} {claim['name']}" for claim in verdict["claims"]]
    return "\n".join(lines)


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
    """The largest total z2 gain a sampled loop tolerates (a designer's number for a gain file)."""
    from rafnn_cli.analysis.sampled_limit import scaled_limit
    from rafnn_cli.config import load_robot

    if not rate > 0:
        raise InputError("--rate", f"must be > 0 (got {rate:g})")
    try:
        values = [1.0, 1.0, 1.0] if shape is None else [float(v) for v in shape.split(",")]
    except ValueError:
        raise InputError("--shape", f"must be 3 comma-separated numbers (got {shape!r})") from None
    if len(values) != 3 or not all(v > 0 for v in values):
        raise InputError("--shape", f"must be 3 numbers > 0 (got {shape!r})")
    arm, _, _ = load_robot(robot)
    Progress(quiet)(f"sampled-limit: searching the poses of {robot}")
    limit = scaled_limit(arm, 1.0 / rate, values)
    result = {
        "robot": robot,
        "rate": rate,
        "control_period": limit.control_period,
        "shape": list(limit.shape),
        "eigenvalue_max": limit.eigenvalue_max,
        "worst_q": [0.0, limit.worst_q2, limit.worst_q3],
        "scale": limit.scale,
        "limit": list(limit.limit),
    }
    lines = [
        f"{robot} at {rate:g} Hz (T = {limit.control_period:g} s), gain shape {', '.join(f'{v:g}' for v in values)}:",
        f"  max over q of lambda_max(G^1/2 M(q)^-1 G^1/2) = {limit.eigenvalue_max:.6g} "
        f"at q2 = {limit.worst_q2:.4g}, q3 = {limit.worst_q3:.4g} rad",
        f"  stable while T lambda_max < 2: largest scale s = {limit.scale:.6g}",
        "  total z2 gain limit per joint [N m s/rad]: " + ", ".join(f"{v:.6g}" for v in limit.limit),
    ]
    emit(output_format, json=lambda: result, text=lambda: "\n".join(lines))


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
    """Draw one run as the report does: q with q_d, the tracking error e and the torque τ, per joint."""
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
    """Export what a log holds: the URDF, a ROS 2 copy, the time series (one row per sample)."""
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
    0.2-0.5 s of a command that takes 1-2 s (measured under load: 0.6-1.3 s after the command
    returned). An exception other than an exit still goes the usual way (its traceback)."""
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
