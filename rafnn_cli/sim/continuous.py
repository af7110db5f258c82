"""The continuous time model: the plant and the controller's state integrated as one ODE.

:func:`continuous_chunk` runs log periods of the joined ODE y = [q, qd, controller state,
torque integrals]; the controller's ``rate`` gives d(state)/dt and the torques at every stage,
its ``project`` applies the law's constraints after every accepted step. Steppers, selected by
``method``: Dormand-Prince 5(4) with PI step-size control (Hairer, Norsett & Wanner, *Solving
ODEs I*, II.4 and IV.2), and Shampine & Reichelt's Rosenbrock 2(3) W-method (MATLAB's ode23s)
linearly implicit in the plant block. The loop around them (runs, chunks, logs) is
:mod:`rafnn_cli.sim.loop`'s. Pure numerics.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.signatures import PROJECT_FUNCTION_TYPE, RATE_FUNCTION_TYPE, njit_on_use, ready
from rafnn_cli.sim import arm
from rafnn_cli.sim.plant import PLANT_FUNCTION_TYPE, Plant, paper_arm_acceleration
from rafnn_cli.sim.signals import external_torque_into, reference_at, reference_into
from rafnn_cli.sim.specs import STATUS_NON_FINITE, STATUS_STEP_TOO_SMALL

_V = types.float64[::1]
_M = types.float64[:, ::1]
_I = types.int64
_F = types.float64

# Dormand-Prince 5(4) (Hairer, Norsett & Wanner, Table II.5.2); the 5th-order solution advances.
_C2, _C3, _C4, _C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
_A21 = 1.0 / 5.0
_A31, _A32 = 3.0 / 40.0, 9.0 / 40.0
_A41, _A42, _A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
_A51, _A52, _A53, _A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
_A61, _A62, _A63, _A64, _A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
_A71, _A73, _A74, _A75, _A76 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
_E1, _E3, _E4, _E5, _E6, _E7 = (
    71.0 / 57600.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
)
# PI step-size control (Hairer's DOPRI5): safety, bounds on the step ratio, beta of the PI term.
_SAFETY, _FAC_MIN, _FAC_MAX, _PI_BETA = 0.9, 0.2, 10.0, 0.04
_EXPONENT = 0.2 - 0.75 * _PI_BETA

N_TORQUE_INTEGRALS = 4  # desired, commanded, applied, disturbance: each n entries at the end of y
# The W-methods' Jacobian, (2 + N_TORQUE_INTEGRALS) n x 2 n: the columns are the plant states
# (q, qd); the rows are the plant's (qd, qdd) and the torque integrals' (the last 4 n entries of y).
# The integrals' rows make the integrals take the same linearly implicit stages as the plant, so a
# period's logged mean torque is the torque the step applied to the plant (without them the plant
# feels the stiff feedback's implicit correction and the integrals do not: the log breaks the
# equation of motion). The kernels read n from the arrays: the Jacobian's columns are 2 n.
SCRATCH_PER_JOINT = 10  # _rhs's scratch: 10 n + the controller's integrated states


def jacobian_rows(n_joints: int) -> int:
    """Rows of the W-methods' Jacobian of an ``n_joints`` plant (its columns: 2 ``n_joints``)."""
    return (2 + N_TORQUE_INTEGRALS) * n_joints


_PAPER_PLANT_ROWS = 2 * arm.N_JOINTS  # the paper's arm's Jacobian, constants when its copy is compiled
_PAPER_JACOBIAN_ROWS = jacobian_rows(arm.N_JOINTS)


@njit(cache=True, error_model="numpy")
def _rhs(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, dy, reference, disturbance_table,
    noise, noise_row, encoder_resolution, torque_limit, scratch, adaptation,
):  # fmt: skip  # pragma: no cover - compiled
    """dy/dt of the joined ODE: y = [q (n), qd (n), controller state (n_int), torque integrals (4 n)].

    The plant is ``acceleration`` (:data:`~rafnn_cli.sim.plant.PLANT_FUNCTION_TYPE`) over ``model``,
    or ``None`` for the paper's arm's own step called directly (every kernel here passes
    ``acceleration`` on: None compiles a copy of its own, with no function pointer); its dead zone
    ``deadzone`` (2, n): d_r, d_l per joint; n is the torque limit's length.
    ``scratch`` (:data:`SCRATCH_PER_JOINT` n + n_int): measured q, qd, reference (3 n), tau_d, u,
    tau, external torque, rate buffer, net torque. The rate buffer stays where it was before the
    plant was sized n, at 9 n: at another offset, RAFNN's fastmath rate gives the paper's runs
    other last bits (measured). For the paper's arm n is a constant (its loops unrolled, like the
    W-methods' sizes in its copy), and the reference comes from ``reference_into`` (one sine and
    cosine for the joints that share an angle); its runs are the same to the bit as the kernel's for
    any plant (``tests/test_continuous_plants.py``) and as before the plant contract, when n was
    read from the arrays and each joint had a sine of its own (``benchmarks/README.md``).
    A plant that cannot form q̈ (status 1) leaves it NaN unless a value is already not finite.
    Returns the controller's status.
    """
    n = arm.N_JOINTS if acceleration is None else torque_limit.shape[0]
    q_meas = scratch[0:n]
    qd_meas = scratch[n : 2 * n]
    q_ref = scratch[2 * n : 3 * n]
    qd_ref = scratch[3 * n : 4 * n]
    qdd_ref = scratch[4 * n : 5 * n]
    desired = scratch[5 * n : 6 * n]
    commanded = scratch[6 * n : 7 * n]
    applied = scratch[7 * n : 8 * n]
    external = scratch[8 * n : 9 * n]
    rates = scratch[9 * n : 9 * n + n_int]
    net = scratch[9 * n + n_int : 10 * n + n_int]
    reference_into(t, reference, q_ref, qd_ref, qdd_ref)
    for j in range(n):
        q_meas[j] = y[j]
        qd_meas[j] = y[n + j]
        if noise_row >= 0:
            q_meas[j] += noise[noise_row, j]
            qd_meas[j] += noise[noise_row, n + j]
        if encoder_resolution > 0.0:
            q_meas[j] = encoder_resolution * math.floor(q_meas[j] / encoder_resolution + 0.5)
    for i in range(n_int):
        cstate[i] = y[2 * n + i]
    fault = rate(
        t, q_meas, qd_meas, q_ref, qd_ref, qdd_ref, gains, layout, cstate, rates, desired, commanded, adaptation
    )
    for i in range(n_int):
        dy[2 * n + i] = rates[i]
    for j in range(n):
        u = min(max(commanded[j], -torque_limit[j]), torque_limit[j])
        applied[j] = arm.dead_zone(u, deadzone[0, j], deadzone[1, j])
    external_torque_into(t, disturbance_table, external)
    for j in range(n):
        net[j] = applied[j] - external[j]
    if acceleration is None:  # the paper's arm on its fast path: its hand-written step inlined, in scalars
        dy[n], dy[n + 1], dy[n + 2] = arm.acceleration(
            y[0], y[1], y[2], y[3], y[4], y[5], net[0], net[1], net[2], model
        )
    elif acceleration(y[0:n], y[n : 2 * n], net, model, dy[n : 2 * n]) != 0:
        _mark_not_formed(dy[n : 2 * n])
    base = 2 * n + n_int
    for j in range(n):
        dy[j] = y[n + j]
        dy[base + j] = desired[j]
        dy[base + n + j] = commanded[j]
        dy[base + 2 * n + j] = applied[j]
        dy[base + 3 * n + j] = external[j]
    return fault


