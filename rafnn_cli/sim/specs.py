"""What a simulation is made of, as plain frozen dataclasses: the arm, the reference, the
external torques, the sensor, the whole spec, and the :class:`Run` the loop returns.

No numba here: loading a case file imports this module, not the compiled kernels.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

STATUS_COMPLETED = 0
STATUS_NON_FINITE = 1
STATUS_TRACKING_LOST = 2
STATUS_TORQUE_BOUND = 3
STATUS_CONTROLLER_FAULT = 4
STATUS_STEP_TOO_SMALL = 5

STATUS_TEXT = {
    STATUS_COMPLETED: "completed",
    STATUS_NON_FINITE: "a state or torque became non-finite (NaN or inf)",
    STATUS_TRACKING_LOST: "the tracking error exceeded the case's max_position_error",
    STATUS_TORQUE_BOUND: "the controller's desired torque exceeded the case's max_desired_torque",
    STATUS_CONTROLLER_FAULT: "the controller reported a fault",
    STATUS_STEP_TOO_SMALL: "the continuous integrator's step fell below its minimum",
}

CONTINUOUS = math.inf
"""``SimulationSpec.control_rate`` of the continuous time model (no sample-and-hold)."""


@dataclass(frozen=True)
class Tolerances:
    """The continuous integrator's error control: per-component |error| <= atol + rtol |y|,
    no step longer than ``max_step`` [s]; ``initial_step`` [s] is its first try."""

    rtol: float = 1.0e-3
    atol: float = 1.0e-8
    max_step: float = 1.0e-3
    initial_step: float = 1.0e-5
    method: str = "ros34pw2"  # a W-method, linearly implicit in the plant's state; or "rosenbrock23", "dopri5"


Triple = tuple[float, float, float]
"""One value per link of the 3-link arm."""


def triple(values: Iterable[float]) -> Triple:
    """``values`` (exactly three) as a :data:`Triple` of floats."""
    first, second, third = values
    return float(first), float(second), float(third)


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the planar 3-link arm (SI units, joint order 1..3)."""

    masses: Triple
    lengths: Triple
    gravity: float
    viscous_friction: Triple
    coulomb_friction: Triple
    deadzone_right: Triple
    deadzone_left: Triple

    def with_payload(self, payload: Iterable[float]) -> ArmParameters:
        """The same arm with ``payload[i]`` kg added to the point mass of link i."""
        return ArmParameters(
            masses=triple(m + p for m, p in zip(self.masses, payload, strict=True)),
            lengths=self.lengths,
            gravity=self.gravity,
            viscous_friction=self.viscous_friction,
            coulomb_friction=self.coulomb_friction,
            deadzone_right=self.deadzone_right,
            deadzone_left=self.deadzone_left,
        )


