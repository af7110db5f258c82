"""The arm against its physics: M, C (Christoffel), G, energy, dead zone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numba import njit

from rafnn_cli.sim import arm


def random_poses(rng: np.random.Generator, count: int = 200) -> np.ndarray:
    return rng.uniform(-np.pi, np.pi, size=(count, 3))


def test_paper_parameters_loaded(paper_arm: arm.ArmParameters) -> None:
    assert paper_arm.masses == (5.4, 4.4, 2.0)
    assert paper_arm.lengths == (0.52, 0.42, 0.26)
    assert paper_arm.deadzone_right == (10.0, 10.0, 10.0)
    assert paper_arm.deadzone_left == (-10.0, -10.0, -10.0)


def test_mass_matrix_symmetric_positive_definite(plant: np.ndarray, rng: np.random.Generator) -> None:
    mass = np.empty((3, 3))
    for q in random_poses(rng):
        arm.mass_matrix(q, plant, mass)
        np.testing.assert_allclose(mass, mass.T, rtol=0, atol=1e-14)
        assert np.linalg.eigvalsh(mass).min() > 1e-3


def test_mass_matrix_matches_printed_value_at_zero(plant: np.ndarray) -> None:
    m1, m2, m3, l1, l2, l3 = 5.4, 4.4, 2.0, 0.52, 0.42, 0.26
    mass = np.empty((3, 3))
    arm.mass_matrix(np.zeros(3), plant, mass)
    expected_m11 = (m1 + m2 + m3) * l1**2 + (m2 + m3) * l2**2 + m3 * l3**2 + 2 * (m2 + m3) * l1 * l2
    expected_m11 += 2 * m3 * l1 * l3 + 2 * m3 * l2 * l3
    assert mass[0, 0] == pytest.approx(expected_m11, rel=1e-14)
    assert mass[2, 2] == pytest.approx(m3 * l3**2, rel=1e-14)


def finite_difference_partials(q: np.ndarray, plant: np.ndarray, step: float = 1e-6) -> np.ndarray:
    partials = np.empty((3, 3, 3))
    plus, minus = np.empty((3, 3)), np.empty((3, 3))
    for i in range(3):
        offset = np.zeros(3)
        offset[i] = step
        arm.mass_matrix(q + offset, plant, plus)
        arm.mass_matrix(q - offset, plant, minus)
        partials[i] = (plus - minus) / (2 * step)
    return partials


def test_mass_matrix_partials_match_finite_differences(plant: np.ndarray, rng: np.random.Generator) -> None:
    analytic = np.empty((3, 3, 3))
    for q in random_poses(rng, 50):
        arm.mass_matrix_partials(q, plant, analytic)
        np.testing.assert_allclose(analytic, finite_difference_partials(q, plant), atol=1e-8)


def test_skew_symmetry_property_2(plant: np.ndarray, rng: np.random.Generator) -> None:
    """x^T (Mdot - 2C) x = 0 with Mdot = sum_i dM/dq_i qd_i."""
    partials, coriolis = np.empty((3, 3, 3)), np.empty((3, 3))
    for q in random_poses(rng):
        qd = rng.normal(0, 3, 3)
        x = rng.normal(0, 1, 3)
        arm.mass_matrix_partials(q, plant, partials)
        mass_rate = np.tensordot(qd, partials, axes=1)
        arm.coriolis_matrix(q, qd, plant, partials, coriolis)
        skew = mass_rate - 2 * coriolis
        np.testing.assert_allclose(skew, -skew.T, atol=1e-12)
        assert abs(x @ skew @ x) < 1e-11


def test_coriolis_vector_matches_lagrange_by_finite_differences(plant: np.ndarray, rng: np.random.Generator) -> None:
    """C qd = Mdot qd - 1/2 d(qd^T M qd)/dq, with every derivative by finite differences of M."""
    vector, matrix, partials = np.empty(3), np.empty((3, 3)), np.empty((3, 3, 3))
    for q in random_poses(rng, 50):
        qd = rng.normal(0, 3, 3)
        fd = finite_difference_partials(q, plant)
        expected = np.tensordot(qd, fd, axes=1) @ qd - 0.5 * np.array([qd @ fd[k] @ qd for k in range(3)])
        arm.coriolis_vector(q, qd, plant, vector)
        arm.coriolis_matrix(q, qd, plant, partials, matrix)
        np.testing.assert_allclose(vector, expected, atol=1e-7)
        np.testing.assert_allclose(matrix @ qd, expected, atol=1e-7)


def test_printed_coriolis_matrix_is_wrong(plant: np.ndarray) -> None:
    """The paper's printed C (section 4.1) misses C21 and C31: row 2 of C qd differs."""
    q, qd = np.array([0.3, 0.8, 0.5]), np.array([2.0, 1.0, 1.5])
    m3, l2, l3 = 2.0, 0.42, 0.26
    s3 = np.sin(q[2])
    printed_row2 = -2 * m3 * l2 * l3 * s3 * qd[2] * qd[1] - m3 * l2 * l3 * s3 * qd[2] * qd[2]
    vector = np.empty(3)
    arm.coriolis_vector(q, qd, plant, vector)
    assert abs(vector[1] - printed_row2) > 0.5


