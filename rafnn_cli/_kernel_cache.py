"""Where numba keeps rafnn's compiled kernels: a directory named by a hash of the kernels' sources.

numba's on-disk cache checks only the stamp (mtime, size) of the file that defines a kernel, not
of the modules whose kernels it inlines or calls, nor of the constants it imports: after an
in-place upgrade (or an edit) of ``sim/arm.py`` the cached loop of ``sim/sampled.py`` would still
run the old plant. So rafnn points ``NUMBA_CACHE_DIR`` at
``<cache home>/rafnn/numba/<version>-<hash>``, the hash taken over every source file of the
subpackages that hold kernels and everything they compile in (:data:`KERNEL_PACKAGES`): any
change there is a directory no stale kernel lives in. Set before numba is imported (the package's
``__init__`` calls :func:`configure`); a ``NUMBA_CACHE_DIR`` the user chose is left alone.
Imports nothing heavy.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

KERNEL_PACKAGES = ("sim", "controllers")
"""The subpackages whose sources go into the hash: every numba kernel of rafnn and every module
a kernel imports from (layouts, signatures, specs) lives in them."""
_MARK = "RAFNN_NUMBA_CACHE_DIR"  # the directory rafnn chose, so a child process can tell it from a user's


def source_hash(package_root: Path) -> str:
    """sha256 (first 16 hex digits) over the relative path and bytes of every ``*.py`` of
    :data:`KERNEL_PACKAGES` under ``package_root`` (the ``rafnn_cli`` directory), in sorted order."""
    digest = hashlib.sha256()
    for package in KERNEL_PACKAGES:
        for path in sorted((package_root / package).rglob("*.py")):
            digest.update(path.relative_to(package_root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def cache_home() -> Path:
    """``$XDG_CACHE_HOME`` or ``~/.cache``."""
    configured = os.environ.get("XDG_CACHE_HOME")
    return Path(configured) if configured else Path.home() / ".cache"


def kernel_cache_dir(package_root: Path, version: str, home: Path | None = None) -> Path:
    """The directory of the kernels compiled from the sources under ``package_root``."""
    return (home or cache_home()) / "rafnn" / "numba" / f"{version}-{source_hash(package_root)}"


def configure(version: str) -> Path | None:
    """Point numba's cache at :func:`kernel_cache_dir` of this installation, unless the user set
    ``NUMBA_CACHE_DIR`` themselves (or the sources cannot be read: numba's default then). Returns
    the directory used, or None."""
    current = os.environ.get("NUMBA_CACHE_DIR")
    if current and current != os.environ.get(_MARK):
        return None  # the user's choice (an inherited value rafnn set is recomputed: sources may differ)
    try:
        directory = kernel_cache_dir(Path(__file__).parent, version)
    except OSError:
        return None
    os.environ["NUMBA_CACHE_DIR"] = os.environ[_MARK] = str(directory)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba imported before rafnn: its config read the environment already
        config.CACHE_DIR = str(directory)  # type: ignore[attr-defined]
    return directory
