"""What made a result: package versions, the git commit of the code, a hash of the configuration.

Every run log carries these (see ``runlog.py``), so a log says which code and which settings
produced it, and a stored log can be reused when the hash of the configuration that would
produce it again matches.

Nothing here imports the heavy packages it reports on: versions come from
``importlib.metadata``; the git commit costs at most one ``git`` process per checkout and
process (cached).
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
from collections.abc import Mapping
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

REPORTED_PACKAGES = (
    "rafnn",
    "numpy",
    "scipy",
    "numba",
    "polars",
    "mcap",
    "optuna",
    "jinja2",
    "matplotlib",
    "typer",
)
NOT_INSTALLED = "not installed"
_GIT_TIMEOUT = 5.0  # [s]
_PACKAGE_DIRECTORY = Path(__file__).resolve().parent


def package_versions() -> dict[str, str]:
    """Installed version of each package in :data:`REPORTED_PACKAGES`, plus ``python``.

    A package that is not installed (e.g. ``rafnn`` run from a checkout through ``PYTHONPATH``)
    reports ``"not installed"``. The answer is cached: versions do not change within a process.
    """
    return dict(_cached_package_versions())


@lru_cache(maxsize=1)
def _cached_package_versions() -> tuple[tuple[str, str], ...]:
    versions = [(name, _installed_version(name)) for name in REPORTED_PACKAGES]
    versions.append(("python", platform.python_version()))
    return tuple(versions)


def _installed_version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return NOT_INSTALLED


def git_commit(start: Path | None = None) -> str | None:
    """HEAD of the git checkout holding ``start`` (default: this package's source), or None.

    The full 40-hex commit, with ``-dirty`` appended when tracked files are modified. None when
    ``start`` is not in a git checkout, git is missing or fails — never raises. The default start
    is the package directory, so the answer describes the code that runs, not the working
    directory; an installed copy (under ``site-packages``) has no commit. One ``git`` process per
    directory and process: the answer is cached.
    """
    directory = (start if start is not None else _PACKAGE_DIRECTORY).resolve()
    if start is None and "site-packages" in directory.parts:
        return None
    return _cached_git_commit(directory)


@lru_cache(maxsize=16)
def _cached_git_commit(directory: Path) -> str | None:
    # `describe --always --exclude=*` ignores every tag, so it prints the bare commit; one
    # process answers both "which commit" and "is the tree modified".
    command = ["git", "-C", str(directory), "describe", "--always", "--dirty", "--abbrev=40", "--exclude=*"]
    try:
        completed = subprocess.run(command, capture_output=True, text=True, timeout=_GIT_TIMEOUT, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    answer = completed.stdout.strip()
    if completed.returncode != 0 or not answer:
        return None
    return answer


def config_hash(value: Any) -> str:
    """sha256 (hex) of the canonical JSON of ``value``, a nested structure of plain data.

    Canonical: mapping keys sorted, no whitespace, tuples as lists, floats written with
    ``repr`` (shortest round-trip form, so the hash is stable across runs and platforms;
    ``1`` and ``1.0`` differ, ``nan``/``inf`` are written ``NaN``/``Infinity``). Accepted leaves: str, int, float,
    bool, None, numpy scalars and arrays (via ``tolist``), and paths (as strings). Mapping keys
    must be strings. Anything else raises ``TypeError``.
    """
    text = json.dumps(canonical_data(value), sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def canonical_data(value: Any) -> Any:
    """``value`` reduced to dicts, lists, str, int, float, bool and None (see :func:`config_hash`)."""
    if value is None or isinstance(value, str | bool | int | float):
        return value
    if isinstance(value, Mapping):
        return {_canonical_key(key): canonical_data(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [canonical_data(item) for item in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        return canonical_data(value.tolist())
    raise TypeError(f"config_hash: cannot hash a value of type {type(value).__name__}: {value!r}")


def _canonical_key(key: Any) -> str:
    if not isinstance(key, str):
        raise TypeError(f"config_hash: mapping keys must be strings, got {key!r}")
    return key
