"""``rafnn tune``: one Optuna study per controller asked for, and the combined summary of several."""

from __future__ import annotations

from pathlib import Path

import typer

from rafnn_cli._output import OutputFormat, Progress, emit


def tune(
    *,
    controller: str,
    cases: list[str] | None,
    space: list[str] | None,
    trials: int,
    timeout: float | None,
    seed: int,
    jobs: int,
    storage: str | None,
    study: str | None,
    objective: str,
    multi_objective: bool,
    prune: bool,
    torque_limit: str | None,
    rate: str | None,
    overrides: list[str] | None,
    out: Path,
    output_format: OutputFormat,
    quiet: bool,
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
    mode = tuning.check_torque_limit(torque_limit or ("budget" if several else "own"))
    chosen_cases = tuple(cases or (tuning.ALL_CASES if several else ["payload"]))
    budgets = tuning.case_budgets(chosen_cases, tuple(overrides or ())) if mode == "budget" else {}
    if mode == "shared":
        limits = tuning.shared_torque_limits(chosen_cases, tuple(overrides or ()))
    else:
        limits = tuple((name, budget.limit) for name, budget in budgets.items())
    chosen_spaces = {space_controller(value): value for value in space or ()}
    requests = [
        tuning.TuneRequest(
            controller=name,
            space=chosen_spaces.get(name, name),
            cases=chosen_cases,
            overrides=tuple(overrides or ()),
            torque_limits=limits,
            torque_limit_mode=mode,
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
            typer.echo(tuning.summary_text(result.summary))
    if several:
        budget_rows = [budget.as_json() for budget in budgets.values()]
        combined = tuning.write_combined_summary(out, summaries, budget_rows)  # OUT/summary.json
        if output_format is OutputFormat.text:
            typer.echo(tuning.combined_text(combined))
    if output_format is OutputFormat.json:
        emit(output_format, json=lambda: summaries)  # always a list, one summary per controller
