"""``rafnn tune``: an Optuna search of a controller's gains, on one machine or many.

The pieces, in the order a tuning run uses them:

* :class:`TuneRequest`: what was asked (controller, search space, cases, objective, budget,
  storage, study), validated before anything is written.
* :class:`Objective`: a trial's gains → closed-loop runs of every case, in memory, through the
  same ``simulate`` and ``metrics`` functions as ``rafnn simulate`` / ``compare`` (no files).
  The run goes in 1-s segments (:func:`rafnn_cli.simulate.run_in_segments`); the running
  objective is reported after each, and a median pruner may stop the trial. A diverged run is
  recorded as PRUNED (FAIL with ``--multi-objective``) with its reason in user attributes.
* Storage (:class:`StorageSpec`): an Optuna journal file under ``--out`` (no server), an SQLite
  file, or PostgreSQL for many workers on many machines.
* The worker loop (:func:`run_worker`): reserve a trial under a lock shared by every worker of
  the study (a file lock, or a PostgreSQL advisory lock), run it, tell it. A worker asks for a
  new trial only while COMPLETE + RUNNING < ``--trials``, and waits while in-flight trials may
  still complete, so a study ends with exactly ``--trials`` complete trials, however many
  workers share it. RUNNING trials of dead workers are failed (same host: the process is gone;
  PostgreSQL: Optuna's heartbeat), so a killed run resumes cleanly.
* Outputs (:func:`write_outputs`): the best gain set as a TOML gain file, the trials as CSV and
  Parquet, and a JSON summary, each written atomically.

docs/tuning.md describes the search-space format, the objective and constraint, resume and the
reproducibility guarantees.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import math
import os
import socket
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rafnn_cli.atomic import write_atomically, write_text
from rafnn_cli.config import Case, load_case
from rafnn_cli.errors import InputError
from rafnn_cli.search_space import SearchSpace, load_search_space

if TYPE_CHECKING:
    import optuna
    import polars as pl

    from rafnn_cli.metrics import MetricsSettings
    from rafnn_cli.simulate import Run

DEFAULT_OBJECTIVE = "window.rms_error"
SMOOTHNESS_METRIC = "window.torque_total_variation"
CONSTRAINT_NAME = "torque_smoothness"  # ≤ 0: torque total variation no worse than the defaults
SIMULATION_SEED = 0  # every trial runs with the seed `rafnn simulate` uses by default
SEGMENT_SECONDS = 1.0
STEPS_PER_CASE = 100_000  # intermediate step of case i, segment k: i * STEPS_PER_CASE + k
TPE_STARTUP_TRIALS = 20
PRUNER_STARTUP_TRIALS = 10
PRUNER_WARMUP_STEPS = 2
HEARTBEAT_INTERVAL = 5  # [s] PostgreSQL / SQLite: a RUNNING trial's worker proves it is alive
HEARTBEAT_GRACE = 30  # [s] ... and is failed as abandoned after this long without
WAIT_SECONDS = 0.05  # poll period while in-flight trials of other workers may still complete
STORAGE_ATTEMPTS = 5  # opening a fresh database races with other workers creating its tables
ANONYMOUS_RUNNING_GRACE = 60.0  # [s] a RUNNING trial nobody claimed is abandoned after this


# --------------------------------------------------------------------------- the request


@dataclass(frozen=True)
class TuneRequest:
    """One controller's tuning run, as the command line asked for it (picklable for workers)."""

    controller: str
    space: str  # name in data/search-spaces or a file
    cases: tuple[str, ...]
    overrides: tuple[str, ...] = ()
    objective: str = DEFAULT_OBJECTIVE
    multi_objective: bool = False
    trials: int = 200
    timeout: float | None = None
    seed: int = 0
    jobs: int = 1
    storage: str | None = None
    study: str | None = None
    out: Path = Path("tune")

    @property
    def study_name(self) -> str:
        return self.study or f"{self.controller}-{'+'.join(self.cases)}"

    @property
    def out_dir(self) -> Path:
        return self.out / self.controller


def check_budget(trials: int, jobs: int, timeout: float | None) -> None:
    if trials < 1:
        raise InputError("--trials", f"must be >= 1 (got {trials})")
    if jobs < 1:
        raise InputError("--jobs", f"must be >= 1 (got {jobs})")
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise InputError("--timeout", f"must be > 0 seconds (got {timeout:g})")


