"""The run store through the commands: the README tour loses no log, concurrent runs keep theirs, `rafnn runs`."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from rafnn_cli.logs.runlog import read_log_metadata
from tests.cli_helpers import assert_one_line_error, invoke

PID_GAINS = (
    'controller = "pid"\nproportional = {p}\nintegral = [24000.0, 18000.0, 6000.0]\n'
    "derivative = [300.0, 200.0, 80.0]\noutput_limit = 300.0\nintegral_limit = 1.0\n"
)


def snapshot(runs: Path) -> dict[Path, str]:
    """Every log under ``runs`` and the sha256 of its bytes."""
    return {path: hashlib.sha256(path.read_bytes()).hexdigest() for path in sorted(runs.rglob("*.mcap"))}


def assert_kept(before: dict[Path, str], runs: Path) -> dict[Path, str]:
    now = snapshot(runs)
    for path, digest in before.items():
        assert now.get(path) == digest, f"{path} was removed or changed"
    return now


@pytest.mark.slow
def test_the_readme_tour_keeps_every_finished_log(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    step = invoke("simulate", "--case", "payload", "--runs", runs)
    assert step.exit_code == 0, step.stderr
    logs = snapshot(runs)
    assert len(logs) == 3
    step = invoke(
        "simulate", "--case", "disturbance", "--controller", "rafnn", "--gains", "paper-literal",
        "--duration", "30", "--runs", runs, "--format", "json",
    )  # fmt: skip
    assert step.exit_code == 1, step.stderr  # the literal law diverges
    (diverged,) = json.loads(step.stdout)
    assert diverged["status"] == "diverged" and Path(diverged["log"]).is_file()
    logs = assert_kept(logs, runs)
    assert len(logs) == 4
    for args in ((), ("--samples", "2"), ("--seed", "1")):
        step = invoke("compare", "--runs", runs, "--format", "json", *args)
        assert step.exit_code == 0, step.stderr
        for record in json.loads(step.stdout)["records"]:
            # the hash compare names is the hash of the file it read
            assert read_log_metadata(Path(record["log"]))["config_hash"] == record["config_hash"]
        before = len(logs)
        logs = assert_kept(logs, runs)
        if args == ("--seed", "1"):
            assert len(logs) >= before + 9  # nine new configurations (more with every world compared)
    step = invoke("report", "--runs", runs, "--out", tmp_path / "report", "--format", "json")
    assert step.exit_code == 0, step.stderr
    logs = assert_kept(logs, runs)
    assert Path(diverged["log"]) in logs
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    for record in metrics["records"]:
        assert read_log_metadata(Path(record["log"]))["config_hash"] == record["config_hash"]
    page = (tmp_path / "report" / "index.html").read_text()
    assert all(record["config_hash"][:16] in page for record in metrics["records"])


def _simulate(runs: Path, *args: str | Path) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "rafnn_cli.cli", "simulate", "--case", "simulation", "--controller", "pid"]
    return subprocess.Popen(
        [*command, "--duration", "3", "--runs", str(runs), "--format", "json", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_two_concurrent_runs_with_different_gains_both_keep_their_logs(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    files = []
    for p in (5000.0, 6000.0):
        gains = tmp_path / f"pid-{p:g}.toml"
        gains.write_text(PID_GAINS.format(p=p))
        files.append(gains)
    processes = [_simulate(runs, "--gains", gains) for gains in files]
    outputs = [process.communicate(timeout=120) for process in processes]
    assert [process.returncode for process in processes] == [0, 0], outputs
    logs = [Path(json.loads(stdout)[0]["log"]) for stdout, _ in outputs]
    assert logs[0] != logs[1] and all(log.is_file() for log in logs)
    assert sorted(runs.rglob("*.mcap")) == sorted(logs)
    # the log holds the gains as the file gives them: one number, every joint
    assert [read_log_metadata(log)["gains"]["proportional"] for log in logs] == [[5000.0], [6000.0]]


def test_two_concurrent_runs_of_one_configuration_leave_one_whole_log(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    processes = [_simulate(runs) for _ in range(2)]
    outputs = [process.communicate(timeout=120) for process in processes]
    assert [process.returncode for process in processes] == [0, 0], outputs
    (log,) = runs.rglob("*.mcap")
    assert {json.loads(stdout)[0]["log"] for stdout, _ in outputs} == {str(log)}
    assert [p for p in log.parent.iterdir() if p.name.endswith(".tmp")] == []
    check = invoke("runs", "--runs", runs, "--damaged")
    assert check.exit_code == 0 and "no logs" in check.stdout  # it verifies: not torn


def test_the_stop_hook_sequence_keeps_both_seeds(tmp_path: Path) -> None:
    first = invoke("simulate", "--case", "simulation", "--controller", "pid", "--duration", "1", "--runs", tmp_path)
    second = invoke(
        "simulate", "--case", "simulation", "--controller", "pid", "--duration", "1", "--seed", "9", "--runs", tmp_path
    )
    assert first.exit_code == second.exit_code == 0
    assert len(list(tmp_path.rglob("*.mcap"))) == 2


def test_a_flipped_byte_makes_simulate_run_again_beside_the_damaged_log(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    made = json.loads(
        invoke("simulate", "--controller", "pid", "--duration", "1", "--runs", runs, "--format", "json").stdout
    )
    log = Path(made[0]["log"])
    data = bytearray(log.read_bytes())
    data[len(data) // 3] ^= 0x01
    log.write_bytes(bytes(data))
    again = invoke("simulate", "--controller", "pid", "--duration", "1", "--runs", runs, "--format", "json")
    assert again.exit_code == 0, again.stderr
    (record,) = json.loads(again.stdout)
    assert not record["reused"] and record["log"] != str(log) and log.read_bytes() == bytes(data)
    assert f"warning: {log}: damaged" in again.stderr
    listed = json.loads(invoke("runs", "--runs", runs, "--format", "json").stdout)["logs"]
    assert sorted((entry["log"], entry["status"]) for entry in listed) == sorted(
        [(str(log), "damaged"), (record["log"], "completed")]
    )


def test_runs_lists_and_prunes_only_what_it_is_told(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for seed in ("0", "1"):
        assert (
            invoke("simulate", "--controller", "pid", "--duration", "0.5", "--runs", runs, "--seed", seed).exit_code
            == 0
        )
    assert invoke("simulate", "--controller", "nn", "--duration", "0.5", "--runs", runs).exit_code == 0
    listing = invoke("runs", "--runs", runs)
    assert listing.exit_code == 0 and len(listing.stdout.splitlines()) == 2 + 3 and "latest" in listing.stdout
    entries = json.loads(invoke("runs", "--runs", runs, "--format", "json").stdout)["logs"]
    assert sorted((e["controller"], e["seed"], e["latest"]) for e in entries) == [
        ("nn", 0, True), ("pid", 0, False), ("pid", 1, True),
    ]  # fmt: skip
    assert_one_line_error(invoke("runs", "--runs", runs, "--prune"), "--prune", "say what to delete")
    assert_one_line_error(invoke("runs", "--runs", runs, "--prune", "--hash", "12"), "--hash")
    before = snapshot(runs)
    dry = invoke("runs", "--runs", runs, "--prune", "--not-latest")
    assert dry.exit_code == 0 and "dry run" in dry.stdout and snapshot(runs) == before
    done = json.loads(invoke("runs", "--runs", runs, "--prune", "--not-latest", "--yes", "--format", "json").stdout)
    (old,) = [e for e in entries if not e["latest"]]
    assert done["pruned"] == [old["log"]] and not done["dry_run"]
    assert set(snapshot(runs)) == set(before) - {Path(old["log"])}
    nn = next(e for e in entries if e["controller"] == "nn")
    gone = json.loads(
        invoke("runs", "--runs", runs, "--prune", "--hash", nn["config_hash"][:8], "--yes", "--format", "json").stdout
    )
    assert gone["pruned"] == [nn["log"]]
    assert [p.name for p in runs.rglob("*.mcap")] == [Path(e["log"]).name for e in entries if e["seed"] == 1]


def test_a_store_folder_stands_for_its_latest_log(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for seed in ("0", "1"):
        assert (
            invoke("simulate", "--controller", "pid", "--duration", "1.5", "--runs", runs, "--seed", seed).exit_code
            == 0
        )
    latest = json.loads(invoke("runs", "--runs", runs, "--format", "json").stdout)["logs"]
    (chosen,) = [entry["log"] for entry in latest if entry["latest"]]
    by_folder = invoke("metrics", runs / "simulation" / "pid", "--format", "json")
    by_file = invoke("metrics", chosen, "--format", "json")
    assert by_folder.exit_code == 0, by_folder.stderr
    assert json.loads(by_folder.stdout)[0]["metrics"] == json.loads(by_file.stdout)[0]["metrics"]
    assert json.loads(by_folder.stdout)[0]["log"] == chosen
    assert_one_line_error(invoke("metrics", runs / "simulation", "--format", "json"), "latest.json")
