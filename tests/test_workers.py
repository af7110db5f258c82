"""Runs in worker processes: the same logs, numbers and errors as one after the other."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from rafnn_cli._workers import Workers
from rafnn_cli.errors import InputError
from tests.cli_helpers import invoke


def _square_or_fail(value: int) -> int:
    if value < 0:
        raise InputError(f"item {value}", "is negative")
    return value * value


def _pid(_: object) -> int:
    return os.getpid()


def test_one_job_runs_here_in_order_when_asked() -> None:
    calls: list[int] = []
    workers = Workers(1)
    futures = [workers.submit(calls.append, index) for index in range(3)]
    assert calls == []  # nothing runs before its result is asked for, as in a plain loop
    futures[1].result()
    assert calls == [1]
    assert workers.map(_pid, range(2)) == [os.getpid()] * 2


def test_workers_give_the_results_and_errors_in_order() -> None:
    with Workers(2) as workers:
        if not workers.parallel:
            pytest.skip("this platform cannot fork")
        assert workers.map(_square_or_fail, range(6)) == [0, 1, 4, 9, 16, 25]
        assert set(workers.map(_pid, range(4))) - {os.getpid()}  # other processes did the work
        with pytest.raises(InputError) as raised:  # comes back whole: where and reason
            workers.submit(_square_or_fail, -2).result()
    assert (raised.value.where, raised.value.reason) == ("item -2", "is negative")


def test_compare_in_worker_processes_writes_the_same_logs_and_numbers(tmp_path: Path) -> None:
    documents = {}
    for jobs in ("1", "2"):
        runs = tmp_path / f"runs-{jobs}"
        result = invoke(
            "compare", "--set", "case.duration=0.3", "--runs", runs, "--format", "json", "--jobs", jobs, "--quiet"
        )
        assert result.exit_code == 0, result.stderr
        document = json.loads(result.stdout)
        for record in document["records"]:
            record["log"] = str(Path(record["log"]).relative_to(runs))
        for world in document["worlds"]:
            for record in world["records"]:
                record["log"] = str(Path(record["log"]).relative_to(runs))
        documents[jobs] = document
    assert documents["1"] == documents["2"]
    logs = sorted(path.relative_to(tmp_path / "runs-1") for path in (tmp_path / "runs-1").rglob("*.mcap"))
    assert len(logs) == 9 + 2 * 15
    for log in logs:
        assert (tmp_path / "runs-1" / log).read_bytes() == (tmp_path / "runs-2" / log).read_bytes(), log
