"""Checked reading of TOML files: every error names the file and the reason.

:func:`load_toml` parses a file; what its tables may hold is declared once per table
(:mod:`rafnn_cli._tables`), which also rejects unknown keys, so a typo in a configuration file is
an error instead of a silently ignored value.
"""

from __future__ import annotations

import tomllib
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
