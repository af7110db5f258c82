"""Continuous runs in lockstep: a lane of members integrated with one step sequence.

:func:`lane_kernel` integrates L continuous runs (the joined ODE of
:mod:`rafnn_cli.sim.continuous`, one per member: its own plant, gains, reference, disturbances and
bounds) with *one* step size and one accept/reject decision for the lane. Every member attempts
the lane's step with the single run's own stepper (:func:`rafnn_cli.sim.continuous._attempt`:
the same stages, Jacobian and error estimate); the lane's error is the *largest* of the members'
scaled errors, and the step-size controller (the single run's, on that error) proposes the next
step. A step is accepted only when every active member's scaled error is <= 1, so each member
meets its own tolerance at every accepted step, as its single run does.

A member stops as its single run would (bounds, a controller fault, a non-finite value) and then
leaves the lane: its error no longer enters the lane's, and the others go on. When a rejection
would take the lane's step below the smallest step the clock resolves, the members whose error
rejected it stop there ("step too small", or "non-finite" when their estimate was not finite, as
in the single run) and the attempt is judged again over the others.

Per member the kernel records what the log would hold at each log instant (q, qd, the period's
mean torques, the adaptation values), its status, samples recorded, failure time, step counts and
the largest scaled error of its accepted steps. A lane of one member takes the single run's steps
and gives its numbers bit for bit. One saving the single run does not make: at a log instant the
first stage f(t_L, y) of a noiseless member is the last step's f(t_next, y_new) (first same as
last; the torque integrals that restart there do not enter f), so it is not evaluated again.

The kernel is compiled with ``nogil``: lanes run in threads. Pure numerics.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.signatures import PROJECT_FUNCTION_TYPE, RATE_FUNCTION_TYPE, njit_on_use, ready
from rafnn_cli.sim.batch import SUMMARY_NAMES, BatchConfig, Windows, _summarise
from rafnn_cli.sim.continuous import (
    _EXPONENT,
    _FAC_MIN,
    _PI_BETA,
    _SAFETY,
    JACOBIAN_REUSE,
    METHOD_DOPRI5,
    METHODS,
    N_TORQUE_INTEGRALS,
    SCRATCH_PER_JOINT,
    _accepted_step,
    _attempt,
    _bounds_status,
    _record_means,
    _rhs,
    _step_to_try,
    _take_step,
)
from rafnn_cli.sim.loop import _NoiseStreams
from rafnn_cli.sim.plant import PLANT_FUNCTION_TYPE, Plant, paper_arm_acceleration, plant_of
from rafnn_cli.sim.signals import disturbance_table, sample_reference, stacked_reference_tables
from rafnn_cli.sim.specs import STATUS_COMPLETED, STATUS_NON_FINITE, STATUS_STEP_TOO_SMALL

# per-member counts written by the kernel (float64 columns of ``out_counts``)
C_ACCEPTED, C_REJECTED, C_EVALUATIONS, C_MIN_STEP, C_FAILURE_TIME, C_LARGEST_ERROR = range(6)
COUNTS = 6
STATUS_RUNNING = -1  # a member still in the lane (internal)

_V = types.float64[::1]
_M = types.float64[:, ::1]
_T = types.float64[:, :, ::1]
_I = types.int64
_F = types.float64
_IV = types.int64[::1]
_CONTROLLER_ARGUMENTS = (
    RATE_FUNCTION_TYPE,  # controller rate (one controller and gain layout for the lane)
    PROJECT_FUNCTION_TYPE,  # controller project
    _M,  # gains (L, G)
    _IV,  # layout (shared)
    _M,  # controller states with scratch (L, S), mutated
    _I,  # length of the integrated part
)
_LANE_ARGUMENTS = (
    _M,  # plant model vectors (L, P)
    _T,  # plant dead zones (L, 2, n): d_r, d_l per joint
    _M,  # y (L, size), mutated: q, qd, controller state, torque integrals
    _I,  # log samples
    _F,  # log period
    _T,  # reference tables (L, n, width)
    _T,  # disturbance tables (L, rows, n + 3)
    _IV,  # disturbance rows used (L,)
    _T,  # noise (L, log samples or 0, 2n)
    _IV,  # noise rows used (L,): 0 for a noiseless sensor
    _V,  # encoder resolution (L,)
    _M,  # torque limit (L, n)
    _F,  # rtol
    _F,  # atol
    _F,  # max step
    _F,  # first step
    _I,  # method (continuous.METHOD_*)
    _V,  # max position error (L,)
    _V,  # max desired torque (L,)
    _T,  # out position (L, samples, n)
    _T,  # out velocity
    _T,  # out desired (period mean)
    _T,  # out commanded
    _T,  # out applied
    _T,  # out disturbance
    _T,  # out adaptation (L, samples, values)
    _IV,  # out status (L,)
    _IV,  # out samples recorded (L,)
    _M,  # out counts (L, COUNTS)
)
LANE_SIGNATURE = types.void(*_CONTROLLER_ARGUMENTS, *_LANE_ARGUMENTS)
PLANT_LANE_SIGNATURE = types.void(*_CONTROLLER_ARGUMENTS, PLANT_FUNCTION_TYPE, *_LANE_ARGUMENTS)


@njit(cache=True, error_model="numpy")
def _open_log_period(
    rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f_at_start, reference, table, noise, row,
    encoder_resolution, torque_limit, scratch, adaptation, sample, out_position, out_velocity, out_adaptation,
    max_position_error, max_desired_torque, evaluate,
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`rafnn_cli.sim.continuous._begin_log_period`, the evaluation of f at the log instant
    only when ``evaluate`` (else ``f_at_start`` and ``adaptation`` already hold f(t, y)'s: the last
    step's, first same as last). Returns (status, evaluations)."""
    n = out_position.shape[1]
    base = 2 * n + n_int
    for j in range(n):
        out_position[sample, j] = y[j]
        out_velocity[sample, j] = y[n + j]
    for i in range(base, y.shape[0]):
        y[i] = 0.0
    used = 0
    fault = 0
    if evaluate:
        for i in range(n_int):
            cstate[i] = y[2 * n + i]
        fault = _rhs(rate, gains, layout, cstate, n_int, acceleration, model, deadzone, t, y, f_at_start, reference,
                     table, noise, row, encoder_resolution, torque_limit, scratch, adaptation)  # fmt: skip
        used = 1
    for i in range(adaptation.shape[0]):
        out_adaptation[sample, i] = adaptation[i]
    if fault != 0:
        return 4, used
    return _bounds_status(t, y, f_at_start, base, reference, max_position_error, max_desired_torque), used


