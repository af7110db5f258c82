"""The equal budget tuned per world, as a results folder: what ``python -m rafnn_cli.tuning.worlds``
writes and what ``rafnn report --tuned`` and the docs' tables read.

Layout of a results folder (``benchmarks/results/tuned`` in the checkout)::

    <world>/summary.json              the world's budget, every seed's tuned numbers, their spreads
    <world>/seed-<s>/<controller>.toml  the best gain file of seed s

``summary.json`` (``"format": FORMAT``) holds, per world: its time model, the budget per case
(:class:`rafnn_cli.analysis.torque_budget.CaseBudget`), the trials asked for and the seeds, and
per controller its search dimension, start gain set and, per seed, the tuning objective, its
change from the start set, the trials that completed, the CPU and wall time of the command
that last wrote it (a resumed study counts only the trials it ran then), and the claim metrics
of the tuned gains per case; the claims' verdicts of each seed's tuned trio; and the spread over seeds of every
tuned number (:func:`spreads`, recomputed by the tests from the per-seed values).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rafnn_cli.analysis.seed_spread import seed_spread
from rafnn_cli.errors import InputError

FORMAT = "rafnn.tuned-world/1"
SUMMARY = "summary.json"
CLAIM_METRICS = (
    "window.rms_error",
    "convergence_time",
    "window.torque_total_variation",
    "window.excess_torque_variation",
    "window.torque_high_frequency_fraction",
    "disturbance.error_amplitude",
)
"""The metrics of the tuned gains kept per case (those a run has; the claims' and the budget's)."""
SEED_NUMBERS = ("objective", "improvement")
"""The tuning's own numbers per seed, beside the claim metrics."""
WHERE = "--tuned"
SPEC_SEEDS = (0, 1, 2, 3, 4)
SPEC_TRIALS = 80
"""The equal budget's seeds and complete trials per study (docs/metrics.md, "The equal budget")."""


def smaller_run_note(document: Mapping[str, Any]) -> str | None:
    """A sentence when a world's results are a smaller run than :data:`SPEC_SEEDS` × :data:`SPEC_TRIALS`
    (None when they are the full set)."""
    run = document["run"]
    if tuple(run["seeds"]) == SPEC_SEEDS and run["trials"] >= SPEC_TRIALS:
        return None
    return (
        f"These results are a smaller run than the equal budget's {len(SPEC_SEEDS)} seeds × {SPEC_TRIALS} trials: "
        f"`python -m rafnn_cli.tuning.worlds --world {document['world']['name']}` makes the full set."
    )


def gain_file(world: str, seed: int, controller: str) -> str:
    """The path of a seed's gain file, relative to the results folder."""
    return f"{world}/seed-{seed}/{controller}.toml"


def spreads(controller_row: Mapping[str, Any]) -> dict[str, Any]:
    """The spread over seeds (:func:`rafnn_cli.analysis.seed_spread.seed_spread`) of every tuned
    number of one controller: its objective and change, and each case's claim metrics."""
    seeds = list(controller_row["seeds"].values())
    out: dict[str, Any] = {}
    for name in SEED_NUMBERS:
        spread = seed_spread([row[name] for row in seeds if row.get(name) is not None])
        out[name] = spread.as_json() if spread is not None else None
    cases: dict[str, dict[str, Any]] = {}
    for row in seeds:
        for case, metrics in row["metrics"].items():
            for metric in metrics:
                cases.setdefault(case, {}).setdefault(metric, None)
    for case, metrics in cases.items():
        for metric in metrics:
            values = [row["metrics"].get(case, {}).get(metric) for row in seeds]
            spread = seed_spread([v for v in values if v is not None])
            cases[case][metric] = spread.as_json() if spread is not None else None
            if spread is not None and spread.seeds < len(values):
                cases[case][metric]["missing"] = len(values) - spread.seeds  # "never" or not available
    out["metrics"] = cases
    return out


def claim_counts(claims: Mapping[str, Mapping[str, bool | None]]) -> dict[str, dict[str, int]]:
    """Per claim: at how many seeds the tuned trio's verdict holds, fails, or is not evaluated."""
    counts: dict[str, dict[str, int]] = {}
    for verdicts in claims.values():
        for name, holds in verdicts.items():
            row = counts.setdefault(name, {"holds": 0, "fails": 0, "not evaluated": 0})
            row[{True: "holds", False: "fails", None: "not evaluated"}[holds]] += 1
    return counts


def world_document(
    world: Mapping[str, Any],
    budgets: Sequence[Mapping[str, Any]],
    controllers: Mapping[str, Mapping[str, Any]],
    claims: Mapping[str, Mapping[str, bool | None]],
    run: Mapping[str, Any],
) -> dict[str, Any]:
    """The world's ``summary.json``: ``controllers[name]`` holds ``search_dimension``, ``space``,
    ``start`` and ``seeds`` (seed → its numbers); the spreads and claim counts are added here."""
    rows = {name: {**row, "spread": spreads(row)} for name, row in controllers.items()}
    return {
        "format": FORMAT,
        "world": dict(world),
        "budget": [dict(b) for b in budgets],
        "run": dict(run),
        "controllers": rows,
        "claims": {seed: dict(verdicts) for seed, verdicts in claims.items()},
        "claim_counts": claim_counts(claims),
    }


def is_results_folder(folder: str | Path) -> bool:
    """True if ``folder`` is a world's results folder or holds one per world."""
    return bool(world_folders(Path(folder)))


def world_folders(folder: Path) -> list[Path]:
    """``folder`` itself if it is one world's results, else its sub-folders that are (sorted)."""
    if _is_world(folder):
        return [folder]
    if not folder.is_dir():
        return []
    # a world's folder in the making (``.<world>.partial``) is not one yet
    return sorted(child for child in folder.iterdir() if not child.name.startswith(".") and _is_world(child))


def _is_world(folder: Path) -> bool:
    try:
        document = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(document, dict) and document.get("format") == FORMAT


def read_world(folder: Path) -> dict[str, Any]:
    """One world's ``summary.json``, checked: every seed's gain file is present."""
    path = folder / SUMMARY
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(WHERE, f"{path}: not readable JSON ({error})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InputError(WHERE, f"{path}: not a tuned world's summary (format {FORMAT})")
    for name, row in document.get("controllers", {}).items():
        for seed, numbers in row.get("seeds", {}).items():
            gains = folder.parent / numbers["gains"]
            if not gains.is_file():
                raise InputError(WHERE, f"{gains} is missing (the summary lists {name!r} seed {seed})")
    return document


def read_results(folder: str | Path) -> list[dict[str, Any]]:
    """Every world's summary of a results folder, in world-name order."""
    folders = world_folders(Path(folder))
    if not folders:
        raise InputError(WHERE, f"{folder} holds no tuned world (python -m rafnn_cli.tuning.worlds makes one)")
    return [read_world(child) for child in folders]
