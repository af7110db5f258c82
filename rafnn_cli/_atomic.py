"""Writing files so that nothing half written is ever seen: temporary name, fsync, rename.

Every artifact rafnn writes (logs, reports, metrics, baselines, tuning outputs, caches) goes
through here. The temporary file sits next to the target (same file system, so the rename is
atomic), is created with the usual ``0666 & ~umask`` permissions, and is removed on any error,
leaving an existing target untouched. An ``OSError`` becomes an :class:`InputError` naming
``where`` (the option or file the user can fix).
"""

from __future__ import annotations

import functools
import os
import secrets
from collections.abc import Callable, Mapping
from contextlib import suppress
from pathlib import Path
from typing import IO

from rafnn_cli.errors import InputError


def _temporary_next_to(path: Path) -> tuple[Path, int]:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    return temporary, os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)


def _fsync_directory(directory: Path) -> None:
    with suppress(OSError):
        descriptor = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)


def _failure(where: str, path: Path, error: OSError) -> InputError:
    return InputError(where, f"cannot write {path} ({error.strerror or error})")


def _write_bytes(stream: IO[bytes], content: bytes) -> None:
    stream.write(content)


def _write_temporary(path: Path, write: Callable[[IO[bytes]], object], where: str) -> Path:
    """The complete, fsynced temporary file for ``path`` (the caller renames or removes it)."""
    try:
        temporary, descriptor = _temporary_next_to(path)
    except OSError as error:
        raise _failure(where, path, error) from None
    try:
        with os.fdopen(descriptor, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
    except BaseException as error:
        with suppress(FileNotFoundError):
            os.unlink(temporary)
        if isinstance(error, OSError):
            raise _failure(where, path, error) from None
        raise
    return temporary


def write_atomically(path: Path, write: Callable[[IO[bytes]], object], *, where: str | None = None) -> None:
    """Write ``path`` through ``write(stream)``; see the module docstring."""
    temporary = _write_temporary(path, write, where or str(path))
    try:
        os.replace(temporary, path)
    except OSError as error:
        with suppress(FileNotFoundError):
            os.unlink(temporary)
        raise _failure(where or str(path), path, error) from None
    _fsync_directory(path.parent)


def write_bytes(path: Path, data: bytes, *, where: str | None = None) -> None:
    write_atomically(path, lambda stream: stream.write(data), where=where)


def write_text(path: Path, text: str, *, where: str | None = None) -> None:
    write_bytes(path, text.encode("utf-8"), where=where)


def write_files(folder: Path, files: Mapping[str, bytes], *, where: str) -> None:
    """Several files of one artifact (e.g. a report): every temporary file is complete before any
    is renamed into place, so an error leaves the previous files as they were."""
    temporaries: list[tuple[Path, Path]] = []
    try:
        for name, content in files.items():
            target = folder / name
            temporaries.append(
                (_write_temporary(target, functools.partial(_write_bytes, content=content), where), target)
            )
        for temporary, target in temporaries:
            os.replace(temporary, target)
    except OSError as error:
        raise InputError(where, f"cannot write to {folder} ({error.strerror or error})") from None
    finally:
        for temporary, _ in temporaries:
            temporary.unlink(missing_ok=True)
    _fsync_directory(folder)
