"""``rafnn compare``: the metrics of every case x controller, the paper's claims in each world,
the robustness table and the regression gate against a baseline."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from rafnn_cli._output import OutputFormat, Progress, emit, table, warn
from rafnn_cli.errors import InputError

if TYPE_CHECKING:
    from rafnn_cli import runner
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.baseline import GateResult
    from rafnn_cli.analysis.comparison import Comparison, RobustnessRecord
    from rafnn_cli.analysis.sweep import PendingSweep, WorldSweep
    from rafnn_cli.analysis.worlds import WorldComparison

DEFAULT_CASES = ["simulation", "payload", "disturbance"]


def compare(
    *,
    cases: list[str] | None,
    controller: str,
    gains: list[str] | None,
    rate: str | None,
    seed: int,
    overrides: list[str] | None,
    runs: Path,
    out: Path | None,
    output_format: OutputFormat,
    require_claims: bool,
    baseline: Path | None,
    tolerance: str,
    gate_metrics: list[str] | None,
    save_baseline: Path | None,
    samples: int,
    jobs: int | None,
    allow_missing: bool,
    force: bool,
    worlds: list[str] | None,
    tuned: Path | None,
    quiet: bool,
    sweep: bool = False,
    shard: str | None = None,
) -> None:
    """Metrics of every case x controller, the paper's claims (in each world), and a regression gate."""
    from rafnn_cli import runner
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis import text as tabulate

    share = runner.parse_shard(shard)
    if share is not None:
        _check_shard_options(out=out, save_baseline=save_baseline, baseline=baseline, require_claims=require_claims,
                             samples=samples, tuned=tuned)  # fmt: skip
    tolerance_value = parse_tolerance(tolerance)
    inputs = _compare_inputs(cases, controller, gains, rate, overrides, tuned, baseline, gate_metrics, worlds)
    if share is not None:
        with Workers(jobs) as workers:
            tally = _compare_shard(inputs, share, seed=seed, runs=runs, reuse=not force, workers=workers)
        emit(output_format, json=tally.summary, text=tally.text)
        return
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
        sweeps = _start_sweeps(inputs, seed=seed, runs=runs, reuse=not force, workers=workers) if sweep else []
        comparison, world_results = _compare_runs(
            inputs, seed=seed, runs=runs, reuse=not force, metric_names=wanted, workers=workers, progress=progress
        )
        swept = [pending.result(progress) for pending in sweeps]
        if samples > 0:  # each world's claims over a paired population of plants
            from rafnn_cli.analysis.population import with_populations

            world_results = with_populations(
                world_results, size=samples, seed=seed, runs=runs, workers=workers, jobs=jobs, progress=progress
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
    if swept:
        from rafnn_cli.analysis.sweep import sweep_json

        document["sweep"] = [sweep_json(result) for result in swept]

    _write_compare_files(document, comparison, out, save_baseline, replace=force)
    preface = _tuned_header(inputs.tuned_folder.budget) if inputs.tuned_folder is not None else None
    emit(
        output_format,
        json=lambda: document,
        csv=lambda: tabulate.comparison_csv(comparison),
        text=lambda: _compare_text(
            OutputFormat.text, comparison, robustness, samples, gate_result, preface, world_results, swept
        ),
        markdown=lambda: _compare_text(
            OutputFormat.markdown, comparison, robustness, samples, gate_result, preface, world_results, swept
        ),
    )
    if _compare_failed(comparison, gate_result, require_claims, output_format):
        raise typer.Exit(1)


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
    chosen_worlds = load_worlds(worlds or [_default_worlds(loaded)])
    names = runner.resolve_controllers(controller)
    tuned_folder = None
    if tuned is not None:
        from rafnn_cli.report.tuned_folder import read_tuned_folder

        tuned_folder = read_tuned_folder(tuned)
        gains = [*(gains or ()), *(str(p) for c, p in tuned_folder.gain_files.items() if c in names)]
    gain_sets = runner.resolve_gain_sets(names, gains or (), loaded)
    for gain_set in gain_sets.values():
        runner.build_controller(gain_set)
    runner.check_time_model(loaded, gain_sets)
    reference = gate.parse_baseline(baseline) if baseline is not None else None
    return _CompareInputs(
        list(case_names), loaded, gain_sets, chosen_worlds, tuple(overrides or ()), tuned_folder, reference
    )


def _default_worlds(cases: list[Any]) -> str:
    """``all`` (every shipped world) when the cases run the paper's planar arm, else ``none``:
    the worlds are the paper's arm's (their gain sets are sized for it)."""
    from rafnn_cli.sim.specs import ArmParameters

    return "all" if all(isinstance(case.unloaded_arm, ArmParameters) for case in cases) else "none"


def _check_compare_targets(out: Path | None) -> None:
    """``--out`` can take files (the run store is checked where a log must go: one whose logs are
    all reused may be read-only)."""
    from rafnn_cli import runner

    if out is not None:
        runner.check_writable(out)


def _start_sweeps(
    inputs: _CompareInputs, *, seed: int, runs: Path, reuse: bool, workers: Workers
) -> list[PendingSweep]:
    """Each world's stiffness sweep handed to ``workers`` (kept under ``runs/sweep/<world>``)."""
    from rafnn_cli.analysis.sweep import start_sweep
    from rafnn_cli.analysis.worlds import world_cases

    if not inputs.worlds:
        raise InputError("--sweep", "needs a world (--world): the sweep scales each world's RAFNN set")
    return [
        start_sweep(
            world,
            world_cases(world, inputs.case_names, inputs.overrides),
            seed=seed,
            cache=runs / "sweep" / world.name,
            reuse=reuse,
            workers=workers,
        )
        for world in inputs.worlds
    ]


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


def _check_shard_options(**given: object) -> None:
    """A shard makes runs only: the options that need every run's results are refused with it."""
    for name, value in given.items():
        if value not in (None, False, 0):
            option = "--" + name.replace("_", "-")
            raise InputError(
                "--shard", f"not with {option} (it needs every run: use it without --shard, after merging)"
            )


def _compare_shard(
    inputs: _CompareInputs, shard: runner.Shard, *, seed: int, runs: Path, reuse: bool, workers: Workers
) -> runner.ShardTally:
    """``compare --shard k/N``: that shard's logs of the comparison and of each world, made (or
    found) in the run store, none measured."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.comparison import comparison_requests, start_runs
    from rafnn_cli.analysis.worlds import world_requests

    requests = comparison_requests(inputs.cases, inputs.gain_sets, seed=seed, out=runs)
    parts = [start_runs(requests, runs, reuse=reuse, workers=workers, shard=shard)]
    for world in inputs.worlds:
        _, world_runs, roots = world_requests(
            world, inputs.case_names, seed=seed, out=runs / "worlds", overrides=inputs.overrides
        )
        parts.append(start_runs(world_runs, roots, reuse=reuse, workers=workers, shard=shard))
    in_shard = sum(len(part.requests) for part in parts)
    total = in_shard + sum(part.elsewhere for part in parts)
    return runner.ShardTally(shard, total, in_shard, sum(part.reused() for part in parts), runs)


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
    sweeps: Sequence[WorldSweep] = (),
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
    for swept in sweeps:
        from rafnn_cli.analysis.sweep import sweep_rows

        header, rows = sweep_rows(swept)
        parts.append(
            f"\nStiffness sweep, {swept.world} world ({swept.time_model}), nominal plant: claim 1 {swept.statement}"
        )
        parts.append(table(table_format, header, rows))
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
