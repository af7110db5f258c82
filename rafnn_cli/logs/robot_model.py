"""The arm as Foxglove's 3D panel sees it: the robot's URDF and ``/tf`` frames of its links.

A robot read from a URDF (:class:`ChainModel`) logs that URDF's own text and ``/tf`` for every
joint of its link tree (fixed ones too, e.g. a hand, and joints off the simulated chain, e.g.
fingers, at their zero): the transform from each joint's parent link to its child link, the
joint's origin turned about its axis by the joint's angle, as a robot state publisher gives it.

The paper's planar arm (:class:`ArmModel`) has a URDF written from its parameters. Geometry
(``sim/arm.py``, ``data/robots/``): a planar chain of three links in the x-z plane of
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

from rafnn_cli.robot_files import LinkTree, locate_urdf, read_link_tree
from rafnn_cli.sim.specs import ArmParameters, SimulationSpec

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


@dataclass(frozen=True)
class ChainModel:
    """A robot read from a URDF: the URDF's text (logged as it is), its link tree and the names
    of the simulated joints (the log's joint order)."""

    name: str
    joint_names: tuple[str, ...]
    urdf_text: str
    tree: LinkTree

    def __post_init__(self) -> None:
        tree_joints = {joint.name for joint in self.tree.joints}
        missing = [name for name in self.joint_names if name not in tree_joints]
        if missing:
            raise ValueError(f"joints {', '.join(missing)} are not in the URDF's link tree")

    @property
    def angle_columns(self) -> np.ndarray:
        """Per tree joint, the column of its angle among ``joint_names`` (−1: held at zero)."""
        index = {name: j for j, name in enumerate(self.joint_names)}
        return np.array(
            [index.get(joint.name, -1) if joint.kind in TURNING else -1 for joint in self.tree.joints], dtype=np.int64
        )


RobotModel = ArmModel | ChainModel
"""What a log's robot description and ``/tf`` are written from."""
TURNING = ("revolute", "continuous")


def arm_model(spec: SimulationSpec, name: str = "arm") -> RobotModel:
    """The arm a simulation ran for the log: the planar arm's lengths and masses (payload
    included), or a chain's URDF (read from the file the robot file named) and link tree."""
    if isinstance(spec.arm, ArmParameters):
        return ArmModel(name, tuple(spec.joint_names), tuple(spec.arm.lengths), tuple(spec.arm.masses))
    located = locate_urdf(spec.arm.urdf)
    if located is None:
        raise ValueError(f"the robot's URDF {spec.arm.urdf!r} is not there")
    text = located.read_text(encoding="utf-8")
    return ChainModel(name, tuple(spec.joint_names), text, read_link_tree(located))


def chain_model_of_urdf(name: str, joint_names: Sequence[str], urdf_text: str, where: str) -> ChainModel:
    """A :class:`ChainModel` from a URDF's text (a log's attachment; ``where`` names it in errors)."""
    return ChainModel(name, tuple(joint_names), urdf_text, read_link_tree(where, text=urdf_text))


def _quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (w ≥ 0)."""
    m = rotation
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0.0:
        r = math.sqrt(1.0 + trace) * 2.0
        w, x, y, z = 0.25 * r, (m[2, 1] - m[1, 2]) / r, (m[0, 2] - m[2, 0]) / r, (m[1, 0] - m[0, 1]) / r
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        r = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        w, x, y, z = (m[2, 1] - m[1, 2]) / r, 0.25 * r, (m[0, 1] + m[1, 0]) / r, (m[0, 2] + m[2, 0]) / r
    elif m[1, 1] > m[2, 2]:
        r = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        w, x, y, z = (m[0, 2] - m[2, 0]) / r, (m[0, 1] + m[1, 0]) / r, 0.25 * r, (m[1, 2] + m[2, 1]) / r
    else:
        r = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
        w, x, y, z = (m[1, 0] - m[0, 1]) / r, (m[0, 2] + m[2, 0]) / r, (m[1, 2] + m[2, 1]) / r, 0.25 * r
    sign = -1.0 if w < 0.0 else 1.0
    return float(sign * x), float(sign * y), float(sign * z), float(sign * w)


def chain_rotations(model: ChainModel, poses: np.ndarray) -> np.ndarray:
    """The rotation (x, y, z, w) of every tree joint's transform at each pose, (poses, joints, 4):
    the origin's quaternion times the turn about the axis by the joint's angle (``math``'s sine
    and cosine, elementwise products: the same bytes for one pose or many)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    columns = model.angle_columns
    angles = np.where(columns >= 0, poses[:, np.maximum(columns, 0)], 0.0)
    halves = (0.5 * angles).ravel().tolist()
    sines = np.fromiter(map(math.sin, halves), dtype=np.float64, count=len(halves)).reshape(angles.shape)
    cosines = np.fromiter(map(math.cos, halves), dtype=np.float64, count=len(halves)).reshape(angles.shape)
    origin = np.array([_quaternion(joint.rotation) for joint in model.tree.joints]).reshape(-1, 4)
    axis = np.array([joint.axis for joint in model.tree.joints]).reshape(-1, 3)
    ox, oy, oz, ow = (origin[None, :, k] for k in range(4))
    ax, ay, az = (axis[None, :, k] * sines for k in range(3))  # the turn's vector part; its scalar: cosines
    return np.stack(
        (
            ow * ax + cosines * ox + (oy * az - oz * ay),
            ow * ay + cosines * oy + (oz * ax - ox * az),
            ow * az + cosines * oz + (ox * ay - oy * ax),
            ow * cosines - (ox * ax + oy * ay + oz * az),
        ),
        axis=-1,
    )


def _vector(values: np.ndarray) -> dict[str, float]:
    return {"x": float(values[0]), "y": float(values[1]), "z": float(values[2])}


def tip_positions(lengths: Sequence[float], q: np.ndarray) -> np.ndarray:
    """Forward kinematics: positions [m] of the link tips in ``base_link``, (samples, links, 3)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    absolute = np.cumsum(q, axis=1)
    steps = (
        np.stack((np.sin(absolute), np.zeros_like(absolute), -np.cos(absolute)), axis=-1)
        * np.asarray(lengths)[None, :, None]
    )
    return np.cumsum(steps, axis=1)


def frame_transforms(model: RobotModel, sec: int, nsec: int, q: Sequence[float]) -> dict[str, object]:
    """One ``foxglove.FrameTransforms`` message at the pose ``q``: ``base_link`` → ``link1`` → …
    for the planar arm; every joint's parent → child link for a chain."""
    stamp = {"sec": sec, "nsec": nsec}
    transforms: list[dict[str, object]] = []
    if isinstance(model, ChainModel):
        rotations = chain_rotations(model, np.asarray([q], dtype=np.float64))[0].tolist()
        for joint, rotation in zip(model.tree.joints, rotations, strict=True):
            transforms.append(
                {
                    "timestamp": stamp,
                    "parent_frame_id": joint.parent,
                    "child_frame_id": joint.child,
                    "translation": _vector(joint.translation),
                    "rotation": {"x": rotation[0], "y": rotation[1], "z": rotation[2], "w": rotation[3]},
                }
            )
        return {"transforms": transforms}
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
    model: RobotModel, channel_id: int, streams: Streams, stamps: np.ndarray, poses: np.ndarray
) -> MessageTemplate:
    """The ``foxglove.FrameTransforms`` messages of ``poses`` (poses, joints) at ``stamps`` (poses,
    2: sec, nsec), as :func:`frame_transforms` writes them (``orjson.dumps``), as a message
    template whose numbers go to ``streams``: the rotations' sines and cosines are ``math``'s,
    as there."""
    import orjson

    from rafnn_cli.logs._record_layout import MessageTemplate

    if isinstance(model, ChainModel):
        return _chain_template(model, channel_id, streams, stamps, poses)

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


