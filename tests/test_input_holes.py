"""Input holes: each bad input is exit 2 with one line, and leaves no file behind."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli_helpers import assert_one_line_error, files_under, invoke

NOT_UTF8 = b'[case]\nname = "caf\xe9"\n\xff\xfe\n'


@pytest.mark.parametrize(
    ("command", "option"),
    [
        (("simulate", "--controller", "pid"), "--case"),
        (("simulate", "--controller", "pid"), "--gains"),
        (("report",), "--pipeline"),
        (("tune", "--controller", "pid", "--trials", "1"), "--space"),
    ],
)
def test_a_file_that_is_not_utf8_is_one_line(tmp_path: Path, command: tuple[str, ...], option: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_bytes(NOT_UTF8)
    out = tmp_path / "out"
    result = invoke(*command, option, bad, "--runs" if command[0] != "tune" else "--out", out)
    assert_one_line_error(result, "bad.toml", "not UTF-8")
    assert files_under(out) == []


@pytest.mark.parametrize("name", ["../../etc", "..", "a/b", ".hidden", "x\\y", "tab\there"])
def test_a_case_name_that_would_leave_the_store_is_refused(tmp_path: Path, name: str) -> None:
    runs = tmp_path / "deep" / "runs"
    result = invoke(
        "simulate", "--controller", "pid", "--duration", "0.2", "--runs", runs, "--set", f"case.name={json.dumps(name)}"
    )
    assert_one_line_error(result, "case.name", "cannot name a folder")
    assert files_under(tmp_path) == []


def test_a_case_file_naming_an_escaping_case_is_refused(tmp_path: Path) -> None:
    case = tmp_path / "mine.toml"
    case.write_text('[case]\nname = "../../../tmp/evil"\nduration = 0.2\n')
    result = invoke("compare", "--case", case, "--controller", "pid", "--runs", tmp_path / "runs")
    assert_one_line_error(result, "mine.toml", "case.name")
    assert files_under(tmp_path) == [case]


def test_controller_names_from_files_cannot_reach_a_path(tmp_path: Path) -> None:
    gains = tmp_path / "gains.toml"
    gains.write_text('controller = "../../etc"\nproportional = 1.0\n')
    result = invoke("simulate", "--controller", "pid", "--gains", gains, "--runs", tmp_path / "runs")
    assert_one_line_error(result, "--gains", "'../../etc'")
    pipeline = tmp_path / "pipeline.toml"
    pipeline.write_text('[report]\n[report.controllers]\n"../../etc" = "default"\n')
    result = invoke("report", "--pipeline", pipeline, "--out", tmp_path / "report", "--runs", tmp_path / "runs")
    assert_one_line_error(result, "pipeline.toml", "unknown controller")
    assert files_under(tmp_path) == sorted([gains, pipeline])


def test_a_study_name_that_would_escape_is_refused(tmp_path: Path) -> None:
    result = invoke("tune", "--controller", "pid", "--trials", "1", "--study", "../../etc", "--out", tmp_path / "tune")
    assert_one_line_error(result, "--study", "cannot name a folder")
    assert files_under(tmp_path) == []


@pytest.mark.parametrize("storage", ["{blocker}/sub/journal.log", "sqlite:///{blocker}/study.db", "{blocker}/j.log"])
def test_storage_under_a_file_is_one_line(tmp_path: Path, storage: str) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = invoke(
        "tune",
        "--controller",
        "pid",
        "--trials",
        "1",
        "--storage",
        storage.format(blocker=blocker),
        "--out",
        tmp_path / "tune",
    )
    assert_one_line_error(result, "--storage", "a-file")
    assert files_under(tmp_path) == [blocker] and blocker.read_text() == "not a folder"


def _baseline(records: list[dict]) -> str:
    return json.dumps({"schema": "rafnn.metrics/1", "records": records})


@pytest.fixture(scope="module")
def small_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("holes") / "runs"
    result = invoke(
        "compare", "--case", "simulation", "--controller", "pid,nn", "--runs", runs, "--set", "case.duration=1.5"
    )
    assert result.exit_code == 0, result.stderr
    return runs


def _gate(runs: Path, baseline: Path, *extra: str):
    return invoke(
        "compare", "--case", "simulation", "--controller", "pid,nn", "--runs", runs, "--set", "case.duration=1.5",
        "--baseline", baseline, "--format", "json", *extra,
    )  # fmt: skip


def test_the_gate_fails_on_an_empty_or_partial_baseline(small_store: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.json"
    empty.write_text(_baseline([]))
    result = _gate(small_store, empty)
    assert result.exit_code == 1 and "nothing compared" in result.stderr
    assert json.loads(result.stdout)["gate"]["passed"] is False
    assert _gate(small_store, empty, "--allow-missing").exit_code == 1  # nothing compared never passes
    full = tmp_path / "full.json"
    assert _gate(small_store, empty, "--save-baseline", full).exit_code == 1
    records = json.loads(full.read_text())["records"]
    assert _gate(small_store, full).exit_code == 0
    partial = tmp_path / "partial.json"
    partial.write_text(_baseline(records[:1]))
    result = _gate(small_store, partial)
    assert result.exit_code == 1 and "not in the baseline" in result.stderr
    assert _gate(small_store, partial, "--allow-missing").exit_code == 0
    fewer = tmp_path / "fewer.json"
    fewer.write_text(
        _baseline([{**r, "metrics": {"window.rms_error": r["metrics"]["window.rms_error"]}} for r in records])
    )
    assert _gate(small_store, fewer).exit_code == 1
    assert _gate(small_store, fewer, "--metric", "window.rms_error").exit_code == 0


def test_save_baseline_refuses_an_existing_file_without_force(small_store: Path, tmp_path: Path) -> None:
    committed = tmp_path / "paper.json"
    committed.write_text("the committed baseline\n")
    args = (
        "compare",
        "--case",
        "simulation",
        "--controller",
        "pid",
        "--runs",
        small_store,
        "--set",
        "case.duration=1.5",
    )
    result = invoke(*args, "--save-baseline", committed)
    assert_one_line_error(result, "--save-baseline", "exists", "--force")
    assert committed.read_text() == "the committed baseline\n"
    assert invoke(*args, "--save-baseline", committed, "--force").exit_code == 0
    assert json.loads(committed.read_text())["schema"] == "rafnn.metrics/1"
    assert files_under(tmp_path) == [committed]


def test_a_run_that_would_not_fit_memory_is_refused_with_the_number(tmp_path: Path) -> None:
    # simulate streams the run into its log: ~128 B per sample, so 45 000 s (4.5e7 samples) do not fit
    result = invoke("simulate", "--controller", "pid", "--duration", "45000", "--runs", tmp_path / "runs")
    assert_one_line_error(result, "--duration", "45000 s logged at 1000 Hz", "4.5e+07 samples", "5.8 GB", "limit 4 GiB")
    assert files_under(tmp_path) == []


def test_logs_that_would_not_fit_the_disk_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _path: usage(10**9, 10**9 - 10**6, 10**6))
    result = invoke("simulate", "--controller", "all", "--duration", "2", "--runs", tmp_path / "runs")
    assert_one_line_error(result, "--runs", "up to 0.01 GB", "0.00 GB free")
    assert files_under(tmp_path) == []
