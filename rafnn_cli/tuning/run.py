"""One `rafnn tune` run: validate, run the workers (one or several processes), collect."""

from __future__ import annotations

import contextlib
import functools
import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rafnn_cli._names import checked_name
from rafnn_cli.config import load_case
from rafnn_cli.errors import InputError
from rafnn_cli.runner import check_writable
from rafnn_cli.tuning.objective import Objective, check_default_score
from rafnn_cli.tuning.outputs import TuneResult, write_outputs
from rafnn_cli.tuning.request import TuneRequest, check_budget
from rafnn_cli.tuning.space import load_search_space, robot_gain_set
from rafnn_cli.tuning.storage import ReservationLock, StorageSpec, check_journal, commit_storage, open_storage
from rafnn_cli.tuning.study import _quiet_optuna, check_existing_study, load_study, prepare_study
from rafnn_cli.tuning.worker import (
    STOP,
    WAIT,
    WAIT_SECONDS,
    ProgressHook,
    Worker,
    WorkerReport,
    reserve_batch,
    run_trial,
    run_worker,
)

if TYPE_CHECKING:
    import optuna

    from rafnn_cli.analysis.torque_budget import CaseBudget


def validate(request: TuneRequest) -> Objective:
    """Everything that can be checked before a study or a file is touched."""
    check_budget(request.trials, request.jobs, request.timeout)
    if request.study is not None:
        checked_name(request.study, "--study", "study name")
    space = load_search_space(request.space, request.space_base or robot_gain_set(request.controller, request.cases))
    if space.controller != request.controller:
        raise InputError(
            "--space", f"{space.source} is a search space for {space.controller!r}, not {request.controller!r}"
        )
    cases = tuple(load_case(name, request.overrides) for name in request.cases)
    spec = StorageSpec.parse(request.storage, request.out)
    check_journal(spec)  # a journal Optuna cannot read whole: named now, before any lock file is made
    if request.storage is not None and spec.lock_path is not None:  # a file storage: its folder must be writable
        check_writable(spec.lock_path.parent, "--storage")
    objective = Objective(request, space, cases)
    check_default_score(objective)
    return objective


SHARED_LIMIT_CONTROLLERS = ("rafnn", "nn", "pid")


def shared_torque_limits(cases: tuple[str, ...], overrides: tuple[str, ...]) -> tuple[tuple[str, float], ...]:
    """The torque limit every controller of a fair comparison gets, per case: the largest
    ``window.torque_total_variation`` of the shipped controllers' default gains on it (so each
    default is feasible, and no controller's limit is set by who chose its gains)."""
    limits: dict[str, float] = {}
    for name in SHARED_LIMIT_CONTROLLERS:
        objective = validate(TuneRequest(controller=name, space=name, cases=cases, overrides=overrides))
        for case, value in objective.default.tv_per_case.items():
            limits[case] = max(limits.get(case, 0.0), value)
    return tuple(limits.items())


def case_budgets(cases: tuple[str, ...], overrides: tuple[str, ...]) -> dict[str, CaseBudget]:
    """The equal budget per case (``--torque-limit budget``): 1.5 × TV(τ*) on the case's nominal
    plant (:mod:`rafnn_cli.analysis.torque_budget`), the cases loaded with ``overrides``."""
    from rafnn_cli.analysis.torque_budget import torque_budgets

    return torque_budgets([load_case(name, overrides) for name in cases])


def tune(request: TuneRequest, objective: Objective, on_progress: ProgressHook | None = None) -> TuneResult:
    """Tune one controller (``objective`` from :func:`validate`): run the workers, write the outputs."""
    import optuna

    _quiet_optuna()
    started = time.time()
    cpu_started = _cpu_seconds()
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
        reports = _run_jobs(request, objective, deadline, study, on_progress)
    errors = [r.error for r in reports if r.error]
    if errors:
        raise InputError("tune", errors[0].removeprefix("error: "))
    study = optuna.load_study(study_name=request.study_name, storage=storage)
    seconds, cpu_seconds = time.time() - started, _cpu_seconds() - cpu_started
    return write_outputs(request, objective, study, spec, reports, seconds, before, cpu_seconds)


def _cpu_seconds() -> float:
    """User + system CPU time of this process and of its finished children (``--jobs`` workers)."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _run_jobs(
    request: TuneRequest,
    objective: Objective,
    deadline: float | None,
    study: optuna.Study,
    on_progress: ProgressHook | None,
) -> list[WorkerReport]:
    """``--jobs N`` on this machine, reproducibly: this process owns the sampler and reserves up to
    N trials at a time with their parameters fixed; N processes evaluate them; the results are
    told in trial order once the whole batch is done. No trial's sampling or pruning depends on
    which process finishes first, so a fixed ``--seed`` and ``--jobs N`` give the same trials."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from rafnn_cli.tuning.batch import batch_unsupported

    if batch_unsupported(objective) is None:
        return _run_batched(request, objective, deadline, study, on_progress)
    context = get_context("spawn")
    pool = ProcessPoolExecutor(
        request.jobs, mp_context=context, initializer=_start_evaluator, initargs=(request, os.getpid())
    )
    with pool:

        def evaluate(batch: list[Any]) -> list[tuple[Any, Any]]:
            return list(pool.map(_evaluate_reserved, [trial._trial_id for trial in batch]))

        return _reservation_loop(request, objective, deadline, study, on_progress, evaluate)


