"""One `rafnn tune` run: validate, run the workers (one or several processes), collect."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rafnn_cli.config import load_case
from rafnn_cli.errors import InputError
from rafnn_cli.search_space import load_search_space
from rafnn_cli.tuning.objective import Objective, check_default_score
from rafnn_cli.tuning.outputs import TuneResult, write_outputs
from rafnn_cli.tuning.request import TuneRequest, check_budget
from rafnn_cli.tuning.storage import ReservationLock, StorageSpec, open_storage
from rafnn_cli.tuning.study import _quiet_optuna, check_existing_study, load_study, prepare_study
from rafnn_cli.tuning.worker import ProgressHook, WorkerReport, _worker_process, run_worker

if TYPE_CHECKING:
    import optuna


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