def test_gravity_is_gradient_of_potential(plant: np.ndarray, rng: np.random.Generator) -> None:
    gravity = np.empty(3)
    for q in random_poses(rng, 50):
        arm.gravity_vector(q, plant, gravity)
        numeric = np.empty(3)
        for i in range(3):
            offset = np.zeros(3)
            offset[i] = 1e-6
            numeric[i] = (arm.potential_energy(q + offset, plant) - arm.potential_energy(q - offset, plant)) / 2e-6
        np.testing.assert_allclose(gravity, numeric, atol=1e-6)


@njit(cache=True)
def _integrate_with_gravity_compensation(q, qd, plant, period, steps):  # pragma: no cover - compiled
    """RK4 of M qdd + C qd + G = tau with tau = G(q) at every stage (no friction, no dead zone)."""
    tau = np.empty(3)
    ext = np.zeros(3)
    acc = np.empty(3)
    kq = np.empty((4, 3))
    kv = np.empty((4, 3))
    energy = np.empty(steps + 1)
    energy[0] = arm.kinetic_energy(q, qd, plant)
    for k in range(steps):
        for stage in range(4):
            offset = 0.0 if stage == 0 else (period if stage == 3 else 0.5 * period)
            sq = q + offset * kq[stage - 1] if stage > 0 else q.copy()
            sv = qd + offset * kv[stage - 1] if stage > 0 else qd.copy()
            arm.gravity_vector(sq, plant, tau)
            arm.forward_dynamics(sq, sv, tau, ext, plant, acc)
            kq[stage] = sv
            kv[stage] = acc
        q = q + period / 6.0 * (kq[0] + 2 * kq[1] + 2 * kq[2] + kq[3])
        qd = qd + period / 6.0 * (kv[0] + 2 * kv[1] + 2 * kv[2] + kv[3])
        energy[k + 1] = arm.kinetic_energy(q, qd, plant)
    return energy


def test_rk4_conserves_energy_with_gravity_compensation(paper_arm: arm.ArmParameters) -> None:
    frictionless = dataclasses.replace(paper_arm, viscous_friction=(0.0,) * 3, coulomb_friction=(0.0,) * 3)
    plant = arm.plant_vector(frictionless)
    energy = _integrate_with_gravity_compensation(
        np.array([0.2, -0.4, 0.6]), np.array([1.0, -0.5, 0.8]), plant, 1e-3, 10_000
    )
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert drift < 1e-8
    assert energy[0] > 0.1