@dataclass(frozen=True, eq=False)
class SerialChain:
    """The arrays of an n-joint revolute chain (see the module docstring for the frames).

    rotation (n, 3, 3), translation (n, 3): joint i's frame in joint i − 1's at q = 0;
    axis (n, 3): the unit axis in joint i's frame; mass (n,) [kg]; com (n, 3) [m] in joint i's
    frame; inertia (n, 3, 3) [kg m²] about the centre of mass, in joint i's frame;
    gravity (3,) [m/s²] in the base frame (e.g. (0, 0, −9.81)).
    """

    joint_names: tuple[str, ...]
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        shapes = {
            "rotation": (n, 3, 3),
            "translation": (n, 3),
            "axis": (n, 3),
            "mass": (n,),
            "com": (n, 3),
            "inertia": (n, 3, 3),
            "gravity": (3,),
        }
        for name, shape in shapes.items():
            value = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"SerialChain.{name} has shape {value.shape}, expected {shape}")
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        """Equal names and equal arrays (a value, as a spec's other parts are)."""
        if not isinstance(other, SerialChain):
            return NotImplemented
        return self.joint_names == other.joint_names and all(
            np.array_equal(a, b) for a, b in zip(self.arrays(), other.arrays(), strict=True)
        )

    def __hash__(self) -> int:
        """From the names and the arrays' bytes (a spec holding the chain is a cache key)."""
        return hash((self.joint_names, *(a.tobytes() for a in self.arrays())))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arguments the kernels take, in their order."""
        return (self.rotation, self.translation, self.axis, self.mass, self.com, self.inertia, self.gravity)

    def with_point_mass(self, link: int, mass: float, point: Iterable[float]) -> SerialChain:
        """The same chain with a point mass of ``mass`` kg fixed to link ``link`` at ``point`` [m]
        (in joint ``link``'s frame): the link's mass, centre of mass and inertia about it combined
        by the parallel-axis theorem."""
        at = np.asarray(tuple(point), dtype=np.float64)
        masses, coms, inertias = self.mass.copy(), self.com.copy(), self.inertia.copy()
        old_mass, old_com = masses[link], coms[link]
        total = old_mass + mass
        if total > 0.0:
            com = (old_mass * old_com + mass * at) / total
            inertia = inertias[link] + _point_inertia(old_mass, old_com - com) + _point_inertia(mass, at - com)
            masses[link], coms[link], inertias[link] = total, com, inertia
        return SerialChain(
            self.joint_names, self.rotation, self.translation, self.axis, masses, coms, inertias, self.gravity
        )


def _point_inertia(mass: float, offset: np.ndarray) -> np.ndarray:
    """The rotational inertia of a point mass at ``offset`` from the reference point [kg m²]."""
    return mass * (float(offset @ offset) * np.eye(3) - np.outer(offset, offset))


@dataclass(frozen=True)
class ChainArm:
    """A robot that is not the paper's arm: a :class:`SerialChain` (from a URDF) with the plant's
    viscous and Coulomb friction and the actuators' dead zone per joint (SI units, joint order 1..n).

    ``urdf`` is the robot description's path as the robot file resolved it (logged with the run).
    """

    chain: SerialChain
    viscous_friction: tuple[float, ...]
    coulomb_friction: tuple[float, ...]
    deadzone_right: tuple[float, ...]
    deadzone_left: tuple[float, ...]
    urdf: str = ""

    @property
    def n_joints(self) -> int:
        return self.chain.n_joints

    def with_point_mass(self, link: int, mass: float, point: Iterable[float]) -> ChainArm:
        """The same robot carrying ``mass`` kg at ``point`` on link ``link`` (:meth:`SerialChain.with_point_mass`)."""
        return ChainArm(
            self.chain.with_point_mass(link, mass, point),
            self.viscous_friction,
            self.coulomb_friction,
            self.deadzone_right,
            self.deadzone_left,
            self.urdf,
        )


Arm = ArmParameters | ChainArm
"""A plant's parameters: the paper's planar arm (its hand-written fast path) or any serial chain."""


def planar_arm(arm: Arm, what: str) -> ArmParameters:
    """``arm`` as the paper's planar arm, for what exists only for it (``what`` names it): a
    :class:`ValueError` for any other robot."""
    if not isinstance(arm, ArmParameters):
        raise ValueError(f"{what} is for the paper's planar arm, not a serial chain ({arm.urdf or 'no URDF'})")
    return arm


@dataclass(frozen=True)
class SineReference:
    """q_d,j(t) = offset_j + amplitude_j sin(2 pi frequency_j t + phase_j), per joint."""

    amplitude: tuple[float, ...]
    frequency: tuple[float, ...]  # [Hz]
    phase: tuple[float, ...] = (0.0, 0.0, 0.0)  # [rad]
    offset: tuple[float, ...] = (0.0, 0.0, 0.0)  # [rad]
    kind: ClassVar[str] = "sine"

    def sample(self, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``time`` (n,), each (n, joints) (compiled: ``signals``)."""
        return _sample(self, time)


@dataclass(frozen=True)
class MultisineReference:
    """q_d,j(t) = offset_j + sum_i a_ji sin(2 pi f_ji t + phi_ji): per joint its own sine terms
    ``terms[j]``, each (amplitude [rad], frequency [Hz], phase [rad])."""

    offset: tuple[float, ...]  # [rad]
    terms: tuple[tuple[tuple[float, float, float], ...], ...]
    kind: ClassVar[str] = "multisine"

    def sample(self, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``time`` (n,), each (n, joints)."""
        return _sample(self, time)


@dataclass(frozen=True)
class MinimumJerkReference:
    """A point-to-point move at rest at each end: from ``start`` through each of ``waypoints`` (at
    rest there too) to ``goal``, over [start_time, start_time + duration] split into equal
    segments, each the minimum-jerk quintic; q_d holds ``start`` before and ``goal`` after."""

    start: tuple[float, ...]  # [rad]
    goal: tuple[float, ...]  # [rad]
    start_time: float  # [s]
    duration: float  # [s]
    waypoints: tuple[tuple[float, ...], ...] = ()  # [rad] each
    kind: ClassVar[str] = "minimum-jerk"

    def sample(self, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``time`` (n,), each (n, joints)."""
        return _sample(self, time)


@dataclass(frozen=True)
class SampledReference:
    """A trajectory given by samples (``time`` increasing, from 0; ``position[j]`` joint j's value
    at each), followed through the cubic spline of each joint's samples (zero velocity at both
    ends; q_d holds the first sample before and the last after). ``source`` names where the samples
    were read (a file's name)."""

    time: tuple[float, ...]  # [s]
    position: tuple[tuple[float, ...], ...]  # [rad] per joint
    source: str = ""
    kind: ClassVar[str] = "file"

    def sample(self, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``time`` (n,), each (n, joints)."""
        return _sample(self, time)


Reference = SineReference | MultisineReference | MinimumJerkReference | SampledReference
"""q_d(t) of a case, one of the kinds of ``[reference] kind``; each packs into ``signals.reference_table``."""


def _sample(reference: Reference, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from rafnn_cli.sim.signals import sample_reference

    return sample_reference(reference, time)


@dataclass(frozen=True)
class Disturbance:
    """An external joint torque amplitude_j sin(angular_frequency t + phase), from ``onset`` [s]."""

    name: str
    amplitude: tuple[float, ...]  # [N m] per joint
    angular_frequency: float  # [rad/s]
    phase: float = 0.0  # [rad]
    onset: float = 0.0  # [s]


@dataclass(frozen=True)
class SensorModel:
    """Additive Gaussian noise (std, 0 = off) and encoder quantisation (rad/count, 0 = off)."""

    position_noise: float = 0.0  # [rad]
    velocity_noise: float = 0.0  # [rad/s]
    encoder_resolution: float = 0.0  # [rad per count]


@dataclass(frozen=True)
class SimulationSpec:
    """Everything the loop needs besides the controller. SI units, joint order 1..n.

    ``control_rate`` is the sampled loop's rate [Hz], or :data:`CONTINUOUS` (inf) for the
    continuous time model; ``log_rate`` [Hz] is the rate of the recorded samples (a sampled
    loop records at most once per control period); ``tolerances`` serve the continuous model.
    """

    arm: Arm
    reference: Reference
    duration: float  # [s]
    control_rate: float  # [Hz], or CONTINUOUS
    plant_substeps: int = 1
    torque_limit: tuple[float, ...] = (math.inf, math.inf, math.inf)  # [N m]
    initial_position: tuple[float, ...] = (0.0, 0.0, 0.0)
    initial_velocity: tuple[float, ...] = (0.0, 0.0, 0.0)
    disturbances: tuple[Disturbance, ...] = ()
    sensor: SensorModel = field(default_factory=SensorModel)
    max_position_error: float = math.inf  # [rad]
    max_desired_torque: float = math.inf  # [N m]
    joint_names: tuple[str, ...] = ("joint1", "joint2", "joint3")
    log_rate: float = 1000.0  # [Hz]
    tolerances: Tolerances = field(default_factory=Tolerances)

    @property
    def continuous(self) -> bool:
        """Whether the controller is integrated with the plant (no sample-and-hold)."""
        return math.isinf(self.control_rate)

    @property
    def n_steps(self) -> int:
        """Control periods of a sampled run; log samples of a continuous one."""
        return self.n_samples if self.continuous else round(self.duration * self.control_rate)

    @property
    def control_period(self) -> float:
        """[s]; 0 in the continuous model."""
        return 1.0 / self.control_rate

    @property
    def log_decimation(self) -> int:
        """Control periods per log sample (sampled); 1 in the continuous model."""
        if self.continuous or self.control_rate <= self.log_rate:
            return 1
        return round(self.control_rate / self.log_rate)

    @property
    def effective_log_rate(self) -> float:
        """The rate of the recorded samples [Hz]."""
        return self.log_rate if self.continuous else self.control_rate / self.log_decimation

    @property
    def log_period(self) -> float:
        return 1.0 / self.effective_log_rate

    @property
    def n_samples(self) -> int:
        """Recorded (log) samples of the whole run."""
        if self.continuous:
            return round(self.duration * self.log_rate)
        return round(self.duration * self.control_rate) // self.log_decimation

    @property
    def rate_label(self) -> str:
        """``continuous`` or the control rate, e.g. ``1000 Hz``."""
        return "continuous" if self.continuous else f"{self.control_rate:g} Hz"

    def sample_times(self, first: int, count: int) -> np.ndarray:
        """The times [s] of log samples ``first`` .. ``first + count - 1`` (the loops' own t)."""
        if self.continuous:
            return np.arange(first, first + count, dtype=np.int64) * self.log_period
        decimation = self.log_decimation  # the control period's index k of each sample, then k * period
        return (
            np.arange(first * decimation, (first + count) * decimation, decimation, dtype=np.int64)
            * self.control_period
        )


@dataclass(frozen=True)
class Run:
    """One closed-loop run (or a chunk of one), sampled at the log instants; arrays are (samples, joints).

    ``position``/``velocity`` are the true joint state [rad, rad/s] at the log instants;
    ``desired`` is tau_d, ``commanded`` u (before the actuator limit and dead zone), ``applied``
    tau (at the joint, after the dead zone), ``disturbance`` the external torque (tau0 + d_e)
    [N m], each the mean over the log period that starts at the sample's time;
    ``adaptation`` (samples, len(adaptation_names)) the controller's logged internals at the
    log instants. ``status`` is ``"completed"`` or ``"diverged"``; a diverged run holds the
    samples up to the failure, with ``failure`` saying why and ``failure_time`` when [s].
    ``integration`` says how the run was integrated (time model, method, step counts).
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    ref_position: np.ndarray
    ref_velocity: np.ndarray
    ref_acceleration: np.ndarray
    desired: np.ndarray
    commanded: np.ndarray
    applied: np.ndarray
    disturbance: np.ndarray
    adaptation: np.ndarray
    adaptation_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    status: str = "completed"
    failure: str | None = None
    failure_time: float | None = None
    integration: dict[str, Any] = field(default_factory=dict)

    @property
    def tracking_error(self) -> np.ndarray:
        """q_d - q [rad], (samples, joints)."""
        return self.ref_position - self.position

    @property
    def tracking_error_velocity(self) -> np.ndarray:
        """qd_d - qd [rad/s], (samples, joints)."""
        return self.ref_velocity - self.velocity

    @property
    def completed(self) -> bool:
        return self.status == "completed"


RUN_SAMPLES = (
    "time",
    "position",
    "velocity",
    "ref_position",
    "ref_velocity",
    "ref_acceleration",
    "desired",
    "commanded",
    "applied",
    "disturbance",
    "adaptation",
)
"""The per-sample arrays of a :class:`Run`, in its field order: the time, then the loop's outputs."""