@njit(cache=True, error_model="numpy")
def _lane_error(error, status):  # pragma: no cover - compiled
    """(the largest scaled error of the members still running, whether one of them is not finite)."""
    largest = 0.0
    non_finite = False
    for m in range(error.shape[0]):
        if status[m] != STATUS_RUNNING:
            continue
        if not math.isfinite(error[m]):
            non_finite = True
        elif error[m] > largest:
            largest = error[m]
    return largest, non_finite


@njit(cache=True, error_model="numpy")
def _rejected_step(step, error, non_finite, exponent):  # pragma: no cover - compiled
    """The next step after a rejected one, as the single run's loop takes it."""
    if non_finite:
        return step * _FAC_MIN
    return step / min(1.0 / _FAC_MIN, error**exponent / _SAFETY)


@njit(cache=True, error_model="numpy")
def _stop(
    m, status, t, sample, span, y, f_at_start, base, outputs, out_status, out_counts
):  # fmt: skip  # pragma: no cover - compiled
    """Member ``m`` stops at t with ``status``: its last sample's means over the ``span`` of the
    period it ran (as the single run records them), its status and failure time."""
    out_desired, out_commanded, out_applied, out_disturbance = outputs
    _record_means(sample, span, y, f_at_start, base, out_desired[m], out_commanded[m], out_applied[m],
                  out_disturbance[m])  # fmt: skip
    out_status[m] = status
    out_counts[m, C_FAILURE_TIME] = t


