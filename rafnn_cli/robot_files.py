"""A URDF's serial chain of revolute joints as a :class:`~rafnn_cli.sim.specs.SerialChain`.

The chain runs from ``base`` (default: the URDF's root link) to ``tip`` (default: the one leaf
the movable joints lead to; required when the tree branches). On it:

- ``revolute`` and ``continuous`` joints are the chain's joints (a ``continuous`` joint is a
  revolute one without limits: one angle, as :mod:`rafnn_cli.sim.chain` models it);
- ``fixed`` joints join their links rigidly to the link before;
- any other joint type (``prismatic``, ``floating``, ``planar``) is refused.

Links that hang off the chain (a gripper's fingers, a tool frame) are attached rigidly at
their zero position, whatever their joints: their mass moves with the chain link they hang
from. Links before the first movable joint are the base and do not move. Every moving link
needs an ``<inertial>`` (a massless frame is written as mass 0); every mesh a link names must
be there (``package://`` is resolved under the URDF's own ancestors and the ``share/`` folders
of the installed prefixes, e.g. example-robot-data's). Bad input raises
:class:`~rafnn_cli.errors.InputError` naming the file, the link or joint, and what is wrong.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import SerialChain

MOVABLE = ("revolute", "continuous")
RIGID = ("fixed",)
STANDARD_GRAVITY = (0.0, 0.0, -9.81)  # [m/s²] in the base frame, z up (REP 103)


@dataclass(frozen=True)
class _Body:
    """Mass [kg], centre of mass [m] and rotational inertia about it [kg m²], in one frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @staticmethod
    def empty() -> _Body:
        return _Body(0.0, np.zeros(3), np.zeros((3, 3)))

    def moved(self, rotation: np.ndarray, translation: np.ndarray) -> _Body:
        """The body in a frame where this one's frame has pose (rotation, translation)."""
        return _Body(self.mass, rotation @ self.com + translation, rotation @ self.inertia @ rotation.T)

    def plus(self, other: _Body) -> _Body:
        """The rigid union of two bodies given in the same frame (parallel-axis theorem)."""
        mass = self.mass + other.mass
        if mass == 0.0:
            return _Body(0.0, np.zeros(3), self.inertia + other.inertia)
        com = (self.mass * self.com + other.mass * other.com) / mass
        inertia = np.zeros((3, 3))
        for body in (self, other):
            d = body.com - com
            inertia += body.inertia + body.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
        return _Body(mass, com, inertia)


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


