"""The arm as Foxglove's 3D panel sees it: a URDF from the robot parameters and ``/tf`` frames.

Geometry (``sim/arm.py``, ``data/robots/``): a planar chain of three links in the x-z plane of
``base_link`` (z up, gravity along −z), joint j at the tip of link j − 1, relative angles
measured from the downward vertical (q = 0 hangs straight down), a point mass m_j at the tip of
link j. Joint j turns about −y, so a positive angle swings the link towards +x:

    tip_j = sum_{i<=j} l_i (sin(q_1 + ... + q_i), 0, −cos(q_1 + ... + q_i))

Frame ``link_j`` sits at joint j and is rotated by q_j about −y from its parent (``base_link``
for j = 1, else ``link_{j-1}``, offset by (0, 0, −l_{j-1})). The URDF carries the same
lengths, the point masses (at (0, 0, −l_j) in ``link_j``, with a negligible inertia) and simple
visuals (a rod per link, a sphere per mass).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rafnn_cli.sim.specs import SimulationSpec

BASE_FRAME = "base_link"
JOINT_AXIS = (0.0, -1.0, 0.0)
_POINT_INERTIA = 1e-6  # [kg m^2] URDF needs a positive inertia; a point mass has none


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
    return ArmModel(name, tuple(spec.joint_names), tuple(spec.arm.lengths), tuple(spec.arm.masses))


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


def frame_transforms_json(
    model: ArmModel, stamps: Sequence[tuple[int, int]], poses: Sequence[Sequence[float]]
) -> list[bytes]:
    """``orjson.dumps(frame_transforms(model, sec, nsec, q))`` for many poses, byte for byte,
    without building the dicts: one template per arm, the rotations' numbers written by one
    ``orjson.dumps`` (the same shortest round-trip numbers it writes inside the dicts)."""
    import orjson

    if not poses:
        return []
    parts = []
    parent, offset = BASE_FRAME, 0.0
    for frame, length in zip(model.link_frames, model.lengths, strict=True):
        fixed = orjson.dumps({"parent_frame_id": parent, "child_frame_id": frame})[1:-1]
        translation = orjson.dumps({"x": 0.0, "y": 0.0, "z": -offset})
        parts.append(
            b'{"timestamp":{"sec":%%d,"nsec":%%d},%b,"translation":%b,"rotation":{"x":0.0,"y":%%b,"z":0.0,"w":%%b}}'
            % (fixed, translation)
        )
        parent, offset = frame, length
    template = b'{"transforms":[' + b",".join(parts) + b"]}"
    rotations: list[float] = []
    for q in poses:
        for angle in q:
            half = 0.5 * angle
            rotations += (-math.sin(half), math.cos(half))
    numbers = orjson.dumps(rotations)[1:-1].split(b",")
    per_pose = 2 * len(model.lengths)
    messages = []
    for index, (sec, nsec) in enumerate(stamps):
        values = numbers[index * per_pose : (index + 1) * per_pose]
        fields: list[object] = []
        for j in range(len(model.lengths)):
            fields += (sec, nsec, values[2 * j], values[2 * j + 1])
        messages.append(template % tuple(fields))
    return messages


def urdf(model: ArmModel) -> str:
    """The URDF of the arm (see the module docstring for the frames)."""
    from xml.sax.saxutils import quoteattr  # here: it imports urllib, http and ssl (~40 ms)

    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(model.name)}>", f'  <link name="{BASE_FRAME}"/>']
    parent, offset = BASE_FRAME, 0.0
    for frame, joint, length, mass in zip(
        model.link_frames, model.joint_names, model.lengths, model.masses, strict=True
    ):
        inertia = _POINT_INERTIA
        lines += [
            f'  <link name="{frame}">',
            "    <inertial>",
            f'      <origin xyz="0 0 {-length!r}" rpy="0 0 0"/>',
            f'      <mass value="{mass!r}"/>',
            f'      <inertia ixx="{inertia}" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia}"/>',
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
            f'  <joint name={quoteattr(joint)} type="continuous">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{frame}"/>',
            f'    <origin xyz="0 0 {-offset!r}" rpy="0 0 0"/>',
            '    <axis xyz="0 -1 0"/>',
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