def job_seed(seed: int, job: int) -> int:
    """The sampler seed of job ``job`` of ``--jobs N``: job 0 uses ``seed`` itself."""
    if job == 0:
        return seed
    import numpy as np

    return int(np.random.SeedSequence([seed, job]).generate_state(1)[0])


# --------------------------------------------------------------------------- the objective


@dataclass(frozen=True)
class Score:
    """What one gain set scores on the cases: the objective (mean over cases) and smoothness."""

    objective: float
    torque_total_variation: float
    per_case: Mapping[str, float]
    tv_per_case: Mapping[str, float]


class Diverged(Exception):
    """A run of the trial diverged: ``case``, ``reason``, ``time`` [s]."""

    def __init__(self, case: str, reason: str, at: float | None) -> None:
        super().__init__(f"{case}: {reason} at t = {at} s")
        self.case = case
        self.reason = reason
        self.at = at


def _metrics_settings(case: Case) -> MetricsSettings:
    from rafnn_cli.comparison import metrics_settings

    return metrics_settings(case)


SCORED_PREFIXES = ("error_position_", "effort_")  # the columns the tracking and torque metrics read


def scoring_frame(run: Run) -> pl.DataFrame:
    """The run's frame (:func:`rafnn_cli.frames.run_columns`) with only the columns metrics read."""
    import numpy as np
    import polars as pl

    from rafnn_cli.frames import run_columns

    columns = {
        name: np.ascontiguousarray(values)
        for name, values in run_columns(run).items()
        if name == "time" or name.startswith(SCORED_PREFIXES)
    }
    return pl.DataFrame(columns)


