"""ROS 2 bags in: CDR JointState (and JointTrajectoryControllerState) read by `rafnn metrics`,
joints matched by name, wall-clock epochs, uneven sample times; `export --ros2` reads back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer as Ros2Writer

from rafnn_cli.logs import ros2, runlog
from tests.cli_helpers import assert_one_line_error, invoke

JOINTS = ["shoulder", "elbow", "wrist"]
EPOCH = 1_765_000_000 * 1_000_000_000  # a wall-clock start (Dec 2025) [ns]

JTCS_DEFINITION = "\n".join(
    [
        "std_msgs/Header header",
        "string[] joint_names",
        "trajectory_msgs/JointTrajectoryPoint reference",
        "trajectory_msgs/JointTrajectoryPoint feedback",
        "=" * 80,
        "MSG: std_msgs/Header",
        "builtin_interfaces/Time stamp",
        "string frame_id",
        "=" * 80,
        "MSG: builtin_interfaces/Time",
        "int32 sec",
        "uint32 nanosec",
        "=" * 80,
        "MSG: trajectory_msgs/JointTrajectoryPoint",
        "float64[] positions",
        "float64[] velocities",
        "float64[] accelerations",
        "float64[] effort",
        "builtin_interfaces/Duration time_from_start",
        "=" * 80,
        "MSG: builtin_interfaces/Duration",
        "int32 sec",
        "uint32 nanosec",
    ]
)


def _signals(rng: np.random.Generator, rate: float, seconds: float, start: int) -> tuple[np.ndarray, np.ndarray]:
    """Uneven sample times (±30 % jitter around 1/rate) [ns] and (samples, 3) positions."""
    count = round(seconds * rate)
    period = 1e9 / rate
    times = start + np.rint(np.arange(count) * period + rng.uniform(-0.3, 0.3, count) * period).astype(np.int64)
    times.sort()
    t = (times - EPOCH) / 1e9
    return times, np.column_stack([np.sin(2 * np.pi * 0.5 * t + j) for j in range(3)])


def _joint_state(time: int, names: list[str], position: np.ndarray) -> dict:
    return {
        "header": {"stamp": ros2.ros_time(time), "frame_id": ""},
        "name": names,
        "position": position.tolist(),
        "velocity": [],
        "effort": [],
    }


def _write_bag(
    path: Path, measured_rate: float, reference: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    measured_times, measured = _signals(rng, measured_rate, 3.0, EPOCH + 2_000_000)
    reference_times, reference_positions = _signals(rng, 500.0, 3.1, EPOCH)
    reference_positions = reference_positions + 0.01 * np.array([1.0, -2.0, 3.0])  # a known offset per joint
    with path.open("wb") as stream:
        writer = Ros2Writer(stream)
        joint_state = writer.register_msgdef(ros2.JOINT_STATE, ros2.MESSAGE_DEFINITIONS[ros2.JOINT_STATE])
        for time, position in zip(measured_times, measured, strict=True):
            writer.write_message("/joint_states", joint_state, _joint_state(int(time), JOINTS, position), int(time))
        order = [2, 0, 1]  # the reference names the joints in another order
        names = [JOINTS[i] for i in order]
        if reference == "joint_state":
            for time, position in zip(reference_times, reference_positions, strict=True):
                message = _joint_state(int(time), names, position[order])
                writer.write_message("/reference_states", joint_state, message, int(time))
        else:
            state = writer.register_msgdef(ros2.TRAJECTORY_CONTROLLER_STATE, JTCS_DEFINITION)
            empty = {"positions": [], "velocities": [], "accelerations": [], "effort": [], "time_from_start": {}}
            for time, position in zip(reference_times, reference_positions, strict=True):
                point = {**empty, "positions": position[order].tolist(), "velocities": [0.0, 0.0, 0.0]}
                message = {
                    "header": {"stamp": ros2.ros_time(int(time)), "frame_id": ""},
                    "joint_names": names,
                    "reference": point,
                    "feedback": empty,
                }
                writer.write_message("/controller_state", state, message, int(time))
        writer.finish()
    return measured_times, measured, reference_times, reference_positions


def _expected_rms(measured_times, measured, reference_times, reference_positions) -> np.ndarray:
    latest = np.searchsorted(reference_times, measured_times, side="right") - 1  # reference at or before
    assert latest.min() >= 0
    error = reference_positions[latest] - measured
    return np.sqrt(np.mean(error**2, axis=0))


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_metrics_of_a_cdr_bag_with_a_joint_state_reference(tmp_path: Path, rate: float) -> None:
    bag = tmp_path / "robot.mcap"
    expected = _expected_rms(*_write_bag(bag, rate, "joint_state"))

    result = invoke(
        "metrics", bag, "--reference-topic", "/reference_states", "--metric", "rms_error_joints", "--format", "json"
    )

    assert result.exit_code == 0, result.stderr
    (record,) = json.loads(result.stdout)
    np.testing.assert_allclose(record["metrics"]["rms_error_joints"], expected, rtol=1e-12)
    assert expected[0] != pytest.approx(expected[2], rel=0.1)  # a mismatched joint order would show


def test_metrics_with_a_trajectory_controller_state_reference(tmp_path: Path) -> None:
    bag = tmp_path / "robot.mcap"
    expected = _expected_rms(*_write_bag(bag, 1000.0, "controller_state"))

    log = runlog.read_run_log(bag, reference_topic="/controller_state")

    assert log.joint_names == tuple(JOINTS)
    error = log.frame.select([f"error_position_{j}" for j in (1, 2, 3)]).to_numpy()
    np.testing.assert_allclose(np.sqrt(np.mean(error**2, axis=0)), expected, rtol=1e-12)
    assert log.frame["time"][0] == 0.0 and log.frame.height == 3000


def test_joints_option_chooses_and_orders_the_joints(tmp_path: Path) -> None:
    bag = tmp_path / "robot.mcap"
    expected = _expected_rms(*_write_bag(bag, 1000.0, "joint_state"))

    result = invoke(
        "metrics",
        bag,
        "--reference-topic",
        "/reference_states",
        "--joints",
        "wrist,shoulder",
        "--metric",
        "rms_error_joints",
        "--format",
        "json",
    )

    assert result.exit_code == 0, result.stderr
    np.testing.assert_allclose(json.loads(result.stdout)[0]["metrics"]["rms_error_joints"], expected[[2, 0]])


def test_an_unknown_joint_is_one_line(tmp_path: Path) -> None:
    bag = tmp_path / "robot.mcap"
    _write_bag(bag, 500.0, "joint_state")

    result = invoke("metrics", bag, "--reference-topic", "/reference_states", "--joints", "shoulder,knee")

    assert_one_line_error(result, "robot.mcap", "no joint 'knee'")


def test_export_ros2_writes_a_cdr_copy_that_reads_back(tmp_path: Path) -> None:
    log = _small_pid_log(tmp_path)
    copy = tmp_path / "ros2.mcap"

    result = invoke("export", log, "--ros2", copy)

    assert result.exit_code == 0, result.stderr
    from mcap.reader import make_reader

    with copy.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    encodings = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name) for c in summary.channels.values()}
    assert encodings["/joint_states"] == ("cdr", "sensor_msgs/msg/JointState")
    assert encodings["/tf"] == ("cdr", "tf2_msgs/msg/TFMessage")
    frame = runlog.read_run_log(copy).frame
    original = runlog.read_run_log(log).frame
    for column in ("position_1", "velocity_3", "effort_2", "ref_position_2", "ref_velocity_1", "error_position_3"):
        np.testing.assert_array_equal(frame[column].to_numpy(), original[column].to_numpy(), err_msg=column)


def test_export_ros2_holds_every_channel_and_a_ros2_reader_decodes_the_same_values(tmp_path: Path) -> None:
    """Every channel rafnn writes is in the ROS 2 copy (the types docs/log-schema.md names), and
    mcap-ros2-support's decoder gives back the log's values, sample by sample."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from rafnn_cli.logs.export import ROS2_TOPICS

    log = _small_pid_log(tmp_path)
    copy = tmp_path / "ros2.mcap"
    assert invoke("export", log, "--ros2", copy).exit_code == 0
    original = runlog.read_run_log(log)
    frame, names = original.frame, list(original.joint_names)
    decoded: dict[str, list] = {}
    types: dict[str, str] = {}
    with copy.open("rb") as stream:
        for schema, channel, _message, ros in make_reader(
            stream, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append(ros)
            types[channel.topic] = schema.name
    assert types == {topic: kind for topic, (kind, _what) in ROS2_TOPICS.items()}

    def stacked(prefix: str) -> np.ndarray:
        return frame.select(f"{prefix}_{j + 1}" for j in range(len(names))).to_numpy()

    def joint_field(topic: str, field: str) -> np.ndarray:
        assert all(list(m.name) == names for m in decoded[topic])
        return np.array([list(getattr(m, field)) for m in decoded[topic]])

    for topic, field, prefix in [
        ("/joint_states", "position", "position"),
        ("/joint_states", "velocity", "velocity"),
        ("/joint_states", "effort", "effort"),
        ("/reference", "position", "ref_position"),
        ("/reference", "velocity", "ref_velocity"),
        ("/control/desired", "effort", "control_desired"),
        ("/control/commanded", "effort", "control_commanded"),
        ("/disturbance", "effort", "disturbance"),
    ]:
        np.testing.assert_array_equal(joint_field(topic, field), stacked(prefix), err_msg=f"{topic} {field}")
    acceleration = decoded["/reference/acceleration"]
    assert acceleration[0].layout.dim[0].label == ",".join(names)
    np.testing.assert_array_equal(np.array([list(m.data) for m in acceleration]), stacked("ref_acceleration"))
    adaptation_names = [c.removeprefix("adaptation.") for c in frame.columns if c.startswith("adaptation.")]
    assert adaptation_names and decoded["/adaptation"][0].layout.dim[0].label == ",".join(adaptation_names)
    np.testing.assert_array_equal(
        np.array([list(m.data) for m in decoded["/adaptation"]]),
        frame.select(f"adaptation.{n}" for n in adaptation_names).to_numpy(),
    )
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in decoded["/disturbance"]]
    start = original.metadata["start_epoch_ns"]
    np.testing.assert_array_equal(np.array(stamps) - start, np.rint(frame["time"].to_numpy() * 1e9))
    assert len(decoded["/tf"]) >= 3 and decoded["/robot_description"][0].data.startswith("<?xml")
    # and rafnn still reads the copy (its CDR /disturbance and /adaptation are listed, not read)
    again = runlog.read_run_log(copy)
    assert {"/adaptation", "/disturbance", "/control/desired"} <= set(again.topics)
    np.testing.assert_array_equal(again.frame["position_2"].to_numpy(), frame["position_2"].to_numpy())


def _small_pid_log(tmp_path: Path) -> Path:
    """``tmp_path``/run.mcap: 0.3 s of the small PID run (with its arm), the tests' source log."""
    from rafnn_cli.controllers.pid import PidController
    from rafnn_cli.sim import arm, loop, specs
    from tests.test_log_integrity import PID_GAINS  # the same small PID run

    plant = arm.ArmParameters(
        (5.4, 4.4, 2.0), (0.52, 0.42, 0.26), 9.8, (5, 5, 5), (0.3, 0.3, 0.3), (10, 10, 10), (-10, -10, -10)
    )
    spec = loop.SimulationSpec(
        arm=plant, reference=specs.SineReference((0.5,) * 3, (1.0,) * 3), duration=0.3, control_rate=1000.0
    )
    run = loop.run_closed_loop(spec, PidController.from_gains(PID_GAINS, "test").kernel(3, 1e-3, 0))
    model = runlog.ArmModel("paper-3link", spec.joint_names, plant.lengths, plant.masses)
    return runlog.write_run_log(tmp_path / "run.mcap", run, {"case": "unit"}, arm=model)
