"""The sampled time model for any plant: ``sim/sampled.py``'s loop over arrays sized n at run time.

The steps per control period are those of :mod:`rafnn_cli.sim.sampled` (measure, the
controller's step, actuate with the torque limit then the plant's dead zone, hold, the stop
tests, RK4 over the period with the external torques at the stage times, the log means), in
the same order and with the same arithmetic; only the sizes differ. The plant is the plant
contract's (:mod:`rafnn_cli.sim.plant`): its ``acceleration`` is a first-class function argument
of type :data:`~rafnn_cli.sim.plant.PLANT_FUNCTION_TYPE` over its flat model vector, and its
dead zone comes as two (n,) arrays. So one compiled loop serves every robot: any serial chain,
and the paper's arm (through ``paper_arm_acceleration``), whose log then equals the 3-scalar fast
path's to the bit (``tests/test_sampled_plant.py``).

The rules of ``sim/sampled.py``'s docstring hold here too. The controller's step goes through a
first-class function pointer (:func:`sampled_plant_chunk`), except PID's (IEEE-strict), which
its own copy (:func:`_pid_plant_chunk`) calls directly. No fastmath anywhere. Nothing is
allocated per period: the loop's arrays, the RK4 stages' among them, are allocated once per
call. The RK4 over a period (:func:`advance_any_plant`) is inlined into the loop (a call of its
own took its 14 arrays' reference counts every period); the disturbance's mean over a log period
is a call of its own, as in the fast path.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, types

from rafnn_cli.controllers._pid_kernels import pid_step
from rafnn_cli.controllers.signatures import STEP_FUNCTION_TYPE, njit_on_use, ready
from rafnn_cli.sim import arm
from rafnn_cli.sim.plant import PLANT_FUNCTION_TYPE
from rafnn_cli.sim.sampled import (
    O_ADAPTATION,
    O_DISTURBANCE,
    OUTPUTS,
    _hold_torques,
    _joint_status,
    _log_adaptation,
    _log_held_torques,
    _log_instant,
    _measure,
)
from rafnn_cli.sim.signals import external_torque_into, external_torque_mean_over_into, reference_into

# --------------------------------------------------------------------------- the plant over a period


@njit(inline="always", cache=True, error_model="numpy")
def advance_any_plant(
    acceleration, model, q, qd, applied, t0, period, substeps, table, known, a, b, c, d, stage_q, stage_qd, net,
    external,
):  # fmt: skip  # pragma: no cover - compiled
    """Advance (q, qd) in place over ``period`` at constant applied torque: ``substeps`` classic RK4
    steps, the external torque at each step's start, middle and end, ``acceleration`` the plant's.

    The arithmetic of ``sim/sampled.py``'s ``rk4_hold``, joint by joint. ``known`` (n + 1,) carries
    the external torque at a time (its first entry; NaN: none) from call to call; a..d,
    ``stage_q``, ``stage_qd``, ``net`` and ``external`` (n,) are scratch. Returns 1 when a state
    became non-finite or the plant could not form q̈, else 0.
    """
    n = q.shape[0]
    h = period / substeps
    half = 0.5 * h
    failed = 0
    for sub in range(substeps):
        t = t0 + sub * h
        if t == known[0]:
            for j in range(n):
                external[j] = known[1 + j]
        else:
            external_torque_into(t, table, external)
        for j in range(n):
            net[j] = applied[j] - external[j]
        failed |= acceleration(q, qd, net, model, a)
        external_torque_into(t + half, table, external)
        for j in range(n):
            net[j] = applied[j] - external[j]
            stage_q[j] = q[j] + half * qd[j]
            stage_qd[j] = qd[j] + half * a[j]
        failed |= acceleration(stage_q, stage_qd, net, model, b)
        for j in range(n):
            stage_q[j] = q[j] + half * (qd[j] + half * a[j])  # the stage-2 velocity is dq/dt's slope
            stage_qd[j] = qd[j] + half * b[j]
        failed |= acceleration(stage_q, stage_qd, net, model, c)
        known[0] = t + h
        external_torque_into(known[0], table, external)
        for j in range(n):
            known[1 + j] = external[j]
            net[j] = applied[j] - external[j]
            stage_q[j] = q[j] + h * (qd[j] + half * b[j])  # the stage-3 velocity
            stage_qd[j] = qd[j] + h * c[j]  # the stage-4 velocity
        failed |= acceleration(stage_q, stage_qd, net, model, d)
        sixth = h / 6.0
        for j in range(n):
            w = qd[j]
            q[j] += sixth * (w + 2.0 * (w + half * a[j]) + 2.0 * (w + half * b[j]) + (w + h * c[j]))
            qd[j] += sixth * (a[j] + 2.0 * b[j] + 2.0 * c[j] + d[j])
    status = 1 if failed != 0 else 0
    for j in range(n):
        if not (math.isfinite(q[j]) and math.isfinite(qd[j])):
            status = 1
    return status


@njit_on_use(
    types.int64(PLANT_FUNCTION_TYPE, *(types.float64[::1],) * 4, types.float64, types.float64, types.int64,
                types.float64[:, ::1]),
    cache=True,
    error_model="numpy",
)  # fmt: skip
def _advance_once(acceleration, model, q, qd, applied, t0, period, substeps, table):  # pragma: no cover - compiled
    n = q.shape[0]
    known = np.full(n + 1, np.nan)
    a, b, c, d = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    stage_q, stage_qd, net, external = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    return advance_any_plant(
        acceleration, model, q, qd, applied, t0, period, substeps, table, known, a, b, c, d, stage_q, stage_qd, net,
        external,
    )  # fmt: skip


def rk4_period_any(
    acceleration: Any,
    model: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    applied: np.ndarray,
    t0: float,
    period: float,
    substeps: int,
    table: np.ndarray,
) -> int:
    """Advance (q, qd) in place over ``period`` at constant applied torque through a plant's
    ``acceleration`` (the loop's :func:`advance_any_plant`, for tests and callers outside the loop)."""
    return int(
        ready(_advance_once)(ready(acceleration), model, q, qd, applied, float(t0), float(period), int(substeps), table)
    )


# --------------------------------------------------------------------------- one control period


@njit(inline="always", cache=True, error_model="numpy")
def _actuate_any(commanded, torque_limit, deadzone_right, deadzone_left, applied):
    """Step 3: tau = D(sat(u)), the torque at the joints, with the plant's dead zone per joint."""
    for j in range(applied.shape[0]):
        u = min(max(commanded[j], -torque_limit[j]), torque_limit[j])
        applied[j] = arm.dead_zone(u, deadzone_right[j], deadzone_left[j])


@njit(cache=True, error_model="numpy")
def _disturbance_mean_into(begin, end, table, known_means, out):  # pragma: no cover - compiled
    """The disturbance's exact mean over [begin, end) into ``out`` (n,): a call of its own (see
    ``sim/sampled.py``'s ``_disturbance_mean``)."""
    external_torque_mean_over_into(begin, end, table, known_means, out)


# --------------------------------------------------------------------------- the loop


@njit(inline="always", cache=True, error_model="numpy")
def _run_plant_periods(
    step, acceleration, gains, layout, state, model, deadzone_right, deadzone_left, q, qd, start_index, n_log,
    decimation, reference, table, noise, encoder_resolution, torque_limit, period, substeps, max_position_error,
    max_desired_torque, out,
):  # fmt: skip  # pragma: no cover - compiled
    """``sim/sampled.py``'s ``_run_periods`` for a plant of n = len(q) joints (module docstring).

    (q, qd) and the controller state end as the final state. Returns (status, log samples
    recorded, index of the last control period run).
    """
    n = q.shape[0]
    q_meas = np.empty(n)
    qd_meas = np.empty(n)
    q_ref = np.empty(n)
    qd_ref = np.empty(n)
    qdd_ref = np.empty(n)
    desired = np.empty(n)
    commanded = np.empty(n)
    applied = np.empty(n)
    held = np.empty((3, n))  # the held torques' sums over the log period
    mean = np.empty(n)  # the disturbance's mean over the log period
    adaptation = np.empty(out[O_ADAPTATION].shape[1])
    known_means = np.full((table.shape[0], 2), np.nan)  # per disturbance term: a time and its cosine
    known = np.full(n + 1, np.nan)  # the external torque at a time (the last period's end)
    a, b, c, d = np.empty(n), np.empty(n), np.empty(n), np.empty(n)  # the RK4 stages' q̈
    stage_q, stage_qd, net, external = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    index = start_index
    for sample in range(n_log):
        first_index = start_index + sample * decimation
        for sub in range(decimation):
            index = first_index + sub
            t = index * period
            reference_into(t, reference, q_ref, qd_ref, qdd_ref)
            if sub == 0:
                _log_instant(n, out, sample, q, qd, q_ref, qd_ref, qdd_ref)
            _measure(n, q, qd, noise, index - start_index, encoder_resolution, q_meas, qd_meas)
            fault = step(
                t, period, q_meas, qd_meas, q_ref, qd_ref, qdd_ref, gains, layout, state, desired, commanded, adaptation
            )
            _actuate_any(commanded, torque_limit, deadzone_right, deadzone_left, applied)
            _hold_torques(n, held, sub == 0, desired, commanded, applied)
            status = 0
            for j in range(n):
                status = _joint_status(
                    status, desired[j], commanded[j], q_ref[j], q[j], max_position_error, max_desired_torque
                )
            if sub == 0:
                _log_adaptation(out, sample, adaptation)
            if fault != 0:
                status = 4
            if status == 0:
                status = advance_any_plant(
                    acceleration, model, q, qd, applied, t, period, substeps, table, known, a, b, c, d, stage_q,
                    stage_qd, net, external,
                )  # fmt: skip
            if status != 0 or sub == decimation - 1:
                _disturbance_mean_into(first_index * period, (index + 1) * period, table, known_means, mean)
                for j in range(n):
                    out[O_DISTURBANCE][sample, j] = mean[j]
                _log_held_torques(n, out, sample, held, sub + 1)
            if status != 0:
                return status, sample + 1, index
    return 0, n_log, index


_V = types.float64[::1]
_M = types.float64[:, ::1]
_I = types.int64
_F = types.float64
_ARGUMENTS = (
    PLANT_FUNCTION_TYPE,  # the plant's acceleration
    _V,  # controller gains
    types.int64[::1],  # controller layout
    _V,  # controller state (mutated)
    _V,  # the plant's model vector
    _V,  # dead zone d_r per joint (n,)
    _V,  # dead zone d_l per joint (n,)
    _V,  # joint position, in: initial, out: final (mutated)
    _V,  # joint velocity, in: initial, out: final (mutated)
    _I,  # index of the first control period (t = index * period)
    _I,  # log samples to run
    _I,  # control periods per log sample
    _M,  # reference table (n, 4)
    _M,  # disturbance table (terms, n + 3): amplitude..., omega, phase, onset
    _M,  # measurement noise (periods, 2n), or (0, 2n) when off
    _F,  # encoder resolution
    _V,  # torque limit (n,)
    _F,  # control period
    _I,  # plant substeps
    _F,  # max position error
    _F,  # max desired torque
    types.UniTuple(_M, len(OUTPUTS)),  # outputs (log samples, width), in the order of OUTPUTS
)
_RESULT = types.UniTuple(types.int64, 3)


@njit_on_use(_RESULT(STEP_FUNCTION_TYPE, *_ARGUMENTS), cache=True, error_model="numpy")
def sampled_plant_chunk(
    step, acceleration, gains, layout, state, model, deadzone_right, deadzone_left, q, qd, start_index, n_log,
    decimation, reference, table, noise, encoder_resolution, torque_limit, period, substeps, max_position_error,
    max_desired_torque, out,
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`_run_plant_periods` for any controller: ``step`` through a first-class function pointer."""
    return _run_plant_periods(
        step, acceleration, gains, layout, state, model, deadzone_right, deadzone_left, q, qd, start_index, n_log,
        decimation, reference, table, noise, encoder_resolution, torque_limit, period, substeps, max_position_error,
        max_desired_torque, out,
    )  # fmt: skip


@njit_on_use(_RESULT(*_ARGUMENTS), cache=True, error_model="numpy")
def _pid_plant_chunk(
    acceleration, gains, layout, state, model, deadzone_right, deadzone_left, q, qd, start_index, n_log,
    decimation, reference, table, noise, encoder_resolution, torque_limit, period, substeps, max_position_error,
    max_desired_torque, out,
):  # fmt: skip  # pragma: no cover - compiled
    return _run_plant_periods(
        pid_step, acceleration, gains, layout, state, model, deadzone_right, deadzone_left, q, qd, start_index, n_log,
        decimation, reference, table, noise, encoder_resolution, torque_limit, period, substeps, max_position_error,
        max_desired_torque, out,
    )  # fmt: skip


_DIRECT = {id(pid_step): _pid_plant_chunk}  # IEEE-strict steps only: see sim/sampled.py's docstring


def plant_chunk_kernel(step: Any, direct: bool = True) -> tuple[Any, tuple[Any, ...]]:
    """The compiled loop for a controller's ``step`` and the leading arguments it takes (as
    ``sim/sampled.py``'s ``chunk_kernel``): call as ``kernel(*leading, acceleration, gains, ...)``."""
    ready(step)  # compiled before a loop that calls it (PID's copy types its call against it)
    kernel = _DIRECT.get(id(step)) if direct else None
    return (ready(kernel), ()) if kernel is not None else (ready(sampled_plant_chunk), (step,))
