"""A ``rafnn tune`` output folder, read for the report: summary JSON, trials CSV, best gains.

What is read, each part optional but at least one of the first two present:

* ``summary.json``: any JSON object. Known keys are used when present — ``controller``,
  ``case``/``cases``, ``direction`` or ``directions`` ("minimize"/"maximize"), ``objectives``
  or ``objective`` (names), ``best_gains`` (a gain file, relative to the folder); every
  top-level scalar is shown as is.
* ``trials.csv``: ``number``, ``state`` (only ``COMPLETE`` rows are used), the objective
  columns — ``rafnn tune``'s ``objective`` [, ``torque_total_variation_objective``], or Optuna's
  ``value`` / ``values_0``, ``values_1`` … — and the parameters, ``param.<name>`` (rafnn tune)
  or ``params_<name>`` (Optuna).
* the best gain set: ``best.toml`` (``files.best_gains`` of rafnn tune's summary, looked up in
  the folder), else the one ``*.toml`` file of the folder that names a ``controller``.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rafnn_cli._toml import load_toml
from rafnn_cli.config import GainSet, load_gain_set
from rafnn_cli.errors import InputError

SUMMARY_FILE = "summary.json"
TRIALS_FILE = "trials.csv"


@dataclass(frozen=True)
class TuningStudy:
    """What the report shows of a study."""

    folder: Path
    summary: dict[str, Any]
    numbers: list[float] = field(default_factory=list)  # trial numbers of the complete trials
    objectives: list[str] = field(default_factory=list)  # objective names
    minimise: list[bool] = field(default_factory=list)  # per objective
    values: list[list[float]] = field(default_factory=list)  # trials × objectives
    parameters: dict[str, list[float]] = field(default_factory=dict)  # numeric params per trial
    best_gains: GainSet | None = None

    @property
    def scalars(self) -> list[tuple[str, str]]:
        """The summary's scalars, as (key, text); one level of nested tables as ``table.key``."""
        out = []
        for key, value in self.summary.items():
            items = value.items() if isinstance(value, dict) else [("", value)]
            for inner, item in items:
                name = f"{key}.{inner}" if inner else key
                if isinstance(item, list) and len(item) <= 4 and all(not isinstance(v, dict | list) for v in item):
                    out.append((name, ", ".join(str(v) for v in item)))
                elif isinstance(item, float):
                    out.append((name, f"{item:.6g}"))
                elif isinstance(item, str | int | bool) or item is None:
                    out.append((name, str(item)))
        return out


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _directions(summary: dict[str, Any], count: int) -> list[bool]:
    raw = summary.get("directions", summary.get("direction", "minimize"))
    items = raw if isinstance(raw, list) else [raw] * count
    minimise = [not str(item).lower().startswith("max") for item in items]
    return (minimise + [True] * count)[:count]


def _objective_names(summary: dict[str, Any], columns: list[str]) -> list[str]:
    raw = summary.get("objectives", summary.get("objective"))
    if isinstance(raw, str) and len(columns) > 1:
        raw = [raw, *columns[1:]]
    names = raw if isinstance(raw, list) else ([raw] if isinstance(raw, str) else [])
    names = [str(name) for name in names]
    return [names[i] if i < len(names) else column for i, column in enumerate(columns)]


def _read_trials(path: Path, summary: dict[str, Any]) -> dict[str, Any]:
    try:
        with path.open(newline="", encoding="utf-8") as stream:
            rows = list(csv.DictReader(stream))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise InputError("--tuned", f"{path}: cannot read ({error})") from None
    if not rows:
        return {}
    header = list(rows[0])
    if "objective" in header:  # rafnn tune
        value_columns = [c for c in ("objective", "torque_total_variation_objective") if c in header]
    elif "value" in header:  # optuna, single objective
        value_columns = ["value"]
    else:
        value_columns = sorted(
            (c for c in header if c.startswith("values_") and c.removeprefix("values_").isdigit()),
            key=lambda c: int(c.removeprefix("values_")),
        )
    if not value_columns:
        raise InputError("--tuned", f"{path}: no 'value' or 'values_<i>' column (columns: {', '.join(header)})")
    complete = [row for row in rows if row.get("state", "COMPLETE").upper() == "COMPLETE"]
    numbers, values = [], []
    parameter_columns = [c for c in header if c.startswith(("params_", "param."))]

    def parameter_name(column: str) -> str:
        return column.removeprefix("params_").removeprefix("param.")

    parameters: dict[str, list[float]] = {parameter_name(c): [] for c in parameter_columns}
    for index, row in enumerate(complete):
        objective = [_number(row.get(column, "")) for column in value_columns]
        if any(value is None for value in objective):
            continue
        numbers.append(_number(row.get("number", "")) or float(index))
        values.append(objective)
        for column in parameter_columns:
            value = _number(row.get(column, ""))
            parameters[parameter_name(column)].append(math.nan if value is None else value)
    numeric = {name: items for name, items in parameters.items() if any(math.isfinite(v) for v in items)}
    return {
        "numbers": numbers,
        "values": values,
        "objectives": _objective_names(summary, value_columns),
        "minimise": _directions(summary, len(value_columns)),
        "parameters": numeric,
    }


def _best_gains(folder: Path, summary: dict[str, Any]) -> GainSet | None:
    files = summary.get("files")
    named = summary.get("best_gains") or (files.get("best_gains") if isinstance(files, dict) else None)
    candidates = [folder / Path(named).name] if isinstance(named, str) else sorted(folder.glob("*.toml"))
    for path in candidates:
        if not path.is_file():
            raise InputError("--tuned", f"best gain file {path} not found")
        controller = load_toml(path).get("controller")
        if isinstance(controller, str):
            return load_gain_set(controller, str(path))
    return None


def read_tuning_folder(value: str | Path) -> TuningStudy:
    """A study folder, or its ``summary.json`` / ``trials.csv`` file."""
    path = Path(value)
    if not path.exists():
        raise InputError("--tuned", f"{value} not found (a `rafnn tune` output folder, or its summary.json)")
    if path.is_dir() and not (path / SUMMARY_FILE).is_file() and not (path / TRIALS_FILE).is_file():
        # `rafnn tune --out DIR` writes DIR/<controller>/: take the one controller folder
        studies = sorted(child for child in path.iterdir() if (child / SUMMARY_FILE).is_file())
        if len(studies) > 1:
            names = ", ".join(str(child) for child in studies)
            raise InputError("--tuned", f"{value} holds several studies ({names}): name one")
        if studies:
            path = studies[0]
    folder = path if path.is_dir() else path.parent
    summary_path = folder / SUMMARY_FILE if path.is_dir() or path.suffix == ".csv" else path
    trials_path = path if path.suffix == ".csv" else folder / TRIALS_FILE
    if not summary_path.is_file() and not trials_path.is_file():
        raise InputError("--tuned", f"{value}: neither {SUMMARY_FILE} nor {TRIALS_FILE} found")
    summary: dict[str, Any] = {}
    if summary_path.is_file():
        try:
            loaded = json.loads(summary_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise InputError("--tuned", f"{summary_path}: not valid JSON ({error})") from None
        if not isinstance(loaded, dict):
            raise InputError("--tuned", f"{summary_path}: must hold a JSON object")
        summary = loaded
    trials = _read_trials(trials_path, summary) if trials_path.is_file() else {}
    return TuningStudy(folder=folder, summary=summary, best_gains=_best_gains(folder, summary), **trials)
