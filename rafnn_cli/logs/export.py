"""A run log's contents in other shapes: the URDF, the time series as CSV or Parquet, a ROS 2 copy.

Every export reads (and so verifies) the log first and writes its output atomically; a log
without what is asked for is an :class:`InputError` naming it.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from rafnn_cli._atomic import write_atomically, write_bytes
from rafnn_cli.errors import InputError
from rafnn_cli.logs import ros2
from rafnn_cli.logs.channels import ADAPTATION_PREFIX
from rafnn_cli.logs.integrity import scan_log
from rafnn_cli.logs.robot_model import BASE_FRAME, ArmModel, RobotModel, chain_model_of_urdf, frame_transforms
from rafnn_cli.logs.runlog import (
    DEFAULT_START_EPOCH_NS,
    METADATA_NAME,
    NANOSECONDS,
    REFERENCE_TOPIC,
    TF_RATE,
    URDF_ATTACHMENT,
    URDF_MEDIA_TYPE,
    RunLog,
    read_run_log,
)

TABLE_FORMATS = ("csv", "parquet")


def log_attachment(path: Path, name: str) -> bytes | None:
    """The data of the (last) attachment called ``name`` in the verified log, or None."""
    found = scan_log(path, keep_attachment=lambda candidate: candidate == name).attachments
    return found[-1].data if found else None


def export_urdf(log: Path, out: Path) -> None:
    """Write the log's URDF attachment (the arm the run simulated) to ``out``."""
    data = log_attachment(log, URDF_ATTACHMENT)
    if data is None:
        raise InputError(str(log), f"has no {URDF_ATTACHMENT!r} attachment (it was written without a robot model)")
    write_bytes(out, data, where="--urdf")


def export_table(log: Path, out: Path, table_format: str, *, reference_topic: str = REFERENCE_TOPIC) -> None:
    """Write the log's frame (one row per joint-state sample) as CSV or Parquet; the reference
    (``ref_*`` columns) is read from ``reference_topic``."""
    if table_format not in TABLE_FORMATS:
        raise InputError("--format", f"{table_format!r} is not one of {', '.join(TABLE_FORMATS)}")
    frame = read_run_log(log, reference_topic=reference_topic).frame
    buffer = io.BytesIO()
    if table_format == "csv":
        frame.write_csv(buffer, float_precision=None)
    else:
        frame.write_parquet(buffer, compression="zstd", statistics=False)
    write_bytes(out, buffer.getvalue(), where="--out")


def export_ros2(log: Path, out: Path, *, reference_topic: str = REFERENCE_TOPIC) -> None:
    """Write a ROS 2 (``ros2`` profile, CDR) copy of every channel of the log (topics and types:
    :data:`ROS2_TOPICS`); the URDF attachment and the ``rafnn.run`` record are copied. Times
    are the log's (start epoch + simulated time). The reference is read from ``reference_topic``
    (a foreign log's) and written as ``/reference``."""
    run_log = read_run_log(log, reference_topic=reference_topic)
    scan = scan_log(log, keep_attachment=lambda name: name == URDF_ATTACHMENT)
    records = [values for name, values in scan.metadata if name == METADATA_NAME]
    urdf_text = scan.attachments[-1].data.decode() if scan.attachments else None
    write_atomically(out, lambda stream: _write_ros2(stream, run_log, records, urdf_text), where="--ros2")


# topic in the ROS 2 copy → (message type, what it holds); the JSON log's channel in brackets
ROS2_TOPICS = {
    "/joint_states": (ros2.JOINT_STATE, "q, q̇, τ [/joint_states]"),
    "/reference": (ros2.JOINT_STATE, "position q_d, velocity q̇_d [/reference]"),
    "/reference/acceleration": (ros2.FLOAT64_MULTI_ARRAY, "q̈_d per joint, label: the joint names [/reference]"),
    "/control/desired": (ros2.JOINT_STATE, "effort τ_d [/control desired]"),
    "/control/commanded": (ros2.JOINT_STATE, "effort u [/control commanded]"),
    "/disturbance": (ros2.JOINT_STATE, "effort: the external torque [/disturbance]"),
    "/adaptation": (ros2.FLOAT64_MULTI_ARRAY, "one value per name, label: the names [/adaptation]"),
    "/tf": (ros2.TF_MESSAGE, "the links' transforms [/tf]"),
    "/robot_description": (ros2.STRING, "the URDF [/robot_description]"),
}
_EFFORT_TOPICS = {
    "/control/desired": "control_desired",
    "/control/commanded": "control_commanded",
    "/disturbance": "disturbance",
}


def _stack(run_log: RunLog, prefix: str) -> np.ndarray | None:
    columns = [f"{prefix}_{j + 1}" for j in range(len(run_log.joint_names))]
    if not all(column in run_log.frame.columns for column in columns):
        return None
    return run_log.frame.select(columns).to_numpy()


def _adaptation(run_log: RunLog) -> tuple[list[str], np.ndarray | None]:
    columns = [c for c in run_log.frame.columns if c.startswith(ADAPTATION_PREFIX)]
    if not columns:
        return [], None
    return [c[len(ADAPTATION_PREFIX) :] for c in columns], run_log.frame.select(columns).to_numpy()


