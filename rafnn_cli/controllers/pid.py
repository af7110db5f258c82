"""PID per joint with anti-windup (the paper's third comparator; it gives no gains).

    e = q_d - q,  tau = K_p e + K_i int(e) dt + K_d (qd_d - qd)

The derivative acts on the measured velocity error, so no differentiation of noisy positions.
Anti-windup by conditional integration: the integrator holds while the output is at the
controller's ``output_limit`` and the error would push it further. The integral is also
clamped to ``integral_limit`` [rad s]. There is no dead-zone compensation: u = tau_d.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rafnn_cli._tables import Table
from rafnn_cli.controllers.base import (
    PROJECT_SIGNATURE,
    RATE_SIGNATURE,
    STEP_SIGNATURE,
    Controller,
    ControllerKernel,
    JointNonNegative,
    JointPositive,
)


@njit(inline="always", cache=True, error_model="numpy")
def pid_law(scale, q, qd, q_ref, qd_ref, gains, state, out_rate, rate_at):  # pragma: no cover - compiled
    """The integrator's law: ``out_rate[rate_at + j]`` = scale * e_j, or 0 while the output is
    saturated and the error pushes further (conditional integration). ``scale`` = dt gives the
    sampled step's Euler increment, 1 the derivative of the continuous form."""
    n = q.shape[0]
    for j in range(n):
        kp = gains[j]
        ki = gains[n + j]
        kd = gains[2 * n + j]
        limit = gains[3 * n + j]
        error = q_ref[j] - q[j]
        error_rate = qd_ref[j] - qd[j]
        unclipped = kp * error + ki * state[j] + kd * error_rate
        saturated_up = unclipped >= limit and error > 0.0
        saturated_down = unclipped <= -limit and error < 0.0
        out_rate[rate_at + j] = 0.0 if (saturated_up or saturated_down) else error * scale


@njit(inline="always", cache=True, error_model="numpy")
def pid_clamp(gains, state):  # pragma: no cover - compiled
    """The integral clamped to +-integral_limit; returns 1 when a value changed."""
    n = gains.shape[0] // 5
    changed = 0
    for j in range(n):
        integral_limit = gains[4 * n + j]
        clamped = min(max(state[j], -integral_limit), integral_limit)
        if clamped != state[j]:
            changed = 1
        state[j] = clamped
    return changed


@njit(inline="always", cache=True, error_model="numpy")
def pid_output(q, qd, q_ref, qd_ref, gains, state, out_desired, out_commanded, out_adaptation):  # pragma: no cover
    """tau = sat(K_p e + K_i int(e) + K_d (qd_d - qd)) from the integral in ``state``; u = tau."""
    n = q.shape[0]
    for j in range(n):
        kp = gains[j]
        ki = gains[n + j]
        kd = gains[2 * n + j]
        limit = gains[3 * n + j]
        tau = kp * (q_ref[j] - q[j]) + ki * state[j] + kd * (qd_ref[j] - qd[j])
        tau = min(max(tau, -limit), limit)
        out_desired[j] = tau
        out_commanded[j] = tau
        out_adaptation[j] = state[j]


@njit(STEP_SIGNATURE, cache=True, error_model="numpy")
def pid_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """Sampled form: Euler step of the integral, clamp, then the output from the new integral."""
    n = q.shape[0]
    pid_law(dt, q, qd, q_ref, qd_ref, gains, state, state, n)  # increments into the scratch half
    for j in range(n):
        state[j] = state[j] + state[n + j]
    pid_clamp(gains, state)
    pid_output(q, qd, q_ref, qd_ref, gains, state, out_desired, out_commanded, out_adaptation)
    return 0


@njit(RATE_SIGNATURE, cache=True, error_model="numpy")
def pid_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """Continuous form: d(int e)/dt and the output from the current integral."""
    pid_law(1.0, q, qd, q_ref, qd_ref, gains, state, out_rate, 0)
    pid_output(q, qd, q_ref, qd_ref, gains, state, out_desired, out_commanded, out_adaptation)
    return 0


@njit(PROJECT_SIGNATURE, cache=True, error_model="numpy")
def pid_project(gains, layout, state):  # pragma: no cover - compiled
    return pid_clamp(gains, state)


class PidGains(Table, frozen=True, kw_only=True):
    """A PID gain set (one table: the gain file's top level), per joint."""

    proportional: JointNonNegative  # K_p [N m/rad]
    integral: JointNonNegative  # K_i [N m/(rad s)]
    derivative: JointNonNegative  # K_d [N m s/rad]
    output_limit: JointPositive  # [N m]
    integral_limit: JointPositive  # [rad s]


class PidController(Controller):
    name = "pid"
    label = "PID"
    summary = "PID per joint with conditional-integration anti-windup (gains chosen by rafnn)"

    gains_model = PidGains

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains

    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        g = self.gains
        packed = np.concatenate([g.proportional, g.integral, g.derivative, g.output_limit, g.integral_limit])
        return ControllerKernel(
            step=pid_step,
            gains=packed.astype(np.float64),
            layout=np.zeros(1, dtype=np.int64),
            initial_state=np.zeros(2 * n_joints),  # the integral, then scratch for its increments
            adaptation_names=tuple(f"integral_{j + 1}" for j in range(n_joints)),
            rate=pid_rate,
            project=pid_project,
            n_integrated=n_joints,
        )