@njit(cache=True, error_model="numpy")
def _mark_not_formed(qdd):  # pragma: no cover - compiled
    """q̈ that the plant could not form: NaN, unless a value is not finite already (kept as it is)."""
    for j in range(qdd.shape[0]):
        if not math.isfinite(qdd[j]):
            return
    for j in range(qdd.shape[0]):
        qdd[j] = math.nan


@njit(cache=True, error_model="numpy")
def _bounds_status(t, y, dy, base, reference, max_position_error, max_desired_torque):  # pragma: no cover
    """The run's status at (t, y) with dy = f(t, y): 1 non-finite, 3 demand too high, 2 error too large, else 0.

    ``base`` is where the torque integrals start: n = (len(y) - base) / N_TORQUE_INTEGRALS."""
    n = (y.shape[0] - base) // N_TORQUE_INTEGRALS
    for j in range(n):
        finite = math.isfinite(y[j]) and math.isfinite(y[n + j])
        if not (finite and math.isfinite(dy[base + j]) and math.isfinite(dy[base + n + j])):
            return 1
    for j in range(n):
        if abs(dy[base + j]) > max_desired_torque:
            return 3
    for j in range(n):
        if abs(reference_at(t, reference, j)[0] - y[j]) > max_position_error:
            return 2
    return 0


@njit(cache=True, error_model="numpy")
def _dopri_attempt(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, k, y_new, stage, reference,
    disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation, atol, rtol,
):  # fmt: skip  # pragma: no cover - compiled
    """One Dormand-Prince 5(4) step from (t, y) with k[0] = f(t, y) (first same as last).

    Writes the stages k[1..6] (k[6] = f(t_next, y_new)) and y_new; returns (scaled RMS error
    estimate, controller status, evaluations).
    """
    size = y.shape[0]
    k1, k2, k3, k4, k5, k6, k7 = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    for i in range(size):
        stage[i] = y[i] + step * _A21 * k1[i]
    fault = _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + _C2 * step, stage, k2,
                 reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                 adaptation)  # fmt: skip
    for i in range(size):
        stage[i] = y[i] + step * (_A31 * k1[i] + _A32 * k2[i])
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + _C3 * step, stage, k3,
                  reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                  adaptation)  # fmt: skip
    for i in range(size):
        stage[i] = y[i] + step * (_A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i])
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + _C4 * step, stage, k4,
                  reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                  adaptation)  # fmt: skip
    for i in range(size):
        stage[i] = y[i] + step * (_A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i] + _A54 * k4[i])
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + _C5 * step, stage, k5,
                  reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                  adaptation)  # fmt: skip
    for i in range(size):
        stage[i] = y[i] + step * (_A61 * k1[i] + _A62 * k2[i] + _A63 * k3[i] + _A64 * k4[i] + _A65 * k5[i])
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t_next, stage, k6, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    for i in range(size):
        y_new[i] = y[i] + step * (_A71 * k1[i] + _A73 * k3[i] + _A74 * k4[i] + _A75 * k5[i] + _A76 * k6[i])
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t_next, y_new, k7, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    total = 0.0
    for i in range(size):
        estimate = step * (_E1 * k1[i] + _E3 * k3[i] + _E4 * k4[i] + _E5 * k5[i] + _E6 * k6[i] + _E7 * k7[i])
        scale = atol + rtol * max(abs(y[i]), abs(y_new[i]))
        total += (estimate / scale) ** 2
    return math.sqrt(total / size), fault, 6


_ROS_D = 1.0 / (2.0 + math.sqrt(2.0))  # Shampine & Reichelt's Rosenbrock 2(3) W-method (MATLAB ode23s)
_ROS_E32 = 6.0 + math.sqrt(2.0)
METHOD_DOPRI5, METHOD_ROSENBROCK23, METHOD_ROS34PW2 = 0, 1, 2
METHODS = {"dopri5": METHOD_DOPRI5, "rosenbrock23": METHOD_ROSENBROCK23, "ros34pw2": METHOD_ROS34PW2}
METHOD_ORDER = {"dopri5": 5, "rosenbrock23": 2, "ros34pw2": 3}  # the order of the solution that advances

