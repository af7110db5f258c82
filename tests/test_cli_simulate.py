"""`rafnn simulate`: logs, output formats, and the bad-input convention (exit 2, one line, no file)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rafnn_cli.logs.runlog import read_run_log
from tests.cli_helpers import assert_one_line_error, files_under, invoke


def test_simulate_writes_one_log_per_controller(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    result = invoke("simulate", "--controller", "pid", "--duration", "1.5", "--runs", out)
    assert result.exit_code == 0, result.stderr
    (log,) = (out / "simulation" / "pid").glob("*.mcap")
    assert log.name == read_run_log(log).metadata["config_hash"][:16] + ".mcap"
    line = result.stdout.strip().splitlines()[0]
    assert "pid" in line and "RMS error" in line and str(log) in line
    frame = read_run_log(log).frame
    assert frame.height == 1500


def test_simulate_json_and_reuse(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    args = ("simulate", "--controller", "pid", "--duration", "1.5", "--runs", out, "--format", "json")
    first = json.loads(invoke(*args).stdout)
    second = json.loads(invoke(*args).stdout)
    (run,) = first
    assert run["status"] == "completed" and not run["reused"]
    assert len(run["rms_error"]) == 3 and all(0 < v < 0.5 for v in run["rms_error"])
    assert second[0]["reused"] is True
    assert second[0]["rms_error"] == pytest.approx(run["rms_error"], rel=1e-12)
    changed = json.loads(invoke(*args, "--seed", "3", "--set", "sensor.position_noise=1e-4").stdout)
    assert changed[0]["reused"] is False


def test_diverged_run_keeps_a_partial_log(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    gains = tmp_path / "weak.toml"
    gains.write_text(
        'controller = "pid"\nproportional = 1.0\nintegral = 0.0\nderivative = 0.0\n'
        "output_limit = 300.0\nintegral_limit = 1.0\n"
    )
    result = invoke(
        "simulate",
        "--controller",
        "pid",
        "--gains",
        gains,
        "--duration",
        "3",
        "--runs",
        out,
        "--set",
        "case.max_position_error=0.3",
    )
    assert result.exit_code == 1
    (partial,) = (out / "simulation" / "pid").glob("*.mcap")
    assert "diverged" in result.stderr and "tracking error" in result.stderr and "t = " in result.stderr
    assert f"partial log kept at {partial}" in result.stderr
    log = read_run_log(partial)
    assert log.metadata["status"] == "diverged"
    assert 0 < log.frame["time"].max() < 3.0
    again = invoke(
        "simulate", "--controller", "pid", "--gains", gains, "--duration", "3", "--runs", out,
        "--set", "case.max_position_error=0.3", "--format", "json",
    )  # fmt: skip
    assert again.exit_code == 1
    (record,) = json.loads(again.stdout)
    assert record["reused"] is True and record["status"] == "diverged" and record["log"] == str(partial)


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("--case", "nope"), ("--case", "unknown case 'nope'")),
        (("--controller", "lqr"), ("--controller", "unknown controller 'lqr'")),
        (("--gains", "fast"), ("--gains", "unknown gain set 'fast'")),
        (("--duration", "-1"), ("--duration", "must be > 0")),
        (("--rate", "-1000"), ("--rate", "must be > 0")),
        (("--rate", "0"), ("--rate", "must be > 0")),
        (("--set", "case.plant_substeps=0"), ("case.plant_substeps", "must be >= 1")),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(
    tmp_path: Path, args: tuple[str, ...], fragments: tuple[str, ...]
) -> None:
    out = tmp_path / "runs"
    result = invoke("simulate", "--controller", "pid", "--runs", out, *args)
    assert_one_line_error(result, *fragments)
    assert files_under(out) == []


def test_malformed_case_file(tmp_path: Path) -> None:
    case = tmp_path / "broken.toml"
    case.write_text("[case\nduration = 3\n")
    result = invoke("simulate", "--case", case, "--runs", tmp_path / "runs")
    assert_one_line_error(result, "broken.toml", "malformed TOML")
    assert files_under(tmp_path / "runs") == []


def test_nan_gain(tmp_path: Path) -> None:
    gains = tmp_path / "nan.toml"
    gains.write_text(
        'controller = "pid"\nproportional = nan\nintegral = 0.0\nderivative = 0.0\n'
        "output_limit = 300.0\nintegral_limit = 1.0\n"
    )
    result = invoke("simulate", "--controller", "pid", "--gains", gains, "--runs", tmp_path / "runs")
    assert_one_line_error(result, "nan.toml", "proportional[0]", "finite")
    assert files_under(tmp_path / "runs") == []


def test_unwritable_runs(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = invoke("simulate", "--controller", "pid", "--duration", "0.5", "--runs", blocker / "runs")
    assert_one_line_error(result, "--runs", "not a directory")
    assert blocker.read_text() == "not a folder"
    assert files_under(tmp_path) == [blocker]


def test_help_does_not_import_heavy_libraries() -> None:
    import subprocess
    import sys

    code = (
        "import sys; from rafnn_cli.cli import app; "
        "from typer.testing import CliRunner; CliRunner().invoke(app, ['--help']); "
        "print(','.join(m for m in ('optuna', 'matplotlib', 'polars', 'numba') if m in sys.modules))"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""


def test_controller_equals_name_applies_a_gain_set_to_that_controller(tmp_path: Path) -> None:
    result = invoke(
        "simulate",
        "--gains",
        "rafnn=paper-literal",
        "--duration",
        "0.5",
        "--runs",
        tmp_path / "runs",
        "--format",
        "json",
    )
    assert result.exit_code == 0, result.stderr
    gain_sets = {run["controller"]: run["gain_set"] for run in json.loads(result.stdout)}
    assert gain_sets == {"rafnn": "paper-literal", "nn": "default", "pid": "default"}


def test_version() -> None:
    from rafnn_cli import __version__

    result = invoke("--version")
    assert result.exit_code == 0 and result.stdout.strip() == f"rafnn {__version__}"
