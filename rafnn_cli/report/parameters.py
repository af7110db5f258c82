"""The parameters side by side: every value the paper states against RAFNN's gain sets.

``data/paper-values.toml`` lists each parameter once, with the paper's value (or none, where the
paper is silent) and its source. Each gain set's value is read from its validated gain table
(``runner.build_controller``, so a key a file leaves out shows its model default), each plant
and case value from the robot or case file named; nothing in the table is typed twice.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rafnn_cli._resources import resource_dir
from rafnn_cli._toml import load_toml
from rafnn_cli.config import GainSet
from rafnn_cli.errors import InputError

PAPER_VALUES = "paper-values.toml"
NOT_STATED = "not stated"


@dataclass(frozen=True)
class ParameterRow:
    """One parameter: its symbol, the paper's value (text), one value per column, its source."""

    symbol: str
    key: str
    paper: str
    values: tuple[str, ...]
    differs: tuple[bool, ...]  # per column: the value is not the paper's (False where the paper is silent)
    source: str


def format_value(value: Any) -> str:
    """``6 ×3`` for equal entries (``0.5 ×3, 3.2 ×6`` for runs of them), ``100 / 110 / 100``
    otherwise; numbers in ``%g``; text as it is."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return f"{value:g}"
    if isinstance(value, list | tuple):
        texts = [format_value(v) for v in value]
        runs: list[list[Any]] = []  # consecutive equal entries: [text, count]
        for text in texts:
            if runs and runs[-1][0] == text:
                runs[-1][1] += 1
            else:
                runs.append([text, 1])
        if len(runs) < len(texts):  # some repeat: 0.5 ×3, 3.2 ×6, 20 ×3
            return ", ".join(f"{text} ×{count}" if count > 1 else text for text, count in runs)
        return " / ".join(texts)
    return str(value)


def _same(left: Any, right: Any) -> bool:
    if isinstance(left, list | tuple) and isinstance(right, list | tuple):
        return len(left) == len(right) and all(_same(a, b) for a, b in zip(left, right, strict=True))
    if isinstance(left, int | float) and isinstance(right, int | float):
        return math.isclose(float(left), float(right), rel_tol=1e-12, abs_tol=0.0)
    return bool(left == right)


def lookup(document: Any, key: str, where: str) -> Any:
    """``document`` at the dotted ``key`` (attributes of a struct, entries of a table, list
    indices); a missing part is an :class:`InputError` naming ``where`` and the key."""
    value = document
    for part in key.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list | tuple) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        elif hasattr(value, part):
            value = getattr(value, part)
        else:
            raise InputError(where, f"no value at {key!r}")
    return value


def _resource_file(name: str) -> Any:
    kind, _, rest = name.partition("/")
    return load_toml(resource_dir(kind) / rest)


def parameter_tables(gain_sets: Sequence[GainSet]) -> dict[str, Any]:
    """The controller table (the paper against each of ``gain_sets``) and the plant table."""
    from rafnn_cli import runner

    source = f"data/{PAPER_VALUES}"
    document = load_toml(resource_dir("data") / PAPER_VALUES)
    gains = [runner.build_controller(gain_set).gains for gain_set in gain_sets]
    controller_rows = []
    for index, entry in enumerate(document.get("gain", [])):
        where = f"{source}: gain[{index}]"
        values = [
            lookup(table, entry["key"], f"{gain_set.source}") for table, gain_set in zip(gains, gain_sets, strict=True)
        ]
        controller_rows.append(_row(entry, values, where))
    plant_rows = []
    for index, entry in enumerate(document.get("plant", [])):
        where = f"{source}: plant[{index}]"
        value = lookup(_resource_file(entry["file"]), entry["key"], entry["file"])
        row = _row(entry, [value], where)
        plant_rows.append({"row": row, "file": entry["file"]})
    return {
        "source": source,
        "gain_sets": [{"name": g.name, "source": g.source} for g in gain_sets],
        "controller": controller_rows,
        "plant": plant_rows,
    }


def _row(entry: dict[str, Any], values: Sequence[Any], where: str) -> ParameterRow:
    for name in ("symbol", "key", "source"):
        if not isinstance(entry.get(name), str):
            raise InputError(f"{where}.{name}", "missing (a text)")
    stated = "paper" in entry
    return ParameterRow(
        symbol=entry["symbol"],
        key=entry["key"],
        paper=str(entry.get("paper_text", format_value(entry["paper"]))) if stated else NOT_STATED,
        values=tuple(format_value(value) for value in values),
        differs=tuple(stated and not _same(value, entry["paper"]) for value in values),
        source=entry["source"],
    )
