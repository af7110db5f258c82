"""``rafnn tune``: an Optuna search of a controller's gains, on one machine or many.

The pieces, in the order a tuning run uses them:

* :class:`TuneRequest`: what was asked (controller, search space, cases, objective, budget,
  storage, study), validated before anything is written.
* :class:`Objective`: a trial's gains → closed-loop runs of every case, in memory, through the
  same ``simulate`` and ``metrics`` functions as ``rafnn simulate`` / ``compare`` (no files).
  The run goes in 1-s segments (:func:`rafnn_cli.sim.loop.run_in_segments`); the running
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

from rafnn_cli.tuning.objective import Diverged, Objective, Score, check_default_score, scoring_frame
from rafnn_cli.tuning.outputs import (
    TuneResult,
    best_trial,
    combined_summary,
    combined_text,
    gain_toml,
    summary_text,
    trials_frame,
    write_combined_summary,
    write_outputs,
)
from rafnn_cli.tuning.progress import ProgressPrinter
from rafnn_cli.tuning.request import ALL_CASES, TuneRequest, check_budget, check_torque_limit, job_seed
from rafnn_cli.tuning.run import case_budgets, shared_torque_limits, tune, validate
from rafnn_cli.tuning.storage import ReservationLock, StorageSpec, open_storage
from rafnn_cli.tuning.study import load_study
from rafnn_cli.tuning.worker import Worker, WorkerReport, run_worker

__all__ = [
    "ALL_CASES",
    "Diverged",
    "Objective",
    "ProgressPrinter",
    "ReservationLock",
    "Score",
    "StorageSpec",
    "TuneRequest",
    "TuneResult",
    "Worker",
    "WorkerReport",
    "best_trial",
    "case_budgets",
    "check_budget",
    "check_default_score",
    "check_torque_limit",
    "combined_summary",
    "combined_text",
    "gain_toml",
    "job_seed",
    "load_study",
    "open_storage",
    "run_worker",
    "scoring_frame",
    "shared_torque_limits",
    "summary_text",
    "trials_frame",
    "tune",
    "validate",
    "write_combined_summary",
    "write_outputs",
]
