"""The run store: one MCAP log per configuration, found by its hash, never replaced by another.

Layout under a root folder (``--runs``, default ``runs/``)::

    runs/<case>/<controller>/<hash16>.mcap      one log per configuration (hash16: the first 16
                                                hex digits of its configuration hash)
    runs/<case>/<controller>/<hash16>-1.mcap    a fresh log written beside a damaged one
    runs/<case>/<controller>/latest.json        which log the last command made or reused there

A log's identity is the sha256 of everything that determines its numbers (``RunRequest.
configuration`` in ``runner.py``), stored in full in its ``rafnn.run`` metadata. Lookup checks
that full hash and verifies the file (CRCs, summary) before it is reused. A damaged log is
reported, never reused and never removed: the fresh log goes beside it under the next free
name. Publishing is a hard link of a complete temporary file, which fails rather than replaces,
so two processes never tear or clobber a file: with the same configuration the second finds the
first's log (identical bytes, the runs are deterministic) and uses it. Only :func:`prune`
deletes, and only the logs it is given. ``latest.json`` is a small JSON pointer (not a
symbolic link, so a copied store keeps it); writing it atomically makes the last writer win.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from rafnn_cli._atomic import NotWritable, link_into_place, write_temporary, write_text
from rafnn_cli._names import checked_name
from rafnn_cli.errors import InputError

HASH_DIGITS = 16
LATEST_FILE = "latest.json"
LATEST_FORMAT = "rafnn.runs-latest/1"
MAX_BESIDE = 100  # fresh logs beside damaged ones before the store gives up on a configuration
Warn = Callable[[str], None]


def verify_log(path: Path) -> dict[str, Any]:
    """The ``rafnn.run`` metadata of ``path`` after checking it end to end (every CRC, the summary).

    A damaged or truncated file raises :class:`InputError` naming it and what is damaged.
    """
    from rafnn_cli.logs.runlog import read_log_metadata  # verifies the whole file first

    return read_log_metadata(path)


@dataclass(frozen=True)
class StoredLog:
    """One ``*.mcap`` of the store as :func:`list_logs` sees it; ``damage`` None when it verified."""

    path: Path
    case: str
    controller: str
    config_hash: str | None
    metadata: dict[str, Any]
    size: int
    modified: float
    latest: bool
    damage: str | None

    @property
    def status(self) -> str:
        return "damaged" if self.damage else str(self.metadata.get("status", "unknown"))


def log_folder(root: Path, case: str, controller: str) -> Path:
    """``root/<case>/<controller>``, the names checked so that no path leaves ``root``."""
    return root / checked_name(case, "case.name", "case name") / checked_name(controller, "controller", "controller")


def _names(digest: str) -> Iterable[str]:
    """The file names a log of ``digest`` may have, in the order they are taken."""
    stem = digest[:HASH_DIGITS]
    yield f"{stem}.mcap"
    for index in range(1, MAX_BESIDE + 1):
        yield f"{stem}-{index}.mcap"


def _existing(folder: Path, digest: str) -> list[Path]:
    """The names of :func:`_names` that ``folder`` holds, in that order (one directory read)."""
    try:
        present = set(os.listdir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return []
    return [folder / name for name in _names(digest) if name in present]


def _describe(path: Path, digest: str) -> tuple[dict[str, Any] | None, str | None]:
    """(metadata, None) when ``path`` verifies and holds ``digest``; (None, why not) otherwise."""
    try:
        metadata = verify_log(path)
    except InputError as error:
        return None, f"damaged: {error.reason}"
    held = metadata.get("config_hash")
    if held != digest:
        return None, f"holds another configuration ({str(held)[:HASH_DIGITS]})"
    return metadata, None


@dataclass(frozen=True)
class Lookup:
    """What :func:`find_log` found: the verified log (or None) and the damaged files it passed."""

    path: Path | None
    metadata: dict[str, Any]
    passed_over: tuple[Path, ...]


def find_log(root: Path, case: str, controller: str, digest: str, warn: Warn | None = None) -> Lookup:
    """The verified log of configuration ``digest`` and its metadata (path None when there is none).

    Every damaged file met on the way is reported through ``warn`` and left as it is.
    """
    passed_over: list[Path] = []
    for path in _existing(log_folder(root, case, controller), digest):
        metadata, problem = _describe(path, digest)
        if metadata is not None:
            return Lookup(path, metadata, tuple(passed_over))
        if warn:
            warn(f"{path}: {problem}; not reused, kept as it is")
        passed_over.append(path)
    return Lookup(None, {}, tuple(passed_over))


def publish_log(
    root: Path,
    case: str,
    controller: str,
    digest: str,
    write: Callable[[IO[bytes]], object],
    *,
    replace: bool = False,
    warn: Warn | None = None,
    passed_over: Sequence[Path] = (),
) -> Path:
    """Write the log of configuration ``digest`` through ``write(stream)``; returns where it is.

    The file is complete before it gets its name. A name taken by a verified log of the same
    configuration: that log is kept and returned (``replace``: replaced by this one, which is the
    same configuration). A name taken by a damaged file or another configuration: reported,
    kept, and the next name ``<hash16>-<n>.mcap`` is tried. ``passed_over``: names a lookup
    already found damaged (not verified or reported again).
    """
    folder = log_folder(root, case, controller)
    temporary = write_temporary(folder / f"{digest[:HASH_DIGITS]}.mcap", write, where="--runs")
    try:
        for name in _names(digest):
            path = folder / name
            if link_into_place(temporary, path, where="--runs"):
                return path
            if path in passed_over:
                continue
            metadata, problem = _describe(path, digest)
            if metadata is not None:
                if replace:
                    _replace(temporary, path)
                return path
            if warn:
                warn(f"{path}: {problem}; kept as it is, the new log goes beside it")
        raise InputError("--runs", f"{folder}: {MAX_BESIDE} damaged logs of configuration {digest[:HASH_DIGITS]}")
    finally:
        temporary.unlink(missing_ok=True)


def _replace(temporary: Path, target: Path) -> None:
    try:
        os.replace(temporary, target)
    except OSError as error:
        raise InputError("--runs", f"cannot write {target} ({error.strerror or error})") from None


def mark_latest(root: Path, case: str, controller: str, path: Path, metadata: dict[str, Any]) -> None:
    """Point ``latest.json`` of ``case × controller`` at ``path`` (last writer wins; a folder
    that cannot be written keeps its pointer: reusing a read-only store's logs writes nothing)."""
    folder = log_folder(root, case, controller)
    pointer = {
        "format": LATEST_FORMAT,
        "log": path.name,
        "config_hash": metadata.get("config_hash"),
        "status": metadata.get("status"),
        "gain_set": metadata.get("gain_set"),
        "seed": metadata.get("seed"),
    }
    text = json.dumps(pointer, indent=1, sort_keys=True) + "\n"
    target = folder / LATEST_FILE
    try:
        if target.read_text(encoding="utf-8") == text:
            return  # already points there: a reused log costs no write (and no fsync)
    except (OSError, UnicodeDecodeError):
        pass  # none yet, or unreadable: write it
    try:
        write_text(target, text, where="--runs")
    except NotWritable:
        return  # a read-only store (an archive, a mount) keeps the pointer it has


def read_latest(folder: Path) -> str | None:
    """The file name ``latest.json`` in ``folder`` points at; None when there is no such file.

    A pointer that cannot be read, is not the JSON object :func:`mark_latest` writes, or names
    anything but a file in ``folder`` itself (``../x.mcap``, an absolute path, a link leading out
    of the folder) raises :class:`InputError` naming it.
    """
    pointer_path = folder / LATEST_FILE
    try:
        text = pointer_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise InputError(str(pointer_path), f"malformed: cannot be read ({reason})") from None
    try:
        pointer = json.loads(text)
    except ValueError as error:
        raise InputError(str(pointer_path), f"malformed: not JSON ({error})") from None
    name = pointer.get("log") if isinstance(pointer, dict) else None
    if not isinstance(name, str):
        raise InputError(str(pointer_path), "malformed: expected a JSON object with a string 'log'")
    target = folder / name
    if not name or name in (".", "..") or any(c in name for c in "/\\") or target.resolve().parent != folder.resolve():
        raise InputError(str(pointer_path), f"'log' may only name a file in its folder, got {name!r}")
    return name


def latest_name(folder: Path) -> str | None:
    """The file name ``latest.json`` in ``folder`` points at (None: none, malformed, or outside the folder)."""
    try:
        return read_latest(folder)
    except InputError:
        return None


def log_argument(path: Path) -> Path:
    """A log given on the command line: a file as it is, a store folder ``RUNS/<case>/<controller>`` as its latest."""
    if not path.is_dir():
        return path
    name = read_latest(path)
    if name is None:
        raise InputError(
            str(path), f"a folder without {LATEST_FILE}: give a log file, or a RUNS/<case>/<controller> folder"
        )
    return path / name


# --------------------------------------------------------------------------------------------- listing


def list_logs(root: Path) -> list[StoredLog]:
    """Every ``*.mcap`` under ``root`` (any depth), sorted by path, each verified (``damage`` says why not)."""
    if not root.is_dir():
        return []
    entries = []
    latest_by_folder: dict[Path, str | None] = {}
    for path in sorted(root.rglob("*.mcap")):
        if not path.is_file() or path.name.startswith("."):
            continue
        folder = path.parent
        if folder not in latest_by_folder:
            latest_by_folder[folder] = latest_name(folder)
        damage = None
        metadata: dict[str, Any] = {}
        try:
            metadata = verify_log(path)
        except InputError as error:
            damage = error.reason
        stat = path.stat()
        relative = path.relative_to(root).parts
        entries.append(
            StoredLog(
                path=path,
                case=str(metadata.get("case") or (relative[0] if len(relative) > 1 else "?")),
                controller=str(metadata.get("controller") or (relative[1] if len(relative) > 2 else "?")),
                config_hash=metadata.get("config_hash"),
                metadata=metadata,
                size=stat.st_size,
                modified=stat.st_mtime,
                latest=latest_by_folder[folder] == path.name,
                damage=damage,
            )
        )
    return entries


@dataclass(frozen=True)
class PruneSelection:
    """What ``rafnn runs --prune`` is told to delete; every given criterion must hold."""

    hashes: tuple[str, ...] = ()  # prefixes of configuration hashes (>= 8 hex digits)
    cases: tuple[str, ...] = ()
    controllers: tuple[str, ...] = ()
    not_latest: bool = False
    damaged: bool = False

    def check(self) -> None:
        if not (self.hashes or self.cases or self.controllers or self.not_latest or self.damaged):
            raise InputError("--prune", "say what to delete: --hash, --case, --controller, --not-latest or --damaged")
        for prefix in self.hashes:
            if len(prefix) < 8 or any(c not in "0123456789abcdef" for c in prefix):
                raise InputError("--hash", f"expected at least 8 lowercase hex digits of a hash, got {prefix!r}")

    def selects(self, log: StoredLog) -> bool:
        if self.hashes and not any(_hash_matches(log, prefix) for prefix in self.hashes):
            return False
        if self.cases and log.case not in self.cases:
            return False
        if self.controllers and log.controller not in self.controllers:
            return False
        if self.not_latest and log.latest:
            return False
        return not (self.damaged and log.damage is None)


def _hash_matches(log: StoredLog, prefix: str) -> bool:
    if log.config_hash:
        return log.config_hash.startswith(prefix)
    return log.path.name.startswith(prefix[:HASH_DIGITS])  # a damaged log: its name says its hash


def select_for_pruning(logs: Sequence[StoredLog], selection: PruneSelection) -> list[StoredLog]:
    selection.check()
    return [log for log in logs if selection.selects(log)]


def prune(logs: Sequence[StoredLog]) -> list[Path]:
    """Delete exactly ``logs`` (and a ``latest.json`` left pointing at one of them); what went."""
    removed = []
    for log in logs:
        try:
            log.path.unlink()
        except FileNotFoundError:
            continue
        except OSError as error:
            raise InputError(str(log.path), f"cannot delete ({error.strerror or error})") from None
        removed.append(log.path)
        if log.latest:
            (log.path.parent / LATEST_FILE).unlink(missing_ok=True)
    return removed