@njit_on_use(LANE_SIGNATURE, cache=True, nogil=True, error_model="numpy")
def lane_kernel(
    rate, project, gains, layout, cstates, n_int, plants, deadzones, ys, n_log, log_period, references, tables,
    table_rows, noise, noise_rows, encoder_resolution, torque_limit, rtol, atol, max_step, first_step, method,
    max_position_error, max_desired_torque, out_position, out_velocity, out_desired, out_commanded, out_applied,
    out_disturbance, out_adaptation, out_status, out_recorded, out_counts,
):  # fmt: skip  # pragma: no cover - compiled; exercised through simulate_lane
    """:func:`_lanes` of the paper's arm (``plants`` its ``arm.plant_vector``s): its step called directly."""
    _lanes(
        rate, project, gains, layout, cstates, n_int, None, plants, deadzones, ys, n_log, log_period, references,
        tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, rtol, atol, max_step, first_step,
        method, max_position_error, max_desired_torque, out_position, out_velocity, out_desired, out_commanded,
        out_applied, out_disturbance, out_adaptation, out_status, out_recorded, out_counts,
    )  # fmt: skip


@njit_on_use(PLANT_LANE_SIGNATURE, cache=True, nogil=True, error_model="numpy")
def plant_lane_kernel(
    rate, project, gains, layout, cstates, n_int, acceleration, plants, deadzones, ys, n_log, log_period,
    references, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, rtol, atol, max_step,
    first_step, method, max_position_error, max_desired_torque, out_position, out_velocity, out_desired,
    out_commanded, out_applied, out_disturbance, out_adaptation, out_status, out_recorded, out_counts,
):  # fmt: skip  # pragma: no cover - compiled; exercised through simulate_lane
    """:func:`_lanes` of any plant: ``acceleration`` (``Plant.acceleration``, one for the lane) through a
    function pointer over each member's ``Plant.model``."""
    _lanes(
        rate, project, gains, layout, cstates, n_int, acceleration, plants, deadzones, ys, n_log, log_period,
        references, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, rtol, atol, max_step,
        first_step, method, max_position_error, max_desired_torque, out_position, out_velocity, out_desired,
        out_commanded, out_applied, out_disturbance, out_adaptation, out_status, out_recorded, out_counts,
    )  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy")
