"""Declared TOML tables: one declaration per table gives its validation, defaults and messages.

A table is a frozen :class:`Table` (a msgspec ``Struct`` that rejects unknown keys) whose fields
carry their type, default and range together::

    class SensorTable(Table):
        position_noise: NonNegative = 0.0

:func:`read_table` validates a parsed TOML document (or one of its tables) against a
declaration and turns every failure into one :class:`~rafnn_cli.errors.InputError` whose
``where`` is ``file: dotted.key`` and whose reason is a short sentence: ``unknown key``,
``missing``, ``must be > 0 (got -1)``, ``must be a number (got 'x')``, ``must have 3 entries
(got 2)``. Every number anywhere in the table must be finite. A vector field marked
:class:`Entries` takes a single number for all its entries (``torque_limit = 300.0``) and has a
fixed count, or one that another field of its table gives (``centres``: one per ``rules``), or
one the reader is told (``Entries(per="$joints")``: ``read_table(..., sizes={"joints": 7})``,
e.g. one per joint of the case's robot); such a field's default of equal entries
(``(0.0, 0.0, 0.0)``) is that many of its entry.
A *joint vector* (``Entries(joints=True)``) is sized by the robot, which a table read before the
robot is known cannot say: it holds one number (every joint) or a list, and
:func:`joint_values` sizes it for an n-joint robot (one number → every joint, n numbers → as
given). A joint vector in groups (``groups``, or per another field: an FNN's inputs are
``[q, q̇, ...]``, each a group of n) also takes one number per group, or ``groups`` × n.
"""

from __future__ import annotations

import functools
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import Meta

from rafnn_cli.errors import InputError

T = TypeVar("T")

NonNegative = Annotated[float, Meta(ge=0)]
Positive = Annotated[float, Meta(gt=0)]
NonPositive = Annotated[float, Meta(le=0)]
SEED_MAX = 2**32 - 1
"""The largest seed: every seed (``--seed`` of each command, a pipeline's ``seed``) is 0 … 2³²−1,
what every random stream it feeds takes (NumPy's generators and Optuna's samplers)."""
Seed = Annotated[int, Meta(ge=0, le=SEED_MAX)]


class Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Base of every declared table: unknown keys are errors. A declaration says
    ``class X(Table, frozen=True, kw_only=True)``: msgspec passes both on, but mypy sees only
    what a class says itself (and keyword-only fields keep the file's order)."""


@dataclass(frozen=True, eq=False)
class Entries:
    """The number of entries of a vector field: ``count``, or the value of the field ``per``
    (mapped through ``counts`` when given, e.g. an input mode → its input count). ``per`` names
    a field of the same table, or with a dot one of another table (``fnn.rules``: from the top),
    or with a ``$`` a size the reader is given (``$joints``: ``read_table``'s ``sizes``);
    ``what`` says in messages what the entries are (``one per joint``)."""

    count: int = 0
    per: str = ""
    counts: Mapping[str, int] | None = None
    what: str = ""
    joints: bool = False
    """A joint vector: ``count`` (or ``per``) gives its number of groups (default 1), each one entry
    per joint; any length that some robot can take is valid when read (1, the groups, a multiple)."""

    def groups(self, siblings: Any, root: Any) -> int | None:
        """A joint vector's number of groups (1 unless ``count`` or ``per`` says); None when the
        field it depends on is not valid."""
        if not self.per and not self.count:
            return 1
        return self.resolve(siblings, root)

    def resolve(self, siblings: Any, root: Any, sizes: Mapping[str, int] | None = None) -> int | None:
        """The count, given the table's values and the whole document's (mappings or tables)
        and the reader's ``sizes``; None when the field it depends on is not valid (that field's
        own error is reported) or the size is not given."""
        if not self.per:
            return self.count
        if self.per.startswith("$"):
            return (sizes or {}).get(self.per[1:])
        value: Any = root if "." in self.per else siblings
        for part in self.per.split("."):
            value = value.get(part) if isinstance(value, Mapping) else getattr(value, part, None)
        if self.counts is not None:
            return self.counts.get(value) if isinstance(value, str) else None
        return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def read_table(
    data: Mapping[str, Any], model: type[T], source: str, prefix: str = "", sizes: Mapping[str, int] | None = None
) -> T:
    """``data`` validated against the declaration ``model``; ``source`` names the file and
    ``prefix`` (``"report."``) the table's place in it, for messages; ``sizes`` the counts of
    ``Entries(per="$name")`` fields."""
    plan = _plan(model)
    prepared = _broadcast(data, plan, data, sizes)
    _reject_non_finite(prepared, source, prefix)  # a single nan given to a vector is its entry [0]
    try:
        value = msgspec.convert(prepared, model)
    except msgspec.ValidationError as error:
        key, reason = _reason(str(error), prepared, model)
        raise InputError(f"{source}: {prefix}{key}", reason) from None
    _check_entries(value, plan, source, prefix, value, sizes)
    return value


def as_plain(value: Any) -> Any:
    """A declared table as plain TOML-like data (tables → dicts, tuples → lists)."""
    return _lists(msgspec.to_builtins(value))


def _lists(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _lists(entry) for key, entry in value.items()}
    if isinstance(value, list | tuple):
        return [_lists(entry) for entry in value]
    return value


# ------------------------------------------------------------------------------- the type walk


def _strip(annotation: Any) -> tuple[Any, tuple[Any, ...]]:
    """(the type without ``Annotated``, its metadata)."""
    if typing.get_origin(annotation) is Annotated:
        inner, *metadata = typing.get_args(annotation)
        stripped, more = _strip(inner)
        return stripped, (*metadata, *more)
    return annotation, ()


def _entries(annotation: Any) -> Entries | None:
    """The :class:`Entries` of a (possibly optional) vector field."""
    kind, metadata = _strip(annotation)
    if not metadata and _non_none(kind) is not kind:
        kind, metadata = _strip(_non_none(kind))
    return next((m for m in metadata if isinstance(m, Entries)), None)


@functools.cache
def _fields(model: Any) -> dict[str, Any]:
    """A declaration's field types (cached: a tuning study builds a controller per trial)."""
    return typing.get_type_hints(model, include_extras=True)


def _is_table(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, msgspec.Struct)


def _item_type(annotation: Any) -> Any:
    """The element type of a ``list[X]``, ``tuple[X, ...]`` or ``dict[str, X]`` (else None)."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (list, tuple) and args:
        return args[0]
    if origin is dict and len(args) == 2:
        return args[1]
    return None


def _non_none(annotation: Any) -> Any:
    """``X`` of ``X | None``."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(rest) == 1:
            return rest[0]
    return annotation


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class _Plan:
    """Where a declaration has work beyond msgspec's: a table's fields with an :class:`Entries`
    count or work inside (``fields``), or the entries of a list or dict (``items``)."""

    fields: tuple[tuple[str, Entries | None, _Plan | None], ...] = ()
    items: _Plan | None = None
    defaults: Mapping[str, Any] | None = None  # a table's fields' defaults (for sized fields' broadcast)


_PLANS: dict[Any, _Plan | None] = {}


def _plan(annotation: Any) -> _Plan | None:
    """The work a declaration needs (None: none), computed once per type."""
    if annotation not in _PLANS:
        _PLANS[annotation] = _new_plan(annotation)
    return _PLANS[annotation]


def _new_plan(annotation: Any) -> _Plan | None:
    kind = _non_none(_strip(annotation)[0])
    if _is_table(kind):
        fields = []
        for name, field in _fields(kind).items():
            entries, inner = _entries(field), _plan(field)
            if entries is not None or inner is not None:
                fields.append((name, entries, inner))
        defaults = {  # a table whose default is its own type's defaults: {} (its sized fields need the count)
            info.name: {} if _is_table(info.default_factory) else info.default for info in msgspec.structs.fields(kind)
        }
        return _Plan(fields=tuple(fields), defaults=defaults) if fields else None
    item = _item_type(kind)
    inner = _plan(item) if item is not None else None
    return _Plan(items=inner) if inner is not None else None


def _broadcast(data: Any, plan: _Plan | None, root: Any, sizes: Mapping[str, int] | None) -> Any:
    """``data`` with every single number given to a vector field repeated to its count, and
    the equal-entries default of a field sized by ``sizes`` given that count."""
    if plan is None:
        return data
    if plan.fields and isinstance(data, Mapping):
        out = dict(data)
        for name, entries, inner in plan.fields:
            if name not in out:
                default = (plan.defaults or {}).get(name)
                if inner is not None and default == {} and sizes:
                    filled = _broadcast({}, inner, root, sizes)
                    if filled:
                        out[name] = filled
                    continue
                default = _sized_default(entries, default, sizes)
                if default is not None:
                    out[name] = default
                continue
            value = out[name]
            if entries is not None and _is_number(value):
                value = [value] * (1 if entries.joints else entries.resolve(data, root, sizes) or 1)
            out[name] = _broadcast(value, inner, root, sizes)
        return out
    if plan.items is not None and isinstance(data, list):
        return [_broadcast(v, plan.items, root, sizes) for v in data]
    if plan.items is not None and isinstance(data, Mapping):
        return {k: _broadcast(v, plan.items, root, sizes) for k, v in data.items()}
    return data


def _sized_default(entries: Entries | None, default: Any, sizes: Mapping[str, int] | None) -> tuple[Any, ...] | None:
    """A ``$``-sized field's default of equal entries repeated to the given count (else None); a
    tuple, which the finite-number check passes by (a default may be inf: no torque limit)."""
    if entries is None or not entries.per.startswith("$") or not isinstance(default, tuple) or not default:
        return None
    count = entries.resolve({}, {}, sizes)
    if count is None or len(default) == count or any(entry != default[0] for entry in default):
        return None
    return (default[0],) * count


def _reject_non_finite(data: Any, source: str, where: str) -> None:
    if isinstance(data, Mapping):
        for key, value in data.items():
            _reject_non_finite(value, source, f"{where}{key}." if isinstance(value, Mapping) else f"{where}{key}")
    elif isinstance(data, list):
        base = where.removesuffix(".")
        for index, value in enumerate(data):
            inner = f"{base}[{index}]"
            _reject_non_finite(value, source, f"{inner}." if isinstance(value, Mapping) else inner)
    elif isinstance(data, float) and not math.isfinite(data):
        raise InputError(f"{source}: {where}", f"must be a finite number (got {data})")


def _check_entries(
    value: Any, plan: _Plan | None, source: str, where: str, root: Any, sizes: Mapping[str, int] | None
) -> None:
    """Every :class:`Entries` vector has its count (from the validated values)."""
    if plan is None:
        return
    if plan.fields and isinstance(value, msgspec.Struct):
        for name, entries, inner in plan.fields:
            entry = getattr(value, name)
            if entries is not None and entries.joints:
                _check_joint_vector(entry, entries.groups(value, root), f"{source}: {where}{name}")
                continue
            count = entries.resolve(value, root, sizes) if entries is not None else None
            if count is not None and entry is not None and len(entry) != count:
                what = f", {entries.what}" if entries is not None and entries.what else ""
                raise InputError(f"{source}: {where}{name}", f"must have {count} entries{what} (got {len(entry)})")
            _check_entries(entry, inner, source, f"{where}{name}.", root, sizes)
    elif plan.items is not None and isinstance(value, list | tuple):
        base = where.removesuffix(".")
        for index, entry in enumerate(value):
            _check_entries(entry, plan.items, source, f"{base}[{index}].", root, sizes)
    elif plan.items is not None and isinstance(value, Mapping):
        for key, entry in value.items():
            _check_entries(entry, plan.items, source, f"{where}{key}.", root, sizes)


def _check_joint_vector(entry: Any, groups: int | None, where: str) -> None:
    """A joint vector holds at least one entry, and one number, one per group or a whole number per group."""
    if entry is None or groups is None:
        return
    if not entry:
        raise InputError(where, "must not be empty")
    if len(entry) != 1 and len(entry) % groups:
        raise InputError(
            where, f"must have 1 entry, {groups} (one per group) or a multiple of {groups} (got {len(entry)})"
        )


def joint_values(values: Any, n_joints: int, groups: int = 1) -> tuple[float, ...] | None:
    """A joint vector sized for an ``n_joints`` robot: ``groups`` × ``n_joints`` entries, group-major
    (one number → every entry; one per group → that group's every joint; ``groups`` × n as given);
    None when ``values`` has any other length."""
    values = tuple(values) if isinstance(values, list | tuple) else (values,)
    if len(values) == 1:
        return values * (groups * n_joints)
    if len(values) == groups * n_joints:
        return values
    if len(values) == groups:
        return tuple(value for value in values for _ in range(n_joints))
    return None


def field_entries(model: Any, path: str) -> Entries | None:
    """The :class:`Entries` of the field at dotted ``path`` in declaration ``model`` (None: not a vector)."""
    annotation: Any = model
    for part in path.split("."):
        kind = _non_none(_strip(annotation)[0])
        if not _is_table(kind) or part not in _fields(kind):
            raise KeyError(path)
        annotation = _fields(kind)[part]
    return _entries(annotation)


def one_per_group(data: Mapping[str, Any], model: Any) -> dict[str, Any]:
    """``data`` (a plain table valid for ``model``) with every joint vector cut to one number per
    group (the first joint's): a table that every robot can take, whatever its number of joints."""
    return _one_per_group(data, _plan(model), data)


def _one_per_group(data: Any, plan: _Plan | None, root: Any) -> Any:
    if plan is None or not isinstance(data, Mapping) or not plan.fields:
        return data
    out = dict(data)
    for name, entries, inner in plan.fields:
        if name not in out:
            continue
        value = out[name]
        if entries is not None and entries.joints and isinstance(value, list | tuple) and value:
            groups = entries.groups(data, root) or 1
            step = max(1, len(value) // groups)
            value = [value[0]] if len(value) == 1 else list(value[::step][:groups])
        out[name] = _one_per_group(value, inner, root)
    return out


# ------------------------------------------------------------------------------- messages

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$")
_PART = re.compile(r"\.(?P<key>[^.\[]+)|\[(?P<index>\d+|\.\.\.)\]")
_BOUND = re.compile(r"^Expected `(?P<type>float|int)` (?P<op>>=|>|<=|<) (?P<bound>\S+)$")
_LENGTH = re.compile(r"^Expected `(?:array|str)` of length (?P<op>>=|<=)? ?(?P<bound>\d+)(?:, got \d+)?$")
_FIELD = re.compile(r"^Object (?P<what>missing required|contains unknown) field `(?P<name>[^`]+)`$")
_NAMES = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "object": "a table",
}


def _reason(message: str, data: Mapping[str, Any], model: Any) -> tuple[str, str]:
    """msgspec's ``Expected `float` > 0.0 - at `$.case.duration``` → (``case.duration``,
    ``must be > 0 (got -1)``), with the offending value looked up in ``data``."""
    match = _AT.match(message)
    assert match is not None
    what, path = match["what"], match["path"] or ""
    parts: list[str | int] = []
    annotation, value = model, data
    for part in _PART.finditer(path):
        key = part["key"] if part["key"] is not None else part["index"]
        if key == "...":  # a dict's key: msgspec does not say which, so find the bad entry
            key = _bad_key(value, _item_type(_non_none(_strip(annotation)[0])))
        elif part["index"] is not None:
            key = int(key)
        annotation, value = _step(annotation, value, key)
        parts.append(key)
    field = _FIELD.match(what)
    if field is not None:
        parts.append(field["name"])
        return _dotted(parts), "missing" if field["what"] == "missing required" else "unknown key"
    return _dotted(parts), _what(what, value, annotation)


def _step(annotation: Any, value: Any, key: str | int) -> tuple[Any, Any]:
    kind = _non_none(_strip(annotation)[0])
    inner = _fields(kind).get(str(key)) if _is_table(kind) else _item_type(kind)
    try:
        return inner, value[key]
    except (KeyError, IndexError, TypeError):
        return inner, None


def _bad_key(value: Any, item: Any) -> str:
    for key, entry in value.items() if isinstance(value, Mapping) else ():
        try:
            msgspec.convert(entry, item)
        except msgspec.ValidationError:
            return str(key)
    return "..."


def _dotted(parts: list[str | int]) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(parts))