# ROS34PW2 (Rang & Angermann, BIT 45 (2005) 761-787): a 4-stage Rosenbrock W-method of order 3
# (embedded order 2), stiffly accurate, L-stable, its order kept with any approximation of the
# Jacobian. Stages k_i = h f(t + c_i h, y + sum_j a_ij k_j) + h J sum_{j<=i} g_ij k_j (Hairer &
# Wanner II, IV.7); coefficients as PETSc's TSROSWRA34PW2 (src/ts/impls/rosw/rosw.c).
_W_GAMMA = 4.3586652150845900e-01
_W_A21 = 8.7173304301691801e-01
_W_A31, _W_A32 = 8.4457060015369423e-01, -1.1299064236484185e-01
_W_A43 = 1.0  # a41 = a42 = 0: stage 4 starts from y + k3
_W_G21 = -8.7173304301691801e-01
_W_G31, _W_G32 = -9.0338057013044082e-01, 5.4180672388095326e-02
_W_G41, _W_G42, _W_G43 = 2.4212380706095346e-01, -1.2232505839045147e00, 5.4526025533510214e-01
_W_B1, _W_B2, _W_B3, _W_B4 = 2.4212380706095346e-01, -1.2232505839045147e00, 1.5452602553351020e00, _W_GAMMA
_W_BHAT1, _W_BHAT2, _W_BHAT3, _W_BHAT4 = (
    3.7810903145819369e-01,
    -9.6042292212423178e-02,
    5.0000000000000000e-01,
    2.1793326075422950e-01,
)
_W_C2, _W_C3 = _W_A21, _W_A31 + _W_A32  # c4 = 1
_W_GS1 = _W_GAMMA  # gamma_i = sum_j g_ij (j <= i): the weights of h^2 df/dt in stage i
_W_GS2 = _W_G21 + _W_GAMMA
_W_GS3 = _W_G31 + _W_G32 + _W_GAMMA
_W_GS4 = _W_G41 + _W_G42 + _W_G43 + _W_GAMMA


@njit(cache=True, error_model="numpy")
def _solve_plant_block(w, rhs, out, size, acceleration):  # pragma: no cover - compiled
    """out = W^-1 rhs where W is the identity but for its leading 2 n x 2 n block ``w`` (Gaussian
    elimination with partial pivoting on a copy). ``acceleration`` None: the paper's arm's 6 x 6,
    a size known when compiled (see :func:`_rhs`); else the size is ``w``'s."""
    if acceleration is None:  # noqa: SIM108 - the paper's arm: a size known when compiled
        m = _PAPER_PLANT_ROWS
    else:
        m = w.shape[0]
    a = w.copy()
    b = np.empty(m)
    for i in range(m):
        b[i] = rhs[i]
    for col in range(m):
        pivot = col
        for r in range(col + 1, m):
            if abs(a[r, col]) > abs(a[pivot, col]):
                pivot = r
        if pivot != col:
            for c in range(m):
                a[col, c], a[pivot, c] = a[pivot, c], a[col, c]
            b[col], b[pivot] = b[pivot], b[col]
        for r in range(col + 1, m):
            factor = a[r, col] / a[col, col]
            for c in range(col, m):
                a[r, c] -= factor * a[col, c]
            b[r] -= factor * b[col]
    for r in range(m - 1, -1, -1):
        total = b[r]
        for c in range(r + 1, m):
            total -= a[r, c] * out[c]
        out[r] = total / a[r, r]
    for i in range(m, size):
        out[i] = rhs[i]


@njit(cache=True, error_model="numpy")
def _solve_w(w, jacobian, h_gamma, rhs, out, size, acceleration):  # pragma: no cover - compiled
    """out = W^-1 rhs for W = I - h gamma J, J the W-methods' Jacobian (:func:`jacobian_rows` x 2 n:
    its columns the plant states, its rows the plant's and the torque integrals', the last rows of
    y); ``w`` its plant block I - h gamma J_pp. W is block lower triangular: the plant block is
    solved, then each integral row is its right-hand side plus h gamma (J_ip out_p)."""
    _solve_plant_block(w, rhs, out, size, acceleration)
    if acceleration is None:  # the paper's arm: sizes known when compiled (its loops unrolled, as before)
        m, rows = _PAPER_PLANT_ROWS, _PAPER_JACOBIAN_ROWS
    else:
        m, rows = jacobian.shape[1], jacobian.shape[0]
    first = size - (rows - m)
    for r in range(rows - m):
        total = 0.0
        for c in range(m):
            total += jacobian[m + r, c] * out[c]
        out[first + r] += h_gamma * total


@njit(cache=True, error_model="numpy")
def _plant_jacobian(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f0, tmp, f1, reference,
    disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation, jacobian,
):  # fmt: skip  # pragma: no cover - compiled
    """``jacobian`` (:func:`jacobian_rows` x 2 n) = d(qd, qdd, torque integrals' rates)/d(q, qd) at
    (t, y) by forward differences (f0 = f(t, y)), the controller's feedback through the measured
    state included; 2 n evaluations. Returns the controller's status."""
    size = y.shape[0]
    if acceleration is None:  # the paper's arm: sizes known when compiled (its loops unrolled, as before)
        m, rows = _PAPER_PLANT_ROWS, _PAPER_JACOBIAN_ROWS
    else:
        m, rows = jacobian.shape[1], jacobian.shape[0]
    plant_rows, integral_rows = m, rows - m
    first = size - integral_rows
    fault = 0
    for col in range(plant_rows):
        delta = 1.0e-7 * max(abs(y[col]), 1.0)
        for i in range(size):
            tmp[i] = y[i]
        tmp[col] += delta
        fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, tmp, f1, reference,
                      disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                      adaptation)  # fmt: skip
        for r in range(plant_rows):
            jacobian[r, col] = (f1[r] - f0[r]) / delta
        for r in range(integral_rows):
            jacobian[plant_rows + r, col] = (f1[first + r] - f0[first + r]) / delta
    return fault


