"""A second derivation of the paper's arm that shares no code with ``rafnn_cli/sim/arm.py``.

Lagrange's equations by sympy from the geometry alone: point masses m1, m2, m3 at the link tips,
link lengths l1, l2, l3, relative joint angles measured from the downward vertical (q = 0 hangs
straight down), gravity g pointing down. Nothing here is copied from the paper's printed
matrices or from arm.py: M is the Hessian of the kinetic energy in q̇, G the gradient of the
potential, and C q̇ what is left of d/dt ∂T/∂q̇ − ∂T/∂q once M q̈ is taken out.

The numbers are the paper's (section 4.1), typed here from the paper, not read from the robot
file: a wrong value in ``data/robots/paper-3link.toml`` shows as a mismatch too.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp

PAPER_MASSES = (5.4, 4.4, 2.0)  # [kg] m1, m2, m3 (section 4.1)
PAPER_LENGTHS = (0.52, 0.42, 0.26)  # [m] l1, l2, l3 (printed in mm)
PAPER_GRAVITY = 9.8  # [m/s^2] "g = 9.8" (section 4.1)
PAPER_VISCOUS = 5.0  # [N m s/rad] F = 5 q̇ + 0.3 sign(q̇)
PAPER_COULOMB = 0.3  # [N m]


class ArmReference:
    """M(q), C(q, q̇) q̇, G(q) and friction of the point-mass arm, lambdified from sympy."""

    def __init__(
        self,
        masses: tuple[float, float, float] = PAPER_MASSES,
        lengths: tuple[float, float, float] = PAPER_LENGTHS,
        gravity: float = PAPER_GRAVITY,
        viscous: float = PAPER_VISCOUS,
        coulomb: float = PAPER_COULOMB,
    ) -> None:
        self.viscous = viscous
        self.coulomb = coulomb
        self._mass, self._velocity, self._gravity, self._kinetic, self._potential, self._kinetic_gradient = _lambdified(
            tuple(masses), tuple(lengths), gravity
        )

    def mass(self, q: np.ndarray) -> np.ndarray:
        return np.array(self._mass(q), dtype=float)

    def coriolis_times_velocity(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.array(self._velocity(q, qd), dtype=float)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.array(self._gravity(q), dtype=float)

    def friction(self, qd: np.ndarray) -> np.ndarray:
        """5 q̇ + 0.3 sign(q̇), sign(0) = 0 (the reading of "Coulomb friction at rest")."""
        return np.array([self.viscous * w + self.coulomb * (1.0 if w > 0 else -1.0 if w < 0 else 0.0) for w in qd])

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        return float(self._kinetic(q, qd))

    def kinetic_energy_gradient(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """∂T/∂q at (q, q̇): with the momentum p = M(q) q̇, Lagrange's equations read
        dp/dt = ∂T/∂q − G − F + net torque."""
        return np.array(self._kinetic_gradient(q, qd), dtype=float)

    def unexplained_torque(
        self, time: np.ndarray, q: np.ndarray, qd: np.ndarray, torque: np.ndarray, external: np.ndarray
    ) -> np.ndarray:
        """What the torques leave unexplained of the motion over each period [t_k, t_k+1) [N m],
        (samples − 1, 3): (p_k+1 − p_k) / h − (g_k + g_k+1) / 2 − (τ̄_k − d̄_k), with the momentum
        p = M(q) q̇ and g = ∂T/∂q − G − F at the instants t_k, τ̄_k and d̄_k the applied and the
        external torque's means over the period (tests/test_equation_of_motion.py derives it)."""
        momentum = np.array([self.mass(q[k]) @ qd[k] for k in range(len(time))])
        state_terms = np.array(
            [
                self.kinetic_energy_gradient(q[k], qd[k]) - self.gravity(q[k]) - self.friction(qd[k])
                for k in range(len(time))
            ]
        )
        period = np.diff(time)[:, None]
        return (
            np.diff(momentum, axis=0) / period
            - 0.5 * (state_terms[1:] + state_terms[:-1])
            - (torque[:-1] - external[:-1])
        )

    def potential_energy(self, q: np.ndarray) -> float:
        return float(self._potential(q))

    def acceleration(self, q: np.ndarray, qd: np.ndarray, net_torque: np.ndarray) -> np.ndarray:
        """q̈ of M q̈ + C q̇ + G + F = net_torque (applied minus external)."""
        rhs = net_torque - self.coriolis_times_velocity(q, qd) - self.gravity(q) - self.friction(qd)
        return np.linalg.solve(self.mass(q), rhs)


@functools.cache
def _lambdified(masses: tuple[float, ...], lengths: tuple[float, ...], gravity: float) -> tuple:
    """M, C q̇, G, T, V and ∂T/∂q lambdified from Lagrange's equations (the derivation depends on the
    geometry and gravity only; friction is added numerically), derived once per geometry."""
    q = sp.symbols("q1:4")
    qd = sp.symbols("qd1:4")
    # tip positions: x to the side, y up; angles add along the chain
    x, y = sp.Integer(0), sp.Integer(0)
    kinetic, potential = sp.Integer(0), sp.Integer(0)
    absolute = sp.Integer(0)
    for i in range(3):
        absolute = absolute + q[i]
        x = x + lengths[i] * sp.sin(absolute)
        y = y - lengths[i] * sp.cos(absolute)
        vx = sum(sp.diff(x, q[j]) * qd[j] for j in range(3))
        vy = sum(sp.diff(y, q[j]) * qd[j] for j in range(3))
        kinetic += sp.Rational(1, 2) * masses[i] * (vx**2 + vy**2)
        potential += masses[i] * gravity * y
    mass = sp.Matrix(3, 3, lambda r, c: sp.diff(kinetic, qd[r], qd[c]))
    momentum = [sp.diff(kinetic, qd[k]) for k in range(3)]
    # d/dt ∂T/∂q̇_k with q̈ = 0, minus ∂T/∂q_k: the velocity terms C q̇ of Lagrange's equations
    velocity_terms = [
        sum(sp.diff(momentum[k], q[j]) * qd[j] for j in range(3)) - sp.diff(kinetic, q[k]) for k in range(3)
    ]
    gravity_terms = [sp.diff(potential, q[k]) for k in range(3)]
    return (
        sp.lambdify([q], mass, "numpy"),
        sp.lambdify([q, qd], velocity_terms, "numpy"),
        sp.lambdify([q], gravity_terms, "numpy"),
        sp.lambdify([q, qd], kinetic, "numpy"),
        sp.lambdify([q], potential - potential.subs(dict.fromkeys(q, 0)), "numpy"),
        sp.lambdify([q, qd], [sp.diff(kinetic, q[k]) for k in range(3)], "numpy"),
    )


@functools.cache
def paper_reference() -> ArmReference:
    return ArmReference()