class Objective:
    """A trial's gains → the mean of the objective metric over the cases (in memory, no files)."""

    def __init__(self, request: TuneRequest, space: SearchSpace | None = None, cases: Sequence[Case] = ()) -> None:
        from rafnn_cli.metrics import metric_spec

        self.request = request
        self.space = space or load_search_space(request.space)
        self.cases = tuple(cases) or tuple(load_case(name, request.overrides) for name in request.cases)
        self.settings = tuple(_metrics_settings(case) for case in self.cases)
        spec = metric_spec(request.objective)
        if spec.per_joint:
            raise InputError("--objective", f"{request.objective!r} is a per-joint list; name its vector metric")
        if request.multi_objective and request.objective == SMOOTHNESS_METRIC:
            raise InputError(
                "--objective", f"with --multi-objective the second objective is already {SMOOTHNESS_METRIC}"
            )
        self.direction = "minimize" if spec.lower_is_better else "maximize"
        self.default = self.score_gains(self.space.default_params, trial=None)

    @property
    def directions(self) -> list[str]:
        return [self.direction, "minimize"] if self.request.multi_objective else [self.direction]

    @property
    def prunes(self) -> bool:
        return not self.request.multi_objective  # Optuna reports intermediate values for one objective only

    def fingerprint(self) -> str:
        """A hash of what defines the objective: metric, cases (their whole specs), seed, segments."""
        document = {
            "objective": self.request.objective,
            "multi_objective": self.request.multi_objective,
            "constraint": None if self.request.multi_objective else SMOOTHNESS_METRIC,
            "cases": [[case.name, dataclasses.asdict(case.spec), dict(case.metrics)] for case in self.cases],
            "simulation_seed": SIMULATION_SEED,
            "segment": SEGMENT_SECONDS,
        }
        return hashlib.sha256(json.dumps(document, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def score_gains(self, params: Mapping[str, float], trial: optuna.Trial | None) -> Score:
        """Run every case with these gains; report intermediate values to ``trial`` (may prune)."""
        from rafnn_cli.runner import build_controller

        controller = build_controller(self.space.gain_set(params))
        values: dict[str, float] = {}
        variations: dict[str, float] = {}
        for index, (case, settings) in enumerate(zip(self.cases, self.settings, strict=True)):
            spec = case.spec
            kernel = controller.kernel(len(spec.joint_names), spec.control_period, SIMULATION_SEED)
            run = self._run_case(case, kernel, settings, trial, step_offset=index * STEPS_PER_CASE)
            values[case.name], variations[case.name] = self._score_run(run, settings)
        return Score(
            objective=sum(values.values()) / len(values),
            torque_total_variation=sum(variations.values()) / len(variations),
            per_case=values,
            tv_per_case=variations,
        )

    def _run_case(
        self, case: Case, kernel: Any, settings: MetricsSettings, trial: optuna.Trial | None, step_offset: int
    ) -> Run:
        import optuna

        from rafnn_cli.simulate import run_in_segments

        run = None
        for step, partial in enumerate(run_in_segments(case.spec, kernel, SIMULATION_SEED, SEGMENT_SECONDS)):
            run = partial
            if not partial.completed:
                raise Diverged(case.name, partial.failure or "diverged", partial.failure_time)
            if trial is not None and self.prunes:
                value = self._running_value(partial, settings)
                if value is not None:
                    trial.report(value, step_offset + step)
                    if trial.should_prune():
                        raise optuna.TrialPruned(
                            f"{case.name}: running objective {value:.6g} at t = {partial.time[-1]:.3f} s"
                        )
        assert run is not None
        return run

    def _running_value(self, run: Run, settings: MetricsSettings) -> float | None:
        from rafnn_cli.metrics import metric_value

        try:
            value = metric_value(scoring_frame(run), self.request.objective, settings)
        except InputError:  # the window (or the after-disturbance window) is not reached yet
            return None
        return value if math.isfinite(value) else None

    def _score_run(self, run: Run, settings: MetricsSettings) -> tuple[float, float]:
        from rafnn_cli.metrics import compute_metrics

        names = list(dict.fromkeys([self.request.objective, SMOOTHNESS_METRIC]))
        metrics = compute_metrics(scoring_frame(run), settings, names)
        return float(metrics.get(self.request.objective)), float(metrics.get(SMOOTHNESS_METRIC))  # type: ignore[arg-type]

    def constraint(self, score: Score) -> float:
        """≤ 0 when no case's torque total variation is worse than the default gains' on it."""
        return max(
            score.tv_per_case[name] / self.default.tv_per_case[name] - 1.0
            if self.default.tv_per_case[name] > 0
            else 0.0
            for name in score.tv_per_case
        )

    def suggest(self, trial: optuna.Trial) -> dict[str, float]:
        return {p.name: trial.suggest_float(p.name, p.low, p.high, log=p.log) for p in self.space.parameters}


def check_default_score(objective: Objective) -> None:
    """The defaults must give finite numbers, else there is nothing to compare against."""
    score = objective.default
    if not (math.isfinite(score.objective) and math.isfinite(score.torque_total_variation)):
        raise InputError(
            "--objective", f"the default gains give a non-finite {objective.request.objective} ({score.objective})"
        )


# --------------------------------------------------------------------------- storage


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
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = _FlockJournalLock(path.with_name(path.name + ".write.lock"))
        return optuna.storages.JournalStorage(JournalFileBackend(str(path), lock_obj=lock))  # type: ignore[arg-type]
    engine_kwargs: dict[str, Any] = {}
    if spec.kind == "postgresql":
        engine_kwargs = {"connect_args": {"connect_timeout": 5}, "pool_pre_ping": True}
    else:
        Path(spec.url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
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


# --------------------------------------------------------------------------- the study

ATTR_SPACE = "rafnn.space_fingerprint"
ATTR_OBJECTIVE = "rafnn.objective_fingerprint"


def _quiet_optuna() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def check_existing_study(
    storage: optuna.storages.BaseStorage, spec: StorageSpec, name: str, space: SearchSpace, objective: Objective
) -> bool:
    """True if the study exists and was made with this space and objective; refuse a mismatch."""
    try:
        study_id = storage.get_study_id_from_name(name)
    except KeyError:
        return False
    attrs = storage.get_study_user_attrs(study_id)
    where = f"--study {name!r} in {spec.shown}"
    if ATTR_SPACE not in attrs:
        if storage.get_all_trials(study_id, deepcopy=False):
            raise InputError("--study", f"{where} exists and is not a rafnn tuning study")
        return True  # created by a run killed before it wrote its attributes: finished by prepare_study
    if attrs[ATTR_SPACE] != space.fingerprint():
        raise InputError(
            "--study",
            f"{where} was made with a different search space (fingerprint {attrs[ATTR_SPACE]}, "
            f"this space {space.fingerprint()} from {space.source}); use another --study",
        )
    if attrs.get(ATTR_OBJECTIVE) != objective.fingerprint():
        raise InputError(
            "--study",
            f"{where} was made with a different objective or case (fingerprint {attrs.get(ATTR_OBJECTIVE)}, "
            f"this one {objective.fingerprint()}); use another --study",
        )
    directions = [d.name.lower() for d in storage.get_study_directions(study_id)]
    if directions != objective.directions:
        raise InputError("--study", f"{where} optimises {directions}, this run {objective.directions}")
    return True


def make_sampler(objective: Objective, seed: int) -> optuna.samplers.BaseSampler:
    import optuna

    if objective.request.multi_objective:
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=20)
    return optuna.samplers.TPESampler(
        seed=seed,
        n_startup_trials=TPE_STARTUP_TRIALS,
        multivariate=True,
        constant_liar=True,
    )


def make_pruner() -> optuna.pruners.BasePruner:
    import optuna

    return optuna.pruners.MedianPruner(n_startup_trials=PRUNER_STARTUP_TRIALS, n_warmup_steps=PRUNER_WARMUP_STEPS)


def load_study(storage: Any, request: TuneRequest, objective: Objective, seed: int) -> optuna.Study:
    import optuna

    return optuna.create_study(
        storage=storage,
        study_name=request.study_name,
        sampler=make_sampler(objective, seed),
        pruner=make_pruner(),
        directions=objective.directions,
        load_if_exists=True,
    )


def prepare_study(study: optuna.Study, space: SearchSpace, objective: Objective) -> None:
    """Mark a new study with the space and objective and enqueue the defaults (under the lock)."""
    if ATTR_SPACE in study.user_attrs:
        return
    study.set_user_attr("rafnn.controller", space.controller)
    study.set_user_attr("rafnn.space", space.source)
    study.set_user_attr("rafnn.objective", objective.request.objective)
    study.set_user_attr("rafnn.cases", [case.name for case in objective.cases])
    study.set_user_attr("rafnn.default_objective", objective.default.objective)
    study.set_user_attr("rafnn.default_torque_total_variation", objective.default.torque_total_variation)
    study.set_user_attr(ATTR_OBJECTIVE, objective.fingerprint())
    enqueue_defaults(study, space)
    study.set_user_attr(ATTR_SPACE, space.fingerprint())


def enqueue_defaults(study: optuna.Study, space: SearchSpace) -> None:
    study.enqueue_trial(space.default_params, user_attrs={"defaults": True})


# --------------------------------------------------------------------------- the worker


@dataclass(frozen=True)
class Worker:
    """Who runs trials: ``host:pid:token`` (recorded on every trial), its job index and seed."""

    host: str
    pid: int
    token: str
    job: int
    seed: int

    @classmethod
    def here(cls, job: int, seed: int) -> Worker:
        return cls(socket.gethostname(), os.getpid(), os.urandom(3).hex(), job, seed)

    @property
    def ident(self) -> str:
        return f"{self.host}:{self.pid}:{self.token}"


@dataclass
class WorkerReport:
    """What one worker did in this invocation."""

    worker: str
    trials: int = 0
    complete: int = 0
    pruned: int = 0
    failed: int = 0
    error: str | None = None

    def count(self, outcome: str) -> None:
        self.trials += 1
        if outcome == "complete":
            self.complete += 1
        elif outcome == "pruned":
            self.pruned += 1
        else:
            self.failed += 1


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _abandoned(trial: optuna.trial.FrozenTrial, me: Worker) -> str | None:
    """Why a RUNNING trial is abandoned (its worker is gone), or None if it may still finish."""
    ident = trial.user_attrs.get("worker")
    if ident is None:
        started = trial.datetime_start.timestamp() if trial.datetime_start else time.time()
        age = time.time() - started
        return f"no worker claimed it for {age:.0f} s" if age > ANONYMOUS_RUNNING_GRACE else None
    host, _, rest = str(ident).partition(":")
    pid_text, _, token = rest.partition(":")
    if host != me.host or not pid_text.isdigit():
        return None  # another machine: PostgreSQL's heartbeat decides
    pid = int(pid_text)
    if pid == me.pid and token != me.token:
        return f"worker {ident} is gone (this process has its pid)"
    if pid != me.pid and not _process_alive(pid):
        return f"worker {ident} is gone (process {pid} not running)"
    return None


def reap_abandoned(study: optuna.Study, space: SearchSpace, me: Worker) -> None:
    """Fail the RUNNING trials of dead workers; re-enqueue the defaults if they were one."""
    import optuna
    from optuna.trial import TrialState

    optuna.storages.fail_stale_trials(study)
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        reason = _abandoned(trial, me)
        if reason is None:
            continue
        storage = study._storage
        try:
            storage.set_trial_user_attr(trial._trial_id, "failure", f"abandoned: {reason}")
            storage.set_trial_user_attr(trial._trial_id, "outcome", "abandoned")
            storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
        if trial.user_attrs.get("defaults"):
            enqueue_defaults(study, space)


def _defaults_lost(study: optuna.Study) -> bool:
    """No trial holds (or will hold) the defaults: they were failed as stale by a heartbeat."""
    from optuna.trial import TrialState

    keep = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING, TrialState.PRUNED)
    return not any(t.user_attrs.get("defaults") for t in study.get_trials(deepcopy=False, states=keep))


STOP = "stop"
WAIT = "wait"


def reserve_trial(study: optuna.Study, target: int, space: SearchSpace, me: Worker) -> optuna.Trial | str:
    """Under the reservation lock: a new trial, or STOP (target reached), or WAIT (in flight may do)."""
    from optuna.trial import TrialState

    reap_abandoned(study, space, me)
    if _defaults_lost(study):
        enqueue_defaults(study, space)
    states = [t.state for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))]
    complete = states.count(TrialState.COMPLETE)
    running = states.count(TrialState.RUNNING)
    if complete >= target:
        return STOP
    if complete + running >= target:
        return WAIT
    trial = study.ask()
    trial.set_user_attr("worker", me.ident)
    trial.set_user_attr("job", me.job)
    trial.set_user_attr("sampler_seed", me.seed)
    return trial


