"""The loop's integrator (loop.rk4_period) against a high-accuracy reference solution.

The reference is scipy's DOP853 at rtol = atol = 1e-10 on the independent Lagrangian arm
(tests/reference_arm.py), period by period with the same zero-order-held applied torque, and an
external torque that varies within every period: τ0 = 3 sin(πt) plus d_e = 100 sin(100 t + 0.3),
the disturbance case's terms. Classic RK4 is 4th order: its error at h = 1 ms over 0.2 s is
~1e-7 rad (measured), and halving h divides it by ~16. Evaluating the external torque at the
wrong stage time, or a wrong stage weight, makes the method 1st or 2nd order in the input term:
the error grows by orders of magnitude and the ratio falls to ~2-4.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rafnn_cli.sim import arm, loop
from tests.reference_arm import ArmReference

PERIOD = 1e-3
STEPS = 200
# rows: amplitude per joint (3), angular frequency, phase, onset (loop.disturbance_table's layout)
TABLE = np.array(
    [
        [3.0, 3.0, 3.0, np.pi, 0.0, 0.0],  # τ0 = 3 sin(π t), eq. (1)
        [100.0, 100.0, 100.0, 100.0, 0.3, 0.0],  # d_e = 100 sin(100 t + 0.3)
    ]
)
Q0 = np.array([0.2, -0.3, 0.5])
QD0 = np.array([0.5, -1.0, 2.0])


def applied_torque(k: int) -> np.ndarray:
    """A held torque that changes every period (what a controller's u does)."""
    t = k * PERIOD
    return np.array([60.0 + 40.0 * np.sin(7.0 * t), 25.0 * np.cos(5.0 * t), 8.0 - 30.0 * t])


def external(t: float) -> np.ndarray:
    total = np.zeros(3)
    for row in TABLE:
        if t >= row[5]:
            total += row[:3] * np.sin(row[3] * t + row[4])
    return total


def reference_solution(reference: ArmReference) -> np.ndarray:
    """DOP853 period by period (the held torque jumps at period boundaries)."""
    state = np.concatenate([Q0, QD0])
    out = np.empty((STEPS + 1, 6))
    out[0] = state
    for k in range(STEPS):
        tau = applied_torque(k)

        def rhs(t: float, x: np.ndarray, tau: np.ndarray = tau) -> np.ndarray:
            return np.concatenate([x[3:], reference.acceleration(x[:3], x[3:], tau - external(t))])

        solution = solve_ivp(rhs, (k * PERIOD, (k + 1) * PERIOD), state, method="DOP853", rtol=1e-10, atol=1e-10)
        state = solution.y[:, -1]
        out[k + 1] = state
    return out


@pytest.fixture(scope="module")
def smooth_plant(paper_arm) -> np.ndarray:
    """The paper's arm without the Coulomb term: sign(q̇) makes the right-hand side jump where a
    velocity reverses, and there every fixed-step method is 1st order (friction has its own
    test against the reference in test_arm_reference.py)."""
    return arm.plant_vector(dataclasses.replace(paper_arm, coulomb_friction=(0.0, 0.0, 0.0)))


@pytest.fixture(scope="module")
def reference_trajectory() -> np.ndarray:
    return reference_solution(ArmReference(coulomb=0.0))


def rk4_trajectory(plant: np.ndarray, substeps: int) -> np.ndarray:
    q, qd = Q0.copy(), QD0.copy()
    out = np.empty((STEPS + 1, 6))
    out[0] = np.concatenate([q, qd])
    for k in range(STEPS):
        loop.rk4_period(q, qd, applied_torque(k), k * PERIOD, PERIOD, substeps, plant, TABLE)
        out[k + 1] = np.concatenate([q, qd])
    return out


def test_rk4_matches_the_reference_with_a_time_varying_input(smooth_plant: np.ndarray, reference_trajectory) -> None:
    error = np.abs(rk4_trajectory(smooth_plant, 1) - reference_trajectory)
    # the run moves: the check is not on a state that stays put
    assert np.ptp(reference_trajectory[:, :3], axis=0).min() > 0.05
    assert error[:, :3].max() < 3e-7  # [rad] measured 7.2e-8
    assert error[:, 3:].max() < 1e-5  # [rad/s] measured 4.0e-6


def test_rk4_is_fourth_order_with_a_time_varying_input(smooth_plant: np.ndarray, reference_trajectory) -> None:
    coarse = np.abs(rk4_trajectory(smooth_plant, 1) - reference_trajectory).max()
    fine = np.abs(rk4_trajectory(smooth_plant, 2) - reference_trajectory).max()
    assert 10.0 < coarse / fine < 24.0  # 2^4 = 16 for a 4th-order method


@pytest.mark.parametrize("substeps", [1, 4])
def test_a_period_starting_at_the_carried_time_reuses_the_carried_torque(substeps: int) -> None:
    """``advance_plant``'s ``known`` = (t, e1, e2, e3): the external torque already known at t.
    A period starting at that t takes it for its first stage instead of evaluating the torque
    again: carrying the true values gives the uncached numbers bit for bit, carrying a different
    value (here 50 N m on joint 1 where the table says 3 sin(π t) + …) changes them, and a
    carried time the period does not start at is ignored. Afterwards ``known`` holds the period's
    end and the torque there."""
    from rafnn_cli.config import load_case
    from rafnn_cli.sim import sampled
    from rafnn_cli.sim.signals import external_torque

    plant = arm.plant_vector(load_case("simulation").spec.arm)
    t0, applied = 0.25, applied_torque(3)
    at_start = external_torque(t0, TABLE)

    def advance(known: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd = Q0.copy(), QD0.copy()
        status = sampled.advance_plant(q, qd, applied, t0, PERIOD, substeps, plant, TABLE, known)
        assert status == 0
        return q, qd, known

    fresh = advance(np.full(4, np.nan))
    true = advance(np.array([t0, *at_start]))
    poisoned = advance(np.array([t0, 50.0, *at_start[1:]]))
    elsewhere = advance(np.array([t0 - PERIOD, 50.0, 50.0, 50.0]))
    for state in (0, 1):
        np.testing.assert_array_equal(true[state], fresh[state])
        np.testing.assert_array_equal(elsewhere[state], fresh[state])
    assert np.any(poisoned[1] != fresh[1])
    end = fresh[2][0]
    assert end == pytest.approx(t0 + PERIOD, rel=1e-15)
    np.testing.assert_array_equal(fresh[2][1:], external_torque(end, TABLE))
