"""Search spaces as data: which gains ``rafnn tune`` varies, over which ranges, around which gain set.

A search space (``data/search-spaces/<controller>.toml``) names the controller, the gain set it
is centred on (``base``, default ``default``) and one ``[parameters.<name>]`` table per searched
number::

    controller = "rafnn"
    base = "default"

    [parameters.k_W]
    key = "adaptation.weight_rate"   # dotted path into the gain table; "key[i]" is entry i
    scale = true                      # the sampled value multiplies the base value
    low = 0.1
    high = 10.0
    log = true

How a sampled value ``x`` sets the gain at ``key``:

* ``scale = true``: gain = x × base (a vector: every entry, so its shape is kept). The default
  trial has x = 1.
* ``scale = false`` (the default): gain = x. A vector without ``[i]`` gets x in every entry, which
  needs a base whose entries are all equal (else use ``scale`` or ``[i]``). The default trial has
  x = the base value.

A key ``name[*]`` is one parameter per entry of the base's vector (the base gain set's robot
decides how many), named ``<name>1``, ``<name>2``, …: ``[parameters.K_p] key = "proportional[*]"``
is K_p1 … K_pn, each set at ``proportional[i]``.

Every range must hold its default value (so the base gain set is a point of the space, enqueued
as the first trial), ``low < high``, ``low > 0`` when ``log``. Gains at each range's ends are
checked by the controller's own validation when the space is loaded, so a sampled gain set is
always one ``simulate --gains`` accepts. Every error names the file and the key.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rafnn_cli._resources import resource_dir
from rafnn_cli._tables import Table, read_table
from rafnn_cli._toml import load_toml
from rafnn_cli.config import GainSet, _display, _looks_like_path, load_gain_set
from rafnn_cli.errors import InputError

_KEY_PATTERN = re.compile(r"^(?P<path>[A-Za-z_][\w.]*?)(?:\[(?P<index>\d+|\*)\])?$")
EVERY_ENTRY = "*"


@dataclass(frozen=True)
class Parameter:
    """One searched number: its name in the study, the gain it sets and its range."""

    name: str
    key: str  # as written: "adaptation.weight_rate" or "proportional[0]"
    path: tuple[str, ...]
    index: int | None
    scale: bool
    low: float
    high: float
    log: bool
    default: float  # the value that reproduces the base gain set


@dataclass(frozen=True)
class SearchSpace:
    """A validated search space: the controller, the base gain set and the parameters in file order."""

    controller: str
    source: str
    base: GainSet
    parameters: tuple[Parameter, ...]

    @property
    def default_params(self) -> dict[str, float]:
        """The point of the space that is the base gain set (the first trial of every study)."""
        return {p.name: p.default for p in self.parameters}

    def gain_table(self, params: Mapping[str, float]) -> dict[str, Any]:
        """The base gain table with each parameter's sampled value set."""
        table = copy.deepcopy(dict(self.base.table))
        for parameter in self.parameters:
            _set_value(table, parameter, float(params[parameter.name]))
        return table

    def gain_set(self, params: Mapping[str, float], name: str = "tuned") -> GainSet:
        source = f"{self.source} (trial gains)"
        return GainSet(controller=self.controller, name=name, source=source, table=self.gain_table(params))

    def fingerprint(self) -> str:
        """A hash of everything that defines the space: its parameters and the base gains."""
        document = {
            "controller": self.controller,
            "base": self.base.table,
            "parameters": [asdict(p) for p in self.parameters],
        }
        return hashlib.sha256(json.dumps(document, sort_keys=True, default=str).encode()).hexdigest()[:16]


def search_space_folder() -> Path:
    return resource_dir("data") / "search-spaces"


def search_space_folders() -> list[Path]:
    """rafnn's search spaces, then those each installed plug-in ships (in name order)."""
    from rafnn_cli import controllers

    shipped = (controllers.shipped_folder(name, "search_spaces") for name in controllers.plugins())
    return [search_space_folder(), *(folder for folder in shipped if folder is not None)]


