"""PID per joint, stepped by hand: the law, the output clamp, the integral clamp and the anti-windup."""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.controllers.pid import PidController

DT = 1e-3


def session(kp=(10.0, 20.0, 30.0), ki=(100.0, 200.0, 300.0), kd=(1.0, 2.0, 3.0), limit=50.0, integral_limit=0.02):
    table = {
        "controller": "pid",
        "proportional": list(kp),
        "integral": list(ki),
        "derivative": list(kd),
        "output_limit": limit,
        "integral_limit": integral_limit,
    }
    controller = PidController.from_gains(table, "test")
    return ControllerSession(controller.kernel(3, DT, 0), 3, DT)


def step(s: ControllerSession, error: float, rate_error: float = 0.0, t: float = 0.0):
    q = np.array([0.1, -0.2, 0.3])
    tau, u, integral = s.step(t, q, np.zeros(3), q + error, np.full(3, rate_error), np.zeros(3))
    return tau, u, integral


def test_one_step_by_hand() -> None:
    """e = 0.01, ė = 0.5: the integral is updated first (0.01 · 1 ms = 1e-5), then
    τ_j = Kp e + Ki 1e-5 + Kd 0.5 = 0.1 + 0.001 + 0.5 = 0.601 (joint 1), 1.202, 1.803."""
    tau, u, integral = step(session(), 0.01, 0.5)
    np.testing.assert_allclose(integral, 1e-5, rtol=1e-12)
    np.testing.assert_allclose(tau, [0.601, 1.202, 1.803], rtol=1e-12)
    np.testing.assert_array_equal(u, tau)  # no dead-zone compensation


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_integral_is_clamped_both_ways(sign: float) -> None:
    """A constant 0.005-rad error (output far below the limit) integrates to the 0.02 clamp in 4 s."""
    s = session(ki=(1.0, 1.0, 1.0))
    for k in range(5000):
        _, _, integral = step(s, sign * 0.005, t=k * DT)
    np.testing.assert_allclose(integral, sign * 0.02, rtol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_output_is_clamped_and_the_integral_holds_while_saturated(sign: float) -> None:
    """e = 10 rad: Kp e = 100..300 > 50: τ = ±50, and the integral does not wind up; when the
    error reverses it integrates again at once."""
    s = session()
    for k in range(100):
        tau, _, integral = step(s, sign * 10.0, t=k * DT)
        np.testing.assert_array_equal(tau, sign * 50.0)
        np.testing.assert_array_equal(integral, 0.0)
    _, _, integral = step(s, -sign * 0.001)
    np.testing.assert_allclose(integral, -sign * 1e-6, rtol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_saturated_by_the_derivative_term_against_the_error_still_integrates(sign: float) -> None:
    """τ saturates (Kd ė large) while e has the other sign: integrating e reduces the output, so it
    is allowed."""
    s = session()
    _, _, integral = step(s, -sign * 0.001, rate_error=sign * 100.0)
    np.testing.assert_allclose(integral, -sign * 1e-6, rtol=1e-12)


def test_logged_integral_names_and_values() -> None:
    s = session()
    assert s.kernel.adaptation_names == ("integral_1", "integral_2", "integral_3")
    _, _, integral = step(s, 0.01)
    np.testing.assert_allclose(integral, 1e-5, rtol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_an_output_exactly_at_the_limit_holds_the_integral(sign: float) -> None:
    """K_p e = ±50 = ±output_limit exactly (K_i = K_d = 0, e = 5, 2.5, 2 rad): the output is at
    its bound and the error pushes further, so the integral holds (saturated is "at or beyond")."""
    s = session(kp=(10.0, 20.0, 25.0), ki=(0.0, 0.0, 0.0), kd=(0.0, 0.0, 0.0), limit=50.0)
    error = sign * np.array([5.0, 2.5, 2.0])
    tau, _, integral = s.step(0.0, np.zeros(3), np.zeros(3), error, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(tau, sign * 50.0)
    np.testing.assert_array_equal(integral, 0.0)
    # just inside the bound it integrates: e dt
    tau, _, integral = s.step(DT, np.zeros(3), np.zeros(3), 0.5 * error, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(tau, sign * 25.0)
    np.testing.assert_allclose(integral, 0.5 * error * DT, rtol=1e-12)


def test_project_clamps_the_integral_and_says_whether_it_changed() -> None:
    """The continuous form's project: 0 when every integral is inside ±integral_limit (state
    untouched), 1 when one was clamped (the integrator then evaluates f again)."""
    kernel = PidController.from_gains(
        {
            "controller": "pid",
            "proportional": [1.0, 1.0, 1.0],
            "integral": [1.0, 1.0, 1.0],
            "derivative": [0.0, 0.0, 0.0],
            "output_limit": 10.0,
            "integral_limit": 0.02,
        },
        "test",
    ).kernel(3, DT, 0)
    state = kernel.initial_state.copy()
    state[:3] = [0.01, -0.02, 0.0]
    assert kernel.project(kernel.gains, kernel.layout, state) == 0
    np.testing.assert_array_equal(state[:3], [0.01, -0.02, 0.0])
    state[:3] = [0.01, -0.5, 0.03]
    assert kernel.project(kernel.gains, kernel.layout, state) == 1
    np.testing.assert_array_equal(state[:3], [0.01, -0.02, 0.02])


def test_project_says_it_changed_for_a_clamp_from_below_alone() -> None:
    """One integral below −integral_limit and none above: still 1 (a change either way)."""
    kernel = session(integral_limit=0.02).kernel
    state = kernel.initial_state.copy()
    state[:3] = [-0.5, 0.0, 0.01]
    assert kernel.project(kernel.gains, kernel.layout, state) == 1
    np.testing.assert_array_equal(state[:3], [-0.02, 0.0, 0.01])


def test_the_integrators_law_decides_saturation_per_joint_with_that_joints_gains() -> None:
    """pid_law (the rate of the integral) with very different gains per joint, so that only a
    joint's own K_i decides whether K_p e + K_i ∫e crosses ±limit: joints 1 and 3 saturate upwards
    through their K_i term (rate 0), joint 2 does not (rate e); and a negative error smaller than
    1 rad with the output below −limit holds the integral too."""
    from rafnn_cli.controllers._pid_kernels import pid_law

    kernel = session(
        kp=(1.0, 2.0, 3.0), ki=(100.0, 0.001, 50.0), kd=(0.0, 0.0, 0.0), limit=10.0, integral_limit=1.0
    ).kernel
    zeros = np.zeros(3)
    rate = np.full(3, np.nan)
    pid_law(1.0, zeros, zeros, np.full(3, 0.5), zeros, kernel.gains, np.full(3, 0.2), rate, 0)
    np.testing.assert_array_equal(rate, [0.0, 0.5, 0.0])  # K_p e + K_i ∫e = 20.5, 1.0002, 11.5 against 10
    pid_law(1.0, zeros, zeros, np.full(3, -0.5), zeros, kernel.gains, np.full(3, -0.2), rate, 0)
    np.testing.assert_array_equal(rate, [0.0, -0.5, 0.0])
