"""`rafnn compare` and `rafnn metrics`: tables, claims, the regression gate, foreign logs, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import orjson
import pytest
from mcap.writer import Writer

from tests.cli_helpers import assert_one_line_error, invoke

SHORT = ("--set", "case.duration=2.0", "--controller", "pid", "--world", "none")  # worlds: tests/test_worlds.py


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("compare")
    result = invoke("compare", *SHORT, "--runs", folder / "runs", "--out", folder / "out", "--format", "json")
    assert result.exit_code == 0, result.stderr
    return folder, json.loads(result.stdout)


def test_compare_json_shape(compared: tuple[Path, dict]) -> None:
    folder, document = compared
    assert document["schema"] == "rafnn.metrics/1"
    assert [(r["case"], r["controller"]) for r in document["records"]] == [
        ("simulation", "pid"),
        ("payload", "pid"),
        ("disturbance", "pid"),
    ]
    record = document["records"][0]
    assert Path(record["log"]).is_file()
    assert len(record["metrics"]["window.rms_error_joints"]) == 3
    assert record["metrics"]["window.rms_error"] > 0
    assert {c["name"] for c in document["claims"]} == {"faster_convergence", "smoother_torque", "disturbance_rejection"}
    written = json.loads((folder / "out" / "metrics.json").read_text())
    assert written["records"] == document["records"]
    csv_lines = (folder / "out" / "metrics.csv").read_text().splitlines()
    assert csv_lines[0].startswith("case,controller,gain_set,status,log,window.rms_error")
    assert len(csv_lines) == 4


def test_compare_rms_matches_numpy_on_the_log(compared: tuple[Path, dict]) -> None:
    from rafnn_cli.logs.runlog import read_run_log

    _, document = compared
    record = document["records"][1]
    frame = read_run_log(Path(record["log"])).frame
    time = frame["time"].to_numpy()
    error = np.column_stack([frame[f"error_position_{j}"].to_numpy() for j in (1, 2, 3)])[time >= 1.0 - 1e-9]
    per_joint = np.sqrt(np.mean(error**2, axis=0))
    vector = np.sqrt(np.mean(np.sum(error**2, axis=1)))
    np.testing.assert_allclose(record["metrics"]["window.rms_error_joints"], per_joint, rtol=1e-12)
    assert record["metrics"]["window.rms_error"] == pytest.approx(vector, rel=1e-12)


def test_compare_table_and_markdown(compared: tuple[Path, dict]) -> None:
    folder, _ = compared
    table = invoke("compare", *SHORT, "--runs", folder / "runs")
    assert table.exit_code == 0
    assert "simulation" in table.stdout and "RMS e [rad]" in table.stdout and "Claims of the paper" in table.stdout
    assert "reused" in table.stdout
    markdown = invoke("compare", *SHORT, "--runs", folder / "runs", "--format", "markdown")
    assert markdown.stdout.splitlines()[0].startswith("| case | controller |")


def test_gate_passes_against_itself_and_fails_when_degraded(compared: tuple[Path, dict], tmp_path: Path) -> None:
    folder, _ = compared
    baseline = tmp_path / "baseline.json"
    saved = invoke("compare", *SHORT, "--runs", folder / "runs", "--save-baseline", baseline)
    assert saved.exit_code == 0 and baseline.is_file()
    same = invoke("compare", *SHORT, "--runs", folder / "runs", "--baseline", baseline)
    assert same.exit_code == 0, same.stdout
    assert "gate: passed" in same.stdout

    document = json.loads(baseline.read_text())
    record = next(r for r in document["records"] if r["case"] == "payload")
    record["metrics"]["window.rms_error"] *= 0.8  # the baseline was better: now we are 25 % worse
    baseline.write_text(json.dumps(document))
    worse = invoke("compare", *SHORT, "--runs", folder / "runs", "--baseline", baseline, "--tolerance", "5%")
    assert worse.exit_code == 1
    assert "regression: payload/pid window.rms_error" in worse.stdout
    loose = invoke("compare", *SHORT, "--runs", folder / "runs", "--baseline", baseline, "--tolerance", "30%")
    assert loose.exit_code == 0


def test_require_claims_exits_1_when_a_claim_is_not_shown(compared: tuple[Path, dict]) -> None:
    folder, _ = compared
    result = invoke("compare", *SHORT, "--runs", folder / "runs", "--require-claims")
    assert result.exit_code == 1
    assert "claims" in result.stderr


def write_foreign_log(path: Path, amplitude: float = 0.5, lag: float = 0.1) -> float:
    """A log another tool wrote: ROS-shaped /joint_states and a /desired reference, no rafnn metadata."""
    time = np.arange(0, 3.0, 0.002)
    desired = amplitude * np.sin(2 * np.pi * time)
    actual = amplitude * np.sin(2 * np.pi * time - lag)
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="a-robot")
        joint_schema = writer.register_schema(
            name="sensor_msgs/JointState", encoding="jsonschema", data=b'{"type": "object"}'
        )
        reference_schema = writer.register_schema(name="Reference", encoding="jsonschema", data=b'{"type": "object"}')
        joints = writer.register_channel(topic="/joint_states", message_encoding="json", schema_id=joint_schema)
        reference = writer.register_channel(topic="/desired", message_encoding="json", schema_id=reference_schema)
        for t, q_d, q in zip(time.tolist(), desired.tolist(), actual.tolist(), strict=True):
            stamp = round((100.0 + t) * 1e9)
            header = {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": ""}
            message = {"header": header, "name": ["j1", "j2"], "position": [q, q], "velocity": [], "effort": [1.0, 2.0]}
            writer.add_message(joints, log_time=stamp, publish_time=stamp, data=orjson.dumps(message))
            writer.add_message(
                reference, log_time=stamp, publish_time=stamp, data=orjson.dumps({"position": [q_d, q_d]})
            )
        writer.finish()
    steady = time >= 1.0
    return float(np.sqrt(np.mean((desired - actual)[steady] ** 2)))


def test_metrics_of_a_foreign_log(tmp_path: Path) -> None:
    log = tmp_path / "robot.mcap"
    expected = write_foreign_log(log)
    result = invoke("metrics", log, "--reference-topic", "/desired", "--format", "json")
    assert result.exit_code == 0, result.stderr
    (entry,) = json.loads(result.stdout)
    assert entry["metrics"]["window.rms_error_joints"] == pytest.approx([expected, expected], rel=1e-9)
    assert entry["metrics"]["window.rms_torque_joints"] == pytest.approx([1.0, 2.0])
    table = invoke("metrics", log, "--reference-topic", "/desired")
    assert "window.rms_error" in table.stdout


def test_metrics_bad_inputs(tmp_path: Path) -> None:
    assert_one_line_error(invoke("metrics", tmp_path / "missing.mcap"), "missing.mcap")
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file at all" * 10)
    assert_one_line_error(invoke("metrics", garbage), "garbage.mcap")
    log = tmp_path / "robot.mcap"
    write_foreign_log(log)
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    assert_one_line_error(invoke("metrics", truncated, "--reference-topic", "/desired"), "truncated.mcap")
    assert_one_line_error(invoke("metrics", log, "--joint-states-topic", "/nothing"), "/nothing")
    assert_one_line_error(
        invoke("metrics", log, "--reference-topic", "/desired", "--metric", "beauty"), "--metric", "beauty"
    )


def test_compare_bad_inputs(tmp_path: Path, compared: tuple[Path, dict]) -> None:
    folder, _ = compared
    assert_one_line_error(invoke("compare", "--case", "nope", "--runs", tmp_path / "r"), "unknown case 'nope'")
    assert_one_line_error(invoke("compare", *SHORT, "--runs", folder / "runs", "--metric", "beauty"), "--metric")
    baseline = tmp_path / "bad.json"
    baseline.write_text("{not json")
    assert_one_line_error(invoke("compare", *SHORT, "--runs", folder / "runs", "--baseline", baseline), "bad.json")
    baseline.write_text('{"schema": "something/else", "records": []}')
    assert_one_line_error(invoke("compare", *SHORT, "--runs", folder / "runs", "--baseline", baseline), "bad.json")
    assert_one_line_error(invoke("compare", *SHORT, "--runs", folder / "runs", "--tolerance", "lots"), "--tolerance")
    assert not (tmp_path / "r").exists()


def test_robustness_samples_are_deterministic(tmp_path: Path) -> None:
    args = (
        "compare",
        "--case",
        "payload",
        "--set",
        "case.duration=1.5",
        "--controller",
        "pid",
        "--world",
        "none",
        "--runs",
        tmp_path / "runs",
        "--samples",
        "4",
        "--jobs",
        "1",
        "--format",
        "json",
    )
    first = json.loads(invoke(*args, "--seed", "5").stdout)["robustness"]
    again = json.loads(invoke(*args, "--seed", "5").stdout)["robustness"]
    other = json.loads(invoke(*args, "--seed", "6").stdout)["robustness"]
    assert first == again
    spread = first[0]["metrics"]["window.rms_error"]
    assert first[0]["samples"] == 4 and spread["count"] == 4
    assert spread["low"] <= spread["mean"] <= spread["high"] and spread["low"] < spread["high"]
    assert other[0]["metrics"]["window.rms_error"]["mean"] != spread["mean"]


def test_robustness_in_parallel_gives_the_same_numbers(tmp_path: Path) -> None:
    args = ("compare", "--case", "payload", "--set", "case.duration=1.5", "--controller", "pid", "--world", "none",
            "--runs", tmp_path / "runs", "--samples", "4", "--seed", "5", "--format", "json")  # fmt: skip
    serial = json.loads(invoke(*args, "--jobs", "1").stdout)["robustness"]
    parallel = json.loads(invoke(*args, "--jobs", "2").stdout)["robustness"]
    assert parallel == serial
