"""Foxglove-ready logs: /tf reproduces the arm's forward kinematics, the URDF carries the robot
TOML's lengths and masses (parsed by urdf_parser_py), the epoch and time shape; plot and export."""

from __future__ import annotations

import csv
import tomllib
from pathlib import Path

import numpy as np
import orjson
import polars as pl
import pytest
from mcap.reader import make_reader
from urdf_parser_py.urdf import URDF

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs import runlog
from rafnn_cli.logs.robot_model import arm_model
from rafnn_cli.runner import RunRequest, execute
from tests.cli_helpers import assert_one_line_error, invoke

ROBOT_TOML = Path(__file__).resolve().parents[1] / "data" / "robots" / "paper-3link.toml"


@pytest.fixture(scope="module")
def case_run():
    case = load_case("disturbance", duration=0.6)
    return case, execute(RunRequest(case, load_gain_set("rafnn"), 0))


@pytest.fixture
def log(tmp_path: Path, case_run) -> Path:
    case, run = case_run
    return runlog.write_run_log(tmp_path / "run.mcap", run, {"controller": "rafnn"}, arm=arm_model(case.spec))


def _rotate(quaternion: dict[str, float], vector: np.ndarray) -> np.ndarray:
    x, y, z, w = (quaternion[k] for k in "xyzw")
    u = np.array([x, y, z])
    return 2 * u.dot(vector) * u + (w * w - u.dot(u)) * vector + 2 * w * np.cross(u, vector)


def _tips_from_tf(message: dict, lengths: list[float]) -> np.ndarray:
    """Compose base_link → link1 → link2 → link3 and place each link's tip (0, 0, −l_j)."""
    rotation = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    origin = np.zeros(3)
    tips = []
    for transform, length in zip(message["transforms"], lengths, strict=True):
        origin = origin + _rotate(rotation, np.array([transform["translation"][k] for k in "xyz"]))
        q1, q2 = rotation, transform["rotation"]  # rotation = q1 * q2
        rotation = {
            "w": q1["w"] * q2["w"] - q1["x"] * q2["x"] - q1["y"] * q2["y"] - q1["z"] * q2["z"],
            "x": q1["w"] * q2["x"] + q1["x"] * q2["w"] + q1["y"] * q2["z"] - q1["z"] * q2["y"],
            "y": q1["w"] * q2["y"] - q1["x"] * q2["z"] + q1["y"] * q2["w"] + q1["z"] * q2["x"],
            "z": q1["w"] * q2["z"] + q1["x"] * q2["y"] - q1["y"] * q2["x"] + q1["z"] * q2["w"],
        }
        tips.append(origin + _rotate(rotation, np.array([0.0, 0.0, -length])))
    return np.array(tips)


