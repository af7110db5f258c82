"""The closed loop in two time models, logged at a rate of its own.

*Sampled* (a rig): the controller's ``step`` every control period with a zero-order hold on its
output, the plant integrated by RK4 over each period (``sim/sampled.py`` holds the kernel and
its steps; PID gets its own compiled copy, which calls its step directly; fastmath steps go
through the function pointer, see its docstring).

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

import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np

from rafnn_cli.controllers.base import ControllerKernel
from rafnn_cli.controllers.signatures import ready
from rafnn_cli.errors import InputError
from rafnn_cli.sim import arm
from rafnn_cli.sim.continuous import (
    K_TIME,
    METHODS,
    N_TORQUE_INTEGRALS,
    continuous_kernel,
    initial_carry,
    step_counts,
)
from rafnn_cli.sim.plant import plant_of
from rafnn_cli.sim.sampled import OUTPUTS, chunk_kernel
from rafnn_cli.sim.sampled import rk4_period as rk4_period
from rafnn_cli.sim.signals import disturbance_table as disturbance_table
from rafnn_cli.sim.signals import reference_table
from rafnn_cli.sim.signals import sample_reference as sample_reference
from rafnn_cli.sim.specs import (
    STATUS_COMPLETED,
    STATUS_TEXT,
    ArmParameters,
    Run,
    SensorModel,
    SimulationSpec,
    planar_arm,
)
from rafnn_cli.sim.specs import Disturbance as Disturbance  # re-exported: callers use loop.Disturbance
from rafnn_cli.sim.specs import SineReference as SineReference  # re-exported: callers use loop.SineReference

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


PLANT_PATHS = ("auto", "generic")
"""How a sampled run reaches its plant: ``auto``, the paper's arm by its 3-scalar fast path
(``sim/sampled.py``) and any other robot by the generic loop (``sim/sampled_plant.py``, the plant
contract's ``plant_of``); ``generic``, every robot by the generic loop (tests, benchmarks)."""


class _Engine:
    """One run's state between chunks: the plant, the controller, the noise streams, the status."""

    def __init__(
        self, spec: SimulationSpec, controller: ControllerKernel, seed: int, direct: bool = True, plant: str = "auto"
    ) -> None:
        n_joints = len(spec.joint_names)
        if plant not in PLANT_PATHS:
            raise ValueError(f"plant must be one of {PLANT_PATHS}, not {plant!r}")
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
        self.generic = plant == "generic" or not isinstance(spec.arm, ArmParameters)
        self.plant_name = "paper-arm"
        if self.generic and not spec.continuous:  # the plant contract's model vector and dead zone
            robot = plant_of(spec.arm)
            self.plant_name, self.plant_acceleration = robot.name, robot.acceleration
            self.plant_arrays: tuple[np.ndarray, ...] = (robot.model, robot.deadzone_right, robot.deadzone_left)
        elif not self.generic:  # the sampled fast path's plant vector (its dead zone inside)
            self.plant_arrays = (arm.plant_vector(planar_arm(spec.arm, "the sampled loop's fast path")),)
        self.reference = reference_table(spec.reference)
        self.table = disturbance_table(spec.disturbances, n_joints)
        self.noise = _NoiseStreams(spec.sensor, n_joints, seed)
        self.torque_limit = np.asarray(spec.torque_limit, dtype=np.float64)
        q0 = np.asarray(spec.initial_position, dtype=np.float64)
        qd0 = np.asarray(spec.initial_velocity, dtype=np.float64)
        if spec.continuous:
            self.continuous_kernel, self.continuous_plant = continuous_kernel(plant_of(spec.arm), self.generic)
            for kernel in (controller.rate, controller.project):
                ready(kernel)
            n_int = controller.n_integrated
            self.y = np.zeros(2 * n_joints + n_int + N_TORQUE_INTEGRALS * n_joints)
            self.y[:n_joints], self.y[n_joints : 2 * n_joints] = q0, qd0
            self.y[2 * n_joints : 2 * n_joints + n_int] = self.state[:n_int]
            self.carry = initial_carry(min(spec.tolerances.max_step, spec.tolerances.initial_step), n_joints)
        else:
            self.q, self.qd = q0.copy(), qd0.copy()
            self.decimation = spec.log_decimation
            self.last_index = -1
            if self.generic:
                from rafnn_cli.sim.sampled_plant import plant_chunk_kernel

                self.sampled_kernel, leading = plant_chunk_kernel(controller.step, direct)
                self.sampled_leading = (*leading, ready(self.plant_acceleration))
            else:
                self.sampled_kernel, self.sampled_leading = chunk_kernel(controller.step, direct)

    @property
    def finished(self) -> bool:
        return self.status != STATUS_COMPLETED or self.done >= self.n_samples

    def advance(self, samples: int) -> Run:
        """The next ``samples`` log samples (fewer at the end or on failure) as a Run of their own."""
        begin = self.done
        count = max(0, min(samples, self.n_samples - begin))
        outputs = _output_arrays(count, self.n_joints, len(self.controller.adaptation_names))
        recorded = 0
        if count and self.status == STATUS_COMPLETED:
            per_call = count if self.spec.continuous else max(1, CONTROL_PERIODS_PER_CALL // self.decimation)
            while recorded < count and self.status == STATUS_COMPLETED:
                size = min(per_call, count - recorded)
                window = slice(recorded, recorded + size)
                status, got = self._call(begin + recorded, size, tuple(a[window] for a in outputs))
                recorded += got
                self.status = status
        self.done = begin + recorded
        time = self.spec.sample_times(begin, recorded)
        kept = dict(zip(OUTPUTS, (a[:recorded] for a in outputs), strict=True))
        if self.spec.continuous:  # the sampled loop records the reference at the log instants itself
            position, velocity, acceleration = sample_reference(self.spec.reference, time)
            kept.update(ref_position=position, ref_velocity=velocity, ref_acceleration=acceleration)
        failed = self.status != STATUS_COMPLETED
        return Run(
            time=time,
            **kept,
            adaptation_names=self.controller.adaptation_names,
            joint_names=self.spec.joint_names,
            status="diverged" if failed else "completed",
            failure=STATUS_TEXT[self.status] if failed else None,
            failure_time=self.failure_time if failed else None,
            integration=self.integration(),
        )

    def _call(self, first: int, size: int, outputs: tuple[np.ndarray, ...]) -> tuple[int, int]:
        """Run log samples ``first`` .. ``first + size - 1`` into ``outputs``: (status, samples written)."""
        if self.spec.continuous:
            return self._call_continuous(first, size, outputs)
        return self._call_sampled(first, size, outputs)

    def _call_continuous(self, first: int, size: int, outputs: tuple[np.ndarray, ...]) -> tuple[int, int]:
        spec = self.spec
        kernel = self.controller
        position, velocity, _, _, _, desired, commanded, applied, disturbance, adaptation = outputs
        tolerances = spec.tolerances
        status, got = self.continuous_kernel(
            kernel.rate,
            kernel.project,
            kernel.gains,
            kernel.layout,
            self.state,
            int(kernel.n_integrated),
            *self.continuous_plant,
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
            position,
            velocity,
            desired,
            commanded,
            applied,
            disturbance,
            adaptation,
        )
        if status != STATUS_COMPLETED:
            self.failure_time = float(self.carry[K_TIME])
        return status, got

    def _call_sampled(self, first: int, size: int, outputs: tuple[np.ndarray, ...]) -> tuple[int, int]:
        spec = self.spec
        kernel = self.controller
        decimation = self.decimation
        status, got, last_index = self.sampled_kernel(
            *self.sampled_leading,
            kernel.gains,
            kernel.layout,
            self.state,
            *self.plant_arrays,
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
            outputs,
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
        sampled = {
            "time_model": "sampled",
            "method": "zero-order hold, classic RK4 plant",
            "control_rate": spec.control_rate,
            "plant_substeps": spec.plant_substeps,
            "control_periods": int(self.last_index + 1),
            "log_rate": spec.effective_log_rate,
        }
        if self.generic:  # the fast path's runs say nothing more, as before
            sampled["plant"] = f"{self.plant_name} (generic loop)"
        return sampled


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


def _output_arrays(count: int, n_joints: int, width: int) -> list[np.ndarray]:
    """The loop's outputs (:data:`~rafnn_cli.sim.sampled.OUTPUTS`) for ``count`` log samples, in one
    allocation: (count, n) each, the adaptation (count, width), C-contiguous and not yet written."""
    widths = [n_joints] * (len(OUTPUTS) - 1) + [width]
    block = np.empty(count * sum(widths))
    arrays, at = [], 0
    for columns in widths:
        arrays.append(block[at : at + count * columns].reshape(count, columns))
        at += count * columns
    return arrays


class _Accumulator:
    """A whole run's arrays, filled chunk by chunk (log-rate sized)."""

    FIELDS = ("time", *OUTPUTS)

    def __init__(self, spec: SimulationSpec, controller: ControllerKernel) -> None:
        total = spec.n_samples
        outputs = _output_arrays(total, len(spec.joint_names), len(controller.adaptation_names))
        self.arrays = dict(zip(OUTPUTS, outputs, strict=True))
        self.arrays["time"] = np.empty(total)
        self.filled = 0

    def add(self, chunk: Run) -> Run:
        """Append ``chunk``; return the run so far (views, valid until the next ``add``)."""
        window = slice(self.filled, self.filled + len(chunk.time))
        for name in self.FIELDS:
            self.arrays[name][window] = getattr(chunk, name)
        self.filled = window.stop
        keep = slice(0, self.filled)
        kept: dict[str, Any] = {name: array[keep] for name, array in self.arrays.items()}
        return dataclasses.replace(chunk, **kept)


def run_closed_loop(
    spec: SimulationSpec, controller: ControllerKernel, seed: int = 0, *, direct: bool = True, plant: str = "auto"
) -> Run:
    """Simulate ``spec`` under ``controller``; deterministic for a given ``seed``.

    The run is one chunk: the loop writes the Run's own arrays. ``direct`` False runs a
    built-in controller through the first-class loop, as a plug-in would be (same numbers).
    ``plant`` (:data:`PLANT_PATHS`) ``generic`` runs the paper's arm through the generic loop.
    """
    return _Engine(spec, controller, seed, direct, plant).advance(spec.n_samples)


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


def run_split_seconds(
    spec: SimulationSpec, controller: ControllerKernel, seed: int = 0, plant: str = "auto"
) -> tuple[float, float]:
    """One run made as :func:`run_closed_loop` makes it (fresh outputs, the Run built), timed:
    (the whole run, of which inside the compiled calls) in seconds. The difference is the run's
    Python work (the engine, its arrays, the Run); the compiled calls include what writing into
    fresh, never-touched output memory costs the loop. For ``rafnn bench``."""
    import time

    started = time.perf_counter()
    engine = _Engine(spec, controller, seed, plant=plant)
    call, compiled = engine._call, [0.0]

    def timed(first: int, size: int, outputs: tuple[np.ndarray, ...]) -> tuple[int, int]:
        entered = time.perf_counter()
        try:
            return call(first, size, outputs)
        finally:
            compiled[0] += time.perf_counter() - entered

    engine._call = timed  # type: ignore[method-assign]  # this engine only
    engine.advance(spec.n_samples)
    return time.perf_counter() - started, compiled[0]


def loop_seconds(
    spec: SimulationSpec, controller: ControllerKernel, seed: int = 0, plant: str = "auto", thread_time: bool = False
) -> float:
    """Seconds one run of ``spec`` spends in the compiled loop alone, its outputs allocated and
    written beforehand: what :func:`run_closed_loop` adds around it is the run's Python set-up
    (packing, allocation and first touch of the outputs, the Run). For ``rafnn bench``.
    ``thread_time``: the thread's CPU time instead of the wall clock's (a loaded machine)."""
    import time

    clock = time.thread_time if thread_time else time.perf_counter
    engine = _Engine(spec, controller, seed, plant=plant)
    count = spec.n_samples
    outputs = _output_arrays(count, engine.n_joints, len(controller.adaptation_names))
    for array in outputs:
        array.fill(0.0)
    per_call = count if spec.continuous else max(1, CONTROL_PERIODS_PER_CALL // engine.decimation)
    started = clock()
    recorded = 0
    while recorded < count and engine.status == STATUS_COMPLETED:
        size = min(per_call, count - recorded)
        engine.status, got = engine._call(recorded, size, tuple(a[recorded : recorded + size] for a in outputs))
        recorded += got
    return clock() - started
