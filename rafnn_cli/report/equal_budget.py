"""The report's fair-comparison section: the three controllers tuned on one equal budget
(``rafnn tune --controller all``), side by side with the claims verdicts, next to the pipeline's
own gain sets (the paper's gains, or whichever ``--gains`` chose).

Its own module and its own template block (``equal_budget``), so the report's other sections
do not change with it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rafnn_cli.analysis.comparison import Comparison, run_comparison
from rafnn_cli.report import figures
from rafnn_cli.report.tuned_folder import TunedFolder, read_tuned_folder

if TYPE_CHECKING:
    from rafnn_cli.analysis.worlds import WorldComparison, WorldVerdict
    from rafnn_cli.config import GainSet


def is_equal_budget_folder(folder: str | Path) -> bool:
    """True if ``folder`` is a ``rafnn tune --controller all`` output (its summary.json has ``equal_budget``)."""
    path = Path(folder) / "summary.json"
    try:
        return isinstance(json.loads(path.read_text(encoding="utf-8")).get("equal_budget"), dict)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        return False


def run_equal_budget(
    folder: str | Path,
    cases: list[Any],
    controllers: list[str],
    seed: int,
    runs: Path,
    reuse: bool,
    progress: Callable[[str], None] | None,
) -> tuple[TunedFolder, Comparison]:
    """Read the folder and run every case with each controller's tuned gains."""
    tuned = read_tuned_folder(Path(folder))
    gain_sets = {name: gain_set for name, gain_set in tuned_gain_sets(tuned).items() if name in controllers}
    comparison = run_comparison(
        cases, gain_sets, seed=seed, out=runs / "tuned-equal-budget", reuse=reuse, progress=progress
    )
    return tuned, comparison


def tuned_gain_sets(tuned: TunedFolder) -> dict[str, GainSet]:
    from rafnn_cli.config import load_gain_set

    return {name: load_gain_set(name, str(path)) for name, path in tuned.gain_files.items()}


def run_world_verdicts(
    tuned: TunedFolder,
    world_results: Sequence[WorldComparison],
    case_names: Sequence[str],
    *,
    seed: int,
    runs: Path,
    overrides: Sequence[str],
    reuse: bool,
    progress: Callable[[str], None] | None,
) -> list[WorldVerdict]:
    """Per world (in the order of ``world_results``): the tuned trio's verdict in its time model."""
    from rafnn_cli.analysis.worlds import run_equal_budget as run_in_world

    gain_sets = tuned_gain_sets(tuned)
    return [
        run_in_world(
            result.world,
            gain_sets,
            case_names,
            seed=seed,
            out=runs / "worlds",
            overrides=overrides,
            reuse=reuse,
            progress=progress,
        )[1]
        for result in world_results
    ]


def world_rows(
    tuned: TunedFolder, world_results: Sequence[WorldComparison], trio: Sequence[WorldVerdict]
) -> list[dict[str, Any]]:
    """One row per world and verdict: the world's comparator sets (RAFNN with the world's gain
    set), then the tuned trio's verdict in that world, marked with the time model it was tuned in."""
    tuned_in = tuned.budget.get("time_model")
    rows = []
    for result, extra in zip(world_results, trio, strict=True):
        world = result.world
        for verdict in [*result.verdicts, extra]:
            equal = verdict is extra
            rows.append(
                {
                    "world": world.name,
                    "time_model": world.time_model,
                    "comparators": f"{verdict.comparator_set} (all three tuned by rafnn tune)"
                    if equal
                    else verdict.comparator_set,
                    "gain_sets": ", ".join(f"{figures.controller_label(c)} {g}" for c, g in verdict.gain_sets.items()),
                    "tuned_in": (tuned_in or "not recorded") if equal else None,
                    "holds": sum(1 for claim in verdict.claims if claim.holds is True),
                    "claims": [{"name": claim.name, "holds": claim.holds} for claim in verdict.claims],
                }
            )
    return rows


