"""What a tuning run writes: the best gain file, the trials (CSV, Parquet) and a JSON summary."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rafnn_cli._atomic import write_atomically, write_text
from rafnn_cli.tuning.objective import SMOOTHNESS_METRIC, Objective
from rafnn_cli.tuning.request import TuneRequest
from rafnn_cli.tuning.space import SearchSpace
from rafnn_cli.tuning.storage import StorageSpec
from rafnn_cli.tuning.worker import WorkerReport

if TYPE_CHECKING:
    import optuna
    import polars as pl
    from optuna.trial import FrozenTrial


@dataclass
class TuneResult:
    """The outcome of tuning one controller: the summary document and the files written."""

    summary: dict[str, Any]
    files: dict[str, Path] = field(default_factory=dict)


def trials_frame(study: optuna.Study, space: SearchSpace, multi_objective: bool) -> pl.DataFrame:
    """One row per trial (by number): state, values, parameters, outcome and its reason."""
    import polars as pl

    value_names = ["objective", "torque_total_variation_objective"][: 2 if multi_objective else 1]
    rows = []
    for trial in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        attrs = trial.user_attrs
        values = list(trial.values) if trial.values else [None] * len(value_names)
        row: dict[str, Any] = {"number": trial.number, "state": trial.state.name}
        row.update({name: _finite(v) for name, v in zip(value_names, values, strict=True)})
        row.update({f"param.{p.name}": _finite(trial.params.get(p.name)) for p in space.parameters})
        row.update(
            {
                "torque_total_variation": _finite(attrs.get("torque_total_variation")),
                "constraint": _finite(attrs.get("constraint")),
                "defaults": bool(attrs.get("defaults", False)),
                "outcome": attrs.get("outcome"),
                "failure": attrs.get("failure"),
                "failure_time": _finite(attrs.get("failure_time")),
                "worker": attrs.get("worker"),
                "job": attrs.get("job"),
                "seconds": _finite(attrs.get("seconds")),
                "datetime_start": trial.datetime_start.isoformat() if trial.datetime_start else None,
                "datetime_complete": trial.datetime_complete.isoformat() if trial.datetime_complete else None,
            }
        )
        rows.append(row)
    schema: dict[str, Any] = {"number": pl.Int64, "state": pl.String}
    schema.update({name: pl.Float64 for name in value_names})
    schema.update({f"param.{p.name}": pl.Float64 for p in space.parameters})
    schema.update(
        {
            "torque_total_variation": pl.Float64,
            "constraint": pl.Float64,
            "defaults": pl.Boolean,
            "outcome": pl.String,
            "failure": pl.String,
            "failure_time": pl.Float64,
            "worker": pl.String,
            "job": pl.Int64,
            "seconds": pl.Float64,
            "datetime_start": pl.String,
            "datetime_complete": pl.String,
        }
    )
    return pl.DataFrame(rows, schema=schema, orient="row")


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def best_trial(study: optuna.Study, objective: Objective) -> optuna.trial.FrozenTrial | None:
    """The best feasible COMPLETE trial (ties: the lowest number); multi-objective: the Pareto
    trial with the best first objective among those no rougher than the defaults."""
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if t.values]
    if objective.request.multi_objective:
        front = {t.number for t in study.best_trials}
        limit = objective.default.torque_total_variation
        candidates = [t for t in complete if t.number in front and t.values[1] <= limit]
    else:
        candidates = [t for t in complete if float(t.user_attrs.get("constraint", 0.0)) <= 0.0]
    if not candidates:
        return None
    sign = 1.0 if objective.direction == "minimize" else -1.0
    return min(candidates, key=lambda t: (sign * t.values[0], t.number))


def write_outputs(
    request: TuneRequest,
    objective: Objective,
    study: optuna.Study,
    spec: StorageSpec,
    reports: Sequence[WorkerReport],
    seconds: float,
    complete_before: int,
    cpu_seconds: float | None = None,
) -> TuneResult:
    """Write best.toml, trials.csv/.parquet and summary.json of the study into ``--out`` (each atomically)."""
    out = request.out_dir
    space = objective.space
    best = best_trial(study, objective)
    best_params = dict(best.params) if best is not None else space.default_params
    files = {
        "best_gains": out / "best.toml",
        "trials_csv": out / "trials.csv",
        "trials_parquet": out / "trials.parquet",
        "summary": out / "summary.json",
    }
    frame = trials_frame(study, space, request.multi_objective)
    write_atomically(files["trials_csv"], frame.write_csv, where="--out")
    write_atomically(files["trials_parquet"], frame.write_parquet, where="--out")
    _write_best_gains(files["best_gains"], request, study, best, dict(space.gain_table(best_params)))
    default = objective.default
    summary: dict[str, Any] = {
        "controller": request.controller,
        "study": request.study_name,
        "storage": spec.shown,
        "space": space.source,
        "cases": [case.name for case in objective.cases],
        "objective": request.objective,
        "direction": objective.directions,
        "constraint": None if request.multi_objective else _constraint_text(request),
        "torque_limits": None if request.multi_objective else dict(objective.torque_limits),
        "torque_limit_mode": None if request.multi_objective else request.torque_limit_mode,
        "trials_requested": request.trials,
        "counts": _trial_counts(study, reports, complete_before),
        "wall_time_s": round(seconds, 3),
        "cpu_time_s": None if cpu_seconds is None else round(cpu_seconds, 3),
        "time_model": time_model(objective),
        "seed": request.seed,
        "jobs": request.jobs,
        "evaluation": evaluation(request, objective),
        "workers": [r.worker for r in reports],
        "default": {
            "objective": _finite(default.objective),
            "torque_total_variation": _finite(default.torque_total_variation),
            "per_case": {k: _finite(v) for k, v in default.per_case.items()},
            "params": space.default_params,
        },
        "best": _best_entry(best, best_params, default.objective),
        "files": {name: str(path) for name, path in files.items()},
    }
    if request.multi_objective:
        summary["pareto_front"] = sorted(
            ({"trial": t.number, "values": [_finite(v) for v in t.values]} for t in study.best_trials),
            key=lambda row: row["trial"],
        )
    text = json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n"
    write_text(files["summary"], text, where="--out")
    return TuneResult(summary, files)


def _write_best_gains(
    path: Path, request: TuneRequest, study: optuna.Study, best: FrozenTrial | None, table: dict[str, Any]
) -> None:
    """best.toml: the best trial's gain table (the defaults when no trial completed), headed by where it came from."""
    header = _gain_file_header(request, study, best)
    if best is not None:
        table["description"] = f"tuned by rafnn tune (study {request.study_name!r}, trial {best.number})"
    write_text(path, gain_toml(table, header), where="--out")


