"""A ``warning:`` line is output, not progress: it reaches stderr when stderr is a file (CI, a
pipe), with ``--quiet`` or without. The commands run as subprocesses with stderr redirected."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SHORT = ("--case", "simulation", "--set", "case.duration=0.3", "--world", "none", "--format", "json")


def _rafnn(*args: str | Path, stderr: Path) -> int:
    command = [sys.executable, "-c", "from rafnn_cli.cli import main; main()", *(str(a) for a in args)]
    with stderr.open("w") as stream:  # a file: not a terminal
        return subprocess.run(command, stdout=subprocess.DEVNULL, stderr=stream, check=False).returncode


def _only_log(folder: Path) -> Path:
    (log,) = folder.glob("*.mcap")
    return log


@pytest.mark.parametrize(
    ("command", "quiet"), [("compare", False), ("compare", True), ("simulate", True)], ids=["compare", "quiet", "sim"]
)
def test_a_damaged_store_log_is_a_warning_line_off_a_terminal(tmp_path: Path, command: str, quiet: bool) -> None:
    runs = tmp_path / "runs"
    first = _rafnn("compare", *SHORT, "--controller", "pid", "--runs", runs, stderr=tmp_path / "first.txt")
    assert first == 0, (tmp_path / "first.txt").read_text()
    log = _only_log(runs / "simulation" / "pid")
    data = bytearray(log.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside a chunk: its CRC fails
    log.write_bytes(bytes(data))

    args = [*SHORT, "--controller", "pid", "--runs", runs, *(["--quiet"] if quiet else [])]
    if command == "simulate":
        args = [a for a in args if a not in ("--world", "none")]
    stderr = tmp_path / "stderr.txt"
    assert _rafnn(command, *args, stderr=stderr) == 0, stderr.read_text()
    warnings = [line for line in stderr.read_text().splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 1, stderr.read_text()
    assert str(log) in warnings[0] and "damaged" in warnings[0] and "kept as it is" in warnings[0]
    assert log.read_bytes() == bytes(data)  # the damaged file is kept, the fresh log beside it
    assert (log.parent / f"{log.stem}-1.mcap").is_file()


@pytest.mark.slow
def test_a_swapped_store_log_is_a_warning_line_off_a_terminal(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for controller in ("pid", "nn"):
        made = _rafnn("compare", *SHORT, "--controller", controller, "--runs", runs, stderr=tmp_path / "made.txt")
        assert made == 0, (tmp_path / "made.txt").read_text()
    pid_log, nn_log = _only_log(runs / "simulation" / "pid"), _only_log(runs / "simulation" / "nn")
    shutil.copyfile(nn_log, pid_log)  # the pid configuration's name now holds the NN run
    stderr = tmp_path / "stderr.txt"
    assert _rafnn("compare", *SHORT, "--controller", "pid", "--runs", runs, "--quiet", stderr=stderr) == 0
    warnings = [line for line in stderr.read_text().splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 1 and str(pid_log) in warnings[0] and "another configuration" in warnings[0], warnings
