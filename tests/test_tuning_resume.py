"""A study killed and resumed ends with the same trials and best gains as one run through.

The kill is real: `rafnn tune` runs as a subprocess, and as soon as its journal shows the
parameters of the trial after the KILL_AFTER-th complete one (that trial is running), the process
gets SIGKILL. The same command then resumes the study to the same budget.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest

TRIALS = 7
KILL_AFTER = 3  # complete trials in the journal when the next one's parameters appear
TUNE = (
    "tune",
    "--controller",
    "pid",
    "--case",
    "simulation",
    "--set",
    "case.duration=2.0",
    "--trials",
    str(TRIALS),
    "--seed",
    "7",
    "--quiet",
    "--format",
    "json",
)
SET_TRIAL_PARAM, SET_TRIAL_STATE_VALUES, COMPLETE = 5, 6, 1  # Optuna's journal operation codes, TrialState


def _tune(out: Path) -> subprocess.Popen[str]:
    command = [sys.executable, "-c", "from rafnn_cli.cli import main; main()", *TUNE, "--out", str(out)]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _running_after(journal: Path, complete: int) -> bool:
    """Whether the journal holds ``complete`` complete trials and then a parameter of another."""
    if not journal.is_file():
        return False
    seen = 0
    for line in journal.read_text().splitlines():
        try:
            record = json.loads(line)
        except ValueError:
            continue  # a line being written
        if record["op_code"] == SET_TRIAL_STATE_VALUES and record.get("state") == COMPLETE:
            seen += 1
        elif record["op_code"] == SET_TRIAL_PARAM and seen >= complete:
            return True
    return False


def _trials(out: Path) -> tuple[list[tuple[dict[str, float], float]], dict[str, float], str, list[str]]:
    """The complete trials (parameters, value) in order, the best trial's parameters, best.toml,
    and every trial's outcome."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(out / "optuna-journal.log")))
    study = optuna.load_study(study_name="pid-simulation", storage=storage)
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    outcomes = [str(t.user_attrs.get("outcome")) for t in study.trials]
    best = (out / "pid" / "best.toml").read_text()
    return [(t.params, t.value) for t in complete], study.best_trial.params, best, outcomes


def _running_trials(out: Path) -> int:
    """How many trials the journal in ``out`` leaves running (neither complete nor failed)."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(out / "optuna-journal.log")))
    study = optuna.load_study(study_name="pid-simulation", storage=storage)
    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)))


@pytest.mark.slow
def test_a_study_killed_and_resumed_ends_as_one_run_through(tmp_path: Path) -> None:
    through = _tune(tmp_path / "through")
    _, errors = through.communicate(timeout=300)
    assert through.returncode == 0, errors

    resumed = tmp_path / "resumed"
    killed = _tune(resumed)
    deadline = time.monotonic() + 300
    while not _running_after(resumed / "optuna-journal.log", KILL_AFTER):
        assert killed.poll() is None, "the study ended before the kill point"
        assert time.monotonic() < deadline
        time.sleep(0.01)
    os.kill(killed.pid, signal.SIGKILL)
    killed.communicate(timeout=60)
    # the trial that was running when the signal landed (a trial is a few milliseconds: on a busy
    # machine the signal may land between two trials, and then none is left running)
    left_running = _running_trials(resumed)
    assert left_running <= 1
    again = _tune(resumed)
    _, errors = again.communicate(timeout=300)
    assert again.returncode == 0, errors

    expected, resumed_trials = _trials(tmp_path / "through"), _trials(resumed)
    assert len(expected[0]) == TRIALS
    assert resumed_trials[3].count("abandoned") == left_running  # the trial running at the kill, failed on resume
    assert resumed_trials[0] == expected[0]  # the same parameters and values, trial by trial (exactly)
    assert resumed_trials[1] == expected[1]  # the same best gains
    assert resumed_trials[2] == expected[2]  # best.toml byte for byte