def test_tf_frames_reproduce_the_forward_kinematics(log: Path, case_run) -> None:
    case, run = case_run
    lengths = list(case.spec.arm.lengths)
    with log.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        tf_channel = next(c for c in summary.channels.values() if c.topic == "/tf")
        assert summary.schemas[tf_channel.schema_id].name == "foxglove.FrameTransforms"
        messages = [(m.log_time, orjson.loads(m.data)) for _, _, m in reader.iter_messages(topics=["/tf"])]
    assert len(messages) == 60  # 100 Hz over 0.6 s
    start = runlog.DEFAULT_START_EPOCH_NS
    for log_time, message in messages[::7]:
        k = round((log_time - start) / 1e6)  # 1 kHz sample index
        q = run.position[k]
        angles = np.cumsum(q)  # relative joint angles from the downward vertical
        expected = np.cumsum(np.column_stack([np.sin(angles), np.zeros(3), -np.cos(angles)]) * np.c_[lengths], axis=0)
        np.testing.assert_allclose(_tips_from_tf(message, lengths), expected, atol=1e-12)
        stamp = message["transforms"][0]["timestamp"]
        assert stamp == {"sec": log_time // 10**9, "nsec": log_time % 10**9}
        assert [t["child_frame_id"] for t in message["transforms"]] == ["link1", "link2", "link3"]


def test_the_urdf_has_the_robot_tomls_lengths_and_masses(log: Path, tmp_path: Path) -> None:
    robot = tomllib.loads(ROBOT_TOML.read_text())["robot"]
    out = tmp_path / "arm.urdf"

    result = invoke("export", log, "--urdf", out)

    assert result.exit_code == 0, result.stderr
    model = URDF.from_xml_string(out.read_text())
    joints = {joint.name: joint for joint in model.joints}
    assert list(joints) == robot["joint_names"]
    offsets = [-joints[name].origin.xyz[2] for name in robot["joint_names"]]
    links = {link.name: link for link in model.links}
    assert offsets == [0.0, *robot["lengths"][:2]]
    assert [-links[f"link{j}"].inertial.origin.xyz[2] for j in (1, 2, 3)] == robot["lengths"]
    assert [links[f"link{j}"].inertial.mass for j in (1, 2, 3)] == robot["masses"]
    assert all(joint.axis == [0.0, -1.0, 0.0] and joint.type == "revolute" for joint in model.joints)
    with log.open("rb") as stream:
        description = next(m for _, c, m in make_reader(stream).iter_messages(topics=["/robot_description"]))
    assert orjson.loads(description.data)["data"] == out.read_text()


def test_a_configurable_epoch_moves_log_times_not_the_frame(tmp_path: Path, case_run) -> None:
    _, run = case_run
    epoch = 1_600_000_000 * 10**9
    moved = runlog.write_run_log(tmp_path / "moved.mcap", run, {}, start_epoch_ns=epoch)
    default = runlog.write_run_log(tmp_path / "default.mcap", run, {})
    with moved.open("rb") as stream:
        first = next(m for _, _, m in make_reader(stream).iter_messages())
    assert first.log_time == epoch
    assert runlog.read_log_metadata(moved)["start_epoch_ns"] == epoch
    assert runlog.read_run_log(moved).frame.equals(runlog.read_run_log(default).frame)


def test_export_without_a_urdf_attachment_is_one_line(tmp_path: Path, case_run) -> None:
    _, run = case_run
    path = runlog.write_run_log(tmp_path / "bare.mcap", run, {})

    assert_one_line_error(invoke("export", path, "--urdf", tmp_path / "x.urdf"), "bare.mcap", "robot.urdf")
    assert not (tmp_path / "x.urdf").exists()


@pytest.mark.parametrize("table_format", ["csv", "parquet"])
def test_export_time_series_round_trips(log: Path, tmp_path: Path, table_format: str) -> None:
    out = tmp_path / f"run.{table_format}"

    result = invoke("export", log, "--format", table_format, "--out", out)

    assert result.exit_code == 0, result.stderr
    frame = runlog.read_run_log(log).frame
    exported = pl.read_csv(out) if table_format == "csv" else pl.read_parquet(out)
    assert exported.columns == frame.columns and exported.height == frame.height == 600
    for column in ("time", "position_1", "error_position_2", "control_applied_3", "adaptation.S"):
        np.testing.assert_array_equal(exported[column].to_numpy(), frame[column].to_numpy(), err_msg=column)
    if table_format == "csv":
        with out.open() as stream:
            assert next(csv.reader(stream))[:2] == ["time", "position_1"]


def test_export_format_needs_out(log: Path) -> None:
    assert_one_line_error(invoke("export", log, "--format", "csv"), "--format and --out go together")


@pytest.mark.parametrize("suffix", [".svg", ".png"])
def test_plot_draws_one_run(log: Path, tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"run{suffix}"

    result = invoke("plot", log, "--out", out)

    assert result.exit_code == 0, result.stderr
    data = out.read_bytes()
    if suffix == ".svg":
        assert data.startswith(b"<?xml") and b"<svg" in data and b"joint 3" in data
    else:
        assert data.startswith(b"\x89PNG\r\n\x1a\n")


def test_plot_of_a_damaged_log_is_one_line(log: Path, tmp_path: Path) -> None:
    log.write_bytes(log.read_bytes()[:-5000])

    assert_one_line_error(invoke("plot", log, "--out", tmp_path / "x.svg"), "truncated MCAP file")
    assert not (tmp_path / "x.svg").exists()


def test_the_foxglove_layout_names_topics_and_fields_a_rafnn_log_has(log: Path) -> None:
    import json
    import re

    layout = json.loads((ROBOT_TOML.parents[2] / "docs" / "foxglove-layout.json").read_text())
    with log.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    properties = {
        channel.topic: orjson.loads(summary.schemas[channel.schema_id].data)["properties"]
        for channel in summary.channels.values()
    }
    paths = [p["value"] for panel in layout["configById"].values() for p in panel.get("paths", [])]
    assert len(paths) >= 12
    script = next(iter(layout["userNodes"].values()))["sourceCode"]
    for value in paths:
        topic, field = re.fullmatch(r"(/[\w/]+)\.(\w+)(?:\[\d\])?", value).groups()
        if topic == "/studio_script/tracking_error":
            assert 'output = "/studio_script/tracking_error"' in script
            continue
        assert field in properties[topic], value
    layers = layout["configById"]["3D!arm"]["layers"].values()
    urdf_layer = next(layer for layer in layers if layer["layerId"] == "foxglove.Urdf")
    assert urdf_layer["topic"] in properties


def test_tf_payloads_in_bulk_are_the_dicts_json_byte_for_byte() -> None:
    import math

    import orjson

    from rafnn_cli.logs.robot_model import ArmModel, frame_transforms, frame_transforms_json

    model = ArmModel("arm", ("a", "b", "c"), (0.52, 0.42, 0.26), (5.4, 4.4, 2.0))
    rng = np.random.default_rng(3)
    poses = [[0.0, -0.0, 1e-300], [math.nan, 1.0, -2.5], *rng.normal(scale=3.0, size=(50, 3)).tolist()]
    stamps = [(1_735_689_600 + k, 10_000_000 * k) for k in range(len(poses))]
    bulk = frame_transforms_json(model, stamps, poses)
    singly = [orjson.dumps(frame_transforms(model, s, n, q)) for (s, n), q in zip(stamps, poses, strict=True)]
    assert bulk == singly
    assert frame_transforms_json(model, [], []) == []
