"""PID's compiled kernels (numba): the law and its sampled and continuous forms.

The controller class and its gain tables live in :mod:`rafnn_cli.controllers.pid` (the
equations are in its docstring); its ``kernel()`` imports this module, so reading and hashing
gains never imports numba.
"""

from __future__ import annotations

from numba import njit

from rafnn_cli.controllers.signatures import PROJECT_SIGNATURE, RATE_SIGNATURE, STEP_SIGNATURE, njit_on_use


@njit(inline="always", cache=True, error_model="numpy")
def pid_terms(j, q, qd, q_ref, qd_ref, gains, state):  # pragma: no cover - compiled
    """Joint ``j``'s error e, its unsaturated output K_p e + K_i int(e) + K_d (qd_d - qd) from the
    integral in ``state``, and its output limit (the gains' blocks: K_p, K_i, K_d, limit, ...)."""
    n = q.shape[0]
    error = q_ref[j] - q[j]
    unclipped = gains[j] * error + gains[n + j] * state[j] + gains[2 * n + j] * (qd_ref[j] - qd[j])
    return error, unclipped, gains[3 * n + j]


@njit(inline="always", cache=True, error_model="numpy")
def pid_law(scale, q, qd, q_ref, qd_ref, gains, state, out_rate, rate_at):  # pragma: no cover - compiled
    """The integrator's law: ``out_rate[rate_at + j]`` = scale * e_j, or 0 while the output is
    saturated and the error pushes further (conditional integration). ``scale`` = dt gives the
    sampled step's Euler increment, 1 the derivative of the continuous form."""
    for j in range(q.shape[0]):
        error, unclipped, limit = pid_terms(j, q, qd, q_ref, qd_ref, gains, state)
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
    for j in range(q.shape[0]):
        _, unclipped, limit = pid_terms(j, q, qd, q_ref, qd_ref, gains, state)
        tau = min(max(unclipped, -limit), limit)
        out_desired[j] = tau
        out_commanded[j] = tau
        out_adaptation[j] = state[j]


@njit_on_use(STEP_SIGNATURE, cache=True, error_model="numpy")
def pid_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """Sampled form: Euler step of the integral, clamp, then the output from the new integral."""
    n = q.shape[0]
    pid_law(dt, q, qd, q_ref, qd_ref, gains, state, state, n)  # increments into the scratch half
    for j in range(n):
        state[j] = state[j] + state[n + j]
    pid_clamp(gains, state)
    pid_output(q, qd, q_ref, qd_ref, gains, state, out_desired, out_commanded, out_adaptation)
    return 0


@njit_on_use(RATE_SIGNATURE, cache=True, error_model="numpy")
def pid_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """Continuous form: d(int e)/dt and the output from the current integral."""
    pid_law(1.0, q, qd, q_ref, qd_ref, gains, state, out_rate, 0)
    pid_output(q, qd, q_ref, qd_ref, gains, state, out_desired, out_commanded, out_adaptation)
    return 0


@njit_on_use(PROJECT_SIGNATURE, cache=True, error_model="numpy")
def pid_project(gains, layout, state):  # pragma: no cover - compiled
    return pid_clamp(gains, state)
