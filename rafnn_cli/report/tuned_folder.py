"""A ``rafnn tune --controller all`` output folder, read back: the tuned gain file of each controller.

``compare --tuned DIR`` and the report's equal-budget section run these gain files in place of
the defaults. The folder must hold ``summary.json`` with an ``equal_budget`` block (the combined
summary of :func:`rafnn_cli.tuning.outputs.write_combined_summary`) and, for every controller it
lists, ``<controller>/best.toml``; each is checked before anything runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rafnn_cli.errors import InputError

WHERE = "--tuned"


@dataclass(frozen=True)
class TunedFolder:
    """The equal budget the controllers were tuned with, and each controller's best gain file."""

    folder: Path
    budget: dict[str, Any]
    gain_files: dict[str, Path]  # controller → OUT/<controller>/best.toml
    results: dict[str, dict[str, Any]]  # controller → its row of the combined summary


def read_tuned_folder(folder: Path) -> TunedFolder:
    summary_path = folder / "summary.json"
    if not summary_path.is_file():
        raise InputError(WHERE, f"{folder} has no summary.json (rafnn tune --controller all --out {folder} makes it)")
    try:
        document = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(WHERE, f"{summary_path}: not readable JSON ({error})") from None
    if not isinstance(document, dict) or not isinstance(document.get("equal_budget"), dict):
        raise InputError(
            WHERE, f"{summary_path} is not the combined summary of rafnn tune --controller all (no equal_budget)"
        )
    controllers = document.get("controllers")
    if not isinstance(controllers, dict) or not controllers:
        raise InputError(WHERE, f"{summary_path}: no controllers listed")
    files: dict[str, Path] = {}
    for name in controllers:
        path = folder / name / "best.toml"
        if not path.is_file():
            raise InputError(WHERE, f"{path} is missing (the summary lists {name!r})")
        files[name] = path
    return TunedFolder(folder, dict(document["equal_budget"]), files, dict(controllers))