@njit(cache=True, error_model="numpy")
def _rosenbrock_attempt(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, f0, y_new, f_new, work,
    reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation, atol, rtol,
    jacobian, refresh,
):  # fmt: skip  # pragma: no cover - compiled
    """One step of the Rosenbrock 2(3) W-method with the plant block of the Jacobian.

    W = I - h d J, J = d(qd, qdd, torque integrals' rates)/d(q, qd), by forward differences into
    ``jacobian`` (:func:`jacobian_rows` x 2 n) when ``refresh``, else the one given (the controller's
    states enter explicitly, and J may be an old one: a W-method keeps its order with any J). Writes y_new
    and f_new = f(t_next, y_new); returns (scaled RMS error, controller status, evaluations).
    """
    size = y.shape[0]
    k1, k2, k3, f1, tmp, dfdt = work[0], work[1], work[2], work[3], work[4], work[5]
    fault = 0
    used = 2  # f(t + delta_t, y) for df/dt and f at stage 2; f_new is the + 1 at the end
    if acceleration is None:  # noqa: SIM108 - the paper's arm: a size known when compiled
        m = _PAPER_PLANT_ROWS
    else:
        m = jacobian.shape[1]
    if refresh:
        used += m
        fault |= _plant_jacobian(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f0, tmp, f1,
                                 reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                                 adaptation, jacobian)  # fmt: skip
    jac_w = np.empty((m, m))
    for r in range(m):
        for c in range(m):
            jac_w[r, c] = (1.0 if r == c else 0.0) - step * _ROS_D * jacobian[r, c]
    delta_t = 1.0e-7 * max(abs(t), 1.0)
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + delta_t, y, f1, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    for i in range(size):
        dfdt[i] = (f1[i] - f0[i]) / delta_t
        tmp[i] = f0[i] + step * _ROS_D * dfdt[i]
    _solve_w(jac_w, jacobian, step * _ROS_D, tmp, k1, size, acceleration)
    for i in range(size):
        tmp[i] = y[i] + 0.5 * step * k1[i]
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + 0.5 * step, tmp, f1, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    for i in range(size):
        tmp[i] = f1[i] - k1[i]
    _solve_w(jac_w, jacobian, step * _ROS_D, tmp, k2, size, acceleration)
    for i in range(size):
        k2[i] += k1[i]
        y_new[i] = y[i] + step * k2[i]
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t_next, y_new, f_new, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    for i in range(size):
        tmp[i] = f_new[i] - _ROS_E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) + step * _ROS_D * dfdt[i]
    _solve_w(jac_w, jacobian, step * _ROS_D, tmp, k3, size, acceleration)
    total = 0.0
    for i in range(size):
        estimate = step / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i])
        scale = atol + rtol * max(abs(y[i]), abs(y_new[i]))
        total += (estimate / scale) ** 2
    return math.sqrt(total / size), fault, used + 1


@njit(cache=True, error_model="numpy")
def _w_stage(jac_w, jacobian, step, g_sum, rhs, out, size, acceleration):  # pragma: no cover - compiled
    """out = (I - h gamma J)^-1 (rhs + h J g_sum), J acting on the plant states (the first 2 n
    entries of ``g_sum``) into the plant's and the torque integrals' rows: the linear solve of one
    ROS34PW2 stage. ``rhs`` is overwritten."""
    if acceleration is None:  # the paper's arm: sizes known when compiled (its loops unrolled, as before)
        m, rows = _PAPER_PLANT_ROWS, _PAPER_JACOBIAN_ROWS
    else:
        m, rows = jacobian.shape[1], jacobian.shape[0]
    first = size - (rows - m)
    for r in range(rows):
        total = 0.0
        for c in range(m):
            total += jacobian[r, c] * g_sum[c]
        rhs[r if r < m else first + r - m] += step * total
    _solve_w(jac_w, jacobian, step * _W_GAMMA, rhs, out, size, acceleration)


@njit(cache=True, error_model="numpy")
def _add_time_column(rhs, jacobian_t, jacobian, weight, size, acceleration):  # pragma: no cover - compiled
    """rhs += weight d(...)/dt on the rows of the Jacobian (the 2 n plant's, then the torque
    integrals'); sizes as :func:`_solve_w`'s."""
    if acceleration is None:  # the paper's arm: sizes known when compiled
        plant_rows, rows = _PAPER_PLANT_ROWS, _PAPER_JACOBIAN_ROWS
    else:
        plant_rows, rows = jacobian.shape[1], jacobian.shape[0]
    first = size - (rows - plant_rows)
    for r in range(rows):
        rhs[r if r < plant_rows else first + r - plant_rows] += weight * jacobian_t[r]


