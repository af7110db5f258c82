"""The worker loop: reserve a trial under the shared lock, run it, tell it; reap dead workers' trials."""

from __future__ import annotations

import contextlib
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rafnn_cli.errors import InputError
from rafnn_cli.tuning.objective import CONSTRAINT_NAME, Diverged, Objective, Score
from rafnn_cli.tuning.request import TuneRequest, job_seed
from rafnn_cli.tuning.space import SearchSpace
from rafnn_cli.tuning.storage import (
    HEARTBEAT_INTERVAL,
    ReservationLock,
    StorageSpec,
    commit_storage,
    open_storage,
)
from rafnn_cli.tuning.study import _quiet_optuna, enqueue_defaults, load_study

if TYPE_CHECKING:
    import optuna


ANONYMOUS_RUNNING_GRACE = 60.0  # [s] a RUNNING trial nobody claimed is abandoned after this
WAIT_SECONDS = 0.05  # poll period while in-flight trials of other workers may still complete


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


def reap_abandoned(
    study: optuna.Study, running: list[optuna.trial.FrozenTrial], space: SearchSpace, me: Worker
) -> tuple[set[int], bool]:
    """Fail the ``running`` trials of dead workers; re-enqueue the defaults if they were one.

    Returns the numbers of the trials failed, and whether the defaults were enqueued again.
    """
    import optuna
    from optuna.trial import TrialState

    reaped: set[int] = set()
    enqueued = False
    for trial in running:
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
        reaped.add(trial.number)
        if trial.user_attrs.get("defaults"):
            enqueue_defaults(study, space)
            enqueued = True
    return reaped, enqueued


DEFAULTS_KEPT_STATES = ("COMPLETE", "RUNNING", "WAITING", "PRUNED")


STOP = "stop"
WAIT = "wait"


def reserve_trial(study: optuna.Study, target: int, space: SearchSpace, me: Worker) -> optuna.Trial | str:
    """Under the reservation lock: a new trial, or STOP (target reached), or WAIT (in flight may do)."""
    import optuna
    from optuna.trial import TrialState

    optuna.storages.fail_stale_trials(study)  # RDB heartbeats; a no-op for files
    trials = study.get_trials(deepcopy=False)  # one read of the study serves everything below
    reaped, enqueued = reap_abandoned(study, [t for t in trials if t.state == TrialState.RUNNING], space, me)
    defaults_kept = any(
        t.user_attrs.get("defaults") and t.state.name in DEFAULTS_KEPT_STATES and t.number not in reaped for t in trials
    )
    if not (defaults_kept or enqueued):  # failed as stale by a heartbeat: the defaults again
        enqueue_defaults(study, space)
    complete = sum(1 for t in trials if t.state == TrialState.COMPLETE)
    running = sum(1 for t in trials if t.state == TrialState.RUNNING and t.number not in reaped)
    if complete >= target:
        return STOP
    if complete + running >= target:
        return WAIT
    trial = study.ask()
    trial.set_user_attr("worker", me.ident)
    trial.set_user_attr("job", me.job)
    trial.set_user_attr("sampler_seed", me.seed)
    return trial


def reserve_batch(
    study: optuna.Study, target: int, objective: Objective, me: Worker, size: int
) -> list[optuna.Trial] | str:
    """Under the reservation lock: up to ``size`` new trials with their parameters fixed now, in
    trial order (so the sampler, in this process, decides them deterministically), or STOP / WAIT."""
    batch: list[optuna.Trial] = []
    while len(batch) < size:
        reserved = reserve_trial(study, target, objective.space, me)
        if isinstance(reserved, str):
            return batch or reserved
        objective.suggest(reserved)  # sampled here and stored; the evaluating process reads them back
        batch.append(reserved)
    return batch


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


def run_trial(
    trial: optuna.Trial, objective: Objective, scored: Score | Exception | None = None
) -> tuple[Any, list[float] | None]:
    """Run one trial (its parameters suggested, or already fixed in the storage) without telling it.

    ``scored``: the trial's score (or the Diverged / ValueError of its run) already computed by
    the batch (:mod:`rafnn_cli.tuning.batch`); recorded exactly as a score computed here.
    Returns (state, values) for ``study.tell``; the outcome and any failure reason are recorded
    as the trial's user attributes.
    """
    import optuna
    from optuna.trial import TrialState

    started = time.perf_counter()
    state = TrialState.FAIL
    values: list[float] | None = None
    try:
        with _Heartbeat(trial.study._storage, trial._trial_id):
            params = objective.suggest(trial)
            if isinstance(scored, Exception):
                raise scored
            score = scored if scored is not None else objective.score_gains(params, trial)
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
    trial.set_user_attr("seconds", round(time.perf_counter() - started, 4))
    return state, values if state == TrialState.COMPLETE else None


def evaluate_trial(study: optuna.Study, trial: optuna.Trial, objective: Objective) -> str:
    """Run one trial and tell the study; returns the state's name (complete / pruned / fail)."""
    from optuna.trial import TrialState

    try:
        state, values = run_trial(trial, objective)
    except BaseException:
        trial.set_user_attr("outcome", "interrupted")
        trial.set_user_attr("failure", "interrupted")
        study.tell(trial, state=TrialState.FAIL)
        raise
    study.tell(trial, values, state=state)
    commit_storage(study._storage)  # fsync'd at trial boundaries, at most once a second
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
        commit_storage(study._storage, force=True)
    return report