class _Reader:
    def __init__(self, path: Path, text: str | None = None) -> None:
        self.path = path
        try:
            root = ElementTree.parse(path).getroot() if text is None else ElementTree.fromstring(text)
        except OSError as error:
            raise InputError(str(path), f"cannot read the URDF ({error.strerror or error})") from None
        except ElementTree.ParseError as error:
            raise InputError(str(path), f"not a URDF: XML {error}") from None
        if root.tag != "robot":
            raise InputError(str(path), f"not a URDF: the root element is <{root.tag}>, not <robot>")
        self.robot_name = root.get("name", path.stem)
        self.links = {self._name(link, "link"): link for link in root.findall("link")}
        self.joints: dict[str, _Joint] = {}
        for element in root.findall("joint"):
            joint = self._joint(element)
            self.joints[joint.name] = joint
        self.parent_joint = {joint.child: joint for joint in self.joints.values()}
        self.children: dict[str, list[_Joint]] = {}
        for joint in self.joints.values():
            self.children.setdefault(joint.parent, []).append(joint)

    def fail(self, where: str, reason: str) -> InputError:
        return InputError(f"{self.path}: {where}", reason)

    def _name(self, element: ElementTree.Element, kind: str) -> str:
        name = element.get("name")
        if not name:
            raise InputError(str(self.path), f"a <{kind}> has no name")
        return name

    def _numbers(self, text: str | None, count: int, where: str, default: str) -> np.ndarray:
        parts = (text if text is not None else default).split()
        try:
            values = np.array([float(part) for part in parts])
        except ValueError:
            raise self.fail(where, f"expected {count} numbers, got {text!r}") from None
        if values.shape != (count,) or not np.all(np.isfinite(values)):
            raise self.fail(where, f"expected {count} finite numbers, got {text!r}")
        return values

    def _origin(self, element: ElementTree.Element, where: str) -> tuple[np.ndarray, np.ndarray]:
        origin = element.find("origin")
        xyz = self._numbers(origin.get("xyz") if origin is not None else None, 3, f"{where} origin xyz", "0 0 0")
        rpy = self._numbers(origin.get("rpy") if origin is not None else None, 3, f"{where} origin rpy", "0 0 0")
        return rpy_matrix(*rpy), xyz

    def _joint(self, element: ElementTree.Element) -> _Joint:
        name = self._name(element, "joint")
        where = f"joint {name!r}"
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise self.fail(where, "needs a <parent link=...> and a <child link=...>")
        rotation, translation = self._origin(element, where)
        axis_element = element.find("axis")
        axis = self._numbers(axis_element.get("xyz") if axis_element is not None else None, 3, f"{where} axis", "1 0 0")
        kind = element.get("type", "")
        if kind in MOVABLE:
            norm = float(np.linalg.norm(axis))
            if norm == 0.0:
                raise self.fail(where, "has a zero axis")
            axis = axis / norm
        return _Joint(name, kind, str(parent.get("link")), str(child.get("link")), rotation, translation, axis)

    def body(self, link: str, moving: bool) -> _Body:
        """The link's inertial in the link's frame; a moving link must have one."""
        element = self.links[link].find("inertial")
        if element is None:
            if moving:
                raise self.fail(
                    f"link {link!r}", "moves with the chain but has no <inertial> (write mass 0 for a frame)"
                )
            return _Body.empty()
        where = f"link {link!r} inertial"
        mass_element, inertia_element = element.find("mass"), element.find("inertia")
        if mass_element is None or inertia_element is None:
            raise self.fail(where, "needs a <mass> and an <inertia>")
        mass = self._numbers(mass_element.get("value"), 1, f"{where} mass", "")[0]
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        missing = [key for key in keys if inertia_element.get(key) is None]
        if missing:
            raise self.fail(where, f"inertia lacks {', '.join(missing)}")
        ixx, ixy, ixz, iyy, iyz, izz = (self._numbers(inertia_element.get(k), 1, f"{where} {k}", "")[0] for k in keys)
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if mass < 0 or np.linalg.eigvalsh(inertia).min() < -1e-12 * max(1.0, float(np.abs(inertia).max())):
            raise self.fail(where, "mass and inertia must be physical (mass ≥ 0, inertia positive semidefinite)")
        rotation, translation = self._origin(element, where)
        return _Body(float(mass), np.zeros(3), inertia).moved(rotation, translation)

    def check_meshes(self, link: str) -> None:
        for kind in ("visual", "collision"):
            for mesh in self.links[link].findall(f"{kind}/geometry/mesh"):
                filename = mesh.get("filename", "")
                if resolve_mesh(filename, self.path) is None:
                    raise self.fail(f"link {link!r} {kind} mesh", f"{filename!r} is not there")

    def subtree(self, link: str, skip: set[str]) -> _Body:
        """Every link hanging from ``link`` (not through ``skip``), rigid at q = 0, in ``link``'s frame."""
        total = _Body.empty()
        for joint in self.children.get(link, []):
            if joint.child in skip:
                continue
            self.check_meshes(joint.child)
            hanging = self.body(joint.child, moving=True).plus(self.subtree(joint.child, skip))
            total = total.plus(hanging.moved(joint.rotation, joint.translation))
        return total


def locate_urdf(name: str, relative_to: Path | None = None) -> Path | None:
    """The URDF file ``name`` names, or None when it is not there: a ``package://<package>/...``
    name under the installed prefixes' ``share/`` folders (e.g. example-robot-data's, offline),
    else a path (relative paths against the folder ``relative_to``, e.g. the robot file's)."""
    if name.startswith("package://"):
        return resolve_mesh(name, Path(relative_to or ".") / "robot.urdf")
    path = Path(name)
    if not path.is_absolute() and relative_to is not None:
        path = relative_to / path
    return path if path.is_file() else None


def resolve_mesh(filename: str, urdf: Path) -> Path | None:
    """The mesh file a URDF names, or None when it is not there."""
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://") :].partition("/")
        roots = [ancestor.parent for ancestor in urdf.resolve().parents if ancestor.name == package]
        for prefix in {sys.prefix, sys.base_prefix}:
            roots += [Path(prefix) / "share", *Path(prefix).glob("lib/python*/site-packages/cmeel.prefix/share")]
        candidates = [root / package / rest for root in roots]
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://") :])]
    else:
        candidates = [urdf.parent / filename]
    return next((path for path in candidates if path.is_file()), None)


def _chain_links(reader: _Reader, base: str | None, tip: str | None) -> list[_Joint]:
    """The joints from ``base`` to ``tip``, in order."""
    for name, link in (("base", base), ("tip", tip)):
        if link is not None and link not in reader.links:
            raise reader.fail(name, f"no link named {link!r}")
    roots = [link for link in reader.links if link not in reader.parent_joint]
    if len(roots) != 1:
        raise reader.fail("links", f"a URDF is a tree with one root link, found {len(roots)}")
    base = base if base is not None else roots[0]
    if tip is None:
        leaves = [link for link in reader.links if link not in reader.children and _movable_above(reader, link, base)]
        ends = {_last_movable_child(reader, leaf, base) for leaf in leaves}
        if len(ends) != 1:
            raise reader.fail("tip", f"the tree branches ({', '.join(sorted(leaves))}): name the chain's tip link")
        tip = leaves[0] if len(leaves) == 1 else ends.pop()
    path: list[_Joint] = []
    link = tip
    while link != base:
        joint = reader.parent_joint.get(link)
        if joint is None:
            raise reader.fail("tip", f"link {tip!r} does not hang from the base {base!r}")
        path.append(joint)
        link = joint.parent
    path.reverse()
    for joint in path:
        if joint.kind not in MOVABLE + RIGID:
            raise reader.fail(
                f"joint {joint.name!r}",
                f"is {joint.kind or 'untyped'}; the chain takes revolute, continuous and fixed joints",
            )
    if not any(joint.kind in MOVABLE for joint in path):
        raise reader.fail("tip", f"no revolute joint between {base!r} and {tip!r}")
    return path


