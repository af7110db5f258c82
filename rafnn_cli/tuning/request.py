"""What a tuning run was asked to do, checked before anything is written."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rafnn_cli.errors import InputError

if TYPE_CHECKING:
    pass

DEFAULT_OBJECTIVE = "window.rms_error"
ALL_CASES = ("simulation", "payload", "disturbance")  # --controller all: the multi-case objective


@dataclass(frozen=True)
class TuneRequest:
    """One controller's tuning run, as the command line asked for it (picklable for workers)."""

    controller: str
    space: str  # name in data/search-spaces or a file
    cases: tuple[str, ...]
    overrides: tuple[str, ...] = ()
    objective: str = DEFAULT_OBJECTIVE
    multi_objective: bool = False
    prune: bool = False  # a median pruner judges the running objective after the transient (--prune)
    trials: int = 200
    timeout: float | None = None
    seed: int = 0
    jobs: int = 1
    storage: str | None = None
    study: str | None = None
    out: Path = Path("tune")
    # The torque constraint's limit per case, window.torque_total_variation [N m/s]: empty = each
    # case's limit is this controller's default gains' value ("own"); else (case, limit) pairs,
    # the same for every controller of a fair comparison: the roughest shipped default's ("shared",
    # :func:`rafnn_cli.tuning.run.shared_torque_limits`) or 1.5 × TV(τ*) ("budget",
    # :mod:`rafnn_cli.analysis.torque_budget`).
    torque_limits: tuple[tuple[str, float], ...] = ()
    space_base: str | None = None  # the gain set the space is centred on (None: the file's ``base``)
    torque_limit_mode: str = "own"  # where torque_limits come from: own, shared or budget (TORQUE_LIMIT_MODES)

    @property
    def study_name(self) -> str:
        return self.study or f"{self.controller}-{'+'.join(self.cases)}"

    @property
    def out_dir(self) -> Path:
        return self.out / self.controller


TORQUE_LIMIT_MODES = ("own", "shared", "budget")


def check_torque_limit(mode: str) -> str:
    if mode not in TORQUE_LIMIT_MODES:
        raise InputError("--torque-limit", f"unknown mode {mode!r} (choose from {', '.join(TORQUE_LIMIT_MODES)})")
    return mode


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