def _exact_length(annotation: Any) -> int | None:
    """N of a field declared with ``Meta(min_length=N, max_length=N)``."""
    for meta in _strip(annotation)[1]:
        if isinstance(meta, Meta) and meta.min_length is not None and meta.min_length == meta.max_length:
            return meta.min_length
    return None


def _describe(annotation: Any, only_choices: bool = False) -> str:
    """``a number or one of continuous`` for ``Positive | Literal["continuous"]`` (``one of
    continuous`` with ``only_choices``)."""
    kind = _non_none(_strip(annotation)[0])
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        members = [m for m in typing.get_args(kind) if m is not type(None)]
        if only_choices:
            members = [m for m in members if typing.get_origin(_strip(m)[0]) is Literal]
        return " or ".join(_describe(member) for member in members)
    if typing.get_origin(kind) is Literal:
        return f"one of {', '.join(map(str, typing.get_args(kind)))}"
    if typing.get_origin(kind) in (tuple, list):
        items = typing.get_args(kind)
        fixed = typing.get_origin(kind) is tuple and Ellipsis not in items
        return f"a list of {len(items)} numbers" if fixed and all(i is float for i in items) else "a list"
    return _NAMES.get(getattr(kind, "__name__", ""), str(kind))


def _got(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value)


def _what(what: str, value: Any, annotation: Any) -> str:
    kind, _ = _strip(annotation)
    entries = _entries(annotation)
    bound = _BOUND.match(what)
    if bound is not None:
        limit = f"{float(bound['bound']):g}" if bound["type"] == "float" else bound["bound"]
        return f"must be {bound['op']} {limit} (got {_got(value)})"
    length = _LENGTH.match(what)
    if length is not None:
        got = len(value) if isinstance(value, list | tuple | str) else 0
        if length["op"] is None or _exact_length(annotation) is not None:
            return f"must have {length['bound']} entries (got {got})"
        if length["op"] == ">=" and length["bound"] == "1":
            return "must not be empty"
        least = "at least" if length["op"] == ">=" else "at most"
        return f"must have {least} {length['bound']} entries (got {got})"
    if what.startswith("Invalid enum value"):  # a string, not one of the choices
        return f"must be {_describe(kind, only_choices=True)} (got {value!r})"
    if re.match(r"^Expected `[^`]* \| [^`]*`, got", what):
        return f"must be {_describe(kind)} (got {value!r})"
    expected = re.match(r"^Expected `(?P<type>[^`]+)`", what)
    if expected is not None:
        name = expected["type"]
        if name == "array":
            if entries is not None:
                count = f"{entries.count} " if not entries.per and not entries.joints else ""
                what = f", {entries.what}" if entries.what else ""
                return f"must be a number or a list of {count}numbers{what} (got {value!r})"
            item = _non_none(_strip(_item_type(_non_none(kind)))[0])
            if _is_table(item):
                return "must be an array of tables ([[...]])"
            return f"must be a list (got {value!r})"
        if name == "object":
            return "must be a table"
        base = name.removesuffix(" | null")
        if base in _NAMES:
            return f"must be {_NAMES[base]} (got {value!r})"
    return what