class _Heartbeat:
    """Records a RUNNING trial's heartbeat in an RDB storage every few seconds (no-op otherwise)."""

    def __init__(self, storage: Any, trial_id: int) -> None:
        self._storage = storage
        self._trial_id = trial_id
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _Heartbeat:
        from optuna.storages import RDBStorage

        if isinstance(self._storage, RDBStorage):
            self._storage.record_heartbeat(self._trial_id)
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()
        return self

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_INTERVAL):
            with contextlib.suppress(Exception):
                self._storage.record_heartbeat(self._trial_id)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def evaluate_trial(study: optuna.Study, trial: optuna.Trial, objective: Objective) -> str:
    """Run one trial and tell the study; returns the state's name (complete / pruned / fail)."""
    import optuna
    from optuna.trial import TrialState

    started = time.perf_counter()
    state = TrialState.FAIL
    values: list[float] | None = None
    try:
        with _Heartbeat(study._storage, trial._trial_id):
            params = objective.suggest(trial)
            score = objective.score_gains(params, trial)
        _record_score(trial, score, objective)
        values = [score.objective, score.torque_total_variation][: len(objective.directions)]
        if not all(math.isfinite(v) for v in values):
            trial.set_user_attr("outcome", "failed")
            trial.set_user_attr("failure", f"non-finite objective {values}")
            values = None
        else:
            state = TrialState.COMPLETE
            trial.set_user_attr("outcome", "complete")
    except Diverged as diverged:
        trial.set_user_attr("outcome", "diverged")
        trial.set_user_attr("failure", f"{diverged.case}: {diverged.reason}")
        trial.set_user_attr("failure_time", diverged.at)
        state = TrialState.FAIL if objective.request.multi_objective else TrialState.PRUNED
    except optuna.TrialPruned as pruned:
        trial.set_user_attr("outcome", "pruned")
        trial.set_user_attr("failure", f"pruned by the median rule: {pruned}")
        state = TrialState.PRUNED
    except (InputError, ValueError, ArithmeticError) as error:
        trial.set_user_attr("outcome", "failed")
        trial.set_user_attr("failure", f"{type(error).__name__}: {error}")
    except BaseException:
        trial.set_user_attr("outcome", "interrupted")
        trial.set_user_attr("failure", "interrupted")
        study.tell(trial, state=TrialState.FAIL)
        raise
    trial.set_user_attr("seconds", round(time.perf_counter() - started, 4))
    study.tell(trial, values if state == TrialState.COMPLETE else None, state=state)
    return state.name.lower()