@njit(cache=True, error_model="numpy")
def _ros34pw2_attempt(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, f0, y_new, f_new, work,
    reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation, atol, rtol,
    jacobian, jacobian_t, refresh,
):  # fmt: skip  # pragma: no cover - compiled
    """One step of ROS34PW2 from (t, y) with f0 = f(t, y), linearly implicit in the plant block.

    J is d(qd, qdd, torque integrals' rates)/d(q, qd) with its column d(...)/dt (``jacobian_t``), t
    being a state of the autonomous form; both formed by differences when ``refresh``, else the
    ones given: a W-method keeps its order with any J, so the controller's states enter
    explicitly. The t column is not optional in practice: through z2 = qd_d(t) + ... - qd the
    sliding term's stiff gain multiplies the reference, and without it the steps were 10x more
    (measured). Writes y_new and f_new =
    f(t_next, y_new); returns (scaled RMS error of the embedded 2nd-order solution, controller
    status, evaluations).
    """
    size = y.shape[0]
    k1, k2, k3, k4, arg, g_sum, tmp = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    f1 = work[7]
    fault = 0
    used = 3
    if acceleration is None:  # noqa: SIM108 - the paper's arm: a size known when compiled
        m = _PAPER_PLANT_ROWS
    else:
        m = jacobian.shape[1]
    if refresh:
        used += m + 1
        fault |= _plant_jacobian(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f0, tmp, f1,
                                 reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                                 adaptation, jacobian)  # fmt: skip
        delta_t = 1.0e-7 * max(abs(t), 1.0)
        fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + delta_t, y, f1,
                      reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                      adaptation)  # fmt: skip
        first = size - (jacobian.shape[0] - m)
        for r in range(jacobian.shape[0]):
            i = r if r < m else first + r - m
            jacobian_t[r] = (f1[i] - f0[i]) / delta_t
    jac_w = np.empty((m, m))
    for r in range(m):
        for c in range(m):
            jac_w[r, c] = (1.0 if r == c else 0.0) - step * _W_GAMMA * jacobian[r, c]
    h2 = step * step
    # stage 1: f(t, y) is known (first same as last)
    for i in range(size):
        tmp[i] = step * f0[i]
    _add_time_column(tmp, jacobian_t, jacobian, h2 * _W_GS1, size, acceleration)
    _solve_w(jac_w, jacobian, step * _W_GAMMA, tmp, k1, size, acceleration)
    # stage 2
    for i in range(size):
        arg[i] = y[i] + _W_A21 * k1[i]
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + _W_C2 * step, arg, f1,
                  reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                  adaptation)  # fmt: skip
    for i in range(size):
        tmp[i] = step * f1[i]
    for i in range(m):
        g_sum[i] = _W_G21 * k1[i]
    _add_time_column(tmp, jacobian_t, jacobian, h2 * _W_GS2, size, acceleration)
    _w_stage(jac_w, jacobian, step, g_sum, tmp, k2, size, acceleration)
    # stage 3
    for i in range(size):
        arg[i] = y[i] + _W_A31 * k1[i] + _W_A32 * k2[i]
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t + _W_C3 * step, arg, f1,
                  reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                  adaptation)  # fmt: skip
    for i in range(size):
        tmp[i] = step * f1[i]
    for i in range(m):
        g_sum[i] = _W_G31 * k1[i] + _W_G32 * k2[i]
    _add_time_column(tmp, jacobian_t, jacobian, h2 * _W_GS3, size, acceleration)
    _w_stage(jac_w, jacobian, step, g_sum, tmp, k3, size, acceleration)
    # stage 4 (c4 = 1)
    for i in range(size):
        arg[i] = y[i] + _W_A43 * k3[i]
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t_next, arg, f1, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    for i in range(size):
        tmp[i] = step * f1[i]
    for i in range(m):
        g_sum[i] = _W_G41 * k1[i] + _W_G42 * k2[i] + _W_G43 * k3[i]
    _add_time_column(tmp, jacobian_t, jacobian, h2 * _W_GS4, size, acceleration)
    _w_stage(jac_w, jacobian, step, g_sum, tmp, k4, size, acceleration)
    total = 0.0
    for i in range(size):
        y_new[i] = y[i] + _W_B1 * k1[i] + _W_B2 * k2[i] + _W_B3 * k3[i] + _W_B4 * k4[i]
        estimate = (
            (_W_B1 - _W_BHAT1) * k1[i]
            + (_W_B2 - _W_BHAT2) * k2[i]
            + (_W_B3 - _W_BHAT3) * k3[i]
            + (_W_B4 - _W_BHAT4) * k4[i]
        )
        scale = atol + rtol * max(abs(y[i]), abs(y_new[i]))
        total += (estimate / scale) ** 2
    fault |= _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t_next, y_new, f_new, reference,
                  disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    return math.sqrt(total / size), fault, used + 1


# --------------------------------------------------------------------------- the carry between chunks

# integrator carry (float64): current time, proposed step, previous error, last step rejected,
# accepted steps, rejected steps, right-hand-side evaluations, smallest accepted step
K_TIME, K_STEP, K_ERROR_OLD, K_REJECTED_LAST, K_ACCEPTED, K_REJECTED, K_EVALUATIONS, K_MIN_STEP = range(8)
K_JACOBIAN_AGE = 8  # Rosenbrock: accepted steps since the plant-block Jacobian was formed (-1: none yet)
K_JACOBIAN = 9  # Rosenbrock: that Jacobian, jacobian_rows(n) x 2 n row-major, then (ROS34PW2) its
# time column, jacobian_rows(n) entries: carry_size(n) in all
JACOBIAN_REUSE = 8  # Rosenbrock: a Jacobian serves this many accepted steps unless a step is rejected


def carry_size(n_joints: int) -> int:
    """The length of the integrator's carry of an ``n_joints`` plant."""
    rows = jacobian_rows(n_joints)
    return K_JACOBIAN + rows * 2 * n_joints + rows


def initial_carry(first_step: float, n_joints: int) -> np.ndarray:
    """The carry of a run of an ``n_joints`` plant that has not started: t = 0, first step
    ``first_step``, no Jacobian."""
    carry = np.zeros(carry_size(n_joints))
    carry[K_STEP] = first_step
    carry[K_ERROR_OLD] = 1.0e-4
    carry[K_MIN_STEP] = math.inf
    carry[K_JACOBIAN_AGE] = -1.0
    return carry


