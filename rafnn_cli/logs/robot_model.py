"""The arm as Foxglove's 3D panel sees it: a URDF from the robot parameters and ``/tf`` frames.

Geometry (``sim/arm.py``, ``data/robots/``): a planar chain of three links in the x-z plane of
``base_link`` (z up, gravity along −z), joint j at the tip of link j − 1, relative angles
measured from the downward vertical (q = 0 hangs straight down), a point mass m_j at the tip of
link j. Joint j turns about −y, so a positive angle swings the link towards +x:

    tip_j = sum_{i<=j} l_i (sin(q_1 + ... + q_i), 0, −cos(q_1 + ... + q_i))

Frame ``link_j`` sits at joint j and is rotated by q_j about −y from its parent (``base_link``
for j = 1, else ``link_{j-1}``, offset by (0, 0, −l_{j-1})). The URDF carries the same
lengths, the point masses (at (0, 0, −l_j) in ``link_j``: a point mass is an inertial whose
rotational inertia about its own origin is zero) and simple visuals (a rod per link, a sphere per
mass). The joints are ``revolute`` (one angle: a ``continuous`` joint is read as a cos/sin pair
by Pinocchio), with limits of ±2π that the simulated arm does not have. Read back by Pinocchio
or :func:`rafnn_cli.robot_files.read_urdf_chain`, the URDF gives ``sim/arm.py``'s M, C q̇ and g
(``tests/test_chain.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rafnn_cli.sim.specs import SimulationSpec, planar_arm

if TYPE_CHECKING:
    from rafnn_cli.logs._record_layout import MessageTemplate, Streams

BASE_FRAME = "base_link"
JOINT_AXIS = (0.0, -1.0, 0.0)
JOINT_LIMIT = 2.0 * math.pi  # [rad] the URDF's lower/upper (the simulated arm has none)
UNLIMITED = 1.0e6  # [N m], [rad/s] the URDF's effort and velocity limits (the simulated arm has none)


@dataclass(frozen=True)
class ArmModel:
    """What the URDF and the transforms need: name, joint names, lengths [m], masses [kg]."""

    name: str
    joint_names: tuple[str, ...]
    lengths: tuple[float, ...]
    masses: tuple[float, ...]

    @property
    def link_frames(self) -> tuple[str, ...]:
        return tuple(f"link{j + 1}" for j in range(len(self.lengths)))


def arm_model(spec: SimulationSpec, name: str = "arm") -> ArmModel:
    """The arm a simulation ran (its lengths and masses, payload included) for the log."""
    planar = planar_arm(spec.arm, "the planar arm's log model")
    return ArmModel(name, tuple(spec.joint_names), tuple(planar.lengths), tuple(planar.masses))


def tip_positions(lengths: Sequence[float], q: np.ndarray) -> np.ndarray:
    """Forward kinematics: positions [m] of the link tips in ``base_link``, (samples, links, 3)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    absolute = np.cumsum(q, axis=1)
    steps = (
        np.stack((np.sin(absolute), np.zeros_like(absolute), -np.cos(absolute)), axis=-1)
        * np.asarray(lengths)[None, :, None]
    )
    return np.cumsum(steps, axis=1)


def frame_transforms(model: ArmModel, sec: int, nsec: int, q: Sequence[float]) -> dict[str, object]:
    """One ``foxglove.FrameTransforms`` message: ``base_link`` → ``link1`` → … at the pose ``q``."""
    stamp = {"sec": sec, "nsec": nsec}
    transforms = []
    parent = BASE_FRAME
    offset = 0.0
    for frame, angle, length in zip(model.link_frames, q, model.lengths, strict=True):
        half = 0.5 * angle
        transforms.append(
            {
                "timestamp": stamp,
                "parent_frame_id": parent,
                "child_frame_id": frame,
                "translation": {"x": 0.0, "y": 0.0, "z": -offset},
                "rotation": {"x": 0.0, "y": -math.sin(half), "z": 0.0, "w": math.cos(half)},
            }
        )
        parent, offset = frame, length
    return {"transforms": transforms}


