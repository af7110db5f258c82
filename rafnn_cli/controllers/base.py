"""The controller contract: what every controller plug-in provides.

A controller is two things:

* a Python class (:class:`Controller`) that validates its gain table and packs it into flat
  arrays, and
* a numba kernel ``step`` compiled with ``STEP_SIGNATURE`` (:mod:`rafnn_cli.controllers.signatures`),
  which the closed loop calls once per control period through a first-class function pointer,
  so one compiled loop serves every controller and stays in numba's on-disk cache.

A controller sees only what a real one would: time, the measured joint positions and
velocities, the reference, and its own gains and state. ``controllers/`` never imports
``arm.py``.

The kernel signature::

    step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state,
         out_desired, out_commanded, out_adaptation) -> int64

``t`` [s] and ``dt`` (the control period) [s]; ``q``, ``qd`` measured joint positions [rad] and
velocities [rad/s]; ``q_ref``, ``qd_ref``, ``qdd_ref`` the reference (n,). ``gains`` (float64)
and ``layout`` (int64) are the controller's packed constants; ``state`` (float64) its mutable
state, updated in place. It writes the desired torque tau_d and the commanded torque u (after
any dead-zone compensation, before the actuator) [N m] and ``len(adaptation_names)`` values
worth logging, and returns 0 (any other value aborts the run as a controller fault).

The *continuous form* (optional; ``rafnn simulate --rate continuous`` needs it) is the same law
as a state derivative, for a loop that integrates the plant and the controller as one ODE::

    rate(t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state,
         out_rate, out_desired, out_commanded, out_adaptation) -> int64
    project(gains, layout, state) -> int64

``state[:n_integrated]`` is the integrated part (the rest is scratch); ``rate`` writes
d(state[:n_integrated])/dt into ``out_rate`` and tau_d, u and the adaptation values as ``step``
does, without changing ``state[:n_integrated]``. ``project`` applies the law's constraints
(projections, floors, bounds: what the sampled step applies after its Euler update) to the
state after every accepted integration step, and returns 1 when it changed a value (0 when not).
Both forms call one function that holds the law (``<name>_law`` with a ``scale``: dt gives the
Euler increment of ``step``, 1 the derivative), so the two cannot drift apart.

This module imports no numba, so loading a plug-in and reading or hashing its gains stays light:
the signatures are in :mod:`rafnn_cli.controllers.signatures` (also readable from here, loaded
on first use) and each controller imports its kernels inside :meth:`Controller.kernel`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Self

import numpy as np

from rafnn_cli._tables import Entries, NonNegative, Positive, Table, as_plain, field_entries, joint_values, read_table
from rafnn_cli.errors import InputError

FAST = {"nsz", "arcp", "contract", "reassoc"}
"""Value-safe fastmath flags for step kernels: reassociation, reciprocals and FMA contraction.

Never ``nnan``/``ninf``: the loop's NaN and bound checks must stay valid. Results stay
deterministic for a given machine and build.
"""


@dataclass(frozen=True)
class ControllerKernel:
    """A controller packed for the compiled loop.

    ``step`` is a numba dispatcher compiled with :data:`STEP_SIGNATURE`; ``gains`` (float64)
    and ``layout`` (int64) are read-only constants; ``initial_state`` is copied for every run;
    ``adaptation_names`` names the values the kernel writes to ``out_adaptation``.
    The continuous form: ``rate`` (:data:`RATE_SIGNATURE`) and ``project``
    (:data:`PROJECT_SIGNATURE`) dispatchers and ``n_integrated``, the length of the state's
    integrated part; ``rate is None`` for a controller that has only the sampled form.
    """

    step: Any
    gains: np.ndarray
    layout: np.ndarray
    initial_state: np.ndarray
    adaptation_names: tuple[str, ...]
    rate: Any = None
    project: Any = None
    n_integrated: int = 0

    @property
    def continuous(self) -> bool:
        """Whether the controller has a continuous form."""
        return self.rate is not None


PER_JOINT = Entries(joints=True)
"""A gain file's per-joint vector: one number (every joint) or one per joint of the robot the
controller is made for (:meth:`Controller.joint_vector` sizes it)."""
JointVector = Annotated[tuple[float, ...], PER_JOINT]
JointPositive = Annotated[tuple[Positive, ...], PER_JOINT]
JointNonNegative = Annotated[tuple[NonNegative, ...], PER_JOINT]


class BacksteppingGains(Table, frozen=True, kw_only=True):
    """``[backstepping]`` of the adaptive controllers: the errors (9)-(12) and the linear part of (37)."""

    lambda1: JointPositive  # lambda1 of (10), per joint [1/s]
    lambda2: JointPositive  # lambda2 = K of (37), per joint [N m s/rad]


class GainFileHead(Table, frozen=True, kw_only=True):
    """The keys every gain file has besides its controller's tables."""

    controller: str  # the controller's name (``--controller``)
    description: str = ""


HEAD_KEYS = tuple(GainFileHead.__struct_fields__)


