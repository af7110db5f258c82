"""The plant contract: a robot as the loops take it, a compiled step over a flat model vector.

A plant is two compiled functions over float64 arrays sized n at run time, and the vector they read:

- ``acceleration(q, qd, tau, model, out_qdd) -> int``: eq. (1) solved for q̈,
  M(q) q̈ = τ − C(q, q̇) q̇ − g(q) − F(q̇), with τ the net joint torque (applied minus external)
  and F the joint friction (viscous and Coulomb per joint, inside the plant). Returns 0, or 1
  when q̈ cannot be formed (M not positive definite, a non-finite value);
- ``inverse(q, qd, qdd, model, out_tau) -> int``: the rigid body's M(q) q̈ + C(q, q̇) q̇ + g(q),
  without friction (callers that need it add :attr:`Plant.viscous` and :attr:`Plant.coulomb`'s terms).

Both have the type :data:`PLANT_FUNCTION_TYPE`, so a loop compiled once calls any plant through a
first-class function pointer. The actuators' dead zone is not the plant's step: the loops apply
it after the torque limit with :attr:`Plant.deadzone_right` and :attr:`Plant.deadzone_left`.

Two plants: the paper's planar arm (``sim/arm.py``'s hand-written model over its
``plant_vector``; its loops also keep a 3-scalar fast path of their own) and any serial chain of
revolute joints (``sim/chain.py``'s articulated-body algorithm over :func:`pack_chain`'s vector,
which ends in the workspace the steps write, so that a call allocates nothing: threads that run
one chain at once each take their own copy of :attr:`Plant.model`). :func:`plant_of` gives the
one a :data:`~rafnn_cli.sim.specs.Arm` needs. Pure numerics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import types

from rafnn_cli.controllers.signatures import njit_on_use
from rafnn_cli.sim import arm, chain
from rafnn_cli.sim.specs import Arm, ArmParameters, ChainArm, SerialChain

_V = types.float64[::1]
PLANT_SIGNATURE = types.int64(_V, _V, _V, _V, _V)
"""(q, qd, tau or qdd, model, out) -> status: the signature of a plant's ``acceleration`` and ``inverse``."""
PLANT_FUNCTION_TYPE = types.FunctionType(PLANT_SIGNATURE)


@dataclass(frozen=True)
class Plant:
    """A robot as the loops take it (see the module docstring): its compiled steps, the flat model
    vector they read, and the per-joint values the loops and the analysis apply themselves."""

    name: str
    n_joints: int
    acceleration: Any  # a compiled function of PLANT_SIGNATURE
    inverse: Any  # a compiled function of PLANT_SIGNATURE
    model: np.ndarray  # the chain's also holds the workspace its steps write: one copy per thread
    viscous: np.ndarray  # [N m s/rad] per joint (inside ``acceleration``)
    coulomb: np.ndarray  # [N m] per joint (inside ``acceleration``)
    deadzone_right: np.ndarray  # d_r [N m] per joint (applied by the loops)
    deadzone_left: np.ndarray  # d_l [N m] per joint (applied by the loops)


# --------------------------------------------------------------------------- the paper's arm


@njit_on_use(PLANT_SIGNATURE, cache=True, error_model="numpy")
def paper_arm_acceleration(q, qd, tau, model, out_qdd):  # pragma: no cover - compiled
    """``arm.acceleration`` over arrays: the same numbers as the fast path's scalars."""
    out_qdd[0], out_qdd[1], out_qdd[2] = arm.acceleration(
        q[0], q[1], q[2], qd[0], qd[1], qd[2], tau[0], tau[1], tau[2], model
    )
    return 0 if np.isfinite(out_qdd[0]) and np.isfinite(out_qdd[1]) and np.isfinite(out_qdd[2]) else 1


@njit_on_use(PLANT_SIGNATURE, cache=True, error_model="numpy")
def paper_arm_inverse(q, qd, qdd, model, out_tau):  # pragma: no cover - compiled
    """M(q) q̈ + C(q, q̇) q̇ + G(q) of section 4.1 (no friction; ``arm.rigid_inverse``)."""
    out_tau[0], out_tau[1], out_tau[2] = arm.rigid_inverse(
        q[0], q[1], q[2], qd[0], qd[1], qd[2], qdd[0], qdd[1], qdd[2], model
    )
    return 0