def _lanes(
    rate, project, gains, layout, cstates, n_int, acceleration, plants, deadzones, ys, n_log, log_period,
    references, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, rtol, atol, max_step,
    first_step, method, max_position_error, max_desired_torque, out_position, out_velocity, out_desired,
    out_commanded, out_applied, out_disturbance, out_adaptation, out_status, out_recorded, out_counts,
):  # fmt: skip  # pragma: no cover - compiled
    """The whole run of every member of the lane (see the module's docstring); ``acceleration`` None
    for the paper's arm's own step (see :func:`rafnn_cli.sim.continuous._rhs`), n the torque limits' width."""
    n = torque_limit.shape[1]
    lanes, size = ys.shape
    base = 2 * n + n_int
    outputs = (out_desired, out_commanded, out_applied, out_disturbance)  # the period means
    stages = np.empty((lanes, 7, size))  # per member: f at the step's start (0) and end (6), the stages
    work = np.empty((lanes, 8, size))
    y_new = np.empty((lanes, size))
    scratch = np.empty((lanes, SCRATCH_PER_JOINT * n + n_int))
    adaptation = np.empty((lanes, out_adaptation.shape[2]))
    rows = (2 + N_TORQUE_INTEGRALS) * n  # continuous.jacobian_rows(n)
    jacobian = np.zeros((lanes, rows, 2 * n))
    jacobian_t = np.zeros((lanes, rows))
    error = np.zeros(lanes)  # the members' scaled errors of the last attempt
    exponent = _EXPONENT if method == METHOD_DOPRI5 else 1.0 / 3.0
    pi_beta = _PI_BETA if method == METHOD_DOPRI5 else 0.0
    for m in range(lanes):
        out_status[m] = STATUS_RUNNING
        out_recorded[m] = 0
        out_counts[m, :] = 0.0
        out_counts[m, C_MIN_STEP] = math.inf
    active = lanes
    t = 0.0
    h = first_step
    error_old = 1.0e-4
    rejected_last = False
    jacobian_age = -1.0
    for sample in range(n_log):
        if active == 0:
            break
        t = sample * log_period
        t_end = (sample + 1) * log_period
        for m in range(lanes):
            if out_status[m] != STATUS_RUNNING:
                continue
            row = sample if noise_rows[m] > 0 else -1
            status, used = _open_log_period(
                rate, gains[m], layout, cstates[m], n_int, acceleration, plants[m], deadzones[m], t, ys[m],
                stages[m, 0], references[m], tables[m, : table_rows[m]], noise[m, : noise_rows[m]], row,
                encoder_resolution[m], torque_limit[m], scratch[m], adaptation[m], sample, out_position[m],
                out_velocity[m], out_adaptation[m], max_position_error[m], max_desired_torque[m],
                sample == 0 or noise_rows[m] > 0,
            )  # fmt: skip
            out_counts[m, C_EVALUATIONS] += used
            out_recorded[m] = sample + 1
            if status != STATUS_COMPLETED:
                _stop(m, status, t, sample, t - sample * log_period, ys[m], stages[m, 0], base, outputs,
                      out_status, out_counts)  # fmt: skip
                active -= 1
        while active > 0 and t < t_end:
            step, last, too_small = _step_to_try(t, h, max_step, t_end, log_period)
            if too_small:  # after an accepted step that was itself near the clock's resolution
                for m in range(lanes):
                    if out_status[m] == STATUS_RUNNING:
                        code = STATUS_NON_FINITE if not math.isfinite(error[m]) else STATUS_STEP_TOO_SMALL
                        _stop(m, code, t, sample, t - sample * log_period, ys[m], stages[m, 0], base, outputs,
                              out_status, out_counts)  # fmt: skip
                active = 0
                break
            t_next = t_end if last else t + step
            refresh = jacobian_age < 0 or jacobian_age >= JACOBIAN_REUSE or rejected_last
            for m in range(lanes):
                if out_status[m] != STATUS_RUNNING:
                    continue
                row = sample if noise_rows[m] > 0 else -1
                error[m], fault, used = _attempt(
                    method, rate, gains[m], layout, cstates[m], n_int, acceleration, plants[m], deadzones[m], t, step,
                    t_next, ys[m], stages[m], y_new[m], work[m], references[m], tables[m, : table_rows[m]],
                    noise[m, : noise_rows[m]], row, encoder_resolution[m], torque_limit[m], scratch[m], adaptation[m],
                    atol, rtol, jacobian[m], jacobian_t[m], refresh,
                )  # fmt: skip
                out_counts[m, C_EVALUATIONS] += used
                if fault != 0:
                    _stop(m, 4, t, sample, t - sample * log_period, ys[m], stages[m, 0], base, outputs,
                          out_status, out_counts)  # fmt: skip
                    active -= 1
            if method != METHOD_DOPRI5 and refresh:
                jacobian_age = 0
            if active == 0:
                break
            # judge the attempt over the active members; a rejection that would leave a step too
            # small stops the members that rejected it, and the attempt is judged over the others
            accept = False
            lane_error = 0.0
            while active > 0:
                lane_error, non_finite = _lane_error(error, out_status)
                if not non_finite and lane_error <= 1.0:
                    accept = True
                    break
                h_next = _rejected_step(step, lane_error, non_finite, exponent)
                if not _step_to_try(t, h_next, max_step, t_end, log_period)[2]:
                    h = h_next
                    break
                for m in range(lanes):
                    if out_status[m] == STATUS_RUNNING and not error[m] <= 1.0:
                        out_counts[m, C_REJECTED] += 1  # the rejection its single run counts
                        code = STATUS_NON_FINITE if not math.isfinite(error[m]) else STATUS_STEP_TOO_SMALL
                        _stop(m, code, t, sample, t - sample * log_period, ys[m], stages[m, 0], base, outputs,
                              out_status, out_counts)  # fmt: skip
                        active -= 1
            if not accept:
                rejected_last = True
                for m in range(lanes):
                    if out_status[m] == STATUS_RUNNING:
                        out_counts[m, C_REJECTED] += 1
                continue
            h_new = _accepted_step(step, lane_error, error_old, rejected_last, exponent, pi_beta)
            error_old = max(lane_error, 1.0e-4)
            rejected_last = False
            jacobian_age += 1
            t = t_next
            for m in range(lanes):
                if out_status[m] != STATUS_RUNNING:
                    continue
                out_counts[m, C_ACCEPTED] += 1
                out_counts[m, C_MIN_STEP] = min(out_counts[m, C_MIN_STEP], step)
                out_counts[m, C_LARGEST_ERROR] = max(out_counts[m, C_LARGEST_ERROR], error[m])
                row = sample if noise_rows[m] > 0 else -1
                status, used = _take_step(
                    rate, project, gains[m], layout, cstates[m], n_int, acceleration, plants[m], deadzones[m], t,
                    ys[m], y_new[m], stages[m, 0], stages[m, 6], references[m], tables[m, : table_rows[m]],
                    noise[m, : noise_rows[m]], row, encoder_resolution[m], torque_limit[m], scratch[m], adaptation[m],
                    max_position_error[m], max_desired_torque[m],
                )  # fmt: skip
                out_counts[m, C_EVALUATIONS] += used
                if status != STATUS_COMPLETED:
                    _stop(m, status, t, sample, t - sample * log_period, ys[m], stages[m, 0], base, outputs,
                          out_status, out_counts)  # fmt: skip
                    active -= 1
            h = h_new if not last else max(h_new, h)
        for m in range(lanes):
            if out_status[m] == STATUS_RUNNING:
                _record_means(sample, t - sample * log_period, ys[m], stages[m, 0], base, out_desired[m],
                              out_commanded[m], out_applied[m], out_disturbance[m])  # fmt: skip
    for m in range(lanes):
        if out_status[m] == STATUS_RUNNING:
            out_status[m] = STATUS_COMPLETED