def step_counts(carry: np.ndarray) -> dict[str, int | float | None]:
    """The carry's counts as the run's metadata: steps accepted and rejected, evaluations, smallest step."""
    return {
        "steps_accepted": int(carry[K_ACCEPTED]),
        "steps_rejected": int(carry[K_REJECTED]),
        "rhs_evaluations": int(carry[K_EVALUATIONS]),
        "smallest_step": float(carry[K_MIN_STEP]) if math.isfinite(carry[K_MIN_STEP]) else None,
    }


def continuous_kernel(plant: Plant, generic: bool = False) -> tuple[Any, tuple[Any, ...]]:
    """The compiled chunk for ``plant`` and the plant's arguments it takes after the controller's:
    the paper's arm on its fast path (:func:`continuous_chunk`: model, dead zone) unless
    ``generic``; any other plant, or the paper's arm with ``generic``, through
    :func:`plant_continuous_chunk` (acceleration, model, dead zone). The same numbers either way."""
    deadzone = np.ascontiguousarray(np.stack([plant.deadzone_right, plant.deadzone_left]), dtype=np.float64)
    ready(plant.acceleration)  # compiled before a loop that calls it (the fast path types its call against it)
    if plant.acceleration is paper_arm_acceleration and not generic:
        return ready(continuous_chunk), (plant.model, deadzone)
    return ready(plant_continuous_chunk), (plant.acceleration, plant.model, deadzone)


# --------------------------------------------------------------------------- one log period at a time


@njit(cache=True, error_model="numpy")
def _step_to_try(t, h, max_step, t_end, log_period):  # pragma: no cover - compiled
    """(step, last, too small): the proposed step capped at ``max_step``, stretched to end on the
    log instant ``t_end`` when it would leave less than two resolvable steps before it (a few
    hundred ulps of t: rounding of t + step never leaves a remainder too small to take, late in
    long runs); ``too small`` when even that is below what the clock resolves at t."""
    step = min(h, max_step)
    smallest = 1e-12 * max(1.0, abs(t))
    last = False
    if t + step >= t_end - max(1e-12 * log_period, 2.0 * smallest):
        step = t_end - t
        last = True
    return step, last, step < smallest


@njit(cache=True, error_model="numpy")
def _attempt(
    method, rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, stages, y_new,
    work, reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation, atol, rtol,
    jacobian, jacobian_t, refresh,
):  # fmt: skip  # pragma: no cover - compiled
    """One step of ``method`` from (t, y), f(t, y) in stages[0]; f(t_next, y_new) goes to stages[6].
    Returns (scaled RMS error estimate, controller status, evaluations)."""
    if method == METHOD_ROSENBROCK23:
        return _rosenbrock_attempt(
            rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, stages[0], y_new,
            stages[6], work, reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
            adaptation, atol, rtol, jacobian, refresh,
        )  # fmt: skip
    if method == METHOD_ROS34PW2:
        return _ros34pw2_attempt(
            rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, stages[0], y_new,
            stages[6], work, reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
            adaptation, atol, rtol, jacobian, jacobian_t, refresh,
        )  # fmt: skip
    return _dopri_attempt(
        rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, stages, y_new, work[0],
        reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation, atol, rtol,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _accepted_step(step, error, error_old, rejected_last, exponent, pi_beta):  # pragma: no cover - compiled
    """The next step after an accepted one with scaled error ``error`` <= 1: PI control (Hairer,
    Norsett & Wanner IV.2; pi_beta = 0 is the plain controller), never growing right after a
    rejection."""
    factor = error**exponent / error_old**pi_beta
    factor = max(1.0 / _FAC_MAX, min(1.0 / _FAC_MIN, factor / _SAFETY))
    h_new = step / factor
    if rejected_last:
        h_new = min(h_new, step)
    return h_new


@njit(cache=True, error_model="numpy")
def _record_means(
    sample, span, y, f_at_start, base, out_desired, out_commanded, out_applied, out_disturbance
):  # fmt: skip  # pragma: no cover - compiled
    """The log sample's torques: the integrals carried in y over the ``span`` run, or the values at
    the log instant (``f_at_start``) when the run failed there."""
    n = out_desired.shape[1]
    for j in range(n):
        if span > 0.0:
            out_desired[sample, j] = y[base + j] / span
            out_commanded[sample, j] = y[base + n + j] / span
            out_applied[sample, j] = y[base + 2 * n + j] / span
            out_disturbance[sample, j] = y[base + 3 * n + j] / span
        else:
            out_desired[sample, j] = f_at_start[base + j]
            out_commanded[sample, j] = f_at_start[base + n + j]
            out_applied[sample, j] = f_at_start[base + 2 * n + j]
            out_disturbance[sample, j] = f_at_start[base + 3 * n + j]


@njit(cache=True, error_model="numpy")
def _begin_log_period(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f_at_start, reference, disturbance_table,
    noise, row, encoder_resolution, torque_limit, scratch, adaptation, sample, out_position, out_velocity,
    out_adaptation, max_position_error, max_desired_torque,
):  # fmt: skip  # pragma: no cover - compiled
    """At the log instant t: record q and qd, restart the torque integrals, evaluate f there into
    ``f_at_start`` (the first stage; the adaptation values at t_L, recorded). Returns the run's status
    (4: the controller's fault); one evaluation."""
    n = out_position.shape[1]
    base = 2 * n + n_int
    for j in range(n):
        out_position[sample, j] = y[j]
        out_velocity[sample, j] = y[n + j]
    for i in range(base, y.shape[0]):
        y[i] = 0.0
    for i in range(n_int):
        cstate[i] = y[2 * n + i]
    fault = _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f_at_start, reference,
                 disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
    for i in range(adaptation.shape[0]):
        out_adaptation[sample, i] = adaptation[i]
    if fault != 0:
        return 4
    return _bounds_status(t, y, f_at_start, base, reference, max_position_error, max_desired_torque)


@njit(cache=True, error_model="numpy")
def _take_step(
    rate, project, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, y_new, f_at_start, f_new,
    reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation,
    max_position_error, max_desired_torque,
):  # fmt: skip  # pragma: no cover - compiled
    """Accept y_new at t: y = y_new, f_at_start = f_new (first same as last), then the controller's
    ``project``; when it changed the state, f is evaluated again there. Returns (status after the
    bounds check, evaluations)."""
    n = torque_limit.shape[0]
    base = 2 * n + n_int
    for i in range(y.shape[0]):
        y[i] = y_new[i]
        f_at_start[i] = f_new[i]
    for i in range(n_int):
        cstate[i] = y[2 * n + i]
    used = 0
    if project(gains, layout, cstate) != 0:
        for i in range(n_int):
            y[2 * n + i] = cstate[i]
        fault = _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f_at_start, reference,
                     disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                     adaptation)  # fmt: skip
        used = 1
        if fault != 0:
            return 4, used
    return _bounds_status(t, y, f_at_start, base, reference, max_position_error, max_desired_torque), used