# The parameters of _run_jobs, which hands the same search to this function when the objective
# runs as a batch; both pass them on to _reservation_loop with their own way of evaluating a batch.
def _run_batched(
    request: TuneRequest,
    objective: Objective,
    deadline: float | None,
    study: optuna.Study,
    on_progress: ProgressHook | None,
) -> list[WorkerReport]:
    """``--jobs N`` through the batch entry point (:mod:`rafnn_cli.tuning.batch`): the same
    reservation of N trials at a time as the worker processes, their runs simulated together in
    N threads in this process, then recorded and told in trial order."""

    from rafnn_cli.tuning.batch import score_batch

    def evaluate(batch: list[Any]) -> list[tuple[Any, Any]]:
        scores = score_batch(objective, [objective.suggest(trial) for trial in batch], request.jobs)
        return [run_trial(trial, objective, score) for trial, score in zip(batch, scores, strict=True)]

    return _reservation_loop(request, objective, deadline, study, on_progress, evaluate)


def _reservation_loop(
    request: TuneRequest,
    objective: Objective,
    deadline: float | None,
    study: optuna.Study,
    on_progress: ProgressHook | None,
    evaluate: Callable[[list[Any]], list[tuple[Any, Any]]],
) -> list[WorkerReport]:
    """This process owns the sampler: under the storage's lock it reserves up to ``--jobs``
    trials at a time (their parameters fixed), ``evaluate`` runs them, and they are told in trial
    order; until the budget is spent, the deadline passes or another machine's trials block it."""
    me = Worker.here(0, request.seed)
    spec = StorageSpec.parse(request.storage, request.out)
    lock = ReservationLock(spec, request.study_name)
    report = WorkerReport(me.ident)
    try:
        while deadline is None or time.time() < deadline:
            with lock.held():
                batch = reserve_batch(study, request.trials, objective, me, request.jobs)
            if batch == STOP:
                break
            if batch == WAIT:  # trials of other machines are in flight
                time.sleep(WAIT_SECONDS)
                continue
            assert not isinstance(batch, str)
            _tell_batch(study, batch, functools.partial(evaluate, batch), report, on_progress)
    finally:
        lock.close()
        commit_storage(study._storage, force=True)
    return [report]


def _tell_batch(
    study: optuna.Study,
    batch: list[Any],
    evaluate: Callable[[], list[tuple[Any, Any]]],
    report: WorkerReport,
    on_progress: ProgressHook | None,
) -> None:
    """Evaluate a reserved batch and tell its results in trial order, then commit the storage
    once; if the evaluation fails, every trial of the batch is told FAIL before the error goes on."""
    from optuna.trial import TrialState

    try:
        results = evaluate()
    except BaseException:
        for trial in batch:
            with contextlib.suppress(Exception):
                trial.set_user_attr("outcome", "interrupted")  # run again by a later trial (RERUN_OUTCOMES)
                study.tell(trial, state=TrialState.FAIL)
        raise
    for trial, (state, values) in zip(batch, results, strict=True):
        study.tell(trial, values, state=state)
        report.count(state.name.lower())
    commit_storage(study._storage)
    if on_progress is not None:
        on_progress(study)


_EVALUATOR: dict[str, Any] = {}


def _start_evaluator(request: TuneRequest, parent: int) -> None:
    """Each ``--jobs`` process: killed with its parent (``parent``'s pid), the objective and a
    study handle, once."""
    import optuna

    from rafnn_cli._workers import die_with_parent

    die_with_parent(parent)
    from rafnn_cli.tuning.study import make_pruner

    _quiet_optuna()
    spec = StorageSpec.parse(request.storage, request.out)
    _EVALUATOR["objective"] = Objective(request)
    _EVALUATOR["study"] = optuna.load_study(
        study_name=request.study_name,
        storage=open_storage(spec),
        sampler=optuna.samplers.RandomSampler(seed=0),  # never used: the parameters are fixed already
        pruner=make_pruner(),
    )


def _evaluate_reserved(trial_id: int) -> tuple[Any, list[float] | None]:
    import optuna

    study = _EVALUATOR["study"]
    result = run_trial(optuna.trial.Trial(study, trial_id), _EVALUATOR["objective"])
    commit_storage(study._storage)
    return result


def _complete_count(study: optuna.Study) -> int:
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
