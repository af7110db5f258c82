"""Checked reading of TOML files: every error names the file, the key and the reason.

:func:`load_toml` parses a file. Configuration tables are declared (:mod:`rafnn_cli._tables`);
the hand-written :class:`TableReader` is left to the search-space reader (``tuning/space.py``).
A :class:`TableReader` wraps one (sub)table of a parsed TOML document. Its typed getters
validate as they read; :meth:`TableReader.finish` rejects keys nobody read, so a typo in a
configuration file is an error instead of a silently ignored value.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rafnn_cli.errors import InputError

_MISSING: Any = object()


def load_toml(path: Path) -> dict[str, Any]:
    """Parse ``path``; a missing, unreadable or malformed file is an :class:`InputError`."""
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise InputError(str(path), "file not found") from None
    except IsADirectoryError:
        raise InputError(str(path), "is a directory, not a TOML file") from None
    except OSError as error:
        raise InputError(str(path), f"cannot read ({error.strerror})") from None
    except tomllib.TOMLDecodeError as error:
        raise InputError(str(path), f"malformed TOML ({error})") from None
    except UnicodeDecodeError as error:
        raise InputError(str(path), f"not UTF-8 text (byte {error.start}: {error.reason})") from None


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class TableReader:
    """Typed, validated access to one TOML table; ``source`` is the file, ``prefix`` the path."""

    def __init__(self, data: Mapping[str, Any], source: str, prefix: str = "") -> None:
        self.data = data
        self.source = source
        self.prefix = prefix
        self._read: set[str] = set()

    def where(self, key: str) -> str:
        """``file: dotted.key`` for error messages."""
        return f"{self.source}: {self.prefix}{key}"

    def error(self, key: str, reason: str) -> InputError:
        return InputError(self.where(key), reason)

    def _get(self, key: str, default: Any) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise self.error(key, "missing")
        return default

    def _check_range(
        self,
        key: str,
        value: float,
        minimum: float | None,
        maximum: float | None,
        positive: bool,
    ) -> None:
        if not math.isfinite(value):
            raise self.error(key, f"must be a finite number (got {value})")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0 (got {value:g})")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be >= {minimum:g} (got {value:g})")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be <= {maximum:g} (got {value:g})")

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> float:
        """A finite float, optionally range-checked."""
        value = self._get(key, default)
        if not _is_number(value):
            raise self.error(key, f"must be a number (got {value!r})")
        value = float(value)
        self._check_range(key, value, minimum, maximum, positive)
        return value

    def flag(self, key: str, default: Any = _MISSING) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false (got {value!r})")
        return value

    def text(self, key: str, default: Any = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        value = self._get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string (got {value!r})")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)} (got {value!r})")
        return value

    def table(self, key: str, *, required: bool = False) -> TableReader:
        """A sub-table (empty when absent and not required)."""
        value = self._get(key, _MISSING if required else {})
        if not isinstance(value, Mapping):
            raise self.error(key, "must be a table")
        return TableReader(value, self.source, f"{self.prefix}{key}.")

    def finish(self) -> None:
        """Reject keys that were never read (typos, keys of another controller)."""
        unknown = sorted(set(self.data) - self._read)
        if unknown:
            raise self.error(unknown[0], "unknown key")
