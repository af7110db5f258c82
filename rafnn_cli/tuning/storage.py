"""Where a study lives (journal file, SQLite, PostgreSQL) and the lock that keeps trial counts exact."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rafnn_cli.errors import InputError

if TYPE_CHECKING:
    import optuna


STORAGE_ATTEMPTS = 5  # opening a fresh database races with other workers creating its tables
HEARTBEAT_GRACE = 30  # [s] ... and is failed as abandoned after this long without
HEARTBEAT_INTERVAL = 5  # [s] PostgreSQL / SQLite: a RUNNING trial's worker proves it is alive


@dataclass(frozen=True)
class StorageSpec:
    """Where the study lives: ``kind`` journal | sqlite | postgresql; ``shown`` hides passwords."""

    kind: str
    url: str  # the journal file path, or the database URL
    shown: str
    lock_path: Path | None  # the reservation lock beside a file storage

    @classmethod
    def parse(cls, value: str | None, out: Path) -> StorageSpec:
        if value is None:
            path = out / "optuna-journal.log"
            return cls("journal", str(path), str(path), path.with_name(path.name + ".lock"))
        if value.startswith(("postgresql://", "postgresql+", "postgres://")):
            url = _postgres_driver_url(value)
            return cls("postgresql", url, _hide_password(url), None)
        if value.startswith("sqlite:///"):
            path = Path(value.removeprefix("sqlite:///"))
            return cls("sqlite", value, value, path.with_name(path.name + ".lock"))
        if value.startswith("journal:") or value.endswith((".log", ".journal")):
            path = Path(value.removeprefix("journal:"))
            return cls("journal", str(path), str(path), path.with_name(path.name + ".lock"))
        raise InputError(
            "--storage",
            f"unsupported storage {_hide_password(value)!r} "
            "(use postgresql://..., sqlite:///FILE or a journal file *.log)",
        )


def _postgres_driver_url(url: str) -> str:
    """A plain postgresql:// URL with the installed driver named (SQLAlchemy 2.1 assumes psycopg 3)."""
    import importlib.util

    scheme, rest = url.split("://", 1)
    if scheme not in ("postgresql", "postgres"):
        return url
    driver = "psycopg" if importlib.util.find_spec("psycopg") else "psycopg2"
    return f"postgresql+{driver}://{rest}"


