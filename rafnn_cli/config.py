"""TOML → frozen, validated configuration: cases, robots and gain sets.

A *case* (``pipelines/<name>.toml``) says what is simulated: robot, reference, duration,
control rate, integration, actuator limit, disturbances, payload, sensor model, divergence
bounds, and how its runs are judged (metrics window, claim thresholds, Monte-Carlo ranges).
A *gain set* (``data/gains/<controller>/<name>.toml``) holds one controller's gains (declared by
the controller: ``Controller.gains_model``). Both are found by name or taken as a path. Every
table a case or robot file may hold is declared once below (``CaseFile``, ``RobotFile``), and
every error names the file, the key and the reason.
"""

from __future__ import annotations

import math
import tomllib
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from rafnn_cli._names import checked_name
from rafnn_cli._resources import resource_dir
from rafnn_cli._tables import Entries, NonNegative, NonPositive, Positive, Table, as_plain, read_table
from rafnn_cli._toml import load_toml
from rafnn_cli.case_tables import ClaimsTable, MetricsTable
from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import (
    CONTINUOUS,
    Arm,
    ArmParameters,
    ChainArm,
    Disturbance,
    MinimumJerkReference,
    MultisineReference,
    Reference,
    SampledReference,
    SensorModel,
    SimulationSpec,
    SineReference,
    Tolerances,
    triple,
)

PLANAR_JOINTS = 3
"""The paper's planar arm's joint count (its robot files' ``masses`` and ``lengths``)."""


def _looks_like_path(value: str) -> bool:
    return value.endswith(".toml") or "/" in value or "\\" in value


def _named_file(value: str, folder: Path, what: str, option: str, known: Callable[[], list[str]] | None = None) -> Path:
    """``value`` as a path if it looks like one, else ``folder/<value>.toml`` — one of ``known()``
    when given (a folder may hold files of another kind: pipelines/ holds the report pipeline)."""
    if _looks_like_path(value):
        path = Path(value)
        if not path.is_file():
            raise InputError(option, f"{what} file {value!r} not found")
        return path
    path = folder / f"{value}.toml"
    names = known() if known is not None else None
    if not path.is_file() or (names is not None and value not in names):
        if names is None:
            names = sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []
        raise InputError(option, f"unknown {what} {value!r} (known: {', '.join(names) or 'none'})")
    return path


