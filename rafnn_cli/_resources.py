"""Where the shipped data lives: the checkout's top-level folders, or the installed wheel's copy.

In a checkout (or an editable install) ``data/``, ``pipelines/`` and ``templates/`` sit beside
the package; a wheel carries them inside the package as ``rafnn_cli/_shipped/<kind>/``.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
KINDS = ("data", "pipelines", "templates")


def resource_dir(kind: str) -> Path:
    """The folder of ``kind`` (one of :data:`KINDS`)."""
    if kind not in KINDS:
        raise ValueError(f"unknown resource kind {kind!r}")
    packaged = _PACKAGE_DIR / "_shipped" / kind
    if packaged.is_dir():
        return packaged
    return _PACKAGE_DIR.parent / kind
