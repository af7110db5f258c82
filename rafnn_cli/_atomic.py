"""Writing files so that nothing half written is ever seen: temporary name, fsync, rename.

Every artifact rafnn writes (logs, reports, metrics, baselines, tuning outputs, caches) goes
through here. The temporary file sits next to the target (same file system, so the rename is
atomic), is created with the usual ``0666 & ~umask`` permissions, and is removed on any error,
leaving an existing target untouched. An ``OSError`` becomes an :class:`InputError` naming
``where`` (the option or file the user can fix); one for want of permission or on a read-only
file system is a :class:`NotWritable`.

A writer killed by ``kill -9`` cannot remove its temporary file. The next write into the same
folder sweeps such leftovers: only names of this module's pattern (``.<name>.<pid>.<8 hex>.tmp``),
only when unmodified for :data:`STALE_AFTER` seconds, and only when no process of that pid runs
on this machine. Nothing else is ever removed.

``durable=False`` (the caches of :mod:`rafnn_cli._kept_json`, which verify themselves when read)
leaves out the two fsyncs, file and folder (~7 ms a file on a busy 2-core machine, ~0.5 s of a
fresh report's 76 cache files): the rename is still atomic, so no process ever sees a half-written
file; only a power loss could leave a torn or empty one, which its checksum rejects on the next
read, and the value is computed again. Everything a user keeps (logs, reports, baselines, tuning
outputs) stays durable.
"""

from __future__ import annotations

import errno
import functools
import os
import re
import secrets
import time
from collections.abc import Callable, Mapping
from contextlib import suppress
from pathlib import Path
from typing import IO

from rafnn_cli.errors import InputError

STALE_AFTER = 3600.0  # [s] a temporary file unmodified this long, of a process that is gone, is swept
_TEMPORARY_NAME = re.compile(r"^\..+\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp$")


def _process_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. PermissionError: it exists, under another user
        return True
    return True


def sweep_stale_temporaries(folder: Path, *, now: float | None = None) -> list[Path]:
    """Remove the stale temporary files of killed writers in ``folder`` (see the module docstring).

    Returns what was removed. Errors (a file vanishing, no permission) leave the file alone.
    """
    removed: list[Path] = []
    now = time.time() if now is None else now
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _TEMPORARY_NAME.match(entry.name)
        if match is None or int(match["pid"]) == os.getpid():
            continue
        try:
            if (
                not entry.is_file(follow_symlinks=False)
                or now - entry.stat(follow_symlinks=False).st_mtime < STALE_AFTER
            ):
                continue
            if _process_running(int(match["pid"])):
                continue
            os.unlink(entry.path)
        except OSError:
            continue
        removed.append(Path(entry.path))
    return removed


def _temporary_next_to(path: Path) -> tuple[Path, int]:
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temporaries(path.parent)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    return temporary, os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)


def _fsync_directory(directory: Path) -> None:
    with suppress(OSError):
        descriptor = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)


_NO_HARD_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK, errno.ENOSYS}


_READ_ONLY = {errno.EACCES, errno.EPERM, errno.EROFS}


class NotWritable(InputError):
    """``path`` cannot be written where it would go: no permission, or a read-only file system.
    A cache or a pointer that is only kept for speed may go without (it catches this); a file the
    command must write is bad input naming it."""


def _failure(where: str, path: Path, error: OSError) -> InputError:
    kind = NotWritable if error.errno in _READ_ONLY else InputError
    return kind(where, f"cannot write {path} ({error.strerror or error})")


def _write_bytes(stream: IO[bytes], content: bytes) -> None:
    stream.write(content)


def write_temporary(path: Path, write: Callable[[IO[bytes]], object], where: str, *, durable: bool = True) -> Path:
    """The complete (with ``durable``, fsynced) temporary file for ``path`` (the caller renames or removes it)."""
    try:
        temporary, descriptor = _temporary_next_to(path)
    except OSError as error:
        raise _failure(where, path, error) from None
    try:
        with os.fdopen(descriptor, "wb") as stream:
            write(stream)
            stream.flush()
            if durable:
                os.fsync(stream.fileno())
    except BaseException as error:
        with suppress(FileNotFoundError):
            os.unlink(temporary)
        if isinstance(error, OSError):
            raise _failure(where, path, error) from None
        raise
    return temporary


def write_atomically(
    path: Path, write: Callable[[IO[bytes]], object], *, where: str | None = None, durable: bool = True
) -> None:
    """Write ``path`` through ``write(stream)``; see the module docstring."""
    temporary = write_temporary(path, write, where or str(path), durable=durable)
    try:
        os.replace(temporary, path)
    except OSError as error:
        with suppress(FileNotFoundError):
            os.unlink(temporary)
        raise _failure(where or str(path), path, error) from None
    if durable:
        _fsync_directory(path.parent)


def link_into_place(temporary: Path, target: Path, *, where: str) -> bool:
    """Give the complete ``temporary`` also the name ``target``, unless ``target`` exists.

    True when ``target`` now holds ``temporary``'s content; False when a file of that name already
    existed (it is left untouched: the caller looks at it). The caller removes ``temporary``.
    Publishing is atomic: a hard link, which fails rather than replaces. On a file system without
    hard links the name is checked, then the file renamed (two writers racing for one name could
    both pass the check; the second then replaces the first's file).
    """
    try:
        os.link(temporary, target)
    except FileExistsError:
        return False
    except OSError as error:
        if error.errno not in _NO_HARD_LINKS:
            raise _failure(where, target, error) from None
        if target.exists():
            return False
        try:
            os.rename(temporary, target)
        except OSError as rename_error:
            raise _failure(where, target, rename_error) from None
    _fsync_directory(target.parent)
    return True


def write_new(path: Path, write: Callable[[IO[bytes]], object], *, where: str) -> bool:
    """Write ``path`` through ``write(stream)`` only if no file has that name; False if one had."""
    temporary = write_temporary(path, write, where)
    try:
        return link_into_place(temporary, path, where=where)
    finally:
        with suppress(FileNotFoundError):
            os.unlink(temporary)


def write_bytes(path: Path, data: bytes, *, where: str | None = None, durable: bool = True) -> None:
    write_atomically(path, lambda stream: stream.write(data), where=where, durable=durable)


def write_text(path: Path, text: str, *, where: str | None = None, durable: bool = True) -> None:
    write_bytes(path, text.encode("utf-8"), where=where, durable=durable)


def write_files(folder: Path, files: Mapping[str, bytes], *, where: str) -> None:
    """Several files of one artifact (e.g. a report): every temporary file is complete before any
    is renamed into place, so an error leaves the previous files as they were."""
    temporaries: list[tuple[Path, Path]] = []
    try:
        for name, content in files.items():
            target = folder / name
            temporaries.append(
                (write_temporary(target, functools.partial(_write_bytes, content=content), where), target)
            )
        for temporary, target in temporaries:
            os.replace(temporary, target)
    except OSError as error:
        raise InputError(where, f"cannot write to {folder} ({error.strerror or error})") from None
    finally:
        for temporary, _ in temporaries:
            temporary.unlink(missing_ok=True)
    _fsync_directory(folder)