def _record_score(trial: optuna.Trial, score: Score, objective: Objective) -> None:
    trial.set_user_attr("torque_total_variation", score.torque_total_variation)
    trial.set_user_attr("case_objective", dict(score.per_case))
    if not objective.request.multi_objective:
        constraint = objective.constraint(score)
        trial.set_user_attr("constraint", constraint)
        trial.set_constraint(CONSTRAINT_NAME, constraint)  # what the sampler and best_trial read


ProgressHook = Callable[["optuna.Study"], None]


def run_worker(
    request: TuneRequest,
    job: int = 0,
    on_trial: ProgressHook | None = None,
    objective: Objective | None = None,
    deadline: float | None = None,
) -> WorkerReport:
    """Ask for, run and tell trials until the study holds ``request.trials`` complete ones."""
    _quiet_optuna()
    objective = objective or Objective(request)
    seed = job_seed(request.seed, job)
    me = Worker.here(job, seed)
    spec = StorageSpec.parse(request.storage, request.out)
    study = load_study(open_storage(spec), request, objective, seed)
    lock = ReservationLock(spec, request.study_name)
    report = WorkerReport(me.ident)
    try:
        while deadline is None or time.time() < deadline:
            with lock.held():
                reserved = reserve_trial(study, request.trials, objective.space, me)
            if reserved == STOP:
                break
            if reserved == WAIT:
                time.sleep(WAIT_SECONDS)
                continue
            assert not isinstance(reserved, str)
            outcome = evaluate_trial(study, reserved, objective)
            report.count(outcome)
            if on_trial is not None:
                on_trial(study)
    finally:
        lock.close()
    return report