def _chain_template(
    model: ChainModel, channel_id: int, streams: Streams, stamps: np.ndarray, poses: np.ndarray
) -> MessageTemplate:
    """:func:`frame_transforms_template` of a chain: a transform per tree joint, its translation
    the joint's origin (text), its rotation four numbers of :func:`chain_rotations`."""
    import orjson

    from rafnn_cli.logs._record_layout import MessageTemplate

    joints = model.tree.joints
    stamp = streams.integers(np.tile(np.asarray(stamps, dtype=np.int64).reshape(-1, 2), len(joints)))
    rotation = streams.numbers(
        chain_rotations(model, np.asarray(poses, dtype=np.float64).reshape(-1, len(model.joint_names)))
    )
    template = MessageTemplate(channel_id).text(b'{"transforms":[')
    for index, joint in enumerate(joints):
        frames = orjson.dumps({"parent_frame_id": joint.parent, "child_frame_id": joint.child})[1:-1]
        translation = orjson.dumps(_vector(joint.translation))
        template.text((b"," if index else b"") + b'{"timestamp":{"sec":').number(stamp).text(b',"nsec":')
        template.number(stamp).text(b"}," + frames + b',"translation":' + translation)
        template.text(b',"rotation":{"x":').number(rotation).text(b',"y":').number(rotation)
        template.text(b',"z":').number(rotation).text(b',"w":').number(rotation).text(b"}}")
    return template.text(b"]}")


def frame_transforms_json(
    model: RobotModel, stamps: Sequence[tuple[int, int]], poses: Sequence[Sequence[float]]
) -> list[bytes]:
    """``orjson.dumps(frame_transforms(model, sec, nsec, q))`` for many poses, byte for byte,
    laid out as the log writer lays them out (:func:`frame_transforms_template`)."""
    from rafnn_cli.logs._record_layout import Streams, lay_out

    if not len(poses):
        return []
    streams = Streams()
    template = frame_transforms_template(model, 1, streams, np.asarray(stamps), np.asarray(poses))
    return lay_out([template], streams, np.zeros(len(poses), dtype=np.int64), 0).payloads()


def urdf(model: RobotModel) -> str:
    """The URDF of the arm: a chain's own file's text, or the planar arm's (see the module
    docstring for its frames)."""
    if isinstance(model, ChainModel):
        return model.urdf_text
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
