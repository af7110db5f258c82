"""ROS 2 (CDR) messages in and out: the message definitions rafnn writes and the two it reads.

Reading (``rafnn metrics`` on a ``ros2 bag`` MCAP): ``sensor_msgs/msg/JointState`` (measured
joints, or a second topic as the reference) and ``control_msgs/msg/JointTrajectoryControllerState``
(ros2_control's trajectory controller: its ``reference``, or ``desired`` before Humble, is the
reference) become the same JointState-shaped dicts the JSON reader decodes, so both encodings
share one path. Writing (``rafnn export --ros2``): JointState, ``tf2_msgs/msg/TFMessage``,
``std_msgs/msg/Float64MultiArray`` and ``std_msgs/msg/String`` definitions for
mcap-ros2-support's writer.
"""

from __future__ import annotations

from typing import Any

JOINT_STATE = "sensor_msgs/msg/JointState"
TRAJECTORY_CONTROLLER_STATE = "control_msgs/msg/JointTrajectoryControllerState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
READ_TYPES = (JOINT_STATE, TRAJECTORY_CONTROLLER_STATE)

_SEPARATOR = "\n" + "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id"

MESSAGE_DEFINITIONS = {
    JOINT_STATE: _SEPARATOR.join(
        [
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort",
            _HEADER,
            _TIME,
        ]
    ),
    TF_MESSAGE: _SEPARATOR.join(
        [
            "geometry_msgs/TransformStamped[] transforms",
            "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
            "geometry_msgs/Transform transform",
            _HEADER,
            _TIME,
            "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
            "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z",
            "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w",
        ]
    ),
    STRING: "string data",
    FLOAT64_MULTI_ARRAY: _SEPARATOR.join(
        [
            "std_msgs/MultiArrayLayout layout\nfloat64[] data",
            "MSG: std_msgs/MultiArrayLayout\nstd_msgs/MultiArrayDimension[] dim\nuint32 data_offset",
            "MSG: std_msgs/MultiArrayDimension\nstring label\nuint32 size\nuint32 stride",
        ]
    ),
}


def labelled_array(labels: list[str], values: list[float]) -> dict[str, Any]:
    """A ``std_msgs/msg/Float64MultiArray`` of one dimension whose label names its entries
    (``"w_norm,m_norm,..."``: MultiArrayDimension has one label per dimension)."""
    return {
        "layout": {"dim": [{"label": ",".join(labels), "size": len(values), "stride": len(values)}], "data_offset": 0},
        "data": values,
    }


def ros_time(log_time: int) -> dict[str, int]:
    """``builtin_interfaces/Time`` of a time [ns]."""
    seconds, nanoseconds = divmod(int(log_time), 1_000_000_000)
    return {"sec": seconds, "nanosec": nanoseconds}


def as_joint_state(schema_name: str, message: Any) -> dict[str, Any] | None:
    """A decoded CDR message as a JointState-shaped dict (name, position, velocity, effort or
    acceleration); None for a type this reader does not read."""
    if schema_name == JOINT_STATE:
        return {
            "name": list(message.name),
            "position": list(message.position),
            "velocity": list(message.velocity),
            "effort": list(message.effort),
        }
    if schema_name == TRAJECTORY_CONTROLLER_STATE:
        point = getattr(message, "reference", None)
        if point is None or not list(point.positions):
            point = message.desired  # the field's name before ROS 2 Humble
        return {
            "name": list(message.joint_names),
            "position": list(point.positions),
            "velocity": list(point.velocities),
            "acceleration": list(point.accelerations),
        }
    return None
