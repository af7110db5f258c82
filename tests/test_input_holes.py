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


@pytest.mark.slow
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


# ------------------------------------------------------------------- tolerances carry their unit


@pytest.mark.parametrize("value", ["5", "1.5", "100"])
def test_a_bare_tolerance_above_one_is_refused(tmp_path: Path, value: str) -> None:
    result = invoke("compare", "--controller", "pid", "--tolerance", value, "--runs", tmp_path / "runs")
    assert_one_line_error(result, "--tolerance", f"write {value}%")
    assert files_under(tmp_path) == []


def test_a_tolerance_is_a_percentage_or_a_fraction() -> None:
    from rafnn_cli.commands.compare import parse_tolerance

    assert parse_tolerance("5%") == pytest.approx(0.05)
    assert parse_tolerance("0.05") == 0.05
    assert parse_tolerance("1") == 1.0
    assert parse_tolerance("500%") == 5.0  # said with its unit: meant


# ------------------------------------------------------------------- seeds: one range


@pytest.mark.parametrize(
    ("command", "seed"),
    [
        (("simulate", "--controller", "pid", "--duration", "0.2", "--runs"), str(2**64)),
        (("simulate", "--controller", "pid", "--duration", "0.2", "--runs"), str(2**32)),
        (("compare", "--controller", "pid", "--runs"), str(2**64)),
        (("compare", "--controller", "pid", "--runs"), "-1"),
        (("tune", "--controller", "pid", "--trials", "1", "--out"), "-1"),
        (("tune", "--controller", "pid", "--trials", "1", "--out"), str(2**64)),
    ],
)
def test_a_seed_out_of_range_is_one_line(tmp_path: Path, command: tuple[str, ...], seed: str) -> None:
    result = invoke(*command, tmp_path / "out", "--seed", seed)
    assert_one_line_error(result, "--seed")
    assert files_under(tmp_path) == []


def test_a_pipeline_seed_out_of_range_is_one_line(tmp_path: Path) -> None:
    shipped = (Path(__file__).parents[1] / "pipelines" / "paper.toml").read_text()
    assert "\nseed = 0 " in shipped
    pipeline = tmp_path / "pipeline.toml"
    pipeline.write_text(shipped.replace("\nseed = 0 ", f"\nseed = {2**32} "))
    result = invoke("report", "--pipeline", pipeline, "--out", tmp_path / "report", "--runs", tmp_path / "runs")
    assert_one_line_error(result, "pipeline.toml: report.seed: must be <= 4294967295")
    assert files_under(tmp_path) == [pipeline]


# ------------------------------------------------------------------- the gain-set rule


@pytest.mark.parametrize("rate", ["1000", "continuous"])
def test_a_gain_set_name_is_for_every_controller_run(tmp_path: Path, rate: str) -> None:
    runs = tmp_path / "runs"
    result = invoke("simulate", "--rate", rate, "--gains", "paper", "--duration", "0.2", "--runs", runs)
    assert_one_line_error(result, "--gains", "no gain set 'paper' for nn, pid", "rafnn=paper")
    alone = invoke("simulate", "--rate", rate, "--controller", "pid", "--gains", "paper", "--runs", runs)
    assert_one_line_error(alone, "--gains", "unknown gain set 'paper' for controller pid")
    assert files_under(tmp_path) == []
    other = invoke("simulate", "--controller", "pid", "--gains", "rafnn=paper", "--runs", runs)
    assert_one_line_error(other, "--gains", "controller 'rafnn' is not being run")
    assert files_under(tmp_path) == []


def test_controller_equals_name_gives_one_controller_its_set(tmp_path: Path) -> None:
    result = invoke(
        "simulate",
        "--rate",
        "continuous",
        "--gains",
        "rafnn=paper",
        "--duration",
        "0.2",
        "--runs",
        tmp_path / "runs",
        "--format",
        "json",
    )
    assert result.exit_code == 0, result.stderr
    gain_sets = {run["controller"]: run["gain_set"] for run in json.loads(result.stdout)}
    assert gain_sets == {"rafnn": "paper", "nn": "default", "pid": "default"}


