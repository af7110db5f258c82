"""Controller plug-ins, found by name.

Built-in controllers are listed in :data:`BUILTIN`; third-party packages add their own under
the ``rafnn.controllers`` entry-point group (``name = "package.module:Class"``), with the gain
sets and search spaces they ship (:func:`shipped_folder`). Classes are
imported only when asked for, so ``rafnn --help`` stays light. The installed entry points are
scanned once per process (3 ms a scan; a tuning run builds a controller per trial):
the scan is cached (``_entry_points.cache_clear()`` forgets it).
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points
from pathlib import Path

from rafnn_cli.controllers.base import Controller
from rafnn_cli.errors import InputError

BUILTIN: dict[str, str] = {
    "rafnn": "rafnn_cli.controllers.rafnn:RafnnController",
    "nn": "rafnn_cli.controllers.nn:NnController",
    "pid": "rafnn_cli.controllers.pid:PidController",
}


def available() -> dict[str, str]:
    """Every controller name with the ``module:Class`` that implements it (a fresh dict)."""
    found = dict(BUILTIN)
    for name, value in _entry_points():
        found.setdefault(name, value)
    return found


@functools.cache
def _entry_points() -> tuple[tuple[str, str], ...]:
    return tuple((entry.name, entry.value) for entry in entry_points(group="rafnn.controllers"))


def controller_class(name: str) -> type[Controller]:
    """The class registered as ``name``; an unknown name is an :class:`InputError`."""
    registry = available()
    if name not in registry:
        raise InputError("--controller", f"unknown controller {name!r} (choose from {', '.join(registry)})")
    module_name, _, class_name = registry[name].partition(":")
    cls = _load(module_name, class_name)
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise InputError("--controller", f"{registry[name]} is not a rafnn Controller")
    return cls


def plugins() -> list[str]:
    """The installed plug-ins' names (not built in), sorted: what ``--controller all`` adds."""
    return sorted(name for name in available() if name not in BUILTIN)


def shipped_folder(name: str, kind: str) -> Path | None:
    """The folder of ``kind`` (``gain_sets`` or ``search_spaces``) that plug-in ``name`` ships,
    None for a built-in controller (whose files are rafnn's) or a plug-in that ships none."""
    if name in BUILTIN or name not in available():
        return None
    folder = getattr(controller_class(name), kind, None)
    return None if folder is None else Path(str(folder))


@functools.cache
def _load(module_name: str, class_name: str) -> object:
    return getattr(importlib.import_module(module_name), class_name)