def frame_transforms_template(
    model: ArmModel, channel_id: int, streams: Streams, stamps: np.ndarray, poses: np.ndarray
) -> MessageTemplate:
    """The ``foxglove.FrameTransforms`` messages of ``poses`` (poses, joints) at ``stamps`` (poses,
    2: sec, nsec), as :func:`frame_transforms` writes them (``orjson.dumps``), as a message
    template whose numbers go to ``streams``: the rotations' sines and cosines are ``math``'s,
    as there."""
    import orjson

    from rafnn_cli.logs._record_layout import MessageTemplate

    links = len(model.lengths)
    halves = (0.5 * np.asarray(poses, dtype=np.float64)).ravel().tolist()
    sines = np.fromiter(map(math.sin, halves), dtype=np.float64, count=len(halves))
    cosines = np.fromiter(map(math.cos, halves), dtype=np.float64, count=len(halves))
    stamp = streams.integers(np.tile(np.asarray(stamps, dtype=np.int64).reshape(-1, 2), links))  # per link
    rotation = streams.numbers(np.stack((-sines, cosines), axis=-1))  # y = -sin(q/2), w = cos(q/2)
    template = MessageTemplate(channel_id).text(b'{"transforms":[')
    parent, offset = BASE_FRAME, 0.0
    for index, (frame, length) in enumerate(zip(model.link_frames, model.lengths, strict=True)):
        fixed = orjson.dumps({"parent_frame_id": parent, "child_frame_id": frame})[1:-1]
        translation = orjson.dumps({"x": 0.0, "y": 0.0, "z": -offset})
        template.text((b"," if index else b"") + b'{"timestamp":{"sec":').number(stamp).text(b',"nsec":')
        template.number(stamp).text(b"}," + fixed + b',"translation":' + translation)
        template.text(b',"rotation":{"x":0.0,"y":').number(rotation).text(b',"z":0.0,"w":').number(rotation)
        template.text(b"}}")
        parent, offset = frame, length
    return template.text(b"]}")


def frame_transforms_json(
    model: ArmModel, stamps: Sequence[tuple[int, int]], poses: Sequence[Sequence[float]]
) -> list[bytes]:
    """``orjson.dumps(frame_transforms(model, sec, nsec, q))`` for many poses, byte for byte,
    laid out as the log writer lays them out (:func:`frame_transforms_template`)."""
    from rafnn_cli.logs._record_layout import Streams, lay_out

    if not len(poses):
        return []
    streams = Streams()
    template = frame_transforms_template(model, 1, streams, np.asarray(stamps), np.asarray(poses))
    return lay_out([template], streams, np.zeros(len(poses), dtype=np.int64), 0).payloads()


def urdf(model: ArmModel) -> str:
    """The URDF of the arm (see the module docstring for the frames)."""
    from xml.sax.saxutils import quoteattr  # here: it imports urllib, http and ssl (~40 ms)

    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(model.name)}>", f'  <link name="{BASE_FRAME}"/>']
    parent, offset = BASE_FRAME, 0.0
    for frame, joint, length, mass in zip(
        model.link_frames, model.joint_names, model.lengths, model.masses, strict=True
    ):
        lines += [
            f'  <link name="{frame}">',
            "    <inertial>",
            f'      <origin xyz="0 0 {-length!r}" rpy="0 0 0"/>',
            f'      <mass value="{mass!r}"/>',
            '      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
            "    </inertial>",
            "    <visual>",
            f'      <origin xyz="0 0 {-length / 2!r}" rpy="0 0 0"/>',
            f'      <geometry><cylinder radius="0.02" length="{length!r}"/></geometry>',
            "    </visual>",
            "    <visual>",
            f'      <origin xyz="0 0 {-length!r}" rpy="0 0 0"/>',
            f'      <geometry><sphere radius="{0.02 + 0.01 * mass ** (1 / 3)!r}"/></geometry>',
            "    </visual>",
            "  </link>",
            f'  <joint name={quoteattr(joint)} type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{frame}"/>',
            f'    <origin xyz="0 0 {-offset!r}" rpy="0 0 0"/>',
            '    <axis xyz="0 -1 0"/>',
            f'    <limit lower="{-JOINT_LIMIT!r}" upper="{JOINT_LIMIT!r}"'
            f' effort="{UNLIMITED!r}" velocity="{UNLIMITED!r}"/>',
            "  </joint>",
        ]
        parent, offset = frame, length
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


FRAME_TRANSFORMS_SCHEMA: dict[str, object] = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "items": {
                "title": "foxglove.FrameTransform",
                "description": "A transform between two reference frames in 3D space",
                "type": "object",
                "properties": {
                    "timestamp": {
                        "type": "object",
                        "title": "time",
                        "properties": {
                            "sec": {"type": "integer", "minimum": 0},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
                        },
                        "description": "Timestamp of transform",
                    },
                    "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
                    "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                    "translation": {
                        "title": "foxglove.Vector3",
                        "type": "object",
                        "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
                        "description": "Translation component of the transform",
                    },
                    "rotation": {
                        "title": "foxglove.Quaternion",
                        "type": "object",
                        "properties": {
                            "x": {"type": "number"},
                            "y": {"type": "number"},
                            "z": {"type": "number"},
                            "w": {"type": "number"},
                        },
                        "description": "Rotation component of the transform",
                    },
                },
            },
            "description": "Array of transforms",
        }
    },
}

STRING_SCHEMA: dict[str, object] = {
    "title": "std_msgs/msg/String",
    "type": "object",
    "properties": {"data": {"type": "string"}},
}