# --------------------------------------------------------------------------- lanes from Python

LANE = 1
"""Members per lane of :func:`simulate_lockstep` by default: one, i.e. each member its own steps,
the lanes in threads. A shared step is the smallest any member needs, and a member's step costs
the same inside a lane as alone (its rate is its own call), so wider lanes take more evaluations
per member and more time (``benchmarks/lockstep.py``; the numbers are in docs/controllers.md,
"Populations of continuous runs in lanes")."""


@dataclass(frozen=True)
class LaneRuns:
    """What a lane recorded, per member: status code, samples recorded, counts (:data:`COUNTS`
    columns, see ``C_*``) and the log's arrays (member, samples, columns)."""

    status: np.ndarray
    recorded: np.ndarray
    counts: np.ndarray
    outputs: dict[str, np.ndarray]


_LANE_OUTPUTS = ("position", "velocity", "desired", "commanded", "applied", "disturbance", "adaptation")


def lane_key(config: BatchConfig) -> tuple:
    """What the members of one lane share: the controller's kernels and sizes, the samples, the
    log period and the integrator's settings."""
    kernel, spec = config.controller, config.spec
    tolerances = spec.tolerances
    return (
        id(kernel.rate),
        id(kernel.project),
        kernel.layout.tobytes(),
        kernel.gains.shape,
        kernel.initial_state.shape,
        int(kernel.n_integrated),
        len(kernel.adaptation_names),
        spec.n_samples,
        spec.log_period,
        len(spec.joint_names),
        type(spec.arm),  # one plant kind (its compiled step) per lane
        tolerances.rtol,
        tolerances.atol,
        tolerances.max_step,
        tolerances.initial_step,
        tolerances.method,
    )


