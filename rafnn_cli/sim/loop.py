"""The closed loop: a sampled controller with zero-order hold driving the RK4-integrated arm.

One compiled kernel, :func:`closed_loop`, runs a whole simulation. The controller's ``step`` is
passed in as a first-class function (see ``controllers/base.py``), so the same cached machine
code serves every controller. Per control period ``k`` (``t_k = k / rate``):

1. the true state (q, qd) at ``t_k`` is recorded;
2. the sensor model measures it (additive Gaussian noise drawn in advance from the seed,
   then encoder quantisation of the position);
3. the controller computes tau_d and u from the measurement and the reference at ``t_k``;
4. u is clipped to the actuator's torque limit and passed through the dead zone (7)-(8):
   tau = D(sat(u)), held constant over the period (zero-order hold);
5. the plant (1) is integrated over the period with ``substeps`` classic RK4 steps, the
   external torques (tau0, d_e) evaluated at each RK4 stage time.

The run stops early, and says why, when a value stops being finite, the tracking error or
the controller's demand exceeds the case's bounds, or the controller reports a fault.

This module is pure numerics: arrays and dataclasses in, a :class:`Run` out.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.base import STEP_FUNCTION_TYPE, ControllerKernel
from rafnn_cli.sim import arm
from rafnn_cli.sim.specs import (
    STATUS_COMPLETED,
    STATUS_TEXT,
    Disturbance,
    Run,
    SensorModel,
    SimulationSpec,
    SineReference,
)


@njit(cache=True, error_model="numpy")
def _sample_sines(time, amplitude, omega, phase, offset, position, velocity, acceleration):  # pragma: no cover
    """offset + A sin(omega t + phase) and its two derivatives, per sample and joint."""
    for k in range(time.shape[0]):
        for j in range(amplitude.shape[0]):
            angle = omega[j] * time[k] + phase[j]
            sine = amplitude[j] * math.sin(angle)
            position[k, j] = offset[j] + sine
            velocity[k, j] = amplitude[j] * omega[j] * math.cos(angle)
            acceleration[k, j] = -omega[j] * omega[j] * sine


def sample_sine_reference(reference: SineReference, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at ``time`` (n,), each (n, joints)."""
    n_samples, n_joints = len(time), len(reference.amplitude)
    position, velocity, acceleration = (np.empty((n_samples, n_joints)) for _ in range(3))
    _sample_sines(
        np.ascontiguousarray(time, dtype=np.float64),
        np.asarray(reference.amplitude, dtype=np.float64),
        2.0 * np.pi * np.asarray(reference.frequency, dtype=np.float64),
        np.asarray(reference.phase, dtype=np.float64),
        np.asarray(reference.offset, dtype=np.float64),
        position,
        velocity,
        acceleration,
    )
    return position, velocity, acceleration


_V = types.float64[::1]
_M = types.float64[:, ::1]
_LOOP_SIGNATURE = types.UniTuple(types.int64, 2)(
    STEP_FUNCTION_TYPE,  # controller step
    _V,  # controller gains
    types.int64[::1],  # controller layout
    _V,  # controller state (mutated)
    _V,  # plant parameters
    _V,  # joint position, in: initial, out: final (mutated)
    _V,  # joint velocity, in: initial, out: final (mutated)
    types.int64,  # index of the first sample (t = index * period)
    _M,  # reference position (steps, n)
    _M,  # reference velocity
    _M,  # reference acceleration
    _M,  # disturbance table (terms, n + 3): amplitude..., omega, phase, onset
    _M,  # measurement noise (steps, 2n): position noise..., velocity noise...
    types.float64,  # encoder resolution
    _V,  # torque limit (n,)
    types.float64,  # control period
    types.int64,  # plant substeps
    types.float64,  # max position error
    types.float64,  # max desired torque
    _M,  # out position
    _M,  # out velocity
    _M,  # out desired
    _M,  # out commanded
    _M,  # out applied
    _M,  # out disturbance
    _M,  # out adaptation
)


@njit(cache=True, error_model="numpy")
def external_torque(t: float, table: np.ndarray) -> tuple[float, float, float]:
    """The sum of the disturbance terms active at ``t`` on the 3 joints [N m], as scalars.

    ``table`` rows: amplitude per joint (3), angular frequency, phase, onset (see
    :func:`disturbance_table`).
    """
    e1 = e2 = e3 = 0.0
    for row in range(table.shape[0]):
        if t >= table[row, 5]:
            wave = math.sin(table[row, 3] * t + table[row, 4])
            e1 += table[row, 0] * wave
            e2 += table[row, 1] * wave
            e3 += table[row, 2] * wave
    return e1, e2, e3