def test_closed_loop_plant_conserves_total_energy_without_torque(paper_arm: arm.ArmParameters) -> None:
    """The loop's own RK4 (loop.rk4_period): zero torque, no friction → KE + PE constant."""
    from rafnn_cli.sim import loop

    frictionless = dataclasses.replace(paper_arm, viscous_friction=(0.0,) * 3, coulomb_friction=(0.0,) * 3)
    plant = arm.plant_vector(frictionless)
    q, qd = np.array([0.3, 0.2, -0.1]), np.zeros(3)
    total0 = arm.kinetic_energy(q, qd, plant) + arm.potential_energy(q, plant)
    table = np.zeros((0, 6))
    for k in range(2000):
        loop.rk4_period(q, qd, np.zeros(3), k * 1e-3, 1e-3, 1, plant, table)
    total = arm.kinetic_energy(q, qd, plant) + arm.potential_energy(q, plant)
    assert abs(total - total0) / total0 < 1e-8


@pytest.mark.parametrize(
    ("command", "expected"),
    [(25.0, 15.0), (10.0, 0.0), (3.0, 0.0), (0.0, 0.0), (-10.0, 0.0), (-10.5, -0.5), (-40.0, -30.0)],
)
def test_dead_zone_eqs_7_8(command: float, expected: float) -> None:
    assert arm.dead_zone(command, 10.0, -10.0) == pytest.approx(expected)


def test_dead_zone_asymmetric() -> None:
    assert arm.dead_zone(5.0, 4.0, -2.0) == pytest.approx(1.0)
    assert arm.dead_zone(-3.0, 4.0, -2.0) == pytest.approx(-1.0)
    assert arm.dead_zone(-1.0, 4.0, -2.0) == 0.0


def test_payload_adds_mass_per_link(paper_arm: arm.ArmParameters) -> None:
    loaded = paper_arm.with_payload((0.5, 0.5, 0.5))
    assert loaded.masses == pytest.approx((5.9, 4.9, 2.5))
    assert loaded.lengths == paper_arm.lengths


def test_acceleration_matches_a_dense_solve(plant: np.ndarray, rng: np.random.Generator) -> None:
    """qdd from the fast scalar path equals numpy.linalg.solve of M qdd = tau - C qd - G - F."""
    mass, coriolis, gravity, friction, qdd = np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for q in random_poses(rng, 100):
        qd = rng.normal(0, 3, 3)
        tau = rng.normal(0, 50, 3)
        arm.mass_matrix(q, plant, mass)
        arm.coriolis_vector(q, qd, plant, coriolis)
        arm.gravity_vector(q, plant, gravity)
        arm.friction_vector(qd, plant, friction)
        expected = np.linalg.solve(mass, tau - coriolis - gravity - friction)
        arm.forward_dynamics(q, qd, tau, np.zeros(3), plant, qdd)
        np.testing.assert_allclose(qdd, expected, rtol=1e-10, atol=1e-9)


def test_each_joint_has_its_own_friction(paper_arm: arm.ArmParameters, rng: np.random.Generator) -> None:
    """Friction per joint (viscous 2, 5, 9 N m s/rad; Coulomb 0.1, 0.4, 0.8 N m): the accelerations
    equal the dense solve with F_j = v_j q̇_j + c_j sign(q̇_j) written out here, so a joint that
    reads another joint's coefficients shows (the paper's arm has the same ones on every joint)."""
    viscous, coulomb = np.array([2.0, 5.0, 9.0]), np.array([0.1, 0.4, 0.8])
    distinct = dataclasses.replace(paper_arm, viscous_friction=tuple(viscous), coulomb_friction=tuple(coulomb))
    plant = arm.plant_vector(distinct)
    mass, coriolis, gravity, qdd = np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3)
    for q in random_poses(rng, 20):
        qd = rng.normal(0, 3, 3)
        tau = rng.normal(0, 50, 3)
        arm.mass_matrix(q, plant, mass)
        arm.coriolis_vector(q, qd, plant, coriolis)
        arm.gravity_vector(q, plant, gravity)
        friction = viscous * qd + coulomb * np.sign(qd)
        arm.forward_dynamics(q, qd, tau, np.zeros(3), plant, qdd)
        np.testing.assert_allclose(
            qdd, np.linalg.solve(mass, tau - coriolis - gravity - friction), rtol=1e-10, atol=1e-9
        )