def _worker_process(request: TuneRequest, job: int, deadline: float | None) -> WorkerReport:
    """A ``--jobs`` process: an InputError comes back as text (it does not pickle)."""
    try:
        return run_worker(request, job, deadline=deadline)
    except InputError as error:
        return WorkerReport(f"job {job}", error=str(error))


# --------------------------------------------------------------------------- one tuning run


@dataclass
class TuneResult:
    """The outcome of tuning one controller: the summary document and the files written."""

    summary: dict[str, Any]
    files: dict[str, Path] = field(default_factory=dict)


def validate(request: TuneRequest) -> Objective:
    """Everything that can be checked before a study or a file is touched."""
    check_budget(request.trials, request.jobs, request.timeout)
    space = load_search_space(request.space)
    if space.controller != request.controller:
        raise InputError(
            "--space", f"{space.source} is a search space for {space.controller!r}, not {request.controller!r}"
        )
    cases = tuple(load_case(name, request.overrides) for name in request.cases)
    objective = Objective(request, space, cases)
    check_default_score(objective)
    return objective


def tune(request: TuneRequest, objective: Objective, on_progress: ProgressHook | None = None) -> TuneResult:
    """Tune one controller (``objective`` from :func:`validate`): run the workers, write the outputs."""
    import optuna

    _quiet_optuna()
    started = time.time()
    deadline = started + request.timeout if request.timeout else None
    spec = StorageSpec.parse(request.storage, request.out)
    storage = open_storage(spec)
    check_existing_study(storage, spec, request.study_name, objective.space, objective)
    lock = ReservationLock(spec, request.study_name)
    try:
        with lock.held():
            study = load_study(storage, request, objective, request.seed)
            prepare_study(study, objective.space, objective)
    finally:
        lock.close()
    before = _complete_count(study)
    if request.jobs == 1:
        reports = [run_worker(request, 0, on_progress, objective, deadline)]
    else:
        reports = _run_jobs(request, deadline, study, on_progress)
    errors = [r.error for r in reports if r.error]
    if errors:
        raise InputError("tune", errors[0].removeprefix("error: "))
    study = optuna.load_study(study_name=request.study_name, storage=storage)
    return write_outputs(request, objective, study, spec, reports, time.time() - started, before)


def _run_jobs(
    request: TuneRequest, deadline: float | None, study: optuna.Study, on_progress: ProgressHook | None
) -> list[WorkerReport]:
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures import wait as wait_for
    from multiprocessing import get_context

    with ProcessPoolExecutor(max_workers=request.jobs, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(_worker_process, request, job, deadline) for job in range(request.jobs)]
        pending = set(futures)
        while pending:
            _, pending = wait_for(pending, timeout=0.5)
            if on_progress is not None:
                on_progress(study)
        return [future.result() for future in futures]


def _complete_count(study: optuna.Study) -> int:
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))


# --------------------------------------------------------------------------- outputs