def _trial_counts(study: optuna.Study, reports: Sequence[WorkerReport], complete_before: int) -> dict[str, int]:
    """How many trials of the study are in each state, diverged ones, and how many this run made."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    states = [t.state for t in trials]
    return {
        "complete": states.count(TrialState.COMPLETE),
        "pruned": states.count(TrialState.PRUNED),
        "failed": states.count(TrialState.FAIL),
        "running": states.count(TrialState.RUNNING),
        "waiting": states.count(TrialState.WAITING),
        "diverged": sum(1 for t in trials if t.user_attrs.get("outcome") == "diverged"),
        "complete_before_this_run": complete_before,
        "run_now": sum(r.trials for r in reports),
    }


def _best_entry(best: FrozenTrial | None, best_params: dict[str, float], default_objective: float) -> dict[str, Any]:
    """The summary's ``best``: the best trial, its score and gains, and its change from the default."""
    return {
        "trial": best.number if best is not None else None,
        "objective": _finite(best.values[0]) if best is not None else _finite(default_objective),
        "torque_total_variation": _finite(best.user_attrs.get("torque_total_variation")) if best else None,
        "params": best_params,
        "improvement": _improvement(default_objective, best.values[0] if best else default_objective),
    }


def _constraint_text(request: TuneRequest) -> str:
    if request.torque_limits and request.torque_limit_mode == "budget":
        return f"{SMOOTHNESS_METRIC} <= the budget 1.5 × TV(τ*) (the perfect tracker's torque), on every case"
    if request.torque_limits:
        return f"{SMOOTHNESS_METRIC} <= the shared limit (the roughest shipped default), on every case"
    return f"{SMOOTHNESS_METRIC} <= the default's, on every case"


def evaluation(request: TuneRequest, objective: Objective) -> str:
    """How this run's trials were simulated: in this process one at a time (``--jobs 1``), in
    batches through sim/batch.py, or in ``--jobs`` worker processes (and why not the batch)."""
    from rafnn_cli.tuning.batch import batch_unsupported

    if request.jobs == 1:
        return "this process, one trial at a time"
    why_not = batch_unsupported(objective)
    if why_not is None:
        return f"batches of {request.jobs} trials in {request.jobs} threads (sim/batch.py)"
    return f"{request.jobs} worker processes ({why_not})"


def time_model(objective: Objective) -> str:
    """The cases' time model, as ``--rate`` names it: "continuous" or "<rate> Hz" (each case's own
    when they differ, joined)."""
    models = []
    for case in objective.cases:
        spec = case.spec
        models.append("continuous" if spec.continuous else f"{spec.control_rate:g} Hz")
    return " / ".join(dict.fromkeys(models))


COMBINED_KEYS = ("trials_requested", "cases", "objective", "seed", "torque_limits", "torque_limit_mode", "time_model")


