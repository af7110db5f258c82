"""Where a study lives (journal file, SQLite, PostgreSQL) and the lock that keeps trial counts exact."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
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


def open_storage(spec: StorageSpec) -> optuna.storages.BaseStorage:
    """Open (create) the storage; an unreachable database is an :class:`InputError`, fast."""
    import optuna
    from optuna.storages.journal import JournalFileBackend

    if spec.kind == "journal":
        path = Path(spec.url)
        _make_folder(path.parent)
        lock = _FlockJournalLock(path.with_name(path.name + ".write.lock"))
        return optuna.storages.JournalStorage(JournalFileBackend(str(path), lock_obj=lock))  # type: ignore[arg-type]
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