def search_space_path(value: str) -> Path:
    """A space by name (``data/search-spaces/<value>.toml``, or a plug-in's own) or a path."""
    if _looks_like_path(value):
        path = Path(value)
        if not path.is_file():
            raise InputError("--space", f"search-space file {value!r} not found")
        return path
    folders = search_space_folders()
    found = next((folder / f"{value}.toml" for folder in folders if (folder / f"{value}.toml").is_file()), None)
    if found is None:
        known = sorted({p.stem for folder in folders for p in folder.glob("*.toml")})
        raise InputError("--space", f"unknown search space {value!r} (known: {', '.join(known) or 'none'})")
    return found


def space_controller(value: str) -> str:
    """The controller a search-space file or name is for (without validating the rest)."""
    path = search_space_path(value)
    named = load_toml(path).get("controller")
    if not isinstance(named, str):
        raise InputError(f"{_display(path)}: controller", "missing (a search space names its controller)")
    return named


class ParameterTable(Table, frozen=True, kw_only=True):
    """One ``[parameters.<name>]``: the gain it sets (a dotted key, ``key[i]`` for entry i) and its range."""

    key: str
    scale: bool = False  # the sampled value multiplies the base value
    low: float
    high: float
    log: bool = False


class SearchSpaceFile(Table, frozen=True, kw_only=True):
    """A search-space file: its controller, the gain set it is centred on and its parameters."""

    controller: str
    description: str = ""
    base: str = "default"
    parameters: dict[str, ParameterTable]  # in file order


def load_search_space(value: str, base_set: str | None = None) -> SearchSpace:
    """Load and validate a search space (see the module docstring for the rules); ``base_set``
    (a gain-set name or file) centres it on another gain set than the file's ``base``."""
    from rafnn_cli.runner import build_controller

    path = search_space_path(value)
    shipped = not _looks_like_path(value) and path.parent != search_space_folder()
    # a plug-in's own space is named by the plug-in, not by where pip put it
    source = f"{load_toml(path).get('controller')} plug-in: {path.name}" if shipped else _display(path)
    declared = read_table(load_toml(path), SearchSpaceFile, source)
    try:
        base = load_gain_set(declared.controller, base_set or declared.base)
    except InputError as error:
        raise InputError(f"{source}: base", error.reason) from None
    if base_set is not None:
        source = f"{source} from {base.name}"
    build_controller(base)
    if not declared.parameters:
        raise InputError(f"{source}: parameters", "no parameters (add a [parameters.<name>] table)")
    parameters = tuple(
        parameter
        for name, table in declared.parameters.items()
        for parameter in _parameters(table, name, base, f"{source}: parameters.{name}.")
    )
    space = SearchSpace(declared.controller, source, base, parameters)
    _check_range_ends(space)
    return space


def _parameters(table: ParameterTable, name: str, base: GainSet, where: str) -> list[Parameter]:
    """The parameter ``name``, or with ``key[*]`` one per entry of the base's vector."""
    match = _KEY_PATTERN.match(table.key)
    if match is None or match["index"] != EVERY_ENTRY:
        return [_parameter(table, name, base, where)]
    path = tuple(match["path"].split("."))
    vector = _base_value(where, table.key, path, None, base)
    if not isinstance(vector, list):
        raise InputError(f"{where}key", f"{table.key!r}: {match['path']} is not a list in {base.source}")
    return [
        _parameter(
            ParameterTable(
                key=f"{match['path']}[{i}]", scale=table.scale, low=table.low, high=table.high, log=table.log
            ),
            f"{name}{i + 1}",
            base,
            where,
        )
        for i in range(len(vector))
    ]


def robot_gain_set(controller: str, cases: Sequence[str]) -> str | None:
    """The gain set named after the cases' robot (``data/gains/<controller>/<robot>.toml``) when
    they share one that is not the paper's arm and it has one; None: the space's own ``base``."""
    from rafnn_cli.config import known_gain_sets, load_case
    from rafnn_cli.runner import robot_name

    robots = {robot_name(load_case(case)) for case in cases}
    if len(robots) != 1:
        return None
    (robot,) = robots
    return robot if robot != "paper-3link" and robot in known_gain_sets(controller) else None


