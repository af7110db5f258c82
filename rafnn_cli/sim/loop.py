"""The closed loop in two time models, logged at a rate of its own.

*Sampled* (a rig): :func:`sampled_chunk` runs the controller's ``step`` every control period
with a zero-order hold on its output. Per control period ``k`` (``t_k = k / rate``):

1. the sensor model measures the true state (q, qd) at ``t_k`` (additive Gaussian noise drawn
   from the seed, then encoder quantisation of the position);
2. the controller computes tau_d and u from the measurement and the reference at ``t_k``;
3. u is clipped to the actuator's torque limit and passed through the dead zone (7)-(8):
   tau = D(sat(u)), held constant over the period;
4. the plant (1) is integrated over the period with ``substeps`` classic RK4 steps, the
   external torques (tau0, d_e) evaluated at each RK4 stage time.

*Continuous* (the paper's simulation): :func:`rafnn_cli.sim.continuous.continuous_chunk`
integrates the plant and the controller's state as one ODE, no hold: the controller's ``rate`` gives d(state)/dt and the
torques at every stage of a Dormand-Prince 5(4) pair with a PI step-size controller (Hairer,
Norsett & Wanner, *Solving ODEs I*, II.4 and IV.2: the DOPRI5 coefficients and step control).
The controller's ``project`` applies the law's constraints after every accepted step. The
torque limit, the dead zone, friction and the external torques stay in the plant, as sampled.
Sensor noise, when on, is one draw per log period, held over it (steps end on log instants).

*Logging* (both models) at the case's log rate: the state and the reference are sampled at each
log instant ``t_L = L / log_rate``; the torques (desired, commanded, applied, disturbance) are
their mean over the log period [t_L, t_L+1) -- the average of the held values (sampled), the
integral of the torque carried as extra ODE states (continuous), the exact integral of the
disturbance sines (sampled); the adaptation values are the controller's at t_L. A sampled loop
logs at most once per control period; its log period is a whole number of control periods.

The run stops early, and says why, when a value stops being finite, the tracking error or
the controller's demand exceeds the case's bounds, the controller reports a fault, or the
integrator's step falls below its minimum. The last log sample then holds the means over the
part of its period that was run.

Memory does not grow with the control rate, and :func:`iter_run_chunks` makes it bounded in
the duration too: it yields the run a chunk of log samples at a time, the reference and the
noise drawn per chunk. The numbers do not depend on the chunk size (the noise streams are
drawn in order, the integrator's state carries over). This module is pure numerics.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.base import STEP_FUNCTION_TYPE, ControllerKernel
from rafnn_cli.errors import InputError
from rafnn_cli.sim import arm
from rafnn_cli.sim.continuous import (
    K_TIME,
    METHODS,
    N_TORQUE_INTEGRALS,
    continuous_chunk,
    initial_carry,
    step_counts,
)
from rafnn_cli.sim.signals import (
    disturbance_table,
    external_torque,
    external_torque_mean,
    sample_sine_reference,
    sine_at,
    sine_table,
)
from rafnn_cli.sim.specs import (
    STATUS_COMPLETED,
    STATUS_TEXT,
    Run,
    SensorModel,
    SimulationSpec,
)
from rafnn_cli.sim.specs import Disturbance as Disturbance  # re-exported: callers use loop.Disturbance
from rafnn_cli.sim.specs import SineReference as SineReference  # re-exported: callers use loop.SineReference

# --------------------------------------------------------------------------- sampled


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


_V = types.float64[::1]
_M = types.float64[:, ::1]
_I = types.int64
_F = types.float64
_SAMPLED_SIGNATURE = types.UniTuple(types.int64, 3)(
    STEP_FUNCTION_TYPE,  # controller step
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
    _M,  # out position (log samples, n)
    _M,  # out velocity
    _M,  # out desired (period mean)
    _M,  # out commanded (period mean)
    _M,  # out applied (period mean)
    _M,  # out disturbance (period mean)
    _M,  # out adaptation (at the log instant)
)


@njit(_SAMPLED_SIGNATURE, cache=True, error_model="numpy")
def sampled_chunk(
    step,
    gains,
    layout,
    state,
    plant,
    q,
    qd,
    start_index,
    n_log,
    decimation,
    reference,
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
    """``n_log`` log samples of ``decimation`` control periods each, from period ``start_index``.

    (q, qd) and the controller state end as the final state. Returns (status, log samples
    recorded, index of the last control period run).
    """
    n = q.shape[0]
    with_noise = noise.shape[0] > 0
    q_meas = np.empty(n)
    qd_meas = np.empty(n)
    desired = np.empty(n)
    commanded = np.empty(n)
    applied = np.empty(n)
    adaptation = np.empty(out_adaptation.shape[1])
    q_ref = np.empty(n)
    qd_ref = np.empty(n)
    qdd_ref = np.empty(n)
    index = start_index
    for sample in range(n_log):
        for j in range(n):
            out_position[sample, j] = q[j]
            out_velocity[sample, j] = qd[j]
        for sub in range(decimation):
            local = sample * decimation + sub
            index = start_index + local
            t = index * period
            for j in range(n):
                q_ref[j], qd_ref[j], qdd_ref[j] = sine_at(t, reference, j)
                q_meas[j] = q[j]
                qd_meas[j] = qd[j]
                if with_noise:
                    q_meas[j] += noise[local, j]
                    qd_meas[j] += noise[local, n + j]
                if encoder_resolution > 0.0:
                    q_meas[j] = encoder_resolution * math.floor(q_meas[j] / encoder_resolution + 0.5)
            fault = step(
                t, period, q_meas, qd_meas, q_ref, qd_ref, qdd_ref, gains, layout, state, desired, commanded, adaptation
            )
            status = 0
            for j in range(n):
                u = min(max(commanded[j], -torque_limit[j]), torque_limit[j])
                applied[j] = arm.dead_zone(u, plant[arm.P_DEADZONE_RIGHT + j], plant[arm.P_DEADZONE_LEFT + j])
                if sub == 0:  # sums of the held values over the log period
                    out_desired[sample, j] = desired[j]
                    out_commanded[sample, j] = commanded[j]
                    out_applied[sample, j] = applied[j]
                else:
                    out_desired[sample, j] += desired[j]
                    out_commanded[sample, j] += commanded[j]
                    out_applied[sample, j] += applied[j]
                if not (math.isfinite(desired[j]) and math.isfinite(commanded[j])):
                    status = 1
                elif abs(desired[j]) > max_desired_torque and status == 0:
                    status = 3
                if abs(q_ref[j] - q[j]) > max_position_error and status == 0:
                    status = 2
            if sub == 0:
                for i in range(adaptation.shape[0]):
                    out_adaptation[sample, i] = adaptation[i]
            if fault != 0:
                status = 4
            if status == 0:
                rk4_period(q, qd, applied, t, period, substeps, plant, disturbance_table)
                for j in range(n):
                    if not (math.isfinite(q[j]) and math.isfinite(qd[j])):
                        status = 1
            if status != 0 or sub == decimation - 1:
                periods = sub + 1
                begin = (start_index + sample * decimation) * period
                e1, e2, e3 = external_torque_mean(begin, (index + 1) * period, disturbance_table)
                out_disturbance[sample, 0], out_disturbance[sample, 1], out_disturbance[sample, 2] = e1, e2, e3
                if periods > 1:
                    for j in range(n):
                        out_desired[sample, j] /= periods
                        out_commanded[sample, j] /= periods
                        out_applied[sample, j] /= periods
            if status != 0:
                return status, sample + 1, index
    return 0, n_log, index


# --------------------------------------------------------------------------- runs


def _normal_rows(generator: np.random.Generator | None, std: float, rows: int, n_joints: int) -> np.ndarray:
    if generator is None:
        return np.zeros((rows, n_joints))
    return generator.normal(0.0, std, (rows, n_joints))


class _NoiseStreams:
    """The sensor noise, drawn in order from two streams of ``seed`` (position, velocity).

    Drawn a chunk at a time; the values do not depend on the chunk size. The position stream
    is ``default_rng(seed)`` (as before logs had a rate of their own), the velocity stream
    ``default_rng([seed, 1])``.
    """

    def __init__(self, sensor: SensorModel, n_joints: int, seed: int) -> None:
        self.n_joints = n_joints
        self.on = sensor.position_noise > 0.0 or sensor.velocity_noise > 0.0
        self.sensor = sensor
        self.position = np.random.default_rng(seed) if self.on else None
        self.velocity = np.random.default_rng([seed, 1]) if self.on else None

    def draw(self, rows: int) -> np.ndarray:
        """The next ``rows`` rows (rows, 2 n), or an empty (0, 2 n) array when the sensor is noiseless."""
        if not self.on:
            return np.zeros((0, 2 * self.n_joints))
        noise = np.empty((rows, 2 * self.n_joints))
        noise[:, : self.n_joints] = _normal_rows(self.position, self.sensor.position_noise, rows, self.n_joints)
        noise[:, self.n_joints :] = _normal_rows(self.velocity, self.sensor.velocity_noise, rows, self.n_joints)
        return noise


CONTROL_PERIODS_PER_CALL = 1 << 16  # bounds the noise drawn at once in a sampled run


_METHOD_TEXT = {
    "dopri5": "Dormand-Prince 5(4), PI step-size control",
    "rosenbrock23": "Rosenbrock 2(3) W-method (ode23s), plant-block Jacobian by differences",
    "ros34pw2": "Rosenbrock W-method ROS34PW2, order 3(2), plant-block Jacobian by differences",
}


class _Engine:
    """One run's state between chunks: the plant, the controller, the noise streams, the status."""

    def __init__(self, spec: SimulationSpec, controller: ControllerKernel, seed: int) -> None:
        n_joints = len(spec.joint_names)
        if spec.continuous and not controller.continuous:
            raise InputError("--rate", "continuous: this controller has no continuous form")
        self.spec = spec
        self.controller = controller
        self.n_joints = n_joints
        self.n_samples = spec.n_samples
        self.done = 0
        self.status = STATUS_COMPLETED
        self.failure_time: float | None = None
        self.state = controller.initial_state.copy()
        self.plant = arm.plant_vector(spec.arm)
        self.reference = sine_table(spec.reference)
        self.table = disturbance_table(spec.disturbances, n_joints)
        self.noise = _NoiseStreams(spec.sensor, n_joints, seed)
        self.torque_limit = np.asarray(spec.torque_limit, dtype=np.float64)
        q0 = np.asarray(spec.initial_position, dtype=np.float64)
        qd0 = np.asarray(spec.initial_velocity, dtype=np.float64)
        if spec.continuous:
            n_int = controller.n_integrated
            self.y = np.zeros(2 * n_joints + n_int + N_TORQUE_INTEGRALS * n_joints)
            self.y[:n_joints], self.y[n_joints : 2 * n_joints] = q0, qd0
            self.y[2 * n_joints : 2 * n_joints + n_int] = self.state[:n_int]
            self.carry = initial_carry(min(spec.tolerances.max_step, spec.tolerances.initial_step))
        else:
            self.q, self.qd = q0.copy(), qd0.copy()
            self.decimation = spec.log_decimation
            self.last_index = -1

    @property
    def finished(self) -> bool:
        return self.status != STATUS_COMPLETED or self.done >= self.n_samples

    def advance(self, samples: int) -> Run:
        """The next ``samples`` log samples (fewer at the end or on failure) as a Run of their own."""
        begin = self.done
        count = max(0, min(samples, self.n_samples - begin))
        n, width = self.n_joints, len(self.controller.adaptation_names)
        outputs = [np.empty((count, n)) for _ in range(6)]
        adaptation = np.empty((count, width))
        recorded = 0
        if count and self.status == STATUS_COMPLETED:
            per_call = count if self.spec.continuous else max(1, CONTROL_PERIODS_PER_CALL // self.decimation)
            while recorded < count and self.status == STATUS_COMPLETED:
                size = min(per_call, count - recorded)
                window = slice(recorded, recorded + size)
                status, got = self._call(begin + recorded, size, [a[window] for a in outputs], adaptation[window])
                recorded += got
                self.status = status
        self.done = begin + recorded
        keep = slice(0, recorded)
        time = self.spec.sample_times(begin, recorded)
        reference = sample_sine_reference(self.spec.reference, time)
        failed = self.status != STATUS_COMPLETED
        position, velocity, desired, commanded, applied, disturbance = (a[keep] for a in outputs)
        return Run(
            time=time,
            position=position,
            velocity=velocity,
            ref_position=reference[0],
            ref_velocity=reference[1],
            ref_acceleration=reference[2],
            desired=desired,
            commanded=commanded,
            applied=applied,
            disturbance=disturbance,
            adaptation=adaptation[keep],
            adaptation_names=self.controller.adaptation_names,
            joint_names=self.spec.joint_names,
            status="diverged" if failed else "completed",
            failure=STATUS_TEXT[self.status] if failed else None,
            failure_time=self.failure_time if failed else None,
            integration=self.integration(),
        )

    def _call(self, first: int, size: int, outputs: list[np.ndarray], adaptation: np.ndarray) -> tuple[int, int]:
        spec = self.spec
        kernel = self.controller
        if spec.continuous:
            tolerances = spec.tolerances
            status, got = continuous_chunk(
                kernel.rate,
                kernel.project,
                kernel.gains,
                kernel.layout,
                self.state,
                int(kernel.n_integrated),
                self.plant,
                self.y,
                self.carry,
                first,
                size,
                float(spec.log_period),
                self.reference,
                self.table,
                self.noise.draw(size),
                float(spec.sensor.encoder_resolution),
                self.torque_limit,
                float(tolerances.rtol),
                float(tolerances.atol),
                float(tolerances.max_step),
                METHODS[tolerances.method],
                float(spec.max_position_error),
                float(spec.max_desired_torque),
                *outputs,
                adaptation,
            )
            if status != STATUS_COMPLETED:
                self.failure_time = float(self.carry[K_TIME])
            return status, got
        decimation = self.decimation
        status, got, last_index = sampled_chunk(
            kernel.step,
            kernel.gains,
            kernel.layout,
            self.state,
            self.plant,
            self.q,
            self.qd,
            first * decimation,
            size,
            decimation,
            self.reference,
            self.table,
            self.noise.draw(size * decimation),
            float(spec.sensor.encoder_resolution),
            self.torque_limit,
            float(spec.control_period),
            int(spec.plant_substeps),
            float(spec.max_position_error),
            float(spec.max_desired_torque),
            *outputs,
            adaptation,
        )
        self.last_index = last_index
        if status != STATUS_COMPLETED:
            self.failure_time = float(last_index * spec.control_period)
        return status, got

    def integration(self) -> dict[str, Any]:
        """How the run was integrated, with its step counts so far (for the run's metadata)."""
        spec = self.spec
        if spec.continuous:
            return {
                "time_model": "continuous",
                "method": _METHOD_TEXT[spec.tolerances.method],
                "rtol": spec.tolerances.rtol,
                "atol": spec.tolerances.atol,
                "max_step": spec.tolerances.max_step,
                **step_counts(self.carry),
                "log_rate": spec.log_rate,
            }
        return {
            "time_model": "sampled",
            "method": "zero-order hold, classic RK4 plant",
            "control_rate": spec.control_rate,
            "plant_substeps": spec.plant_substeps,
            "control_periods": int(self.last_index + 1),
            "log_rate": spec.effective_log_rate,
        }


def iter_run_chunks(
    spec: SimulationSpec, controller: ControllerKernel, seed: int = 0, chunk_samples: int = 1000
) -> Iterator[Run]:
    """The run of ``spec`` as consecutive, non-cumulative chunks of at most ``chunk_samples`` log samples.

    Each chunk holds only its own samples (its own arrays); the last one carries the final
    status (a failure ends the iteration) and the integration counts of the whole run. Memory
    is bounded by the chunk size, not the duration or the control rate. The numbers do not
    depend on ``chunk_samples``.
    """
    if chunk_samples < 1:
        raise ValueError("chunk_samples must be >= 1")
    engine = _Engine(spec, controller, seed)
    while True:
        yield engine.advance(chunk_samples)
        if engine.finished:
            return


class _Accumulator:
    """A whole run's arrays, filled chunk by chunk (log-rate sized)."""

    FIELDS = (
        "position",
        "velocity",
        "ref_position",
        "ref_velocity",
        "ref_acceleration",
        "desired",
        "commanded",
        "applied",
        "disturbance",
    )

    def __init__(self, spec: SimulationSpec, controller: ControllerKernel) -> None:
        total, n = spec.n_samples, len(spec.joint_names)
        self.time = np.empty(total)
        self.arrays = {name: np.empty((total, n)) for name in self.FIELDS}
        self.adaptation = np.empty((total, len(controller.adaptation_names)))
        self.filled = 0

    def add(self, chunk: Run) -> Run:
        """Append ``chunk``; return the run so far (views, valid until the next ``add``)."""
        window = slice(self.filled, self.filled + len(chunk.time))
        self.time[window] = chunk.time
        for name in self.FIELDS:
            self.arrays[name][window] = getattr(chunk, name)
        self.adaptation[window] = chunk.adaptation
        self.filled = window.stop
        keep = slice(0, self.filled)
        return Run(
            time=self.time[keep],
            **{name: array[keep] for name, array in self.arrays.items()},
            adaptation=self.adaptation[keep],
            adaptation_names=chunk.adaptation_names,
            joint_names=chunk.joint_names,
            status=chunk.status,
            failure=chunk.failure,
            failure_time=chunk.failure_time,
            integration=chunk.integration,
        )


def run_closed_loop(spec: SimulationSpec, controller: ControllerKernel, seed: int = 0) -> Run:
    """Simulate ``spec`` under ``controller``; deterministic for a given ``seed``."""
    accumulator = _Accumulator(spec, controller)
    run = None
    for chunk in iter_run_chunks(spec, controller, seed, chunk_samples=max(1, spec.n_samples)):
        run = accumulator.add(chunk)
    assert run is not None
    return run


def run_in_segments(
    spec: SimulationSpec, controller: ControllerKernel, seed: int = 0, segment: float = 1.0
) -> Iterator[Run]:
    """The same run as :func:`run_closed_loop`, yielded after every ``segment`` seconds.

    Each yielded :class:`Run` holds everything so far (its arrays are views, valid until the
    next segment). The last one is the complete run; stop iterating to abandon the rest (e.g.
    a pruned tuning trial). The numbers equal :func:`run_closed_loop`'s exactly.
    """
    accumulator = _Accumulator(spec, controller)
    per_segment = max(1, round(segment * spec.effective_log_rate))
    for chunk in iter_run_chunks(spec, controller, seed, chunk_samples=per_segment):
        yield accumulator.add(chunk)
