"""A read-only run store (an archived or mounted run folder) can be compared and reported when
every log is reused; a command that must write a log into it says where, exit 2.

The store is made read-only for real: ``chmod -R a-w``, and the command runs as a subprocess
that the kernel holds to those permissions. A normal user is; root is not (its
CAP_DAC_OVERRIDE writes anywhere), so as root the command runs under ``setpriv`` with that
capability (and CAP_DAC_READ_SEARCH) dropped from its bounding set: still root, still the
owner, but every write into the store is refused with EACCES, as on an archive.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

SHORT = ("--case", "simulation", "--controller", "pid", "--set", "case.duration=0.3", "--world", "none")


def _held_to_permissions() -> list[str]:
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: nothing holds root to a read-only folder")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search"]


def _rafnn(*args: str | Path, read_only: bool = False) -> subprocess.CompletedProcess[str]:
    prefix = _held_to_permissions() if read_only else []
    command = [*prefix, sys.executable, "-c", "from rafnn_cli.cli import main; main()", *(str(a) for a in args)]
    environment = {**os.environ, "SOURCE_DATE_EPOCH": "1798761600"}  # the report's timestamp line
    return subprocess.run(command, capture_output=True, text=True, check=False, env=environment)


def _make_read_only(folder: Path) -> None:
    for path in [folder, *folder.rglob("*")]:
        mode = path.stat().st_mode
        path.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _restore(folder: Path) -> None:
    for path in [folder, *folder.rglob("*")]:
        path.chmod(path.stat().st_mode | stat.S_IWUSR)


def _contents(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


@pytest.fixture()
def read_only_store(tmp_path: Path):
    runs = tmp_path / "runs"
    made = _rafnn("compare", *SHORT, "--runs", runs)
    assert made.returncode == 0, made.stderr
    reused = _rafnn("compare", *SHORT, "--runs", runs)  # what every later compare prints (all reused)
    assert reused.returncode == 0, reused.stderr
    _make_read_only(runs)
    probe = _rafnn("-c", read_only=True)  # (an unknown option: only that the interpreter starts held)
    assert probe.returncode == 2
    held = subprocess.run([*_held_to_permissions(), "touch", str(runs / "probe")], capture_output=True, check=False)
    assert held.returncode != 0, "the store is not read-only for the command"
    yield runs, reused.stdout
    _restore(runs)


def test_compare_reuses_a_read_only_store(read_only_store: tuple[Path, str]) -> None:
    runs, first = read_only_store
    before = _contents(runs)
    again = _rafnn("compare", *SHORT, "--runs", runs, read_only=True)
    assert again.returncode == 0, again.stderr
    assert again.stdout == first and again.stderr == ""
    as_json = _rafnn(
        "compare", *SHORT, "--runs", runs, "--format", "json", read_only=True
    )  # every metric: a cache miss
    assert as_json.returncode == 0, as_json.stderr
    assert _contents(runs) == before


def test_a_log_that_must_be_made_in_a_read_only_store_is_named(read_only_store: tuple[Path, str]) -> None:
    runs, _ = read_only_store
    before = _contents(runs)
    longer = [a if a != "case.duration=0.3" else "case.duration=0.4" for a in SHORT]
    result = _rafnn("compare", *longer, "--runs", runs, read_only=True)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --runs: the log of simulation/pid must be written: ")
    assert f"{runs / 'simulation' / 'pid'} is not writable" in lines[0]
    assert _contents(runs) == before


SIMULATE = ("simulate", "--case", "simulation", "--controller", "pid", "--set", "case.duration=0.3")


def test_simulate_reuses_a_read_only_store(read_only_store: tuple[Path, str]) -> None:
    runs, _ = read_only_store
    before = _contents(runs)
    again = _rafnn(*SIMULATE, "--runs", runs, "--format", "json", read_only=True)
    assert again.returncode == 0, again.stderr
    assert again.stderr == ""
    assert _contents(runs) == before
    forced = _rafnn(*SIMULATE, "--runs", runs, "--force", read_only=True)  # --force makes the run again
    assert forced.returncode == 2
    lines = forced.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --runs: the log of simulation/pid must be written: ")
    assert _contents(runs) == before


@pytest.mark.slow
def test_report_reuses_a_read_only_store(tmp_path: Path) -> None:
    shipped = (Path(__file__).parents[1] / "pipelines" / "paper.toml").read_text()
    small = shipped[: shipped.index("[report.proof]")]  # no per-world sections, no rate study: the report's runs only
    small = small.replace("# duration = 2.0 ", "duration = 1.0 ").replace('worlds = ["paper", "rig"]', "worlds = []")
    pipeline = tmp_path / "small.toml"
    pipeline.write_text(small)
    runs = tmp_path / "runs"
    made = _rafnn("report", "--pipeline", pipeline, "--runs", runs, "--out", tmp_path / "first")
    assert made.returncode == 0, made.stderr
    _make_read_only(runs)
    try:
        before = _contents(runs)
        again = _rafnn("report", "--pipeline", pipeline, "--runs", runs, "--out", tmp_path / "again", read_only=True)
        assert again.returncode == 0, again.stderr
        assert _contents(runs) == before
        first = (tmp_path / "first" / "index.html").read_text()
        second = (tmp_path / "again" / "index.html").read_text()
        assert second == first.replace(str(tmp_path / "first"), str(tmp_path / "again"))
    finally:
        _restore(runs)


def test_a_read_only_store_keeps_its_latest_pointer(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    longer = [a if a != "case.duration=0.3" else "case.duration=0.4" for a in SHORT]
    for args in (SHORT, longer):  # latest.json ends pointing at the 0.4-s log
        made = _rafnn("compare", *args, "--runs", runs)
        assert made.returncode == 0, made.stderr
    pointer = runs / "simulation" / "pid" / "latest.json"
    _make_read_only(runs)
    try:
        before = _contents(runs)
        again = _rafnn("compare", *SHORT, "--runs", runs, read_only=True)  # reuses the 0.3-s log
        assert again.returncode == 0, again.stderr
        assert _contents(runs) == before and pointer.is_file()
    finally:
        _restore(runs)