def _display(path: Path) -> str:
    """A short, machine-independent name: ``pipelines/x.toml`` for a shipped file, else the
    path relative to the working directory when possible (for messages, logs and reports)."""
    resolved = path.resolve()
    for kind in ("pipelines", "data"):
        try:
            return f"{kind}/{resolved.relative_to(resource_dir(kind).resolve()).as_posix()}"
        except ValueError:
            continue
    try:
        return str(resolved.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """``section.key=value`` (value in TOML syntax: 20, 0.5, [1, 2, 3], "x") → (keys, value)."""
    key, sep, raw = text.partition("=")
    keys = [part.strip() for part in key.split(".")]
    if not sep or not all(keys):
        raise InputError("--set", f"expected section.key=value, got {text!r}")
    try:
        value = tomllib.loads(f"value = {raw.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is taken as a string
    return keys, value


def apply_overrides(document: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``document`` with each ``section.key=value`` override set."""
    result: dict[str, Any] = _deep_copy(document)
    for text in overrides:
        keys, value = parse_override(text)
        target = result
        for key in keys[:-1]:
            child = target.setdefault(key, {})
            if not isinstance(child, dict):
                raise InputError("--set", f"{'.'.join(keys)}: {key!r} is not a table")
            target = child
        target[keys[-1]] = value
    return result


def _deep_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep_copy(v) for v in value]
    return value


# --------------------------------------------------------------------------- declarations
# Every table a case or robot file may hold, each field once with its type, default and range
# (rafnn_cli._tables); the defaults of the simulation's parts are the spec dataclasses' own.

PER_JOINT = Entries(per="$joints", what="one per joint of the robot")
"""The count of a joint vector: the robot's joint count n, which the reader is told (``sizes``)."""
JointVector = Annotated[tuple[float, ...], PER_JOINT]
"""One number per joint of the case's robot (a single number is every joint's)."""
JointNonNegative = Annotated[tuple[NonNegative, ...], PER_JOINT]
JointPositive = Annotated[tuple[Positive, ...], PER_JOINT]
PlanarPositive = Annotated[tuple[Positive, ...], Entries(PLANAR_JOINTS)]
Range = Annotated[tuple[NonNegative, NonNegative], Entries(2)]
"""A Monte-Carlo range (low, high)."""
Vector3 = tuple[float, float, float]
ZEROS: tuple[float, ...] = (0.0,) * PLANAR_JOINTS  # a default: n zeros for an n-joint robot
Method = Literal["ros34pw2", "rosenbrock23", "dopri5"]
_TOLERANCES = Tolerances()
_SENSOR = SensorModel()


class RobotTable(Table, frozen=True, kw_only=True):
    """A robot file's ``[robot]`` table for the paper's kind of arm: point masses at the link
    tips, planar links (``sim/arm.py``)."""

    masses: PlanarPositive  # [kg]
    lengths: PlanarPositive  # [m]
    gravity: NonNegative  # [m/s^2]
    name: str = ""
    description: str = ""
    joint_names: Annotated[tuple[str, ...], Meta(min_length=PLANAR_JOINTS, max_length=PLANAR_JOINTS)] = (
        "joint1",
        "joint2",
        "joint3",
    )


STANDARD_GRAVITY: Vector3 = (0.0, 0.0, -9.81)
"""[m/s^2] in the base frame, z up (REP 103): ``gravity = "standard"``."""


class UrdfRobotTable(Table, frozen=True, kw_only=True):
    """A robot file's ``[robot]`` table for a serial chain read from a URDF
    (:func:`rafnn_cli.robot_files.read_urdf_chain`): its joints are the URDF's revolute and
    continuous joints from ``base`` to ``tip``."""

    urdf: str  # a path (relative to the robot file) or package://<package>/... under the installed share/
    base: str | None = None  # None: the URDF's root link
    tip: str | None = None  # None: the one leaf the movable joints lead to
    gravity: Vector3 | Literal["standard"] = "standard"  # [m/s^2] in the base frame
    name: str = ""
    description: str = ""


class FrictionTable(Table, frozen=True, kw_only=True):
    viscous: JointNonNegative = ZEROS  # [N m s/rad]
    coulomb: JointNonNegative = ZEROS  # [N m]


class DeadZoneTable(Table, frozen=True, kw_only=True):
    right: JointNonNegative = ZEROS  # d_r [N m]
    left: Annotated[tuple[NonPositive, ...], PER_JOINT] = ZEROS  # d_l [N m]


class RobotFile(Table, frozen=True, kw_only=True):
    """``data/robots/<name>.toml`` of the paper's kind of arm."""

    robot: RobotTable
    friction: FrictionTable = msgspec.field(default_factory=FrictionTable)
    dead_zone: DeadZoneTable = msgspec.field(default_factory=DeadZoneTable)


class UrdfRobotFile(Table, frozen=True, kw_only=True):
    """``data/robots/<name>.toml`` that names a URDF (``[robot] urdf = ...``); ``[friction]``
    and ``[dead_zone]`` have one entry per joint of its chain."""

    robot: UrdfRobotTable
    friction: FrictionTable = msgspec.field(default_factory=FrictionTable)
    dead_zone: DeadZoneTable = msgspec.field(default_factory=DeadZoneTable)


class CaseTable(Table, frozen=True, kw_only=True):
    """A case file's ``[case]`` table: what is simulated, for how long, at which rates."""

    name: str | None = None  # None: the file's name
    title: str | None = None  # None: the name
    description: str = ""
    robot: str = "paper-3link"  # data/robots/<robot>.toml or a path
    duration: Positive = 10.0  # [s]
    control_rate: Positive | Literal["continuous"] = 1000.0  # [Hz]
    log_rate: Positive = SimulationSpec.log_rate  # [Hz]
    plant_substeps: Annotated[int, Meta(ge=1, le=1000)] = SimulationSpec.plant_substeps
    torque_limit: JointPositive = SimulationSpec.torque_limit  # [N m]; inf: none
    max_position_error: Positive | None = None  # [rad]; None: no bound
    max_desired_torque: Positive | None = None  # [N m]; None: no bound


class IntegratorTable(Table, frozen=True, kw_only=True):
    """``[integrator]``: the continuous time model's ODE solver."""

    method: Method = typing.cast(Method, _TOLERANCES.method)
    rtol: Annotated[float, Meta(gt=0, le=0.1)] = _TOLERANCES.rtol
    atol: Positive = _TOLERANCES.atol
    max_step: Positive = _TOLERANCES.max_step  # [s]


class ReferenceTermTable(Table, frozen=True, kw_only=True):
    """One ``[[reference.term]]`` of a multisine: a sine per joint (amplitude 0: none on that joint)."""

    amplitude: JointVector  # [rad]
    frequency: JointNonNegative  # [Hz]
    phase: JointVector = ZEROS  # [rad]


ReferenceKind = Literal["sine", "multisine", "minimum-jerk", "file"]

REFERENCE_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "sine": (("amplitude", "frequency"), ("phase", "offset")),
    "multisine": (("term",), ("offset",)),
    "minimum-jerk": (("goal", "duration"), ("start", "start_time", "waypoints")),
    "file": (("path",), ("topic",)),
}
"""Per ``[reference] kind``: the keys it needs and the keys it may have besides ``kind``."""


class ReferenceTable(Table, frozen=True, kw_only=True):
    """``[reference]``: q_d(t), of one ``kind`` (the keys of each: :data:`REFERENCE_KEYS`).

    - ``sine``: offset + amplitude sin(2 pi frequency t + phase) per joint (:class:`SineReference`);
    - ``multisine``: offset + the sum of the ``[[reference.term]]`` sines (:class:`MultisineReference`);
    - ``minimum-jerk``: from ``start`` (default: the initial position) through ``waypoints`` to
      ``goal``, at rest at each, over [start_time, start_time + duration] (:class:`MinimumJerkReference`);
    - ``file``: the samples of a CSV or MCAP file (``path``, relative to the case file; ``topic``
      for MCAP), through a cubic spline (:class:`SampledReference`, ``trajectory_files``).
    """

    kind: ReferenceKind = "sine"
    # A key its kind needs has a default here only for the declaration: it must be given.
    amplitude: JointVector = ZEROS  # [rad]
    frequency: JointNonNegative = ZEROS  # [Hz]
    phase: JointVector = SineReference.phase  # [rad]
    offset: JointVector = SineReference.offset  # [rad]
    term: tuple[ReferenceTermTable, ...] = ()
    start: JointVector = ZEROS  # [rad]; not given: the initial position
    goal: JointVector = ZEROS  # [rad]
    start_time: NonNegative = 0.0  # [s]
    duration: Positive = 1.0  # [s]
    waypoints: tuple[tuple[float, ...], ...] = ()  # [rad] each
    path: str = ""
    topic: str = "/joint_states"


class InitialStateTable(Table, frozen=True, kw_only=True):
    position: JointVector = SimulationSpec.initial_position  # [rad]
    velocity: JointVector = SimulationSpec.initial_velocity  # [rad/s]


class PayloadTable(Table, frozen=True, kw_only=True):
    """``[payload]``: on the paper's arm, ``mass`` [kg] added to each link's point mass (one or
    n numbers); on a chain, one point mass ``mass`` [kg] fixed to ``link`` at ``point`` [m] in
    that link's joint frame (:meth:`ChainArm.with_point_mass`)."""

    mass: JointNonNegative = ZEROS  # [kg]
    link: str | None = None  # a chain's joint (or the link it moves) carrying the mass; None: the last
    point: Vector3 = (0.0, 0.0, 0.0)  # [m] in that joint's frame


class DisturbanceTable(Table, frozen=True, kw_only=True):
    """One ``[[disturbance]]``: amplitude_j sin(angular_frequency t + phase) from ``onset``."""

    name: str | None = None  # None: disturbance<i>
    amplitude: JointVector  # [N m]
    angular_frequency: NonNegative  # [rad/s]
    phase: float = Disturbance.phase  # [rad]
    onset: NonNegative = Disturbance.onset  # [s]


class SensorTable(Table, frozen=True, kw_only=True):
    """``[sensor]``: measurement noise and encoder quantisation (all off by default)."""

    position_noise: NonNegative = _SENSOR.position_noise  # [rad] std
    velocity_noise: NonNegative = _SENSOR.velocity_noise  # [rad/s] std
    encoder_resolution: NonNegative = _SENSOR.encoder_resolution  # [rad per count]


class Perturbation(Table, frozen=True, kw_only=True):
    """``[perturbation]``: Monte-Carlo ranges, each (low, high) drawn uniformly per sample. Scales multiply."""

    mass_scale: Range = (1.0, 1.0)
    payload: Range | None = None  # [kg] per link, replaces the case's payload
    viscous_scale: Range = (1.0, 1.0)
    coulomb_scale: Range = (1.0, 1.0)
    deadzone_scale: Range = (1.0, 1.0)
    position_noise: Range | None = None  # [rad] std, replaces the case's


class CaseFile(Table, frozen=True, kw_only=True):
    """A case file (``pipelines/<name>.toml``): every table it may hold."""

    case: CaseTable
    reference: ReferenceTable
    integrator: IntegratorTable = msgspec.field(default_factory=IntegratorTable)
    initial_state: InitialStateTable = msgspec.field(default_factory=InitialStateTable)
    payload: PayloadTable = msgspec.field(default_factory=PayloadTable)
    disturbance: tuple[DisturbanceTable, ...] = ()
    sensor: SensorTable = msgspec.field(default_factory=SensorTable)
    metrics: MetricsTable = msgspec.field(default_factory=MetricsTable)
    claims: ClaimsTable = msgspec.field(default_factory=ClaimsTable)
    perturbation: Perturbation = msgspec.field(default_factory=Perturbation)


# --------------------------------------------------------------------------- robot


def load_robot(value: str) -> tuple[Arm, tuple[str, ...], dict[str, Any]]:
    """A robot file by name (``data/robots``) or path → (the arm, joint names, raw table): the
    paper's planar kind (:class:`ArmParameters`) or, when ``[robot]`` names a URDF, its serial
    chain (:class:`ChainArm`)."""
    path = _named_file(value, resource_dir("data") / "robots", "robot", "case.robot")
    document = load_toml(path)
    source = _display(path)
    robot = document.get("robot")
    if isinstance(robot, Mapping) and "urdf" in robot:
        return _chain_robot(document, path, source)
    robot_file = read_table(document, RobotFile, source, sizes={"joints": PLANAR_JOINTS})
    planar, friction, dead = robot_file.robot, robot_file.friction, robot_file.dead_zone
    arm = ArmParameters(
        triple(planar.masses),
        triple(planar.lengths),
        planar.gravity,
        triple(friction.viscous),
        triple(friction.coulomb),
        triple(dead.right),
        triple(dead.left),
    )
    return arm, planar.joint_names, document


def _chain_robot(
    document: Mapping[str, Any], path: Path, source: str
) -> tuple[ChainArm, tuple[str, ...], dict[str, Any]]:
    """A robot file naming a URDF: its chain (read offline), then the per-joint tables sized by it."""
    from rafnn_cli.robot_files import locate_urdf, read_urdf_chain

    head = read_table(document.get("robot", {}), UrdfRobotTable, source, "robot.")
    located = locate_urdf(head.urdf, path.parent)
    if located is None:
        package = head.urdf[len("package://") :].partition("/")[0] if head.urdf.startswith("package://") else ""
        hint = f" (is {package} installed? pip install -r requirements-robots.lock)" if package else ""
        raise InputError(f"{source}: robot.urdf", f"{head.urdf!r} is not there{hint}")
    gravity = STANDARD_GRAVITY if head.gravity == "standard" else head.gravity
    chain = read_urdf_chain(located, base=head.base, tip=head.tip, gravity=gravity)
    robot_file = read_table(document, UrdfRobotFile, source, sizes={"joints": chain.n_joints})
    friction, dead = robot_file.friction, robot_file.dead_zone
    # a package:// name is the same on every machine (the run's identity); a file, its resolved path
    name = head.urdf if head.urdf.startswith("package://") else str(located.resolve())
    arm = ChainArm(chain, friction.viscous, friction.coulomb, dead.right, dead.left, urdf=name)
    return arm, chain.joint_names, dict(document)


# --------------------------------------------------------------------------- case


@dataclass(frozen=True)
class PointMass:
    """A chain's payload: ``mass`` [kg] at ``point`` [m] in joint ``link``'s frame (0-based)."""

    link: int
    mass: float
    point: Vector3


@dataclass(frozen=True)
class Case:
    """A validated case: the simulation it describes and how its runs are judged."""

    name: str
    title: str
    description: str
    source: str
    spec: SimulationSpec
    payload: tuple[float, ...]
    metrics: Mapping[str, float]
    claims: Mapping[str, Any]
    perturbation: Perturbation
    document: Mapping[str, Any] = field(repr=False)
    robot: Arm | None = field(default=None, repr=False)  # the robot as its file gives it (no payload)
    point_mass: PointMass | None = None  # a chain's payload

    @property
    def unloaded_arm(self) -> Arm:
        """The robot without the case's payload."""
        return self.robot if self.robot is not None else self.spec.arm

    @property
    def disturbance_onset(self) -> float | None:
        """Onset of the latest-starting disturbance that starts after t = 0 (the injected one)."""
        onsets = [d.onset for d in self.spec.disturbances if d.onset > 0.0]
        return max(onsets) if onsets else None


def case_path(value: str) -> Path:
    return _named_file(value, resource_dir("pipelines"), "case", "--case", known_cases)


def known_cases() -> list[str]:
    """Names of the shipped case files (those with a [case] table)."""
    names = []
    for path in sorted(resource_dir("pipelines").glob("*.toml")):
        try:
            if "case" in load_toml(path):
                names.append(path.stem)
        except InputError:
            continue
    return names


def load_case(
    value: str,
    overrides: Sequence[str] = (),
    *,
    duration: float | None = None,
    control_rate: float | str | None = None,
) -> Case:
    """Load a case by name or path, apply ``--set`` overrides and the common options."""
    path = case_path(value)
    source = _display(path)
    document = apply_overrides(load_toml(path), overrides)
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            raise InputError("--duration", f"must be > 0 (got {duration:g})")
        document.setdefault("case", {})["duration"] = duration
    if control_rate is not None:
        document.setdefault("case", {})["control_rate"] = parse_rate_option(control_rate)
    return parse_case(document, source, default_name=path.stem, folder=path.parent)


def _check_ranges(perturbation: Perturbation, source: str) -> None:
    """Each Monte-Carlo range has low <= high."""
    for name in perturbation.__struct_fields__:
        bounds = getattr(perturbation, name)
        if bounds is not None and bounds[1] < bounds[0]:
            raise InputError(f"{source}: perturbation.{name}", f"range is inverted ({bounds[0]:g} > {bounds[1]:g})")


def _robot(robot_name: str, source: str) -> tuple[Arm, tuple[str, ...]]:
    """The arm and joint names of ``case.robot``; an unknown robot names the case file."""
    try:
        arm, joint_names, _ = load_robot(robot_name)
    except InputError as error:
        if error.where == "case.robot":
            raise InputError(f"{source}: case.robot", error.reason) from None
        raise
    return arm, joint_names


def _payload(case_file: CaseFile, document: Mapping[str, Any], arm: Arm, source: str) -> tuple[Arm, PointMass | None]:
    """The robot carrying the case's ``[payload]``: masses added to the planar arm's point
    masses, or one point mass on a chain's link."""
    table = case_file.payload
    if isinstance(arm, ArmParameters):
        for key in ("link", "point"):
            if key in document.get("payload", {}):
                raise InputError(
                    f"{source}: payload.{key}", "is for a robot read from a URDF (the planar arm takes masses)"
                )
        return arm.with_payload(table.mass), None
    if isinstance(document.get("payload", {}).get("mass"), list):
        raise InputError(f"{source}: payload.mass", "a chain's payload is one point mass: give one number [kg]")
    names = arm.chain.joint_names
    if table.link is None:
        link = len(names) - 1
    else:
        links = _joint_links(arm)
        link = next((j for j, name in enumerate(names) if table.link in (name, links.get(name))), -1)
        if link < 0:
            known = ", ".join(f"{name} ({links[name]})" if name in links else name for name in names)
            raise InputError(f"{source}: payload.link", f"{table.link!r} is not a joint of the robot (known: {known})")
    mass = table.mass[0]
    if mass == 0.0:
        return arm, None
    return arm.with_point_mass(link, mass, table.point), PointMass(link, mass, table.point)


def _joint_links(arm: ChainArm) -> dict[str, str]:
    """Joint name → the link it moves (its URDF child), for the chain's joints."""
    from rafnn_cli.robot_files import locate_urdf, read_link_tree

    located = locate_urdf(arm.urdf)
    if located is None:
        return {}
    return {joint.name: joint.child for joint in read_link_tree(located).joints}


def _reference(
    case_file: CaseFile,
    given: Sequence[str],
    initial_position: tuple[float, ...],
    joint_names: tuple[str, ...],
    source: str,
    folder: Path | None,
) -> Reference:
    """The reference ``[reference]`` describes; ``given`` are the keys the file wrote."""
    table = case_file.reference
    needed, optional = REFERENCE_KEYS[table.kind]
    for key in given:
        if key != "kind" and key not in needed and key not in optional:
            raise InputError(
                f"{source}: reference.{key}",
                f"not a key of kind {table.kind!r} (its keys: {', '.join(needed + optional)})",
            )
    for key in needed:
        if key not in given:
            raise InputError(f"{source}: reference.{key}", f"missing (kind {table.kind!r} needs {', '.join(needed)})")
    n = len(joint_names)
    if table.kind == "sine":
        return SineReference(table.amplitude, table.frequency, table.phase, table.offset)
    if table.kind == "multisine":
        if not table.term:
            raise InputError(f"{source}: reference.term", "a multisine needs at least one [[reference.term]]")
        terms = tuple(
            tuple((term.amplitude[j], term.frequency[j], term.phase[j]) for term in table.term) for j in range(n)
        )
        return MultisineReference(table.offset, terms)
    if table.kind == "minimum-jerk":
        for index, point in enumerate(table.waypoints):
            if len(point) != n or not all(math.isfinite(value) for value in point):
                raise InputError(
                    f"{source}: reference.waypoints[{index}]", f"must have {n} finite entries (got {list(point)})"
                )
        start = table.start if "start" in given else initial_position
        return MinimumJerkReference(start, table.goal, table.start_time, table.duration, table.waypoints)
    from rafnn_cli.trajectory_files import read_trajectory

    path = Path(table.path)
    if not path.is_absolute() and folder is not None:
        path = folder / path
    time, position = read_trajectory(path, joint_names, table.topic)
    return SampledReference(tuple(time.tolist()), tuple(tuple(column) for column in position.T.tolist()), path.name)


def _spec(
    case_file: CaseFile,
    source: str,
    arm: Arm,
    joint_names: tuple[str, ...],
    keys: Sequence[str] = (),
    folder: Path | None = None,
) -> SimulationSpec:
    """The simulation a validated case file describes (its robot, with the payload on; ``keys`` the
    ``[reference]`` keys the file wrote, ``folder`` the case file's, for a relative trajectory path)."""
    head = case_file.case
    control_rate, log_rate = _time_model_rates(head, source)
    initial, tolerances = case_file.initial_state, case_file.integrator
    return SimulationSpec(
        arm=arm,
        reference=_reference(case_file, keys, initial.position, joint_names, source, folder),
        duration=head.duration,
        control_rate=control_rate,
        plant_substeps=head.plant_substeps,
        torque_limit=head.torque_limit,
        initial_position=initial.position,
        initial_velocity=initial.velocity,
        disturbances=tuple(
            Disturbance(
                item.name or f"disturbance{index + 1}", item.amplitude, item.angular_frequency, item.phase, item.onset
            )
            for index, item in enumerate(case_file.disturbance)
        ),
        sensor=SensorModel(**as_plain(case_file.sensor)),
        max_position_error=math.inf if head.max_position_error is None else head.max_position_error,
        max_desired_torque=math.inf if head.max_desired_torque is None else head.max_desired_torque,
        joint_names=joint_names,
        log_rate=log_rate,
        tolerances=Tolerances(
            rtol=tolerances.rtol, atol=tolerances.atol, max_step=tolerances.max_step, method=tolerances.method
        ),
    )


def _given_keys(table: Any) -> tuple[str, ...]:
    return tuple(str(key) for key in table) if isinstance(table, Mapping) else ()


def _case_name(head: CaseTable, source: str, default_name: str) -> str:
    """The case's name, which names a folder of the run store."""
    return checked_name(default_name if head.name is None else head.name, f"{source}: case.name", "case name")


def parse_case(
    document: Mapping[str, Any], source: str, default_name: str = "case", folder: Path | None = None
) -> Case:
    """Validate a parsed case document; ``folder`` (the case file's) resolves a relative trajectory path."""
    if not isinstance(document.get("case"), Mapping):
        read_table(document, CaseFile, source)  # says what is wrong with the [case] table
    # the name first, before any other table is read; then the robot, whose n sizes the joint vectors
    first = read_table(document["case"], CaseTable, source, "case.")
    _case_name(first, source, default_name)
    robot, joint_names = _robot(first.robot, source)
    case_file = read_table(document, CaseFile, source, sizes={"joints": len(joint_names)})
    head = case_file.case
    name = _case_name(head, source, default_name)
    _check_ranges(case_file.perturbation, source)
    arm, point_mass = _payload(case_file, document, robot, source)
    claims: dict[str, Any] = as_plain(case_file.claims)
    claims["reference_case"] = claims["reference_case"] or None
    return Case(
        name=name,
        title=name if head.title is None else head.title,
        description=head.description,
        source=source,
        spec=_spec(case_file, source, arm, joint_names, _given_keys(document.get("reference")), folder),
        payload=case_file.payload.mass,
        metrics=as_plain(case_file.metrics),
        claims=claims,
        perturbation=case_file.perturbation,
        document=document,
        robot=robot,
        point_mass=point_mass,
    )


def with_spec(case: Case, **changes: Any) -> Case:
    """The same case with some :class:`SimulationSpec` fields replaced (for sweeps, Monte Carlo)."""
    return replace(case, spec=replace(case.spec, **changes))


# --------------------------------------------------------------------------- time model
# The case keys of the time model, in one place: case.control_rate (a rate [Hz] or
# "continuous"), case.log_rate [Hz], and the continuous integrator's [integrator] table.


def parse_rate_option(value: float | str) -> float | str:
    """``--rate``: a rate [Hz] > 0 or ``continuous`` (as the case key takes it)."""
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "continuous":
            return "continuous"
        try:
            value = float(text)
        except ValueError:
            raise InputError("--rate", f"expected a rate in Hz or 'continuous', got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise InputError("--rate", f"must be > 0 (got {value:g})")
    return value


def _time_model_rates(head: CaseTable, source: str) -> tuple[float, float]:
    """(control rate or CONTINUOUS, log rate) from the [case] table, checked against its duration."""
    duration, log_rate = head.duration, head.log_rate
    if head.control_rate == "continuous":
        control_rate = CONTINUOUS
        samples = duration * log_rate
    else:
        control_rate = head.control_rate
        samples = duration * control_rate
        if control_rate > log_rate:
            ratio = control_rate / log_rate
            if abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise InputError(
                    f"{source}: case.log_rate",
                    f"control_rate / log_rate must be a whole number (got {control_rate:g} / {log_rate:g})",
                )
            if round(samples) % round(ratio):
                raise InputError(
                    f"{source}: case.duration", f"{duration:g} s is not a whole number of log periods ({log_rate:g} Hz)"
                )
    rate = "continuous" if control_rate == CONTINUOUS else f"{control_rate:g} Hz"
    if samples < 2:
        raise InputError(f"{source}: case.duration", f"{duration:g} s at {rate} is fewer than 2 control or log periods")
    if samples > 5e7:
        raise InputError(
            f"{source}: case.duration", f"{duration:g} s at {rate} is more than 5e7 control or log periods"
        )
    return control_rate, log_rate


# --------------------------------------------------------------------------- gain sets


@dataclass(frozen=True)
class GainSet:
    """One controller's gain table, as read from a file."""

    controller: str
    name: str
    source: str
    table: Mapping[str, Any]


def gains_folder(controller: str) -> Path:
    """Where ``controller``'s named gain sets are: rafnn's ``data/gains/<controller>/``, or the
    folder a plug-in ships (its class's ``gain_sets``)."""
    from rafnn_cli import controllers

    shipped = controllers.shipped_folder(controller, "gain_sets")
    return shipped if shipped is not None else resource_dir("data") / "gains" / controller


def known_gain_sets(controller: str) -> list[str]:
    folder = gains_folder(controller)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


RENAMED_GAIN_SETS: Mapping[tuple[str, str], str] = {
    ("pid", "matched"): "linear-part",
    ("nn", "matched"): "linear-part",
    ("nn", "matched-1khz"): "linear-part-1khz",
}
"""(controller, former name) → the gain set's name now: RAFNN's linear part without its adaptive
terms is an ablation, named for what it is (docs/metrics.md, "The comparator-stiffness sweep")."""


def load_gain_set(controller: str, value: str = "default") -> GainSet:
    """A gain set by name (``data/gains/<controller>/<name>.toml``) or path, for ``controller``;
    a former name (:data:`RENAMED_GAIN_SETS`) is refused naming the new one."""
    if _looks_like_path(value):
        path = Path(value)
        if not path.is_file():
            raise InputError("--gains", f"gain file {value!r} not found")
    else:
        path = gains_folder(controller) / f"{value}.toml"
        renamed = RENAMED_GAIN_SETS.get((controller, value))
        if renamed is not None and not path.is_file():
            raise InputError("--gains", f"gain set {value!r} for controller {controller} is now named {renamed!r}")
        if not path.is_file():
            known = ", ".join(known_gain_sets(controller)) or "none"
            raise InputError("--gains", f"unknown gain set {value!r} for controller {controller} (known: {known})")
    document = load_toml(path)
    # a plug-in's own gain set is named by the plug-in, not by where pip put it (logs stay the same bytes)
    from rafnn_cli.controllers import BUILTIN

    shipped = not _looks_like_path(value) and controller not in BUILTIN
    source = f"{controller} plug-in: {value}.toml" if shipped else _display(path)
    named = document.get("controller")
    if named != controller:
        raise InputError(f"{source}: controller", f"this gain file is for {named!r}, not {controller!r}")
    return GainSet(controller=controller, name=path.stem, source=source, table=document)


def gain_file_controller(value: str) -> str | None:
    """The controller a gain *file* names (None for a gain-set name)."""
    if not _looks_like_path(value):
        return None
    path = Path(value)
    if not path.is_file():
        raise InputError("--gains", f"gain file {value!r} not found")
    named = load_toml(path).get("controller")
    if not isinstance(named, str):
        raise InputError(f"{_display(path)}: controller", "missing (a gain file names its controller)")
    return named


# --------------------------------------------------------------------------- the reading of the paper

READING_FILE = "reading-of-the-paper.toml"


class ReadingEntry(Table, frozen=True, kw_only=True):
    """One ``[[reading]]`` of ``data/reading-of-the-paper.toml``: how rafnn reads one point of the paper."""

    topic: str
    kind: Literal["correction", "interpretation", "modification", "choice", "finding"]
    paper: str = ""  # what the paper says (or does not)
    reading: str  # what rafnn does
    reason: str
    where: str  # where it lives in the configuration or the code
    # what it is about: the controllers' laws and the method (any robot), or the paper's own arm
    # (its model, its gain sets, its worlds and the findings there): a report on another robot
    # leaves the latter out
    scope: Literal["any robot", "the paper's arm"] = "any robot"


class ReadingFile(Table, frozen=True, kw_only=True):
    reading: tuple[ReadingEntry, ...] = ()


def reading_of_the_paper() -> tuple[ReadingEntry, ...]:
    """``data/reading-of-the-paper.toml``, validated: every interpretation and modification, in file order."""
    path = resource_dir("data") / READING_FILE
    return read_table(load_toml(path), ReadingFile, f"data/{READING_FILE}").reading