def _write_ros2(stream, run_log: RunLog, records: list[dict[str, str]], urdf_text: str | None) -> None:
    from mcap_ros2.writer import Writer

    writer = Writer(stream)
    schemas = {name: writer.register_msgdef(name, text) for name, text in ros2.MESSAGE_DEFINITIONS.items()}
    names = list(run_log.joint_names)
    start = int(run_log.metadata.get("start_epoch_ns", DEFAULT_START_EPOCH_NS))
    times = start + np.rint(run_log.frame["time"].to_numpy() * NANOSECONDS).astype(np.int64)
    fields = {prefix: _stack(run_log, prefix) for prefix in ("position", "velocity", "effort")}
    reference = {prefix: _stack(run_log, f"ref_{prefix}") for prefix in ("position", "velocity", "acceleration")}
    efforts = {topic: _stack(run_log, prefix) for topic, prefix in _EFFORT_TOPICS.items()}
    adaptation_names, adaptation = _adaptation(run_log)
    if urdf_text is not None:
        writer.write_message("/robot_description", schemas[ros2.STRING], {"data": urdf_text}, int(times[0]))
    model = _model(run_log, urdf_text)
    every = max(1, round(1.0 / (TF_RATE * float(np.median(np.diff(times))) / NANOSECONDS))) if len(times) > 1 else 1

    def rows(values: np.ndarray | None, k: int) -> list[float]:
        return values[k].tolist() if values is not None else []

    def joint_state(time: int, position: list[float], velocity: list[float], effort: list[float]) -> dict:
        header = {"stamp": ros2.ros_time(time), "frame_id": ""}
        return {"header": header, "name": names, "position": position, "velocity": velocity, "effort": effort}

    for k, time in enumerate(times.tolist()):
        message = joint_state(time, *(rows(fields[f], k) for f in ("position", "velocity", "effort")))
        writer.write_message("/joint_states", schemas[ros2.JOINT_STATE], message, time, sequence=k)
        if reference["position"] is not None:
            desired = joint_state(time, rows(reference["position"], k), rows(reference["velocity"], k), [])
            writer.write_message("/reference", schemas[ros2.JOINT_STATE], desired, time, sequence=k)
        if reference["acceleration"] is not None:
            acceleration = ros2.labelled_array(names, rows(reference["acceleration"], k))
            writer.write_message(
                "/reference/acceleration", schemas[ros2.FLOAT64_MULTI_ARRAY], acceleration, time, sequence=k
            )
        for topic, values in efforts.items():
            if values is not None:
                writer.write_message(
                    topic, schemas[ros2.JOINT_STATE], joint_state(time, [], [], rows(values, k)), time, sequence=k
                )
        if adaptation is not None:
            internals = ros2.labelled_array(adaptation_names, rows(adaptation, k))
            writer.write_message("/adaptation", schemas[ros2.FLOAT64_MULTI_ARRAY], internals, time, sequence=k)
        if model is not None and fields["position"] is not None and k % every == 0:
            sec, nsec = divmod(int(time), NANOSECONDS)
            tf = frame_transforms(model, sec, nsec, fields["position"][k].tolist())
            writer.write_message("/tf", schemas[ros2.TF_MESSAGE], _tf_message(tf), time, sequence=k)
    if urdf_text is not None:
        writer.add_attachment(0, int(times[0]), URDF_ATTACHMENT, URDF_MEDIA_TYPE, urdf_text.encode())
    for record in records:
        writer.add_metadata(METADATA_NAME, record)
    writer.finish()


def _model(run_log: RunLog, urdf_text: str | None) -> RobotModel | None:
    """The robot of the URDF the log carries: the planar arm's lengths (its joint origins and
    last mass offset) when it is the planar arm's URDF, else the URDF's link tree."""
    if urdf_text is None:
        return None
    import xml.etree.ElementTree as ElementTree

    robot = ElementTree.fromstring(urdf_text)
    planar_links = [BASE_FRAME, *(f"link{j + 1}" for j in range(len(run_log.joint_names)))]
    if [link.get("name") for link in robot.findall("link")] != planar_links:
        return chain_model_of_urdf(robot.get("name", "arm"), run_log.joint_names, urdf_text, "URDF attachment")

    def number(element: ElementTree.Element | None, path: str, attribute: str, index: int = 0) -> float:
        found = element.find(path) if element is not None else None
        text = found.get(attribute) if found is not None else None
        if text is None:
            raise InputError("URDF attachment", f"no {path}/@{attribute} where the log's URDF needs one")
        return float(text.split()[index])

    offsets = [number(j, "origin", "xyz", 2) for j in robot.iter("joint")]
    last = number(robot.findall("link")[-1], "inertial/origin", "xyz", 2)
    lengths = tuple(-z for z in [*offsets[1:], last])
    masses = tuple(number(link, "inertial/mass", "value") for link in robot.findall("link")[1:])
    return ArmModel(robot.get("name", "arm"), tuple(run_log.joint_names), lengths, masses)


def _tf_message(message: dict) -> dict:
    transforms = []
    for transform in message["transforms"]:
        stamp = transform["timestamp"]
        transforms.append(
            {
                "header": {
                    "stamp": {"sec": stamp["sec"], "nanosec": stamp["nsec"]},
                    "frame_id": transform["parent_frame_id"],
                },
                "child_frame_id": transform["child_frame_id"],
                "transform": {"translation": transform["translation"], "rotation": transform["rotation"]},
            }
        )
    return {"transforms": transforms}