def _movable_above(reader: _Reader, link: str, base: str) -> bool:
    while link != base and link in reader.parent_joint:
        joint = reader.parent_joint[link]
        if joint.kind not in RIGID:
            return True
        link = joint.parent
    return False


def _last_movable_child(reader: _Reader, leaf: str, base: str) -> str:
    """The child link of the last non-fixed joint above ``leaf``."""
    link = leaf
    while link != base:
        joint = reader.parent_joint[link]
        if joint.kind not in RIGID:
            return joint.child
        link = joint.parent
    return base


def read_urdf_chain(
    path: str | Path,
    *,
    base: str | None = None,
    tip: str | None = None,
    gravity: tuple[float, float, float] = STANDARD_GRAVITY,
) -> SerialChain:
    """The serial chain of the URDF at ``path`` from ``base`` to ``tip`` (see the module docstring)."""
    reader = _Reader(Path(path))
    path_joints = _chain_links(reader, base, tip)
    on_chain = {joint.child for joint in path_joints} | {path_joints[0].parent}
    movable = [joint for joint in path_joints if joint.kind in MOVABLE]
    names: list[str] = []
    rotations, translations, axes, bodies = [], [], [], []
    # the pose of the current link's frame in the last movable joint's frame (identity at a joint)
    pending_rotation, pending_translation = np.eye(3), np.zeros(3)
    body = _Body.empty()
    started = False
    for joint in path_joints:
        if joint.kind in MOVABLE:
            if started:
                bodies.append(body)
            rotations.append(pending_rotation @ joint.rotation)
            translations.append(pending_rotation @ joint.translation + pending_translation)
            axes.append(joint.axis)
            names.append(joint.name)
            pending_rotation, pending_translation = np.eye(3), np.zeros(3)
            started = True
            body = _Body.empty()
        else:
            pending_translation = pending_rotation @ joint.translation + pending_translation
            pending_rotation = pending_rotation @ joint.rotation
        if not started:
            continue
        reader.check_meshes(joint.child)
        link_body = reader.body(joint.child, moving=True).plus(reader.subtree(joint.child, on_chain))
        body = body.plus(link_body.moved(pending_rotation, pending_translation))
    bodies.append(body)
    assert len(bodies) == len(movable)
    return SerialChain(
        joint_names=tuple(names),
        rotation=np.array(rotations),
        translation=np.array(translations),
        axis=np.array(axes),
        mass=np.array([b.mass for b in bodies]),
        com=np.array([b.com for b in bodies]),
        inertia=np.array([b.inertia for b in bodies]),
        gravity=np.asarray(gravity, dtype=np.float64),
    )


@dataclass(frozen=True)
class TreeJoint:
    """One joint of a URDF's link tree: ``child``'s frame is ``parent``'s moved by the origin
    (``rotation``, ``translation``), then turned (revolute, continuous) or slid (prismatic) along
    ``axis`` by the joint's value; ``fixed`` and every other kind hold it at the origin."""

    name: str
    kind: str
    parent: str
    child: str
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray


@dataclass(frozen=True)
class LinkTree:
    """Every link of a URDF: ``root`` and the ``joints`` (parents before children), for the
    forward kinematics of every link frame (``/tf``)."""

    name: str
    root: str
    joints: tuple[TreeJoint, ...]

    @property
    def links(self) -> tuple[str, ...]:
        return (self.root, *(joint.child for joint in self.joints))


def read_link_tree(path: str | Path, text: str | None = None) -> LinkTree:
    """The link tree of the URDF at ``path`` (or of its ``text``, ``path`` naming it in errors);
    bad XML or a tree without one root: InputError."""
    reader = _Reader(Path(path), text)
    roots = [link for link in reader.links if link not in reader.parent_joint]
    if len(roots) != 1:
        raise reader.fail("links", f"a URDF is a tree with one root link, found {len(roots)}")
    ordered: list[TreeJoint] = []
    pending = [roots[0]]
    while pending:  # breadth first: a parent's joint is listed before its children's
        link = pending.pop(0)
        for joint in reader.children.get(link, []):
            ordered.append(
                TreeJoint(
                    joint.name, joint.kind, joint.parent, joint.child, joint.rotation, joint.translation, joint.axis
                )
            )
            pending.append(joint.child)
    return LinkTree(reader.robot_name, roots[0], tuple(ordered))