def _paper_arm(parameters: ArmParameters) -> Plant:
    return Plant(
        name="paper-arm",
        n_joints=arm.N_JOINTS,
        acceleration=paper_arm_acceleration,
        inverse=paper_arm_inverse,
        model=arm.plant_vector(parameters),
        viscous=np.asarray(parameters.viscous_friction, dtype=np.float64),
        coulomb=np.asarray(parameters.coulomb_friction, dtype=np.float64),
        deadzone_right=np.asarray(parameters.deadzone_right, dtype=np.float64),
        deadzone_left=np.asarray(parameters.deadzone_left, dtype=np.float64),
    )


# --------------------------------------------------------------------------- any serial chain
# The chain's model vector: ``chain.pack``'s vector (the chain's constants and the workspace its
# kernels write: one vector per concurrent caller), then viscous (n) and Coulomb (n) friction, last.


def chain_model_size(n_joints: int) -> int:
    """The length of :func:`pack_chain`'s vector for an ``n_joints`` chain."""
    return 2 * n_joints + chain.packed_size(n_joints)


def pack_chain(serial: SerialChain, viscous: np.ndarray, coulomb: np.ndarray) -> np.ndarray:
    """The chain plant's flat model vector (layout above)."""
    n = serial.n_joints
    parts = [np.asarray(viscous, dtype=np.float64).reshape(n), np.asarray(coulomb, dtype=np.float64).reshape(n)]
    vector = np.ascontiguousarray(np.concatenate([chain.pack(serial), *parts]), dtype=np.float64)
    assert vector.shape[0] == chain_model_size(n)
    return vector


@njit_on_use(PLANT_SIGNATURE, cache=True, error_model="numpy")
def chain_acceleration(q, qd, tau, model, out_qdd):  # pragma: no cover - compiled
    """q̈ of the serial chain with its joint friction (``chain.forward_dynamics``, the
    articulated-body algorithm; ``out_qdd`` first holds the net torque τ − F(q̇))."""
    n = q.shape[0]
    viscous = model.shape[0] - 2 * n
    for j in range(n):
        out_qdd[j] = tau[j] - model[viscous + j] * qd[j] - model[viscous + n + j] * np.sign(qd[j])
    if chain.forward_dynamics(model, q, qd, out_qdd, out_qdd) != 0:
        return 1
    for j in range(n):
        if not np.isfinite(out_qdd[j]):
            return 1
    return 0


@njit_on_use(PLANT_SIGNATURE, cache=True, error_model="numpy")
def chain_inverse(q, qd, qdd, model, out_tau):  # pragma: no cover - compiled
    """M(q) q̈ + C(q, q̇) q̇ + g(q) of the serial chain (``chain.inverse_dynamics``, no friction)."""
    chain.inverse_dynamics(model, q, qd, qdd, out_tau)
    return 0


def _serial_chain(robot: ChainArm) -> Plant:
    viscous = np.asarray(robot.viscous_friction, dtype=np.float64)
    coulomb = np.asarray(robot.coulomb_friction, dtype=np.float64)
    return Plant(
        name="serial-chain",
        n_joints=robot.n_joints,
        acceleration=chain_acceleration,
        inverse=chain_inverse,
        model=pack_chain(robot.chain, viscous, coulomb),
        viscous=viscous,
        coulomb=coulomb,
        deadzone_right=np.asarray(robot.deadzone_right, dtype=np.float64),
        deadzone_left=np.asarray(robot.deadzone_left, dtype=np.float64),
    )


def plant_of(robot: Arm) -> Plant:
    """The plant of ``robot``: the paper's arm or a serial chain (its compiled steps not yet compiled:
    :func:`rafnn_cli.controllers.signatures.ready` them before a loop calls them)."""
    if isinstance(robot, ArmParameters):
        return _paper_arm(robot)
    return _serial_chain(robot)