class Controller(ABC):
    """Base class of controller plug-ins.

    Subclasses set ``name`` (what ``--controller`` takes), ``label`` (for tables and legends),
    ``summary`` and ``gains_model``: the declaration of the gain file's tables (besides
    :class:`GainFileHead`'s keys), whose validated value the controller is built from and
    packs into a kernel. A plug-in also sets ``gain_sets`` and ``search_spaces``: the folders
    of the gain sets and search spaces it ships.
    """

    name: ClassVar[str]
    label: ClassVar[str]
    summary: ClassVar[str]
    gains_model: ClassVar[type[Table]]
    gain_sets: ClassVar[Any] = None
    """The folder of named gain sets (``<name>.toml``, ``default`` among them) a plug-in ships, e.g.
    ``importlib.resources.files(__package__) / "gains"``; None: rafnn's ``data/gains/<name>/``."""
    search_spaces: ClassVar[Any] = None
    """The folder of search spaces (``<name>.toml``, ``rafnn tune --space NAME``; the one named as
    the controller is its default) a plug-in ships; None: rafnn's ``data/search-spaces/``."""
    source: str = "the gain set"
    """Where the gains came from (the gain file, set by :meth:`from_gains`), for messages."""

    def __init__(self, gains: Any) -> None:
        self.gains = gains

    def joint_vector(self, key: str, n_joints: int) -> np.ndarray:
        """The gains' joint vector at dotted ``key`` sized for an ``n_joints`` robot (float64):
        one number → every joint, n → as given (a vector in groups, as an FNN's inputs: also one
        per group, or groups × n). Any other length is an :class:`InputError` naming the gain
        file, the key and both sizes."""
        table: Any = self.gains
        *parents, name = key.split(".")
        for part in parents:
            table = getattr(table, part)
        value = getattr(table, name)
        entries = field_entries(type(self.gains), key)
        groups = 1 if entries is None else entries.groups(table, self.gains) or 1
        sized = joint_values(value, n_joints, groups)
        if sized is None:
            need = f"1 or {n_joints}" if groups == 1 else f"1, {groups} (one per group) or {groups * n_joints}"
            raise InputError(
                f"{self.source}: {key}",
                f"has {len(value)} entries, the robot has {n_joints} joints (give {need})",
            )
        return np.asarray(sized, dtype=np.float64)

    @classmethod
    def from_gains(cls, table: Mapping[str, Any], source: str) -> Self:
        """Validate ``table`` (the gain file's contents) against ``gains_model`` and build the controller.

        Raises :class:`rafnn_cli.errors.InputError` naming ``source``, the key and the reason.
        """
        head = read_table({key: table[key] for key in HEAD_KEYS if key in table}, GainFileHead, source)
        if head.controller != cls.name:
            raise InputError(f"{source}: controller", f"must be {cls.name} (got {head.controller!r})")
        gains = {key: value for key, value in table.items() if key not in HEAD_KEYS}
        controller = cls(read_table(gains, cls.gains_model, source))
        controller.source = source
        return controller

    def gains_table(self) -> dict[str, Any]:
        """The gains as a plain table (what a gain file holds, without its description), for logs and exports."""
        return {"controller": self.name, **as_plain(self.gains)}

    @abstractmethod
    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        """Pack for the loop; ``seed`` fixes anything random in the initial state."""


class ControllerSession:
    """Step a controller kernel from Python: for tests and interactive use, not the loop."""

    def __init__(self, kernel: ControllerKernel, n_joints: int, control_period: float) -> None:
        from rafnn_cli.controllers.signatures import ready  # numba: a session steps compiled kernels

        for entry in (kernel.step, kernel.rate, kernel.project):
            if entry is not None:
                ready(entry)
        self.kernel = kernel
        self.n_joints = n_joints
        self.control_period = control_period
        self.state = kernel.initial_state.copy()
        self.desired = np.zeros(n_joints)
        self.commanded = np.zeros(n_joints)
        self.adaptation = np.zeros(len(kernel.adaptation_names))

    def reset(self) -> None:
        """Restore the initial state."""
        self.state[:] = self.kernel.initial_state

    def step(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        q_ref: np.ndarray,
        qd_ref: np.ndarray,
        qdd_ref: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control period; returns copies of (tau_d, u, adaptation values)."""
        status = self.kernel.step(
            float(t),
            float(self.control_period),
            *_contiguous(q, qd, q_ref, qd_ref, qdd_ref),
            self.kernel.gains,
            self.kernel.layout,
            self.state,
            self.desired,
            self.commanded,
            self.adaptation,
        )
        if status != 0:
            raise RuntimeError(f"controller step returned fault code {status}")
        return self.desired.copy(), self.commanded.copy(), self.adaptation.copy()

    def rate(  # the inputs of step (the two entry points of the contract take the same measurements)
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        q_ref: np.ndarray,
        qd_ref: np.ndarray,
        qdd_ref: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The continuous form at the current state: copies of (d state/dt, tau_d, u, adaptation)."""
        if not self.kernel.continuous:
            raise RuntimeError("this controller has no continuous form")
        out_rate = np.zeros(self.kernel.n_integrated)
        status = self.kernel.rate(
            float(t),
            *_contiguous(q, qd, q_ref, qd_ref, qdd_ref),
            self.kernel.gains,
            self.kernel.layout,
            self.state,
            out_rate,
            self.desired,
            self.commanded,
            self.adaptation,
        )
        if status != 0:
            raise RuntimeError(f"controller rate returned fault code {status}")
        return out_rate, self.desired.copy(), self.commanded.copy(), self.adaptation.copy()


def _contiguous(*vectors: np.ndarray) -> tuple[np.ndarray, ...]:
    """The measured and reference vectors as the kernels take them: contiguous float64 arrays."""
    return tuple(np.ascontiguousarray(vector, dtype=np.float64) for vector in vectors)


_SIGNATURE_NAMES = frozenset(
    {
        "STEP_SIGNATURE",
        "STEP_FUNCTION_TYPE",
        "RATE_SIGNATURE",
        "RATE_FUNCTION_TYPE",
        "PROJECT_SIGNATURE",
        "PROJECT_FUNCTION_TYPE",
        "no_projection",
    }
)


def __getattr__(name: str) -> Any:
    """The numba signatures, for plug-ins that import them from here: numba loads on first use."""
    if name in _SIGNATURE_NAMES:
        from rafnn_cli.controllers import signatures

        return getattr(signatures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