def equal_budget_section(
    tuned: TunedFolder,
    comparison: Comparison,
    reference: Comparison,
    claims_of: Callable[[Comparison], list[dict[str, Any]]],
    metrics_table: Callable[..., Any],
    headline_columns: Callable[[Any], list[str]],
    worlds: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Per case: each controller with the report's gains and with its tuned gains; the claims
    verdicts under both; the budget every controller was tuned with; and ``worlds``
    (:func:`world_rows`): every world's verdicts with the tuned trio's beside them."""
    tables = []
    tuned_names = {record.controller for record in comparison.records}
    for case_name, case in comparison.cases.items():
        rows = [
            (f"{figures.controller_label(r.controller)} {r.gain_set}", r.headline)
            for r in reference.records
            if r.case == case_name and r.controller in tuned_names
        ]
        rows += [
            (f"{figures.controller_label(r.controller)} tuned", r.headline)
            for r in comparison.records
            if r.case == case_name
        ]
        tables.append({"case": case, "table": metrics_table(rows, headline_columns(case))})
    verdicts = []
    for before, after in zip(claims_of(reference), claims_of(comparison), strict=True):
        verdicts.append({"name": before["name"], "statement": before["statement"], "reference": before, "tuned": after})
    results = [
        {
            "controller": figures.controller_label(name),
            "default": row.get("default_objective"),
            "best": row.get("best_objective"),
            "improvement": row.get("improvement"),
            "trial": row.get("best_trial"),
        }
        for name, row in tuned.results.items()
    ]
    return {
        "kind": "run",  # one `rafnn tune --controller all` folder (the per-world results: "worlds")
        "folder": tuned.folder.name,
        "budget": tuned.budget,
        "results": results,
        "tables": tables,
        "verdicts": verdicts,
        "worlds": worlds or [],
        "claim_names": [v["name"] for v in verdicts],
    }


# --------------------------------------------------------------------------- the budget tuned per world

WORLD_METRICS = (
    ("window.rms_error", "RMS e [rad]"),
    ("convergence_time", "t_conv [s]"),
    ("window.torque_total_variation", "TV(τ) [N m/s]"),
    ("window.excess_torque_variation", "TV(τ − τ*) [N m/s]"),
    ("disturbance.error_amplitude", "e at d_e's frequency [rad]"),
)
"""The claim metrics of the tuned gains the page shows per case (those the summary holds)."""


def world_budget_section(documents: Sequence[dict[str, Any]], folder: str) -> dict[str, Any]:
    """The equal-budget section from a results folder of ``python -m rafnn_cli.tuning.worlds``
    (:mod:`rafnn_cli.analysis.tuned_worlds`): per world the budget per case, each controller's tuned
    numbers (median over seeds [min, max] CI [95 % interval of the median]) beside its search
    dimension, the claim metrics of the tuned gains per case, and the claims' verdicts per seed."""
    return {"kind": "worlds", "folder": folder, "worlds": [world_budget_view(document) for document in documents]}


def world_budget_view(document: dict[str, Any]) -> dict[str, Any]:
    """One world's part of :func:`world_budget_section`, every number as text."""
    from rafnn_cli.analysis.seed_spread import SeedSpread, spread_percent, spread_text
    from rafnn_cli.analysis.torque_budget import CaseBudget, grouped
    from rafnn_cli.analysis.tuned_worlds import smaller_run_note

    def spread(value: dict[str, Any] | None, percent: bool = False) -> str:
        if value is None:
            return "–"
        numbers = SeedSpread(
            value["median"], value["min"], value["max"], (value["interval"][0], value["interval"][1]), value["seeds"]
        )
        text = spread_percent(numbers) if percent else spread_text(numbers)
        return f"{text}, {value['missing']} never/none" if value.get("missing") else text

    run = document["run"]
    budgets = [
        {
            "case": row["case"],
            "ideal": grouped(row["ideal_torque_total_variation"]),
            "limit": grouped(row["limit"]),
            "text": CaseBudget(row["case"], row["ideal_torque_total_variation"], row["factor"]).text(),
        }
        for row in document["budget"]
    ]
    controllers: list[dict[str, Any]] = []
    cases: dict[str, list[dict[str, Any]]] = {}
    present = {
        metric
        for row in document["controllers"].values()
        for seed in row["seeds"].values()
        for values in seed["metrics"].values()
        for metric, value in values.items()
        if value is not None
    }
    columns = [(metric, label) for metric, label in WORLD_METRICS if metric in present]
    for name, row in document["controllers"].items():
        completes = [seed["complete"] for seed in row["seeds"].values()]
        controllers.append(
            {
                "controller": figures.controller_label(name),
                "start": row["start"],
                "dimension": row["search_dimension"],
                "seeds": len(row["seeds"]),
                "trials": f"{min(completes)}"
                if min(completes) == max(completes)
                else f"{min(completes)}–{max(completes)}",
                "objective": spread(row["spread"]["objective"]),
                "change": spread(row["spread"]["improvement"], percent=True),
            }
        )
        for case, metrics in row["spread"]["metrics"].items():
            cases.setdefault(case, []).append(
                {
                    "controller": figures.controller_label(name),
                    "cells": [spread(metrics.get(metric)) for metric, _ in columns],
                }
            )
    seeds = len(document["claims"])
    claims = [
        {
            "name": name,
            "holds": counts["holds"],
            "fails": counts["fails"],
            "not_evaluated": counts["not evaluated"],
            "seeds": seeds,
        }
        for name, counts in document["claim_counts"].items()
    ]
    return {
        "name": document["world"]["name"],
        "time_model": document["world"]["time_model"],
        "trials": run["trials"],
        "seeds": ", ".join(str(seed) for seed in run["seeds"]),
        "seed_count": len(run["seeds"]),
        "objective": run["objective"],
        "command": run["command"],
        "note": smaller_run_note(document),
        "budgets": budgets,
        "controllers": controllers,
        "columns": [label for _, label in columns],
        "cases": [{"case": case, "rows": rows} for case, rows in cases.items()],
        "claims": claims,
    }
