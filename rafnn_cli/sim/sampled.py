"""The sampled time model (a rig): the controller's step every control period, its output held.

Per control period ``k`` (``t_k = k / rate``):

1. the sensor model measures the true state (q, qd) at ``t_k`` (additive Gaussian noise drawn
   from the seed, then encoder quantisation of the position);
2. the controller computes tau_d and u from the measurement and the reference at ``t_k``;
3. u is clipped to the actuator's torque limit and passed through the dead zone (7)-(8):
   tau = D(sat(u)), held constant over the period;
4. the plant (1) is integrated over the period with ``substeps`` classic RK4 steps, the
   external torques (tau0, d_e) evaluated at each RK4 stage time.

Logged per log sample (a whole number of control periods): the state and the reference at the
log instant, the means of the held torques and the exact mean of the disturbance over the log
period, the controller's adaptation values of the instant's period.

The loop is one inlined body, :func:`_run_periods`, made of the named steps above, compiled
twice over: :func:`sampled_chunk` calls a controller's step through a first-class function
pointer (plug-ins, RAFNN and NN), and :func:`chunk_kernel` gives PID its own copy, which calls
its step directly. The arm has 3 joints, a compile-time size here. No fastmath: the direct and
first-class copies, and the batch's (``sim/batch.py``), give the same numbers.

**Only an IEEE-strict step (no fastmath) may be called directly.** numba links a callee that
is not numba-inlined into its caller's module as a ``linkonce_odr`` copy, and LLVM optimises
that copy again with the caller; the caller's machine code then calls the callee by its mangled
name, which the JIT resolves to a same-named definition already loaded in the process (the
callee's own compiled or cached code) if there is one, else to the caller's copy. The name
carries a per-process compile counter, so which of the two runs depends on which processes
wrote the caller's and the callee's cache entries. Without fastmath flags the second
optimisation cannot change a value, so either copy gives the same bits; with RAFNN's and NN's
``FAST`` flags it can, and did: a cold ``compare`` with two workers cached a loop and a step
from different processes, and every later run of RAFNN gave other numbers
(docs/design.md#kernel-determinism). Through the function pointer the loop always runs the step's own code.
``tests/test_kernel_determinism.py`` checks the rule and the behaviour.

No reference counting per period: numba counts references to an array bound to an inlined
helper's parameter, and its pruning pass removes the pair only in straight-line code or a
simple branch. So the inlined steps that take arrays are straight-line or branch on scalars
only, the stop test takes scalars joint by joint, the held torques are summed in a local
(3, n) array and written once per log sample, and the disturbance's mean over the log period
(a loop with branches over the terms) is a call of its own (``tests`` cannot see this; count
the ``NRT_incref`` calls in the loop's LLVM IR with ``benchmarks/loop_refcounts.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, types

from rafnn_cli.controllers._pid_kernels import pid_step
from rafnn_cli.controllers.signatures import STEP_FUNCTION_TYPE, njit_on_use, ready
from rafnn_cli.sim import arm
from rafnn_cli.sim.signals import external_torque, external_torque_mean_over, reference_into
from rafnn_cli.sim.specs import RUN_SAMPLES

N = arm.N_JOINTS

# the loop's outputs, one tuple of (log samples, width) arrays in this order: a Run's arrays after its time
OUTPUTS = RUN_SAMPLES[1:]
O_POSITION, O_VELOCITY, O_REF_POSITION, O_REF_VELOCITY, O_REF_ACCELERATION = range(5)
O_DESIRED, O_COMMANDED, O_APPLIED, O_DISTURBANCE, O_ADAPTATION = range(5, 10)

# --------------------------------------------------------------------------- the plant over a period


@njit(inline="always", cache=True, error_model="numpy")
def _torque_at(t, table, known_t, known1, known2, known3):
    """:func:`external_torque` at ``t``, or the value already known at ``known_t`` when t is that time."""
    if t == known_t:
        return known1, known2, known3
    return external_torque(t, table)


@njit(inline="always", cache=True, error_model="numpy")
def rk4_hold(q1, q2, q3, w1, w2, w3, u1, u2, u3, t0, period, substeps, plant, table, known):
    """(q, qd) of the 3-joint arm after ``period`` at constant applied torque u, in scalars.

    ``substeps`` classic RK4 steps; the external torque is evaluated at each step's start,
    middle and end (the RK4 stage times). ``known`` = (t, e1, e2, e3): the external torque at a
    time, reused where a stage falls on it (the previous period's end is this one's start).
    Returns the 6 state values and the ``known`` of this period's end.
    """
    h = period / substeps
    half = 0.5 * h
    known_t, known1, known2, known3 = known
    for sub in range(substeps):
        t = t0 + sub * h
        e1, e2, e3 = _torque_at(t, table, known_t, known1, known2, known3)
        f1, f2, f3 = u1 - e1, u2 - e2, u3 - e3
        a1, a2, a3 = arm.acceleration(q1, q2, q3, w1, w2, w3, f1, f2, f3, plant)
        e1, e2, e3 = external_torque(t + half, table)
        f1, f2, f3 = u1 - e1, u2 - e2, u3 - e3
        b1, b2, b3 = arm.acceleration(
            q1 + half * w1, q2 + half * w2, q3 + half * w3, w1 + half * a1, w2 + half * a2, w3 + half * a3,
            f1, f2, f3, plant,
        )  # fmt: skip
        v1, v2, v3 = w1 + half * a1, w2 + half * a2, w3 + half * a3  # stage-2 velocity = dq/dt slope
        c1, c2, c3 = arm.acceleration(
            q1 + half * v1, q2 + half * v2, q3 + half * v3, w1 + half * b1, w2 + half * b2, w3 + half * b3,
            f1, f2, f3, plant,
        )  # fmt: skip
        x1, x2, x3 = w1 + half * b1, w2 + half * b2, w3 + half * b3  # stage-3 velocity
        known_t = t + h
        known1, known2, known3 = external_torque(known_t, table)
        f1, f2, f3 = u1 - known1, u2 - known2, u3 - known3
        y1, y2, y3 = w1 + h * c1, w2 + h * c2, w3 + h * c3  # stage-4 velocity
        d1, d2, d3 = arm.acceleration(q1 + h * x1, q2 + h * x2, q3 + h * x3, y1, y2, y3, f1, f2, f3, plant)
        sixth = h / 6.0
        q1 += sixth * (w1 + 2.0 * v1 + 2.0 * x1 + y1)
        q2 += sixth * (w2 + 2.0 * v2 + 2.0 * x2 + y2)
        q3 += sixth * (w3 + 2.0 * v3 + 2.0 * x3 + y3)
        w1 += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        w2 += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        w3 += sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    return q1, q2, q3, w1, w2, w3, (known_t, known1, known2, known3)


@njit(cache=True, error_model="numpy")
def advance_plant(q, qd, applied, t0, period, substeps, plant, table, known):  # pragma: no cover - compiled
    """Advance (q, qd) of the 3-joint arm in place over ``period`` at constant applied torque
    (:func:`rk4_hold`); ``known`` (4,) carries the external torque at a time from call to call
    (a NaN time: none). Returns 1 when a state became non-finite, else 0.

    Compiled once and called by every copy of the loop: the plant is most of the loop's code.
    """
    q[0], q[1], q[2], qd[0], qd[1], qd[2], end = rk4_hold(
        q[0], q[1], q[2], qd[0], qd[1], qd[2], applied[0], applied[1], applied[2],
        t0, period, substeps, plant, table, (known[0], known[1], known[2], known[3]),
    )  # fmt: skip
    known[0], known[1], known[2], known[3] = end
    status = 0
    for j in range(N):
        if not (math.isfinite(q[j]) and math.isfinite(qd[j])):
            status = 1
    return status


def rk4_period(
    q: np.ndarray,
    qd: np.ndarray,
    applied: np.ndarray,
    t0: float,
    period: float,
    substeps: int,
    plant: np.ndarray,
    table: np.ndarray,
) -> None:
    """Advance (q, qd) of the 3-joint arm in place over ``period`` at constant applied torque
    (the loop's :func:`advance_plant`, for tests and callers outside the loop)."""
    advance_plant(q, qd, applied, float(t0), float(period), int(substeps), plant, table, np.full(4, np.nan))


# --------------------------------------------------------------------------- one control period


@njit(inline="always", cache=True, error_model="numpy")
def _measure(n, q, qd, noise, row, encoder_resolution, q_meas, qd_meas):
    """Step 1: the reading of (q, qd) of ``n`` joints: plus noise row ``row`` (when drawn), then the encoder."""
    with_noise = noise.shape[0] > 0
    for j in range(n):
        q_meas[j] = q[j]
        qd_meas[j] = qd[j]
        if with_noise:
            q_meas[j] += noise[row, j]
            qd_meas[j] += noise[row, n + j]
        if encoder_resolution > 0.0:
            q_meas[j] = encoder_resolution * math.floor(q_meas[j] / encoder_resolution + 0.5)


@njit(inline="always", cache=True, error_model="numpy")
def _actuate(commanded, torque_limit, plant, applied):
    """Step 3: tau = D(sat(u)), the torque at the joints."""
    for j in range(N):
        u = min(max(commanded[j], -torque_limit[j]), torque_limit[j])
        applied[j] = arm.dead_zone(u, plant[arm.P_DEADZONE_RIGHT + j], plant[arm.P_DEADZONE_LEFT + j])


@njit(inline="always", cache=True, error_model="numpy")
def _joint_status(status, desired, commanded, q_ref, q, max_position_error, max_desired_torque):
    """Why the run stops before integrating this period, after one more joint (0: it does not): a
    non-finite torque (1), the desired torque over its bound (3), the tracking error over its
    bound (2), the first joint's reason winning. Scalars in: the loop calls it joint by joint."""
    if not (math.isfinite(desired) and math.isfinite(commanded)):
        status = 1
    elif abs(desired) > max_desired_torque and status == 0:
        status = 3
    if abs(q_ref - q) > max_position_error and status == 0:
        status = 2
    return status


# --------------------------------------------------------------------------- the log


@njit(inline="always", cache=True, error_model="numpy")
def _log_instant(n, out, sample, q, qd, q_ref, qd_ref, qdd_ref):
    """The state and the reference of ``n`` joints at the log instant (the first period of the sample)."""
    for j in range(n):
        out[O_POSITION][sample, j] = q[j]
        out[O_VELOCITY][sample, j] = qd[j]
        out[O_REF_POSITION][sample, j] = q_ref[j]
        out[O_REF_VELOCITY][sample, j] = qd_ref[j]
        out[O_REF_ACCELERATION][sample, j] = qdd_ref[j]


@njit(inline="always", cache=True, error_model="numpy")
def _hold_torques(n, held, first, desired, commanded, applied):
    """Sums of the held torques over the log period in ``held`` (3, n): the first period's values start them."""
    for j in range(n):
        if first:
            held[0, j] = desired[j]
            held[1, j] = commanded[j]
            held[2, j] = applied[j]
        else:
            held[0, j] += desired[j]
            held[1, j] += commanded[j]
            held[2, j] += applied[j]


@njit(inline="always", cache=True, error_model="numpy")
def _log_adaptation(out, sample, adaptation):
    for i in range(adaptation.shape[0]):
        out[O_ADAPTATION][sample, i] = adaptation[i]


@njit(inline="always", cache=True, error_model="numpy")
def _log_held_torques(n, out, sample, held, periods):
    """The held torques' means over the ``periods`` run into the log sample (written once).

    Straight-line (x / 1 is x, so one period needs no branch): a branch here would keep a
    reference count of an output array in every period.
    """
    for j in range(n):
        out[O_DESIRED][sample, j] = held[0, j] / periods
        out[O_COMMANDED][sample, j] = held[1, j] / periods
        out[O_APPLIED][sample, j] = held[2, j] / periods


@njit(cache=True, error_model="numpy")
def _disturbance_mean(begin, end, table, known_means):  # pragma: no cover - compiled
    """The disturbance's exact mean over [begin, end) (:func:`external_torque_mean_reusing`).

    A call of its own, not inlined: its loop over the terms, inlined, would keep a reference
    count of ``table`` and ``known_means`` (two atomic operations each) in every period.
    """
    return external_torque_mean_over(begin, end, table, known_means)


# --------------------------------------------------------------------------- the loop


@njit(inline="always", cache=True, error_model="numpy")
def _run_periods(
    step, gains, layout, state, plant, q, qd, start_index, n_log, decimation, reference, table, noise,
    encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque, out,
):  # fmt: skip  # pragma: no cover - compiled
    """``n_log`` log samples of ``decimation`` control periods each, from period ``start_index``.

    (q, qd) and the controller state end as the final state. Returns (status, log samples
    recorded, index of the last control period run). ``step`` is a controller's step: a
    first-class function or (the built-in controllers) the compiled function itself.
    """
    q_meas = np.empty(N)
    qd_meas = np.empty(N)
    q_ref = np.empty(N)
    qd_ref = np.empty(N)
    qdd_ref = np.empty(N)
    desired = np.empty(N)
    commanded = np.empty(N)
    applied = np.empty(N)
    held = np.empty((3, N))  # the held torques' sums over the log period
    adaptation = np.empty(out[O_ADAPTATION].shape[1])
    known_means = np.full((table.shape[0], 2), np.nan)  # per disturbance term: a time and its cosine
    known = np.full(4, np.nan)  # the external torque at a time (the last period's end)
    index = start_index
    for sample in range(n_log):
        first_index = start_index + sample * decimation
        for sub in range(decimation):
            index = first_index + sub
            t = index * period
            reference_into(t, reference, q_ref, qd_ref, qdd_ref)
            if sub == 0:
                _log_instant(N, out, sample, q, qd, q_ref, qd_ref, qdd_ref)
            _measure(N, q, qd, noise, index - start_index, encoder_resolution, q_meas, qd_meas)
            fault = step(
                t, period, q_meas, qd_meas, q_ref, qd_ref, qdd_ref, gains, layout, state, desired, commanded, adaptation
            )
            _actuate(commanded, torque_limit, plant, applied)
            _hold_torques(N, held, sub == 0, desired, commanded, applied)
            status = 0
            for j in range(N):
                status = _joint_status(
                    status, desired[j], commanded[j], q_ref[j], q[j], max_position_error, max_desired_torque
                )
            if sub == 0:
                _log_adaptation(out, sample, adaptation)
            if fault != 0:
                status = 4
            if status == 0:
                status = advance_plant(q, qd, applied, t, period, substeps, plant, table, known)
            if status != 0 or sub == decimation - 1:
                e1, e2, e3 = _disturbance_mean(first_index * period, (index + 1) * period, table, known_means)
                out[O_DISTURBANCE][sample, 0], out[O_DISTURBANCE][sample, 1], out[O_DISTURBANCE][sample, 2] = e1, e2, e3
                _log_held_torques(N, out, sample, held, sub + 1)
            if status != 0:
                return status, sample + 1, index
    return 0, n_log, index


_V = types.float64[::1]
_M = types.float64[:, ::1]
_I = types.int64
_F = types.float64
_OUT = types.UniTuple(_M, len(OUTPUTS))
_ARGUMENTS = (
    _V,  # controller gains
    types.int64[::1],  # controller layout
    _V,  # controller state (mutated)
    _V,  # plant parameters
    _V,  # joint position, in: initial, out: final (mutated)
    _V,  # joint velocity, in: initial, out: final (mutated)
    _I,  # index of the first control period (t = index * period)
    _I,  # log samples to run
    _I,  # control periods per log sample
    _M,  # sine reference table (n, 4)
    _M,  # disturbance table (terms, n + 3): amplitude..., omega, phase, onset
    _M,  # measurement noise (periods, 2n), or (0, 2n) when off
    _F,  # encoder resolution
    _V,  # torque limit (n,)
    _F,  # control period
    _I,  # plant substeps
    _F,  # max position error
    _F,  # max desired torque
    _OUT,  # outputs (log samples, width), in the order of OUTPUTS
)
_RESULT = types.UniTuple(types.int64, 3)


@njit_on_use(_RESULT(STEP_FUNCTION_TYPE, *_ARGUMENTS), cache=True, error_model="numpy")
def sampled_chunk(
    step, gains, layout, state, plant, q, qd, start_index, n_log, decimation, reference, table, noise,
    encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque, out,
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`_run_periods` for any controller: ``step`` through a first-class function pointer."""
    return _run_periods(
        step, gains, layout, state, plant, q, qd, start_index, n_log, decimation, reference, table, noise,
        encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque, out,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _pid_chunk(
    gains, layout, state, plant, q, qd, start_index, n_log, decimation, reference, table, noise,
    encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque, out,
):  # fmt: skip  # pragma: no cover - compiled
    return _run_periods(
        pid_step, gains, layout, state, plant, q, qd, start_index, n_log, decimation, reference, table, noise,
        encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque, out,
    )  # fmt: skip


_DIRECT = {id(pid_step): _pid_chunk}  # IEEE-strict steps only: see the module docstring


def chunk_kernel(step: Any, direct: bool = True) -> tuple[Any, tuple[Any, ...]]:
    """The compiled loop for a controller's ``step`` and the leading arguments it takes.

    PID's step (IEEE-strict) has its own copy of the loop, which calls it directly (no function
    pointer); any other step (RAFNN's, NN's, a plug-in's) goes through :func:`sampled_chunk`, as
    does every step with ``direct`` False. Call as ``kernel(*leading, gains, layout, ...)``.
    """
    ready(step)  # compiled before a loop that calls it (PID's copy types its call against it)
    kernel = _DIRECT.get(id(step)) if direct else None
    return (kernel, ()) if kernel is not None else (ready(sampled_chunk), (step,))