# ------------------------------------------------------------------- tune journals


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (b"garbage{{{\n", "line 1: not a record of an Optuna journal"),
        (b'{"op_code":0,"worker_id":"w","study_name":"s","directions":[1]}\n{"op_code":4,"work', "line 2"),
        (b"\xff\xfe\x00\n", "line 1: not a record"),
    ],
    ids=["garbage", "cut", "binary"],
)
def test_a_journal_that_cannot_be_read_is_named_and_locks_nothing(
    tmp_path: Path, content: bytes, fragment: str
) -> None:
    out = tmp_path / "tune"
    out.mkdir()
    journal = out / "optuna-journal.log"
    journal.write_bytes(content)
    result = invoke("tune", "--controller", "pid", "--trials", "1", "--out", out)
    assert_one_line_error(result, str(journal), fragment)
    assert files_under(tmp_path) == [journal] and journal.read_bytes() == content  # no lock file, untouched


def test_a_cut_journal_says_where_its_whole_records_end(tmp_path: Path) -> None:
    whole = b'{"op_code":0,"worker_id":"w","study_name":"s","directions":[1]}\n'
    journal = tmp_path / "j.log"
    journal.write_bytes(whole + b'{"op_code":4')
    result = invoke("tune", "--controller", "pid", "--trials", "1", "--storage", journal, "--out", tmp_path / "o")
    assert_one_line_error(result, "j.log", f"truncate -s {len(whole)}")


# ------------------------------------------------------------------- latest.json


def _store_folder(tmp_path: Path) -> Path:
    runs = tmp_path / "runs"
    made = invoke("simulate", "--controller", "pid", "--duration", "0.2", "--runs", runs, "--quiet")
    assert made.exit_code == 0, made.stderr
    return runs / "simulation" / "pid"


@pytest.mark.parametrize("name", ["../../elsewhere.mcap", "/etc/passwd", "..", "sub/x.mcap", "link.mcap"])
def test_latest_json_may_only_name_a_file_in_its_folder(tmp_path: Path, name: str) -> None:
    folder = _store_folder(tmp_path)
    outside = tmp_path / "elsewhere.mcap"
    outside.write_bytes((next(folder.glob("*.mcap"))).read_bytes())  # a valid log, outside the store
    (folder / "link.mcap").symlink_to(outside)
    (folder / "latest.json").write_text(json.dumps({"format": "rafnn.runs-latest/1", "log": name}))
    for command in (("metrics",), ("plot",), ("export", "--format", "csv", "--out", str(tmp_path / "x.csv"))):
        result = invoke(*command[:1], folder, *command[1:])
        assert_one_line_error(result, "latest.json", "may only name a file in its folder")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("text", ["{", "[]", '{"log": 3}', "\xff"])
def test_a_malformed_latest_json_is_reported_as_malformed(tmp_path: Path, text: str) -> None:
    folder = _store_folder(tmp_path)
    (folder / "latest.json").write_bytes(text.encode("latin-1"))
    assert_one_line_error(invoke("metrics", folder), "latest.json: malformed")


def test_a_folder_without_latest_json_is_still_said_so(tmp_path: Path) -> None:
    folder = _store_folder(tmp_path)
    (folder / "latest.json").unlink()
    assert_one_line_error(invoke("metrics", folder), "a folder without latest.json")


# ------------------------------------------------------------------- plot and export: --reference-topic


def test_plot_and_export_read_a_foreign_logs_reference_from_its_topic(tmp_path: Path) -> None:
    from rafnn_cli.logs import runlog
    from tests.test_ros2_bags import _write_bag

    bag = tmp_path / "robot.mcap"
    _write_bag(bag, 400.0, "joint_state")  # its desired trajectory on /reference_states
    unnamed = invoke("plot", bag, "--out", tmp_path / "a.svg")
    assert_one_line_error(unnamed, "robot.mcap", "--reference-topic")

    topic = ("--reference-topic", "/reference_states")
    assert invoke("plot", bag, "--out", tmp_path / "a.svg", *topic).exit_code == 0
    assert "<svg" in (tmp_path / "a.svg").read_text()
    csv, copy = tmp_path / "bag.csv", tmp_path / "ros2.mcap"
    result = invoke("export", bag, "--format", "csv", "--out", csv, "--ros2", copy, *topic)
    assert result.exit_code == 0, result.stderr
    header = csv.read_text().splitlines()[0].split(",")
    assert {"ref_position_1", "ref_position_3", "error_position_2"} <= set(header)
    expected = runlog.read_run_log(bag, reference_topic="/reference_states").frame
    again = runlog.read_run_log(copy).frame  # the ROS 2 copy holds the reference as /reference
    import numpy as np

    for column in ("ref_position_1", "ref_position_3", "error_position_2"):
        np.testing.assert_array_equal(again[column].to_numpy(), expected[column].to_numpy(), err_msg=column)