def _parameter(table: ParameterTable, name: str, base: GainSet, where: str) -> Parameter:
    """The validated parameter ``name``; ``where`` (``file: parameters.<name>.``) prefixes its keys in messages."""
    key, low, high = table.key, table.low, table.high
    match = _KEY_PATTERN.match(key)
    if match is None:
        raise InputError(f"{where}key", f"{key!r} is not a dotted key (like adaptation.weight_rate or proportional[0])")
    path = tuple(match["path"].split("."))
    index = None if match["index"] is None else int(match["index"])
    if not low < high:
        raise InputError(f"{where}high", f"the range [{low:g}, {high:g}] is empty or inverted (need low < high)")
    if table.log and low <= 0:
        raise InputError(f"{where}low", f"a log range needs low > 0 (got {low:g})")
    base_value = _base_value(where, key, path, index, base)
    default = 1.0 if table.scale else _unscaled_default(where, base_value)
    if table.scale and _all_zero(base_value):
        raise InputError(f"{where}scale", f"the base value of {key} is 0, which no factor moves (use scale = false)")
    if not low <= default <= high:
        raise InputError(
            f"{where}low", f"the range [{low:g}, {high:g}] does not hold the default value {default:g} (the base gains)"
        )
    return Parameter(name, key, path, index, table.scale, low, high, table.log, default)


def _base_value(where: str, key: str, path: tuple[str, ...], index: int | None, base: GainSet) -> Any:
    """The number or list of numbers at ``path`` (entry ``index``) in the base gain table."""
    node: Any = base.table
    for depth, part in enumerate(path):
        if not isinstance(node, Mapping) or part not in node:
            within = ".".join(path[: depth + 1])
            raise InputError(f"{where}key", f"{key!r}: {within!r} is not a key of the gain set {base.source}")
        node = node[part]
    if index is not None:
        if not isinstance(node, list):
            raise InputError(f"{where}key", f"{key!r}: {'.'.join(path)} is not a list in {base.source}")
        if index >= len(node):
            raise InputError(f"{where}key", f"{key!r}: index {index} is past the {len(node)} entries in {base.source}")
        node = node[index]
    if _is_number(node) or (isinstance(node, list) and node and all(_is_number(v) for v in node)):
        return node
    raise InputError(f"{where}key", f"{key!r} is not a number or a list of numbers in {base.source}")


def _unscaled_default(where: str, base_value: Any) -> float:
    if isinstance(base_value, list):
        if len(set(base_value)) != 1:
            raise InputError(
                f"{where}key", "the base entries differ, so one value cannot reproduce them: use scale = true or key[i]"
            )
        return float(base_value[0])
    return float(base_value)


def _all_zero(value: Any) -> bool:
    return all(v == 0 for v in value) if isinstance(value, list) else value == 0


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _set_value(table: dict[str, Any], parameter: Parameter, value: float) -> None:
    node = table
    for part in parameter.path[:-1]:
        node = node[part]
    leaf = parameter.path[-1]
    current = node[leaf]
    if parameter.index is not None:
        entry = current[parameter.index]
        current[parameter.index] = value * entry if parameter.scale else value
    elif isinstance(current, list):
        node[leaf] = [value * v for v in current] if parameter.scale else [value] * len(current)
    else:
        node[leaf] = value * current if parameter.scale else value


def _check_range_ends(space: SearchSpace) -> None:
    """Each parameter at its low and its high end (others at default) must give valid gains."""
    from rafnn_cli.runner import build_controller

    for parameter in space.parameters:
        for end, value in (("low", parameter.low), ("high", parameter.high)):
            params = {**space.default_params, parameter.name: value}
            try:
                build_controller(space.gain_set(params))
            except InputError as error:
                raise InputError(
                    f"{space.source}: parameters.{parameter.name}.{end}",
                    f"at {value:g} the gains are invalid ({error.reason})",
                ) from None