@njit(cache=True, error_model="numpy")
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
    """Advance (q, qd) of the 3-joint arm in place over ``period`` at constant applied torque.

    ``substeps`` classic RK4 steps; the external torque is evaluated at each step's start,
    middle and end (the RK4 stage times). The stages run in scalars so that the state stays
    in registers.
    """
    h = period / substeps
    half = 0.5 * h
    q1, q2, q3 = q[0], q[1], q[2]
    w1, w2, w3 = qd[0], qd[1], qd[2]
    u1, u2, u3 = applied[0], applied[1], applied[2]
    for sub in range(substeps):
        t = t0 + sub * h
        e1, e2, e3 = external_torque(t, table)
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
        e1, e2, e3 = external_torque(t + h, table)
        f1, f2, f3 = u1 - e1, u2 - e2, u3 - e3
        y1, y2, y3 = w1 + h * c1, w2 + h * c2, w3 + h * c3  # stage-4 velocity
        d1, d2, d3 = arm.acceleration(q1 + h * x1, q2 + h * x2, q3 + h * x3, y1, y2, y3, f1, f2, f3, plant)
        sixth = h / 6.0
        q1 += sixth * (w1 + 2.0 * v1 + 2.0 * x1 + y1)
        q2 += sixth * (w2 + 2.0 * v2 + 2.0 * x2 + y2)
        q3 += sixth * (w3 + 2.0 * v3 + 2.0 * x3 + y3)
        w1 += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        w2 += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        w3 += sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    q[0], q[1], q[2] = q1, q2, q3
    qd[0], qd[1], qd[2] = w1, w2, w3


@njit(_LOOP_SIGNATURE, cache=True, error_model="numpy")
def closed_loop(
    step,
    gains,
    layout,
    state,
    plant,
    q,
    qd,
    start_index,
    ref_position,
    ref_velocity,
    ref_acceleration,
    disturbance_table,
    noise,
    encoder_resolution,
    torque_limit,
    period,
    substeps,
    max_position_error,
    max_desired_torque,
    out_position,
    out_velocity,
    out_desired,
    out_commanded,
    out_applied,
    out_disturbance,
    out_adaptation,
):  # pragma: no cover - compiled; exercised through run_closed_loop
    """Run ``len(ref_position)`` periods from (q, qd) at sample ``start_index``; (q, qd) end as the final state.

    Returns (status, samples recorded). See the module docstring.
    """
    n_steps, n = ref_position.shape
    q_meas = np.empty(n)
    qd_meas = np.empty(n)
    desired = np.empty(n)
    commanded = np.empty(n)
    applied = np.empty(n)
    adaptation = np.empty(out_adaptation.shape[1])
    # this period's reference, copied: passing row views costs more than copying 3 numbers
    q_ref = np.empty(n)
    qd_ref = np.empty(n)
    qdd_ref = np.empty(n)
    for k in range(n_steps):
        t = (start_index + k) * period
        for j in range(n):
            q_ref[j] = ref_position[k, j]
            qd_ref[j] = ref_velocity[k, j]
            qdd_ref[j] = ref_acceleration[k, j]
            out_position[k, j] = q[j]
            out_velocity[k, j] = qd[j]
            q_meas[j] = q[j] + noise[k, j]
            qd_meas[j] = qd[j] + noise[k, n + j]
            if encoder_resolution > 0.0:
                q_meas[j] = encoder_resolution * math.floor(q_meas[j] / encoder_resolution + 0.5)
        fault = step(
            t,
            period,
            q_meas,
            qd_meas,
            q_ref,
            qd_ref,
            qdd_ref,
            gains,
            layout,
            state,
            desired,
            commanded,
            adaptation,
        )
        external = external_torque(t, disturbance_table)
        status = 0
        for j in range(n):
            u = min(max(commanded[j], -torque_limit[j]), torque_limit[j])
            applied[j] = arm.dead_zone(u, plant[arm.P_DEADZONE_RIGHT + j], plant[arm.P_DEADZONE_LEFT + j])
            out_desired[k, j] = desired[j]
            out_commanded[k, j] = commanded[j]
            out_applied[k, j] = applied[j]
            out_disturbance[k, j] = external[j]
            if not (math.isfinite(desired[j]) and math.isfinite(commanded[j])):
                status = 1
            elif abs(desired[j]) > max_desired_torque and status == 0:
                status = 3
            if abs(q_ref[j] - q[j]) > max_position_error and status == 0:
                status = 2
        for i in range(adaptation.shape[0]):
            out_adaptation[k, i] = adaptation[i]
        if fault != 0:
            return 4, k + 1
        if status != 0:
            return status, k + 1
        rk4_period(q, qd, applied, t, period, substeps, plant, disturbance_table)
        for j in range(n):
            if not (math.isfinite(q[j]) and math.isfinite(qd[j])):
                return 1, k + 1
    return 0, n_steps


def disturbance_table(disturbances: tuple[Disturbance, ...], n_joints: int) -> np.ndarray:
    """Pack disturbance terms into the kernel's (terms, n + 3) table."""
    table = np.zeros((len(disturbances), n_joints + 3))
    for row, term in enumerate(disturbances):
        table[row, :n_joints] = term.amplitude
        table[row, n_joints] = term.angular_frequency
        table[row, n_joints + 1] = term.phase
        table[row, n_joints + 2] = term.onset
    return table


