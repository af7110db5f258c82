"""Names that become one component of a path (a case, a controller): checked once, here.

A name read from a file or an option may not climb out of the folder it is written under
(``../../etc``), hide itself or name a special entry (a leading ``.``), hold a separator
(``/``, ``\\``) or a control character, or exceed :data:`MAX_LENGTH` characters.
"""

from __future__ import annotations

from rafnn_cli.errors import InputError

MAX_LENGTH = 100


def checked_name(value: object, where: str, what: str = "name") -> str:
    """``value`` if it is a safe single path component, else an :class:`InputError` at ``where``."""
    if not isinstance(value, str) or not value.strip():
        raise InputError(where, f"{what} must be a non-empty string (got {value!r})")
    if (
        len(value) > MAX_LENGTH
        or value.startswith(".")
        or any(c in value for c in "/\\:")
        or any(ord(c) < 32 or ord(c) == 127 for c in value)
    ):
        raise InputError(
            where,
            f"{what} {value!r} cannot name a folder: no '/', '\\', ':', control characters or leading '.', "
            f"at most {MAX_LENGTH} characters",
        )
    return value
