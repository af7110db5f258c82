"""Two `rafnn tune` worker processes share one study on a real PostgreSQL server.

Needs ``RAFNN_TEST_POSTGRES_URL`` (e.g. postgresql://rafnn:rafnn@127.0.0.1:5432/rafnn_ci, see
.ci/run). Without it the test is skipped, except under ``RAFNN_REQUIRE_SERVICES=1`` (CI), where
a missing server is a failure.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import uuid
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from rafnn_cli.tuning import StorageSpec

REPO = Path(__file__).resolve().parents[1]
TRIALS = 60


@pytest.fixture
def postgres_url() -> str:
    url = os.environ.get("RAFNN_TEST_POSTGRES_URL")
    if not url:
        reason = "RAFNN_TEST_POSTGRES_URL is not set: no PostgreSQL server for the shared-study test"
        if os.environ.get("RAFNN_REQUIRE_SERVICES") == "1":
            pytest.fail(f"{reason} (RAFNN_REQUIRE_SERVICES=1)")
        pytest.skip(reason)
    return StorageSpec.parse(url, Path(".")).url  # with the installed driver named


def worker(url: str, study: str, seed: int, out: Path) -> subprocess.Popen[str]:
    options = ["--trials", str(TRIALS), "--storage", url, "--study", study, "--seed", str(seed), "--out", str(out)]
    command = [sys.executable, "-m", "rafnn_cli.cli", "tune", "--controller", "rafnn", "--set", "case.duration=2"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [*command, *options], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_two_workers_fill_one_study_exactly(postgres_url: str, tmp_path: Path) -> None:
    study_name = f"rafnn-test-{uuid.uuid4().hex[:8]}"
    workers = [worker(postgres_url, study_name, seed, tmp_path / f"w{seed}") for seed in (1, 2)]
    try:
        for process in workers:
            _, stderr = process.communicate(timeout=300)
            assert process.returncode == 0, stderr
        study = optuna.load_study(study_name=study_name, storage=postgres_url)
        trials = study.get_trials()
        complete = [t for t in trials if t.state == TrialState.COMPLETE]
        assert len(complete) == TRIALS  # none lost, no overshoot
        assert len({t.number for t in trials}) == len(trials)  # distinct numbers
        assert not [t for t in trials if t.state in (TrialState.RUNNING, TrialState.WAITING)]
        recorded = [tuple(sorted(t.params.items())) for t in complete]
        assert len(set(recorded)) == len(recorded)  # each complete trial's parameters recorded once
        assert sum(bool(t.user_attrs.get("defaults")) for t in complete) == 1
        hosts_pids = {t.user_attrs["worker"] for t in complete}
        assert len(hosts_pids) == 2  # both workers contributed
    finally:
        for process in workers:
            if process.poll() is None:
                process.kill()
        with contextlib.suppress(KeyError):
            optuna.delete_study(study_name=study_name, storage=postgres_url)
