"""The report's fair-comparison section: the three controllers tuned on one equal budget
(``rafnn tune --controller all``), side by side with the claims verdicts, next to the pipeline's
own gain sets (the paper's gains, or whichever ``--gains`` chose).

Its own module and its own template block (``equal_budget``), so the report's other sections
do not change with it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rafnn_cli.analysis.comparison import Comparison, run_comparison
from rafnn_cli.report import figures
from rafnn_cli.report.tuned_folder import TunedFolder, read_tuned_folder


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
    from rafnn_cli.config import load_gain_set

    tuned = read_tuned_folder(Path(folder))
    files = tuned.gain_files
    gain_sets = {name: load_gain_set(name, str(files[name])) for name in controllers if name in files}
    comparison = run_comparison(
        cases, gain_sets, seed=seed, out=runs / "tuned-equal-budget", reuse=reuse, progress=progress
    )
    return tuned, comparison


def equal_budget_section(
    tuned: TunedFolder,
    comparison: Comparison,
    reference: Comparison,
    claims_of: Callable[[Comparison], list[dict[str, Any]]],
    metrics_table: Callable[..., Any],
    headline_columns: Callable[[Any], list[str]],
) -> dict[str, Any]:
    """Per case: each controller with the report's gains and with its tuned gains; the claims
    verdicts under both; the budget every controller was tuned with."""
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
    }