def measurement_noise(sensor: SensorModel, n_steps: int, n_joints: int, seed: int) -> np.ndarray:
    """The run's sensor noise, drawn in advance from ``seed``: (steps, 2 n), zeros when off."""
    noise = np.zeros((n_steps, 2 * n_joints))
    if sensor.position_noise > 0.0 or sensor.velocity_noise > 0.0:
        rng = np.random.default_rng(seed)
        noise[:, :n_joints] = rng.normal(0.0, sensor.position_noise, (n_steps, n_joints))
        noise[:, n_joints:] = rng.normal(0.0, sensor.velocity_noise, (n_steps, n_joints))
    return noise


class _LoopBuffers:
    """The arrays of one run: inputs drawn from the spec and seed, outputs filled by the kernel."""

    def __init__(self, spec: SimulationSpec, controller: ControllerKernel, seed: int) -> None:
        n_joints = len(spec.joint_names)
        n_steps = spec.n_steps
        self.spec = spec
        self.controller = controller
        self.time = np.arange(n_steps) * spec.control_period  # the kernel's own t = k * period
        self.reference = [np.ascontiguousarray(a) for a in spec.reference.sample(self.time)]
        # the kernel writes every sample it records; what it does not reach is cut off
        self.outputs = [np.empty((n_steps, n_joints)) for _ in range(6)]
        self.adaptation = np.empty((n_steps, len(controller.adaptation_names)))
        self.state = controller.initial_state.copy()
        self.q = np.asarray(spec.initial_position, dtype=np.float64).copy()
        self.qd = np.asarray(spec.initial_velocity, dtype=np.float64).copy()
        self.plant = arm.plant_vector(spec.arm)
        self.table = disturbance_table(spec.disturbances, n_joints)
        self.noise = measurement_noise(spec.sensor, n_steps, n_joints, seed)
        self.recorded = 0
        self.status = STATUS_COMPLETED

    def advance(self, stop: int) -> None:
        """Run the kernel from the last recorded sample up to sample ``stop`` (exclusive)."""
        begin = self.recorded
        if self.status != STATUS_COMPLETED or begin >= stop:
            return
        window = slice(begin, stop)
        spec = self.spec
        status, recorded = closed_loop(
            self.controller.step,
            self.controller.gains,
            self.controller.layout,
            self.state,
            self.plant,
            self.q,
            self.qd,
            begin,
            *(a[window] for a in self.reference),
            self.table,
            self.noise[window],
            float(spec.sensor.encoder_resolution),
            np.asarray(spec.torque_limit, dtype=np.float64),
            float(spec.control_period),
            int(spec.plant_substeps),
            float(spec.max_position_error),
            float(spec.max_desired_torque),
            *(a[window] for a in self.outputs),
            self.adaptation[window],
        )
        self.recorded = begin + recorded
        self.status = status

    def result(self) -> Run:
        keep = slice(0, self.recorded)
        position, velocity, desired, commanded, applied, disturbance = (a[keep] for a in self.outputs)
        failed = self.status != STATUS_COMPLETED
        return Run(
            time=self.time[keep],
            position=position,
            velocity=velocity,
            ref_position=self.reference[0][keep],
            ref_velocity=self.reference[1][keep],
            ref_acceleration=self.reference[2][keep],
            desired=desired,
            commanded=commanded,
            applied=applied,
            disturbance=disturbance,
            adaptation=self.adaptation[keep],
            adaptation_names=self.controller.adaptation_names,
            joint_names=self.spec.joint_names,
            status="diverged" if failed else "completed",
            failure=STATUS_TEXT[self.status] if failed else None,
            failure_time=float(self.time[self.recorded - 1]) if failed else None,
        )


def run_closed_loop(spec: SimulationSpec, controller: ControllerKernel, seed: int = 0) -> Run:
    """Simulate ``spec`` under ``controller``; deterministic for a given ``seed``."""
    buffers = _LoopBuffers(spec, controller, seed)
    buffers.advance(spec.n_steps)
    return buffers.result()


def run_in_segments(
    spec: SimulationSpec, controller: ControllerKernel, seed: int = 0, segment: float = 1.0
) -> Iterator[Run]:
    """The same run as :func:`run_closed_loop`, yielded after every ``segment`` seconds.

    Each yielded :class:`Run` holds everything so far (its arrays are views, valid until the
    next segment). The last one is the complete run; stop iterating to abandon the rest (e.g.
    a pruned tuning trial). The numbers equal :func:`run_closed_loop`'s exactly.
    """
    buffers = _LoopBuffers(spec, controller, seed)
    per_segment = max(1, round(segment * spec.control_rate))
    for stop in range(per_segment, spec.n_steps + per_segment, per_segment):
        buffers.advance(min(stop, spec.n_steps))
        yield buffers.result()
        if buffers.status != STATUS_COMPLETED:
            return
