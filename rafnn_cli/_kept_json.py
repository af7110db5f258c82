"""Small cache files that verify themselves: ``{"format", <key field>, "sha256", <body field>}``.

The metrics, figure and rate-study caches each keep one JSON document per key. A document is
used only when it parses, names this cache's format and the key asked for, its body has the
expected type and the body's sha256 (computed by the cache's own digest) matches; anything else
reads as "not kept", so the caller computes the value again and writes it back. Writes go
through :mod:`rafnn_cli._atomic` (temporary name, rename), not fsynced: a document torn by a power
loss does not verify, so it is computed again like a missing one. Nothing here deletes a file.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rafnn_cli._atomic import NotWritable, write_text


def text_sha256(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def compact_json_sha256(value: Any) -> str:
    """The sha256 of ``value`` as compact JSON (no spaces, keys in their order)."""
    return text_sha256(json.dumps(value, separators=(",", ":")))


def canonical_json_sha256(value: Any) -> str:
    """The sha256 of ``value`` as canonical JSON (sorted keys, no spaces, no NaN)."""
    return text_sha256(json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False))


@dataclass(frozen=True)
class KeptJson:
    """One kind of self-verifying cache document (see the module docstring)."""

    format: str
    key_field: str
    body_field: str
    body_type: type
    digest: Callable[[Any], str]
    indent: int | None = None
    ensure_ascii: bool = True

    def read(self, path: Path, key: str) -> Any | None:
        """The body kept in ``path`` under ``key``, or None when there is none or it does not verify."""
        try:
            document = json.loads(path.read_text(encoding="utf-8"))
            body = document[self.body_field]
            if document.get("format") != self.format or document.get(self.key_field) != key:
                return None
            if not isinstance(body, self.body_type) or self.digest(body) != document.get("sha256"):
                return None
            return body
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None

    def write(self, path: Path, key: str, body: Any, *, where: str = "--runs") -> None:
        """Keep ``body`` under ``key`` in ``path`` (atomically; ``where`` names it in an error).

        Where ``path`` cannot be written for want of permission (a read-only store), nothing is
        kept: the value is computed again the next time, as after any miss."""
        document = {"format": self.format, self.key_field: key, "sha256": self.digest(body), self.body_field: body}
        text = json.dumps(document, indent=self.indent, ensure_ascii=self.ensure_ascii)
        try:
            write_text(path, text + "\n", where=where, durable=False)  # a torn file does not verify
        except NotWritable:
            return