def lane_kernel_for(plant: Plant, generic: bool = False) -> tuple[Any, tuple[Any, ...]]:
    """The lane kernel for the members' plant kind and the leading plant arguments it takes: the
    paper's arm on its fast path (:func:`lane_kernel`) unless ``generic``, any other plant through
    :func:`plant_lane_kernel` (``acceleration`` first). The same numbers either way."""
    ready(plant.acceleration)  # compiled before a kernel that calls it
    if plant.acceleration is paper_arm_acceleration and not generic:
        return ready(lane_kernel), ()
    return ready(plant_lane_kernel), (plant.acceleration,)


def simulate_lane(configs: Sequence[BatchConfig], generic: bool = False) -> LaneRuns:
    """Run ``configs`` (continuous, one :func:`lane_key`) as one lane: each member's inputs as
    :func:`rafnn_cli.sim.loop.run_closed_loop` builds them (its noise drawn for the whole run);
    ``generic`` runs the paper's arm through the kernel for any plant (same numbers)."""
    first = configs[0]
    spec0, kernel0 = first.spec, first.controller
    if any(not c.spec.continuous for c in configs) or len({lane_key(c) for c in configs}) != 1:
        raise ValueError("a lane holds continuous runs of one lane_key")
    n, n_log, n_int = len(spec0.joint_names), spec0.n_samples, int(kernel0.n_integrated)
    size = len(configs)
    width = 2 * n + n_int + N_TORQUE_INTEGRALS * n
    ys = np.zeros((size, width))
    states = np.stack([c.controller.initial_state for c in configs])
    for m, config in enumerate(configs):
        ys[m, :n] = config.spec.initial_position
        ys[m, n : 2 * n] = config.spec.initial_velocity
        ys[m, 2 * n : 2 * n + n_int] = states[m, :n_int]
    tables = [disturbance_table(c.spec.disturbances, n) for c in configs]
    stacked_tables = np.zeros((size, max(1, max(t.shape[0] for t in tables)), n + 3))
    for m, table in enumerate(tables):
        stacked_tables[m, : table.shape[0]] = table
    streams = [_NoiseStreams(c.spec.sensor, n, c.seed) for c in configs]
    noise = np.zeros((size, n_log if any(s.on for s in streams) else 0, 2 * n))
    for m, stream in enumerate(streams):
        if stream.on:
            noise[m] = stream.draw(n_log)
    outputs = {name: np.zeros((size, n_log, n)) for name in _LANE_OUTPUTS[:-1]}
    outputs["adaptation"] = np.zeros((size, n_log, len(kernel0.adaptation_names)))
    status = np.zeros(size, dtype=np.int64)
    recorded = np.zeros(size, dtype=np.int64)
    counts = np.zeros((size, COUNTS))
    tolerances = spec0.tolerances
    plants = [plant_of(c.spec.arm) for c in configs]
    kernel, plant_leading = lane_kernel_for(plants[0], generic)
    kernel(
        kernel0.rate,
        kernel0.project,
        np.stack([c.controller.gains for c in configs]),
        kernel0.layout,
        states,
        n_int,
        *plant_leading,
        np.stack([plant.model for plant in plants]),
        np.stack([np.stack([plant.deadzone_right, plant.deadzone_left]) for plant in plants]).astype(np.float64),
        ys,
        n_log,
        float(spec0.log_period),
        stacked_reference_tables([c.spec.reference for c in configs]),
        stacked_tables,
        np.array([t.shape[0] for t in tables], dtype=np.int64),
        noise,
        np.array([n_log if s.on else 0 for s in streams], dtype=np.int64),
        np.array([c.spec.sensor.encoder_resolution for c in configs], dtype=np.float64),
        np.array([c.spec.torque_limit for c in configs], dtype=np.float64).reshape(size, n),
        float(tolerances.rtol),
        float(tolerances.atol),
        float(tolerances.max_step),
        float(min(tolerances.max_step, tolerances.initial_step)),
        METHODS[tolerances.method],
        np.array([c.spec.max_position_error for c in configs], dtype=np.float64),
        np.array([c.spec.max_desired_torque for c in configs], dtype=np.float64),
        *(outputs[name] for name in _LANE_OUTPUTS),
        status,
        recorded,
        counts,
    )
    return LaneRuns(status, recorded, counts, outputs)


