"""The largest z2 feedback gain a sampled (zero-order-hold) loop tolerates: a designer's number.

Computed offline from the nominal robot file and the control period, and written into a gain
file by hand (the controllers never see the plant). The bound is the standard discrete-time one
for velocity feedback through a hold. Over one period T with the torque held, the velocity of
M(q) q̈ = τ moves by T M⁻¹ τ (Coriolis, friction and the change of M over T neglected: they
are second order in T, and friction only adds damping). A diagonal gain G on the velocity
error, τ = G z2 + …, makes the error map z2 ← (I − T M⁻¹ G) z2, stable only while every
eigenvalue of T M⁻¹ G is below 2 (at 2 a pole sits at z = −1: the period-2 limit cycle).
M⁻¹ G is similar to the symmetric M^(−1/2) G M^(−1/2), so the condition is ::

    T λ_max(M(q)^(−1/2) G M^(−1/2))  <  2      for every q in the workspace.

(The position part λ K z1 moves the poles by O(T²): for the double integrator with a held
PD law the Jury conditions reduce to T b K_d < 2 exactly, whatever K_p.) λ_max of
M^(−1/2) G M^(−1/2) is monotone in G, so per-joint caps G_max on the *total* gain multiplying
z2 (K plus every adaptive or switching term) keep the loop inside the bound whenever the caps
themselves are. Two forms:

* :func:`uniform_limit` — G = g I: g < 2 / (T max_q λ_max(M(q)⁻¹)), the issue's "104–112 N m s/rad"
  (joint 3, the lightest link, sets it);
* :func:`scaled_limit` — G = s diag(shape): the largest s, for caps shaped like the paper's K.

M depends on q only through q2 and q3 (relative angles); the workspace is the grid
q2, q3 ∈ [−π, π].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import ArmParameters

GRID_POINTS = 121  # per angle over [-pi, pi]: 3° steps (a finer grid moves the numbers < 0.1 %)


@dataclass(frozen=True)
class SampledLimit:
    """The bound for one control period, with where in the workspace it is attained."""

    control_period: float  # T [s]
    shape: tuple[float, ...]  # G = scale * diag(shape); (1, 1, 1) for the uniform bound
    eigenvalue_max: float  # max over q of λ_max(diag(shape)^(1/2) M⁻¹ diag(shape)^(1/2)) [1/(kg m²)]
    worst_q2: float  # [rad] where the maximum is attained
    worst_q3: float  # [rad]
    scale: float  # the largest scale: 2 / (T eigenvalue_max)
    grid_points: int

    @property
    def limit(self) -> tuple[float, ...]:
        """Per-joint caps on the total z2 gain at the stability limit [N m s/rad]: scale · shape."""
        return tuple(self.scale * value for value in self.shape)


def mass_matrices(arm: ArmParameters, grid_points: int = GRID_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """M(q) on the (q2, q3) grid over [−π, π]²: (angles (k, 2), matrices (k, 3, 3))."""
    from rafnn_cli.sim.arm import mass_matrix, plant_vector

    if grid_points < 2:
        raise InputError("grid_points", f"must be at least 2 (got {grid_points})")
    parameters = plant_vector(arm)
    axis = np.linspace(-math.pi, math.pi, grid_points)
    angles = np.array([(a, b) for a in axis for b in axis])
    matrices = np.empty((len(angles), 3, 3))
    q = np.zeros(3)
    for index, (q2, q3) in enumerate(angles):
        q[1], q[2] = q2, q3
        mass_matrix(q, parameters, matrices[index])
    return angles, matrices


def _worst(arm: ArmParameters, shape: tuple[float, ...], grid_points: int) -> tuple[int, float, float, float]:
    angles, matrices = mass_matrices(arm, grid_points)
    root = np.sqrt(np.asarray(shape, dtype=float))
    scaled = root[None, :, None] * np.linalg.inv(matrices) * root[None, None, :]
    eigenvalues = np.linalg.eigvalsh(scaled).max(axis=1)
    index = int(np.argmax(eigenvalues))
    return index, float(angles[index, 0]), float(angles[index, 1]), float(eigenvalues[index])


def scaled_limit(
    arm: ArmParameters, control_period: float, shape: Sequence[float], grid_points: int = GRID_POINTS
) -> SampledLimit:
    """The largest s with T λ_max(s diag(shape) M(q)⁻¹) < 2 over the workspace."""
    if not (math.isfinite(control_period) and control_period > 0):
        raise InputError("control_period", f"must be > 0 (got {control_period!r})")
    values = tuple(float(v) for v in shape)
    if len(values) != 3 or not all(math.isfinite(v) and v > 0 for v in values):
        raise InputError("shape", f"must be 3 numbers > 0 (got {list(shape)!r})")
    _, q2, q3, eigenvalue = _worst(arm, values, grid_points)
    return SampledLimit(control_period, values, eigenvalue, q2, q3, 2.0 / (control_period * eigenvalue), grid_points)


def uniform_limit(arm: ArmParameters, control_period: float, grid_points: int = GRID_POINTS) -> SampledLimit:
    """g I with g < 2 / (T max_q λ_max(M(q)⁻¹)) [N m s/rad]."""
    return scaled_limit(arm, control_period, (1.0, 1.0, 1.0), grid_points)


def limit_share(
    arm: ArmParameters, control_period: float, gains: Sequence[float], grid_points: int = GRID_POINTS
) -> float:
    """How much of the limit a diagonal z2 gain (e.g. K, or the caps) uses: T max_q λ_max(G M⁻¹) / 2
    (≥ 1: the sampled loop is unstable somewhere in the workspace)."""
    return 1.0 / scaled_limit(arm, control_period, gains, grid_points).scale