def _hide_password(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@")[-1] if "@" in url else url


class _FlockJournalLock:
    """The journal file's write lock: ``flock`` on a lock file, released by the kernel if we die."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle: Any = None

    def acquire(self) -> bool:
        self._handle = open(self.path, "a")  # noqa: SIM115 - held until release
        fcntl.flock(self._handle.fileno(), fcntl.LOCK_EX)
        return True

    def release(self) -> None:
        fcntl.flock(self._handle.fileno(), fcntl.LOCK_UN)
        self._handle.close()
        self._handle = None


SYNC_INTERVAL = 1.0  # [s] a journal's records are fsync'd at most this often while trials run, and at the end


def _trial_batched_backend(path: str, lock: _FlockJournalLock) -> Any:
    """A journal file whose appends are written at once but ``fsync``'d at trial boundaries, at
    most once per :data:`SYNC_INTERVAL`.

    Optuna's :class:`JournalFileBackend` fsyncs every record (~25 per trial: parameters, user
    attributes, intermediate values, state): a third of a study's time, and several ms each when
    the disk is shared. Here every record is still written to the file (``write`` + ``flush``,
    under the journal's lock, whole lines) before the call returns, so every process reads it
    back at once and a killed process (SIGKILL) loses nothing: the kernel holds the written
    pages. Only the ``fsync`` — what protects against a crash of the machine itself — is
    batched, by :func:`commit_storage`: a power cut may lose the last second of trials and
    leave a torn last line, which :func:`check_journal` names before anything appends to it.
    """
    import json

    from optuna.storages.journal import JournalFileBackend
    from optuna.storages.journal._file import get_lock_file

    class TrialBatchedJournalBackend(JournalFileBackend):
        unsynced = False
        synced_at = 0.0

        def append_logs(self, logs: list[dict[str, Any]]) -> None:
            with get_lock_file(self._lock):
                text = "\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n"
                with open(self._file_path, "ab") as handle:
                    handle.write(text.encode("utf-8"))
                    handle.flush()
            self.unsynced = True

        def sync(self, force: bool) -> None:
            now = time.monotonic()
            if self.unsynced and (force or now - self.synced_at >= SYNC_INTERVAL):
                with open(self._file_path, "rb") as handle:
                    os.fsync(handle.fileno())
                self.unsynced = False
                self.synced_at = now

    return TrialBatchedJournalBackend(path, lock_obj=lock)  # type: ignore[arg-type]


def commit_storage(storage: Any, force: bool = False) -> None:
    """Make the storage's records durable: a journal's batched ``fsync`` (due after
    :data:`SYNC_INTERVAL`, or now with ``force``); RDB storages commit every call themselves."""
    backend = getattr(storage, "_backend", None)
    sync = getattr(backend, "sync", None)
    if callable(sync):
        sync(force)


def check_journal(spec: StorageSpec) -> None:
    """Refuse, before any file is written or locked, a journal file that Optuna cannot read
    whole: not UTF-8 JSON records one per line, or a last record cut short (a write that never
    finished: appending to it would make the journal unreadable). The :class:`InputError` names
    the file and line, and says where the whole records end."""
    if spec.kind != "journal":
        return
    import json

    path = Path(spec.url)
    try:
        data = path.read_bytes()
    except (FileNotFoundError, NotADirectoryError):
        return  # a new journal (or a folder that cannot hold one, named by the writability check)
    except OSError as error:
        raise InputError(str(path), f"cannot read the tuning journal ({error.strerror or error})") from None
    offset = 0
    for number, line in enumerate(data.splitlines(keepends=True), 1):
        if not line.endswith(b"\n"):
            raise InputError(
                str(path),
                f"line {number}: the journal's last record is cut short (a write that did not finish); "
                f"the records before it end at byte {offset}: `truncate -s {offset}` a copy to resume from them",
            )
        try:
            record = json.loads(line)
        except ValueError:
            record = None
        if not isinstance(record, dict) or "op_code" not in record:
            raise InputError(str(path), f"line {number}: not a record of an Optuna journal (a damaged or foreign file)")
        offset += len(line)


def open_storage(spec: StorageSpec) -> optuna.storages.BaseStorage:
    """Open (create) the storage; an unreachable database is an :class:`InputError`, fast."""
    import optuna

    if spec.kind == "journal":
        path = Path(spec.url)
        _make_folder(path.parent)
        lock = _FlockJournalLock(path.with_name(path.name + ".write.lock"))
        return optuna.storages.JournalStorage(_trial_batched_backend(str(path), lock))
    engine_kwargs: dict[str, Any] = {}
    if spec.kind == "postgresql":
        engine_kwargs = {"connect_args": {"connect_timeout": 5}, "pool_pre_ping": True}
    else:
        _make_folder(Path(spec.url.removeprefix("sqlite:///")).parent)
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    for attempt in range(STORAGE_ATTEMPTS):
        try:
            return optuna.storages.RDBStorage(
                spec.url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=HEARTBEAT_INTERVAL,
                grace_period=HEARTBEAT_GRACE,
            )
        except (IntegrityError, ProgrammingError):  # another worker is creating the tables right now
            if attempt + 1 == STORAGE_ATTEMPTS:
                raise
            time.sleep(0.5 * (attempt + 1))
        except Exception as error:  # connection refused, bad auth, no database, no driver: at once
            reason = str(getattr(error, "orig", None) or error).strip().splitlines()
            first = reason[0] if reason else type(error).__name__
            raise InputError("--storage", f"cannot open {spec.shown}: {first}") from None
    raise AssertionError("unreachable")


def _make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError("--storage", f"cannot create the folder {folder} ({error.strerror or error})") from None


class ReservationLock:
    """Serialises "count the trials, then ask for one" across every worker of a study.

    File storages: ``flock`` on a lock file beside the storage (this machine's processes).
    PostgreSQL: a session advisory lock keyed by the study name (every machine). Either is
    released by the operating system or the server when its holder dies.
    """

    def __init__(self, spec: StorageSpec, study_name: str) -> None:
        self.spec = spec
        self.key = int.from_bytes(hashlib.sha256(f"rafnn-tune:{study_name}".encode()).digest()[:8], "big", signed=True)
        self._connection: Any = None
        self._handle: Any = None

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        if self.spec.kind == "postgresql":
            connection = self._postgres()
            from sqlalchemy import text

            connection.execute(text("SELECT pg_advisory_lock(:key)"), {"key": self.key})
            try:
                yield
            finally:
                connection.execute(text("SELECT pg_advisory_unlock(:key)"), {"key": self.key})
            return
        assert self.spec.lock_path is not None
        self.spec.lock_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.spec.lock_path, "a") as handle:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle.fileno(), fcntl.LOCK_UN)

    def _postgres(self) -> Any:
        if self._connection is None:
            from sqlalchemy import create_engine
            from sqlalchemy.pool import NullPool

            engine = create_engine(self.spec.url, poolclass=NullPool, connect_args={"connect_timeout": 5})
            self._connection = engine.connect().execution_options(isolation_level="AUTOCOMMIT")
        return self._connection

    def close(self) -> None:
        if self._connection is not None:
            self._connection.close()
            self._connection = None
