"""Whatever ends a command, its worker processes end with it: the parent alone is killed here
(``kill -9`` or ``kill -TERM`` of its pid, as a CI runner's timeout does), while its workers are
busy, and every process it started must be gone within a few seconds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

if not Path("/proc/self/stat").is_file():
    pytest.skip("needs Linux's /proc to find a process's children", allow_module_level=True)

GONE_WITHIN = 5.0  # [s]
COMMANDS = {
    "compare": ("compare", "--set", "case.duration=30", "--world", "none", "--jobs", "2", "--quiet"),
    "tune": (
        "tune",
        "--controller",
        "pid",
        "--case",
        "simulation",
        "--set",
        "case.duration=30",
        "--prune",  # pruning needs the worker processes (the batch path has none)
        "--trials",
        "50",
        "--jobs",
        "2",
        "--quiet",
    ),
}


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of ``pid``, None when there is no such process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[1])


def _children(parent: int) -> set[int]:
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            stat = _stat(int(entry))
            if stat is not None and stat[1] == parent and stat[0] != "Z":
                found.add(int(entry))
    return found


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] != "Z"  # a zombie has ended (only its exit status is left)


@pytest.mark.parametrize(
    ("command", "signal_number"),
    [("compare", signal.SIGKILL), ("compare", signal.SIGTERM), ("tune", signal.SIGKILL)],
    ids=["compare-kill-9", "compare-term", "tune-jobs-kill-9"],
)
def test_no_worker_outlives_its_parent(tmp_path: Path, command: str, signal_number: int) -> None:
    args = [*COMMANDS[command], "--runs" if command == "compare" else "--out", str(tmp_path / "out")]
    parent = subprocess.Popen(
        [sys.executable, "-c", "from rafnn_cli.cli import main; main()", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2:  # both workers forked (or spawned) and busy
            assert parent.poll() is None, "the command ended before its workers started"
            assert time.monotonic() < deadline, "no workers after 120 s"
            time.sleep(0.05)
            workers = _children(parent.pid)
        time.sleep(1.0)  # the workers are running their jobs now
        workers |= _children(parent.pid)
        os.kill(parent.pid, signal_number)
        parent.wait(timeout=30)
        deadline = time.monotonic() + GONE_WITHIN
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [pid for pid in workers if _alive(pid)], "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for pid in workers:  # a worker that outlived the test's parent (the test failed): ended here
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
