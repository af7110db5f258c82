"""The arm (sim/arm.py) against an independent Lagrangian derivation (tests/reference_arm.py).

Random poses over the full circle, velocities of a few rad/s in both directions and torques of
the size the paper's trajectory needs (~±150 N m). Tolerances are rounding-level (1e-9 relative
to the term's scale): any wrong coefficient, sign or angle sum shows as an O(1) mismatch.
"""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli.sim import arm
from tests.reference_arm import ArmReference, paper_reference

POSES = 100


@pytest.fixture(scope="module")
def reference() -> ArmReference:
    return paper_reference()


@pytest.fixture(scope="module")
def samples() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(20261216)
    q = rng.uniform(-np.pi, np.pi, (POSES, 3))
    qd = rng.normal(0.0, 3.0, (POSES, 3))
    tau = rng.normal(0.0, 150.0, (POSES, 3))
    return q, qd, tau


def test_mass_matrix_matches_the_lagrangian(plant: np.ndarray, reference: ArmReference, samples) -> None:
    q_all, _, _ = samples
    mass = np.empty((3, 3))
    for q in q_all:
        arm.mass_matrix(q, plant, mass)
        np.testing.assert_allclose(mass, reference.mass(q), rtol=1e-12, atol=1e-12)


def test_coriolis_vector_matches_the_lagrangian(plant: np.ndarray, reference: ArmReference, samples) -> None:
    q_all, qd_all, _ = samples
    vector, matrix, scratch = np.empty(3), np.empty((3, 3)), np.empty((3, 3, 3))
    for q, qd in zip(q_all, qd_all, strict=True):
        expected = reference.coriolis_times_velocity(q, qd)
        arm.coriolis_vector(q, qd, plant, vector)
        arm.coriolis_matrix(q, qd, plant, scratch, matrix)
        np.testing.assert_allclose(vector, expected, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(matrix @ qd, expected, rtol=1e-10, atol=1e-10)


def test_gravity_matches_the_lagrangian(plant: np.ndarray, reference: ArmReference, samples) -> None:
    q_all, _, _ = samples
    gravity = np.empty(3)
    for q in q_all:
        arm.gravity_vector(q, plant, gravity)
        np.testing.assert_allclose(gravity, reference.gravity(q), rtol=1e-12, atol=1e-11)


def test_energies_match_the_lagrangian(plant: np.ndarray, reference: ArmReference, samples) -> None:
    q_all, qd_all, _ = samples
    for q, qd in zip(q_all, qd_all, strict=True):
        assert arm.kinetic_energy(q, qd, plant) == pytest.approx(reference.kinetic_energy(q, qd), rel=1e-12)
        assert arm.potential_energy(q, plant) == pytest.approx(reference.potential_energy(q), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    ("velocity", "expected"),
    # 5 q̇ + 0.3 sign(q̇): the Coulomb term opposes the motion in both directions, 0 at rest
    [(2.0, 10.3), (-2.0, -10.3), (1e-9, 0.3 + 5e-9), (-1e-9, -0.3 - 5e-9), (0.0, 0.0)],
)
def test_friction_viscous_and_coulomb_sign(plant: np.ndarray, velocity: float, expected: float) -> None:
    friction = np.empty(3)
    arm.friction_vector(np.array([velocity, -velocity, velocity]), plant, friction)
    np.testing.assert_allclose(friction, [expected, -expected, expected], rtol=1e-12, atol=1e-15)


def test_forward_dynamics_matches_the_lagrangian(plant: np.ndarray, reference: ArmReference, samples) -> None:
    """q̈ with applied and external torque (τ0 enters with a minus sign, eq. (1))."""
    q_all, qd_all, tau_all = samples
    external = np.array([3.0, -2.0, 1.5])
    qdd = np.empty(3)
    for q, qd, tau in zip(q_all, qd_all, tau_all, strict=True):
        expected = reference.acceleration(q, qd, tau - external)
        arm.forward_dynamics(q, qd, tau, external, plant, qdd)
        np.testing.assert_allclose(qdd, expected, rtol=1e-9, atol=1e-9)


def test_forward_dynamics_near_rest_sees_the_coulomb_sign(plant: np.ndarray, reference: ArmReference) -> None:
    """At tiny velocities the friction is ±0.3 N m (Coulomb) not 0: q̈ differs by M⁻¹ 0.3 sign(q̇)."""
    q = np.array([0.4, -0.7, 1.1])
    tau = np.array([40.0, 20.0, 5.0])
    qdd = np.empty(3)
    for qd in (np.array([1e-7, -1e-7, 1e-7]), np.array([-1e-7, 1e-7, -1e-7]), np.zeros(3)):
        arm.forward_dynamics(q, qd, tau, np.zeros(3), plant, qdd)
        np.testing.assert_allclose(qdd, reference.acceleration(q, qd, tau), rtol=1e-10, atol=1e-10)