_CHUNK_ARGUMENTS = (
    _V,  # plant model vector
    _M,  # plant dead zone (2, n): d_r, d_l per joint
    _V,  # y (mutated): q, qd, controller state, torque integrals
    _V,  # integrator carry (mutated, see K_*; carry_size(n))
    _I,  # index of the first log sample
    _I,  # log samples to run
    _F,  # log period
    _M,  # sine reference table
    _M,  # disturbance table
    _M,  # measurement noise, one row per log sample of this chunk, or (0, 2n)
    _F,  # encoder resolution
    _V,  # torque limit (n,): n, the plant's joints
    _F,  # rtol
    _F,  # atol
    _F,  # max step
    _I,  # method (METHOD_DOPRI5, METHOD_ROSENBROCK23, METHOD_ROS34PW2)
    _F,  # max position error
    _F,  # max desired torque
    _M,  # out position
    _M,  # out velocity
    _M,  # out desired (period mean)
    _M,  # out commanded
    _M,  # out applied
    _M,  # out disturbance
    _M,  # out adaptation (at the log instant)
)
_CONTROLLER_ARGUMENTS = (
    RATE_FUNCTION_TYPE,  # controller rate
    PROJECT_FUNCTION_TYPE,  # controller project
    _V,  # controller gains
    types.int64[::1],  # controller layout
    _V,  # controller state with scratch (its integrated part mirrors y)
    _I,  # length of the integrated part
)
_RESULT = types.UniTuple(types.int64, 2)
_CONTINUOUS_SIGNATURE = _RESULT(*_CONTROLLER_ARGUMENTS, *_CHUNK_ARGUMENTS)
_PLANT_CONTINUOUS_SIGNATURE = _RESULT(*_CONTROLLER_ARGUMENTS, PLANT_FUNCTION_TYPE, *_CHUNK_ARGUMENTS)


@njit_on_use(_CONTINUOUS_SIGNATURE, cache=True, error_model="numpy")
def continuous_chunk(
    rate, project, gains, layout, cstate, n_int, model, deadzone, y, carry, start_sample, n_log, log_period,
    reference, disturbance_table, noise, encoder_resolution, torque_limit, rtol, atol, max_step, method,
    max_position_error, max_desired_torque, out_position, out_velocity, out_desired, out_commanded, out_applied,
    out_disturbance, out_adaptation,
):  # fmt: skip  # pragma: no cover - compiled; exercised through run_closed_loop
    """:func:`_log_periods` of the paper's arm (``model`` its ``arm.plant_vector``): its plant step
    called directly, no function pointer (the fast path)."""
    return _log_periods(
        rate, project, gains, layout, cstate, n_int, None, model, deadzone, y, carry, start_sample,
        n_log, log_period, reference, disturbance_table, noise, encoder_resolution, torque_limit, rtol, atol,
        max_step, method, max_position_error, max_desired_torque, out_position, out_velocity, out_desired,
        out_commanded, out_applied, out_disturbance, out_adaptation,
    )  # fmt: skip


