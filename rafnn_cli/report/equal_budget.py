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
        "folder": tuned.folder.name,
        "budget": tuned.budget,
        "results": results,
        "tables": tables,
        "verdicts": verdicts,
        "worlds": worlds or [],
        "claim_names": [v["name"] for v in verdicts],
    }