def trials_frame(study: optuna.Study, space: SearchSpace, multi_objective: bool) -> pl.DataFrame:
    """One row per trial (by number): state, values, parameters, outcome and its reason."""
    import polars as pl

    value_names = ["objective", "torque_total_variation_objective"][: 2 if multi_objective else 1]
    rows = []
    for trial in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        attrs = trial.user_attrs
        values = list(trial.values) if trial.values else [None] * len(value_names)
        row: dict[str, Any] = {"number": trial.number, "state": trial.state.name}
        row.update({name: _finite(v) for name, v in zip(value_names, values, strict=True)})
        row.update({f"param.{p.name}": _finite(trial.params.get(p.name)) for p in space.parameters})
        row.update(
            {
                "torque_total_variation": _finite(attrs.get("torque_total_variation")),
                "constraint": _finite(attrs.get("constraint")),
                "defaults": bool(attrs.get("defaults", False)),
                "outcome": attrs.get("outcome"),
                "failure": attrs.get("failure"),
                "failure_time": _finite(attrs.get("failure_time")),
                "worker": attrs.get("worker"),
                "job": attrs.get("job"),
                "seconds": _finite(attrs.get("seconds")),
                "datetime_start": trial.datetime_start.isoformat() if trial.datetime_start else None,
                "datetime_complete": trial.datetime_complete.isoformat() if trial.datetime_complete else None,
            }
        )
        rows.append(row)
    schema: dict[str, Any] = {"number": pl.Int64, "state": pl.String}
    schema.update({name: pl.Float64 for name in value_names})
    schema.update({f"param.{p.name}": pl.Float64 for p in space.parameters})
    schema.update(
        {
            "torque_total_variation": pl.Float64,
            "constraint": pl.Float64,
            "defaults": pl.Boolean,
            "outcome": pl.String,
            "failure": pl.String,
            "failure_time": pl.Float64,
            "worker": pl.String,
            "job": pl.Int64,
            "seconds": pl.Float64,
            "datetime_start": pl.String,
            "datetime_complete": pl.String,
        }
    )
    return pl.DataFrame(rows, schema=schema, orient="row")


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def best_trial(study: optuna.Study, objective: Objective) -> optuna.trial.FrozenTrial | None:
    """The best feasible COMPLETE trial (ties: the lowest number); multi-objective: the Pareto
    trial with the best first objective among those no rougher than the defaults."""
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if t.values]
    if objective.request.multi_objective:
        front = {t.number for t in study.best_trials}
        limit = objective.default.torque_total_variation
        candidates = [t for t in complete if t.number in front and t.values[1] <= limit]
    else:
        candidates = [t for t in complete if float(t.user_attrs.get("constraint", 0.0)) <= 0.0]
    if not candidates:
        return None
    sign = 1.0 if objective.direction == "minimize" else -1.0
    return min(candidates, key=lambda t: (sign * t.values[0], t.number))


def write_outputs(
    request: TuneRequest,
    objective: Objective,
    study: optuna.Study,
    spec: StorageSpec,
    reports: Sequence[WorkerReport],
    seconds: float,
    complete_before: int,
) -> TuneResult:
    from optuna.trial import TrialState

    out = request.out_dir
    space = objective.space
    best = best_trial(study, objective)
    best_params = dict(best.params) if best is not None else space.default_params
    files = {
        "best_gains": out / "best.toml",
        "trials_csv": out / "trials.csv",
        "trials_parquet": out / "trials.parquet",
        "summary": out / "summary.json",
    }
    frame = trials_frame(study, space, request.multi_objective)
    write_atomically(files["trials_csv"], frame.write_csv, where="--out")
    write_atomically(files["trials_parquet"], frame.write_parquet, where="--out")
    header = _gain_file_header(request, study, best)
    best_table = dict(space.gain_table(best_params))
    if best is not None:
        best_table["description"] = f"tuned by rafnn tune (study {request.study_name!r}, trial {best.number})"
    write_text(files["best_gains"], gain_toml(best_table, header), where="--out")
    states = [t.state for t in study.get_trials(deepcopy=False)]
    diverged = sum(1 for t in study.get_trials(deepcopy=False) if t.user_attrs.get("outcome") == "diverged")
    default = objective.default
    summary: dict[str, Any] = {
        "controller": request.controller,
        "study": request.study_name,
        "storage": spec.shown,
        "space": space.source,
        "cases": [case.name for case in objective.cases],
        "objective": request.objective,
        "direction": objective.directions,
        "constraint": None if request.multi_objective else f"{SMOOTHNESS_METRIC} <= the default's, on every case",
        "trials_requested": request.trials,
        "counts": {
            "complete": states.count(TrialState.COMPLETE),
            "pruned": states.count(TrialState.PRUNED),
            "failed": states.count(TrialState.FAIL),
            "running": states.count(TrialState.RUNNING),
            "waiting": states.count(TrialState.WAITING),
            "diverged": diverged,
            "complete_before_this_run": complete_before,
            "run_now": sum(r.trials for r in reports),
        },
        "wall_time_s": round(seconds, 3),
        "seed": request.seed,
        "jobs": request.jobs,
        "workers": [r.worker for r in reports],
        "default": {
            "objective": _finite(default.objective),
            "torque_total_variation": _finite(default.torque_total_variation),
            "per_case": {k: _finite(v) for k, v in default.per_case.items()},
            "params": space.default_params,
        },
        "best": {
            "trial": best.number if best is not None else None,
            "objective": _finite(best.values[0]) if best is not None else _finite(default.objective),
            "torque_total_variation": _finite(best.user_attrs.get("torque_total_variation")) if best else None,
            "params": best_params,
            "improvement": _improvement(default.objective, best.values[0] if best else default.objective),
        },
        "files": {name: str(path) for name, path in files.items()},
    }
    if request.multi_objective:
        summary["pareto_front"] = sorted(
            ({"trial": t.number, "values": [_finite(v) for v in t.values]} for t in study.best_trials),
            key=lambda row: row["trial"],
        )
    text = json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n"
    write_text(files["summary"], text, where="--out")
    return TuneResult(summary, files)