@njit_on_use(_PLANT_CONTINUOUS_SIGNATURE, cache=True, error_model="numpy")
def plant_continuous_chunk(
    rate, project, gains, layout, cstate, n_int, acceleration, model, deadzone, y, carry, start_sample, n_log,
    log_period, reference, disturbance_table, noise, encoder_resolution, torque_limit, rtol, atol, max_step, method,
    max_position_error, max_desired_torque, out_position, out_velocity, out_desired, out_commanded, out_applied,
    out_disturbance, out_adaptation,
):  # fmt: skip  # pragma: no cover - compiled; exercised through run_closed_loop
    """:func:`_log_periods` of any plant: ``acceleration`` (``Plant.acceleration``) through a
    first-class function pointer, over ``model`` (``Plant.model``)."""
    return _log_periods(
        rate, project, gains, layout, cstate, n_int, acceleration, model, deadzone, y, carry, start_sample, n_log,
        log_period, reference, disturbance_table, noise, encoder_resolution, torque_limit, rtol, atol, max_step,
        method, max_position_error, max_desired_torque, out_position, out_velocity, out_desired, out_commanded,
        out_applied, out_disturbance, out_adaptation,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _log_periods(
    rate,
    project,
    gains,
    layout,
    cstate,
    n_int,
    acceleration,
    model,
    deadzone,
    y,
    carry,
    start_sample,
    n_log,
    log_period,
    reference,
    disturbance_table,
    noise,
    encoder_resolution,
    torque_limit,
    rtol,
    atol,
    max_step,
    method,
    max_position_error,
    max_desired_torque,
    out_position,
    out_velocity,
    out_desired,
    out_commanded,
    out_applied,
    out_disturbance,
    out_adaptation,
):  # pragma: no cover - compiled
    """``n_log`` log periods of the joined ODE from log sample ``start_sample``, n the torque limit's length.

    Per log period: record the state at the log instant and restart the torque integrals,
    evaluate f there (the adaptation values, the first stage), then step to the next log instant
    (try, accept or reject, project, check the bounds), then record the period's torque means.
    Returns (status, log samples recorded); the time of a failure is ``carry[K_TIME]``.
    """
    n = torque_limit.shape[0]
    size = y.shape[0]
    base = 2 * n + n_int  # the torque integrals: in the error norm too, so their means meet the tolerance
    with_noise = noise.shape[0] > 0
    stages = np.empty((7, size))
    k1, k7 = stages[0], stages[6]  # f at the step's start and end (first same as last)
    work = np.empty((8, size))  # the Rosenbrock stages, or the Dormand-Prince stage argument
    exponent = _EXPONENT if method == METHOD_DOPRI5 else 1.0 / 3.0
    pi_beta = _PI_BETA if method == METHOD_DOPRI5 else 0.0
    y_new = np.empty(size)
    scratch = np.empty(SCRATCH_PER_JOINT * n + n_int)
    adaptation = np.empty(out_adaptation.shape[1])
    t = carry[K_TIME]
    h = carry[K_STEP]
    error_old = carry[K_ERROR_OLD]
    rejected_last = carry[K_REJECTED_LAST] != 0.0
    accepted = carry[K_ACCEPTED]
    rejected = carry[K_REJECTED]
    evaluations = carry[K_EVALUATIONS]
    min_step = carry[K_MIN_STEP]
    jacobian_age = carry[K_JACOBIAN_AGE]
    rows = (2 + N_TORQUE_INTEGRALS) * n  # jacobian_rows(n)
    jacobian_end = K_JACOBIAN + rows * 2 * n
    jacobian = carry[K_JACOBIAN:jacobian_end].copy().reshape((rows, 2 * n))
    jacobian_t = carry[jacobian_end : jacobian_end + rows].copy()
    status = 0
    recorded = 0
    # the last attempt was rejected for a non-finite error estimate: a non-finite value (e.g. an
    # infinite commanded torque) inside the step, which then shrinks towards it; if the step
    # becomes too small that way, the run failed because of that value, not the tolerance
    rejected_non_finite = False
    for sample in range(n_log):
        index = start_sample + sample
        t = index * log_period
        t_end = (index + 1) * log_period
        row = sample if with_noise else -1
        status = _begin_log_period(
            rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, k1, reference, disturbance_table,
            noise, row, encoder_resolution, torque_limit, scratch, adaptation, sample, out_position, out_velocity,
            out_adaptation, max_position_error, max_desired_torque,
        )  # fmt: skip
        evaluations += 1
        recorded = sample + 1
        while status == 0 and t < t_end:
            step, last, too_small = _step_to_try(t, h, max_step, t_end, log_period)
            if too_small:
                status = STATUS_NON_FINITE if rejected_non_finite else STATUS_STEP_TOO_SMALL
                break
            t_next = t_end if last else t + step
            refresh = jacobian_age < 0 or jacobian_age >= JACOBIAN_REUSE or rejected_last
            error, fault, used = _attempt(
                method, rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, step, t_next, y, stages,
                y_new, work, reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch,
                adaptation, atol, rtol, jacobian, jacobian_t, refresh,
            )  # fmt: skip
            if method != METHOD_DOPRI5 and refresh:
                jacobian_age = 0
            evaluations += used
            if fault != 0:
                status = 4
                break
            rejected_non_finite = not math.isfinite(error)
            if rejected_non_finite:
                rejected += 1
                rejected_last = True
                h = step * _FAC_MIN
                continue
            if error > 1.0:
                h = step / min(1.0 / _FAC_MIN, error**exponent / _SAFETY)
                rejected += 1
                rejected_last = True
                continue
            h_new = _accepted_step(step, error, error_old, rejected_last, exponent, pi_beta)
            error_old = max(error, 1.0e-4)
            rejected_last = False
            accepted += 1
            jacobian_age += 1
            min_step = min(min_step, step)
            t = t_next
            status, used = _take_step(
                rate, project, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, y_new, k1, k7,
                reference, disturbance_table, noise, row, encoder_resolution, torque_limit, scratch, adaptation,
                max_position_error, max_desired_torque,
            )  # fmt: skip
            evaluations += used
            h = h_new if not last else max(h_new, h)
        _record_means(
            sample, t - index * log_period, y, k1, base, out_desired, out_commanded, out_applied, out_disturbance
        )
        if status != 0:
            break
    carry[K_TIME] = t
    carry[K_STEP] = h
    carry[K_ERROR_OLD] = error_old
    carry[K_REJECTED_LAST] = 1.0 if rejected_last else 0.0
    carry[K_ACCEPTED] = accepted
    carry[K_REJECTED] = rejected
    carry[K_EVALUATIONS] = evaluations
    carry[K_MIN_STEP] = min_step
    carry[K_JACOBIAN_AGE] = jacobian_age
    carry[K_JACOBIAN:jacobian_end] = jacobian.ravel()
    carry[jacobian_end : jacobian_end + rows] = jacobian_t
    return status, recorded
