"""Drawn figures kept by the hash of what they draw, so a report of the same runs redraws nothing.

A figure's key is the sha256 of the figure code's version (the source of
:mod:`rafnn_cli.report.figures`, rafnn's and matplotlib's versions) and the call — the figure
function's name and every argument, the arrays drawn included, hashed by what they hold (a
numpy scalar as the Python number it is, every NaN alike, a dataclass by its class and fields),
so a result read back from a cache keys like the one just computed. Same key, same SVG bytes (the
figures are deterministic), so a figure found under its key is the one that would be drawn.
A different run, style, zoom or figure code gives another key: a stale figure is never shown.

One file per figure, ``<cache>/<key>.json``: ``{"format", "key", "sha256", "svg"}``. A file is
used only when it parses, names its key and its SVG matches its sha256; anything else is drawn
again and the file rewritten (atomically). Nothing here deletes a file.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from rafnn_cli._kept_json import KeptJson, text_sha256

CACHE_FORMAT = "rafnn.figure/1"


@functools.cache
def code_version() -> str:
    """What a figure's bytes depend on besides its arguments: the figure code and matplotlib."""
    from rafnn_cli import __version__
    from rafnn_cli.report import figures

    try:
        matplotlib_version = version("matplotlib")
    except PackageNotFoundError:  # pragma: no cover - matplotlib is a dependency
        matplotlib_version = "unknown"
    source = hashlib.sha256(Path(figures.__file__).read_bytes()).hexdigest()
    return f"{CACHE_FORMAT} rafnn {__version__} matplotlib {matplotlib_version} figures.py {source}"


def _feed(digest: Any, value: Any) -> None:
    """Hash ``value`` into ``digest`` by what it holds, each part tagged and sized (not pickled:
    pickle's bytes depend on which equal objects are shared)."""

    def part(tag: str, data: bytes) -> None:
        digest.update(f"{tag}:{len(data)}:".encode())
        digest.update(data)

    if isinstance(value, np.ndarray):
        part("ndarray", f"{value.dtype.str}{value.shape}".encode())
        digest.update(np.ascontiguousarray(value).tobytes())
        return
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool) or value is None:
        part("const", repr(value).encode())
    elif isinstance(value, int):
        part("int", str(value).encode())
    elif isinstance(value, float):
        part("float", b"nan" if math.isnan(value) else float.hex(value).encode())
    elif isinstance(value, str):
        part("str", value.encode("utf-8"))
    elif isinstance(value, bytes):
        part("bytes", value)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = dataclasses.fields(value)
        part("dataclass", f"{type(value).__qualname__}/{len(fields)}".encode())
        for item in fields:
            part("field", item.name.encode())
            _feed(digest, getattr(value, item.name))
    elif isinstance(value, list | tuple):
        part("sequence", str(len(value)).encode())
        for item in value:
            _feed(digest, item)
    elif isinstance(value, dict):
        part("dict", str(len(value)).encode())
        for key, item in value.items():
            _feed(digest, key)
            _feed(digest, item)
    else:
        raise TypeError(f"cannot key a figure argument of type {type(value).__name__}")


def figure_key(name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> str:
    """The sha256 of the figure code's version and the call ``figures.<name>(*args, **kwargs)``."""
    digest = hashlib.sha256(code_version().encode())
    _feed(digest, (name, args, dict(sorted(kwargs.items()))))
    return digest.hexdigest()


_KEPT = KeptJson(CACHE_FORMAT, key_field="key", body_field="svg", body_type=str, digest=text_sha256, ensure_ascii=False)


def cache_file(cache: Path, key: str) -> Path:
    return cache / f"{key}.json"


def read_figure(cache: Path, key: str) -> str | None:
    """The SVG kept under ``key``, or None when there is none or the file does not verify."""
    svg: str | None = _KEPT.read(cache_file(cache, key), key)
    return svg


def write_figure(cache: Path, key: str, svg: str) -> None:
    """Keep ``svg`` under ``key`` (written to a temporary name, then renamed)."""
    _KEPT.write(cache_file(cache, key), key, svg)