def _improvement(default: float, best: float) -> float | None:
    """Relative change of the objective from the defaults to the best (negative = lower)."""
    if not (math.isfinite(default) and math.isfinite(best)) or default == 0:
        return None
    return (best - default) / abs(default)


def _gain_file_header(request: TuneRequest, study: optuna.Study, best: optuna.trial.FrozenTrial | None) -> list[str]:
    which = f"trial {best.number}" if best is not None else "no trial beat the defaults: these are the defaults"
    return [
        f"{request.controller} gains found by `rafnn tune` ({which}) in study {request.study_name!r}.",
        f"Objective {request.objective} on {', '.join(request.cases)}; search space {request.space}.",
        f"Use: rafnn simulate --controller {request.controller} --gains <this file>",
    ]


def gain_toml(table: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """A gain table as TOML; ``controller`` is the first key (gain files start with it)."""
    lines = [f"controller = {_toml_value(table['controller'])}"]
    lines[:0] = [f"# {line}" for line in header]
    scalars = {k: v for k, v in table.items() if k != "controller" and not isinstance(v, Mapping)}
    lines += [f"{key} = {_toml_value(value)}" for key, value in scalars.items()]
    lines += _toml_tables(table, ())
    return "\n".join(lines) + "\n"


def _toml_tables(table: Mapping[str, Any], prefix: tuple[str, ...]) -> list[str]:
    lines: list[str] = []
    for key, value in table.items():
        if not isinstance(value, Mapping):
            continue
        path = (*prefix, key)
        lines += ["", f"[{'.'.join(path)}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in value.items() if not isinstance(v, Mapping)]
        lines += _toml_tables(value, path)
    return lines


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


# --------------------------------------------------------------------------- progress


class ProgressPrinter:
    """Progress on stderr: a bar redrawn in place on a terminal, else a line every ``every`` trials."""

    def __init__(self, label: str, target: int, write: Callable[[str], None], terminal: bool) -> None:
        self.label = label
        self.target = target
        self.write = write
        self.terminal = terminal
        self.every = max(1, target // 10)
        self._last = -1

    def __call__(self, study: optuna.Study) -> None:
        from optuna.trial import TrialState

        states = [t.state for t in study.get_trials(deepcopy=False)]
        done = states.count(TrialState.COMPLETE)
        if done == self._last:
            return
        others = states.count(TrialState.PRUNED) + states.count(TrialState.FAIL)
        if self.terminal:
            filled = round(30 * min(done, self.target) / self.target)
            bar = "#" * filled + "-" * (30 - filled)
            self.write(f"\r{self.label} [{bar}] {done}/{self.target} complete, {others} pruned/failed")
            if done >= self.target:
                self.write("\n")
        elif done // self.every != self._last // self.every or done >= self.target:
            self.write(f"{self.label}: {done}/{self.target} complete, {others} pruned/failed\n")
        self._last = done