def combined_summary(
    summaries: Sequence[Mapping[str, Any]], budgets: Sequence[Mapping[str, Any]] = ()
) -> dict[str, Any]:
    """One document for ``--controller all``: the shared budget and each controller's result;
    ``budgets`` (:meth:`rafnn_cli.analysis.torque_budget.CaseBudget.as_json`, one per case) says
    where a ``budget`` limit comes from."""
    first = summaries[0]
    shared = {key: first[key] for key in COMBINED_KEYS}
    unequal = [key for key in COMBINED_KEYS if any(s[key] != first[key] for s in summaries)]
    if unequal:  # a programming error, never a user's: the requests are built alike
        raise AssertionError(f"controllers tuned with different {unequal}")
    if budgets:
        shared["torque_budget"] = [dict(budget) for budget in budgets]
    rows = {
        s["controller"]: {
            "study": s["study"],
            "space": s["space"],
            "search_dimension": len(s["default"]["params"]),
            "complete": s["counts"]["complete"],
            "run_now": s["counts"]["run_now"],
            "pruned": s["counts"]["pruned"],
            "diverged": s["counts"]["diverged"],
            "default_objective": s["default"]["objective"],
            "default_per_case": s["default"]["per_case"],
            "best_objective": s["best"]["objective"],
            "best_trial": s["best"]["trial"],
            "best_torque_total_variation": s["best"]["torque_total_variation"],
            "improvement": s["best"]["improvement"],
            "best_gains": s["files"]["best_gains"],
            "wall_time_s": s["wall_time_s"],
            "cpu_time_s": s["cpu_time_s"],
        }
        for s in summaries
    }
    return {"equal_budget": shared, "controllers": rows}


def write_combined_summary(
    out: Path, summaries: Sequence[Mapping[str, Any]], budgets: Sequence[Mapping[str, Any]] = ()
) -> dict[str, Any]:
    """``OUT/summary.json``: :func:`combined_summary`, written atomically."""
    document = combined_summary(summaries, budgets)
    write_text(out / "summary.json", json.dumps(document, indent=2, allow_nan=False) + "\n", where="--out")
    return document


def budget_lines(budget: Mapping[str, Any]) -> list[str]:
    """The torque limit of every case with where it comes from (``budget 1.5 × TV(τ*) = 1 234 N m/s
    on simulation``, or the shared/own limit's number)."""
    from rafnn_cli.analysis.torque_budget import CaseBudget

    if budget.get("torque_budget"):
        return [
            CaseBudget(row["case"], row["ideal_torque_total_variation"], row["factor"]).text()
            for row in budget["torque_budget"]
        ]
    mode = budget.get("torque_limit_mode") or "shared"
    return [
        f"limit ({mode}) {value:.6g} N m/s on {case}" for case, value in (budget.get("torque_limits") or {}).items()
    ]


def combined_text(document: Mapping[str, Any]) -> str:
    budget = document["equal_budget"]
    lines = [
        f"equal budget: {budget['trials_requested']} complete trials each, cases {', '.join(budget['cases'])}, "
        f"seed {budget['seed']}, objective {budget['objective']}",
        *(f"  {line}" for line in budget_lines(budget)),
        f"  {'controller':<10} {'dim':>4} {'default':>10} {'best':>10} {'change':>8} {'trial':>6} {'TV':>10}",
    ]
    for name, row in document["controllers"].items():
        change = "" if row["improvement"] is None else f"{100 * row['improvement']:+.1f} %"
        tv = row["best_torque_total_variation"]
        lines.append(
            f"  {name:<10} {row['search_dimension']:>4} {row['default_objective']:>10.5g} "
            f"{row['best_objective']:>10.5g} {change:>8} "
            f"{row['best_trial'] if row['best_trial'] is not None else '-':>6} {'-' if tv is None else f'{tv:.4g}':>10}"
        )
    return "\n".join(lines)


def _improvement(default: float, best: float) -> float | None:
    """Relative change of the objective from the defaults to the best (negative = lower)."""
    if not (math.isfinite(default) and math.isfinite(best)) or default == 0:
        return None
    return (best - default) / abs(default)


def _gain_file_header(request: TuneRequest, study: optuna.Study, best: optuna.trial.FrozenTrial | None) -> list[str]:
    which = f"trial {best.number}" if best is not None else "no trial beat the defaults: these are the defaults"
    return [
        f"{request.controller} gains found by `rafnn tune` ({which}) in study {request.study_name!r}.",
        f"Objective {request.objective} on {', '.join(request.cases)}; search space {request.space}.",
        f"Use: rafnn simulate --controller {request.controller} --gains <this file>",
    ]


def gain_toml(table: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """A gain table as TOML; ``controller`` is the first key (gain files start with it)."""
    lines = [f"controller = {_toml_value(table['controller'])}"]
    lines[:0] = [f"# {line}" for line in header]
    scalars = {k: v for k, v in table.items() if k != "controller" and not isinstance(v, Mapping)}
    lines += [f"{key} = {_toml_value(value)}" for key, value in scalars.items()]
    lines += _toml_tables(table, ())
    return "\n".join(lines) + "\n"


def _toml_tables(table: Mapping[str, Any], prefix: tuple[str, ...]) -> list[str]:
    lines: list[str] = []
    for key, value in table.items():
        if not isinstance(value, Mapping):
            continue
        path = (*prefix, key)
        lines += ["", f"[{'.'.join(path)}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in value.items() if not isinstance(v, Mapping)]
        lines += _toml_tables(value, path)
    return lines


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def summary_text(summary: dict[str, Any]) -> str:
    """What ``rafnn tune`` prints for one controller: its study, trial counts, objective and best gains."""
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