@dataclass(frozen=True)
class LockstepResult:
    """Per configuration: status code (0 completed), samples recorded, failure time [s] (NaN for a
    completed run), the summary numbers (:data:`rafnn_cli.sim.batch.SUMMARY_NAMES`, over the samples
    recorded), the applied torques of the steady window and the tracking error q_d − q from
    ``Windows.error_first`` on (None when the run did not complete; the error also when it was
    not asked for), and the counts (:data:`COUNTS` columns)."""

    status: np.ndarray
    recorded: np.ndarray
    failure_time: np.ndarray
    summary: np.ndarray
    steady_torque: list[np.ndarray | None]
    counts: np.ndarray
    error: list[np.ndarray | None]


def lanes_of(configs: Sequence[BatchConfig], windows: Sequence[Windows], lane: int) -> list[list[int]]:
    """The lanes: configurations of one :func:`lane_key` and one ``Windows``, in the order given,
    ``lane`` at a time. Which members share a lane depends on the list alone, never on threads."""
    groups: dict[tuple, list[int]] = {}
    for index, config in enumerate(configs):
        groups.setdefault((lane_key(config), windows[index]), []).append(index)
    return [members[i : i + lane] for members in groups.values() for i in range(0, len(members), lane)]


def simulate_lockstep(
    configs: Sequence[BatchConfig],
    windows: Sequence[Windows] | Windows,
    *,
    jobs: int | None = None,
    lane: int = LANE,
) -> LockstepResult:
    """Run every continuous configuration in lanes of ``lane`` members (:func:`lanes_of`), the lanes
    in ``jobs`` threads, and summarise each as :func:`rafnn_cli.sim.batch.simulate_batch` does.

    Deterministic: the numbers depend on the configurations and ``lane``, not on ``jobs``. A member's
    numbers agree with its single run's to the integrator's tolerance (its steps are its lane's).
    """
    count = len(configs)
    per_config = [windows] * count if isinstance(windows, Windows) else list(windows)
    if len(per_config) != count:
        raise ValueError("one Windows per configuration (or one for all)")
    if lane < 1:
        raise ValueError("lane must be >= 1")
    status = np.zeros(count, dtype=np.int64)
    recorded = np.zeros(count, dtype=np.int64)
    failure_time = np.full(count, np.nan)
    summary = np.full((count, len(SUMMARY_NAMES)), np.nan)
    counts = np.zeros((count, COUNTS))
    steady: list[np.ndarray | None] = [None] * count
    error: list[np.ndarray | None] = [None] * count

    def work(members: list[int]) -> None:
        runs = simulate_lane([configs[i] for i in members])
        spec = configs[members[0]].spec
        time = np.ascontiguousarray(spec.sample_times(0, spec.n_samples))
        window = per_config[members[0]]
        limits = np.array([window.window_first, *window.before, *window.after], dtype=np.int64)
        for row, index in enumerate(members):
            code, got = int(runs.status[row]), int(runs.recorded[row])
            status[index], recorded[index] = code, got
            counts[index] = runs.counts[row]
            if code != STATUS_COMPLETED:
                failure_time[index] = runs.counts[row, C_FAILURE_TIME]
            ref_position = np.ascontiguousarray(sample_reference(configs[index].spec.reference, time)[0])
            _summarise(
                ref_position, runs.outputs["position"][row], runs.outputs["applied"][row],
                runs.outputs["desired"][row], got, limits, float(window.threshold), time, summary[index],
            )  # fmt: skip
            if code == STATUS_COMPLETED:
                steady[index] = runs.outputs["applied"][row, window.window_first :]
                if window.error_first is not None:
                    first = window.error_first
                    error[index] = ref_position[first:] - runs.outputs["position"][row, first:]

    chunks = lanes_of(configs, per_config, lane)
    workers = max(1, min(jobs or os.cpu_count() or 1, len(chunks)))
    if workers == 1:
        for chunk in chunks:
            work(chunk)
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for future in [pool.submit(work, chunk) for chunk in chunks]:
                future.result()
    return LockstepResult(status, recorded, failure_time, summary, steady, counts, error)
