"""Many closed-loop runs in compiled calls across the cores: headline numbers, no logs.

:func:`simulate_batch` takes B configurations (a spec, a controller kernel and a seed each: a
perturbed plant, a gain set of one controller, a seed) and returns, per configuration, the
run's status and a few summary numbers. Configurations that share a step function, gain and
state sizes, step count and period form a group; a group is cut into chunks, and each chunk is
one call of :func:`_chunk_kernel`, compiled with ``nogil``, so the chunks run in threads on
every core at once without process start-up (``jobs`` threads).

Per configuration the kernel runs the sampled loop's body (:func:`rafnn_cli.sim.sampled._run_periods`,
inlined; for a serial chain, or any plant with ``plant="generic"``, the generic loop's,
:func:`rafnn_cli.sim.sampled_plant._run_plant_periods`, with the plant contract's ``acceleration``)
with the arguments the single-run path (:func:`rafnn_cli.sim.loop.run_closed_loop`) passes
(the whole run in one call: the loop's numbers do not depend on its chunking), so the logged arrays
are identical; PID's step is called directly, every other step (RAFNN's and NN's use fastmath,
see ``sim/sampled.py`` for why those must not be called directly) through its function pointer.
It then reduces them (the error norm ‖e‖, with the reference at the log instants, and the torque
norm ‖τ‖ per log sample) over the windows the caller gives into:

- ``rms_error``, ``max_error``, ``rms_torque``, ``peak_torque``, ``torque_total_variation``
  over the steady window (index ``window_first`` to the last recorded sample; the whole run
  when that holds < 2 samples), ``peak_desired_torque`` the peak of finite |τ_d| in it;
- ``convergence_time`` over the whole run, with ``threshold``;
- ``rms_error_before`` / ``rms_error_after`` over two more index windows (a disturbance's).

These follow the formulas of :mod:`rafnn_cli.analysis.metrics` (which turns them into named
metrics and adds the spectrum); summation order differs from polars', so they agree with the
frame path to rounding (tests/test_batch.py: relative 1e-12). The applied torques of the
steady window are returned for the spectrum and the excess torque variation, and, when a
:class:`Windows` asks for it, the tracking error e = q_d − q from a given sample on (the
disturbance's error amplitude). This module is pure numerics.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from numba import njit, types

from rafnn_cli.controllers._pid_kernels import pid_step
from rafnn_cli.controllers.base import ControllerKernel
from rafnn_cli.controllers.signatures import STEP_FUNCTION_TYPE, njit_on_use, ready
from rafnn_cli.sim import arm
from rafnn_cli.sim.loop import _NoiseStreams
from rafnn_cli.sim.plant import PLANT_FUNCTION_TYPE, Plant, plant_of
from rafnn_cli.sim.sampled import O_APPLIED, O_DESIRED, O_POSITION, O_REF_POSITION, OUTPUTS, _run_periods
from rafnn_cli.sim.sampled_plant import _run_plant_periods
from rafnn_cli.sim.signals import disturbance_table, sample_reference, stacked_reference_tables
from rafnn_cli.sim.specs import STATUS_COMPLETED, STATUS_TEXT, ArmParameters, SimulationSpec, planar_arm

SUMMARY_NAMES = (
    "rms_error",
    "max_error",
    "convergence_time",
    "rms_torque",
    "peak_torque",
    "torque_total_variation",
    "peak_desired_torque",
    "rms_error_before",
    "rms_error_after",
)
"""The columns of :attr:`BatchResult.summary`, in order."""
_S = {name: index for index, name in enumerate(SUMMARY_NAMES)}
(
    _S_RMS_ERROR,
    _S_MAX_ERROR,
    _S_CONVERGENCE,
    _S_RMS_TORQUE,
    _S_PEAK_TORQUE,
    _S_TOTAL_VARIATION,
    _S_PEAK_DESIRED,
    _S_RMS_BEFORE,
    _S_RMS_AFTER,
) = range(len(SUMMARY_NAMES))
DIRECT = True
"""PID (the IEEE-strict built-in step) runs in its own copy of the batch kernel, which calls its
step directly (False: every controller through the first-class function pointer, as a plug-in)."""
CHUNK = 4
"""Configurations per compiled call (inputs of a chunk are stacked; ~0.6 MB each at 10 k steps)."""


@dataclass(frozen=True)
class BatchConfig:
    """One run of a batch: what :func:`rafnn_cli.sim.loop.run_closed_loop` takes (sampled time
    model only: a continuous spec is for the single-run path)."""

    spec: SimulationSpec
    controller: ControllerKernel
    seed: int = 0


@dataclass(frozen=True)
class Windows:
    """Sample-index windows [first, last) of the reductions, and the convergence threshold [rad];
    ``error_first``: the first sample of the tracking error returned (None: none)."""

    window_first: int
    before: tuple[int, int] = (0, 0)
    after: tuple[int, int] = (0, 0)
    threshold: float = 0.01
    error_first: int | None = None


@dataclass(frozen=True)
class BatchResult:
    """Per configuration: status code (0 completed), samples recorded, the summary numbers
    (:data:`SUMMARY_NAMES`, over the samples recorded: a stopped run's too), the applied
    torques of the steady window (samples, joints) and the tracking error q_d − q from
    ``Windows.error_first`` on (samples, joints); None when the run did not complete (the error
    also when it was not asked for)."""

    status: np.ndarray
    recorded: np.ndarray
    last_period: np.ndarray  # index of the last control period run (a failure's time: × period)
    summary: np.ndarray
    steady_torque: list[np.ndarray | None]
    error: list[np.ndarray | None] = field(default_factory=list)

    def failure(self, index: int) -> str | None:
        code = int(self.status[index])
        return None if code == STATUS_COMPLETED else STATUS_TEXT[code]


_V = types.float64[::1]
_M = types.float64[:, ::1]
_T = types.float64[:, :, ::1]
_CHUNK_ARGUMENTS = (
    _M,  # gains (C, G)
    types.int64[::1],  # layout (shared)
    _M,  # states (C, S), mutated
    _M,  # plants (C, P)
    _M,  # initial q (C, n)
    _M,  # initial qd (C, n)
    _T,  # reference tables (C, n, width)
    types.int64,  # log samples
    types.int64,  # control periods per log sample
    _T,  # disturbance tables (C, rows, n + 3)
    types.int64[::1],  # disturbance rows used (C,)
    _T,  # noise (C, periods, 2n)
    types.int64[::1],  # noise rows used (C,): 0 for a noiseless sensor
    _V,  # encoder resolution (C,)
    _M,  # torque limit (C, n)
    types.float64,  # period
    types.int64,  # substeps
    _V,  # max position error (C,)
    _V,  # max desired torque (C,)
    types.int64,  # adaptation values per sample
    types.int64[::1],  # windows: window_first, before_first, before_last, after_first, after_last
    types.float64,  # convergence threshold
    _V,  # log sample times (samples,)
    types.int64[::1],  # out status (C,)
    types.int64[::1],  # out recorded (C,)
    types.int64[::1],  # out last control period (C,)
    _M,  # out summary (C, len(SUMMARY_NAMES))
    _T,  # out applied (C, samples, n)
    _T,  # out position (C, samples, n)
)


@njit(inline="always", cache=True, error_model="numpy")
def _norm(values, k):  # pragma: no cover - compiled
    """The Euclidean norm of row ``k`` of ``values``."""
    square = 0.0
    for j in range(values.shape[1]):
        square += values[k, j] * values[k, j]
    return math.sqrt(square)


@njit(cache=True, error_model="numpy")
def _rms_of_norm(values, first, last):  # pragma: no cover - compiled
    total = 0.0
    for k in range(first, last):
        square = 0.0
        for j in range(values.shape[1]):
            square += values[k, j] * values[k, j]
        total += square
    return math.sqrt(total / (last - first))


@njit(inline="always", cache=True, error_model="numpy")
def _larger(peak, value):  # pragma: no cover - compiled
    """The running maximum that skips NaN (polars' max): NaN only while every value is NaN."""
    return value if not math.isnan(value) and not value <= peak else peak


@njit(cache=True, error_model="numpy")
def _steady_peaks(error, applied, desired, first, end, time, summary):  # pragma: no cover - compiled
    """max ‖e‖, peak ‖τ‖, the total variation of τ per second and the peak finite |τ_d| over [first, end)."""
    n = error.shape[1]
    peak_error = np.nan
    peak_torque = np.nan
    peak_desired = np.nan
    variation = 0.0
    for k in range(first, end):
        square_step = 0.0
        for j in range(n):
            if k > first:
                change = applied[k, j] - applied[k - 1, j]
                square_step += change * change
            size = abs(desired[k, j])
            if math.isfinite(size) and not size <= peak_desired:
                peak_desired = size
        peak_error = _larger(peak_error, _norm(error, k))
        peak_torque = _larger(peak_torque, _norm(applied, k))
        variation += math.sqrt(square_step)
    summary[_S_MAX_ERROR] = peak_error
    summary[_S_PEAK_TORQUE] = peak_torque
    summary[_S_TOTAL_VARIATION] = variation / (time[end - 1] - time[first])
    summary[_S_PEAK_DESIRED] = peak_desired


@njit(cache=True, error_model="numpy")
def _convergence_time(error, end, threshold, time):  # pragma: no cover - compiled
    """The time after which ‖e‖ stays below ``threshold`` (linear interpolation of the crossing);
    0 when it never reaches it, NaN when the last sample is still above."""
    last_above = -1
    for k in range(end):
        if _norm(error, k) >= threshold:
            last_above = k
    if last_above < 0:
        return 0.0
    if last_above == end - 1:
        return np.nan
    here = _norm(error, last_above)
    there = _norm(error, last_above + 1)
    t0 = time[last_above]
    crossing = t0 + (here - threshold) / (here - there) * (time[last_above + 1] - t0)
    return crossing - time[0]


@njit(cache=True, error_model="numpy")
def _summarise(
    ref_position, position, applied, desired, end, windows, threshold, time, summary
):  # pragma: no cover - compiled
    """The summary numbers over the first ``end`` samples (a stopped run: what it recorded).

    Like polars' aggregations, maxima skip NaN (NaN when every value is NaN) and sums carry it.
    The steady window is [windows[0], end), or the whole [0, end) when that holds < 2 samples.
    """
    n = position.shape[1]
    summary[:] = np.nan
    if end < 2:
        return
    error = np.empty((end, n))
    for k in range(end):
        for j in range(n):
            error[k, j] = ref_position[k, j] - position[k, j]
    first = windows[0] if end - windows[0] >= 2 else 0
    summary[_S_RMS_ERROR] = _rms_of_norm(error, first, end)
    summary[_S_RMS_TORQUE] = _rms_of_norm(applied, first, end)
    _steady_peaks(error, applied, desired, first, end, time, summary)
    summary[_S_CONVERGENCE] = _convergence_time(error, end, threshold, time)
    if windows[2] - windows[1] >= 2 and windows[2] <= end:
        summary[_S_RMS_BEFORE] = _rms_of_norm(error, windows[1], windows[2])
    if windows[4] - windows[3] >= 2 and windows[4] <= end:
        summary[_S_RMS_AFTER] = _rms_of_norm(error, windows[3], windows[4])


@njit(inline="always", cache=True, error_model="numpy")
def _run_configurations(
    step, gains, layout, states, plants, q0, qd0, references, n_log, decimation, tables, table_rows, noise,
    noise_rows, encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque,
    n_adaptation, windows, threshold, time, out_status, out_recorded, out_last, out_summary, out_applied,
    out_position,
):  # fmt: skip  # pragma: no cover - compiled; exercised through simulate_batch
    """Each configuration c of the chunk through the sampled loop (the single-run path's call:
    the whole run at once, from period 0), then its summary; ``step`` as in the loop."""
    n_configs = gains.shape[0]
    n = q0.shape[1]
    scratch = [np.empty((n_log, n)) for _ in range(len(OUTPUTS) - 1)]
    adaptation = np.empty((n_log, n_adaptation))
    for c in range(n_configs):
        q = q0[c].copy()
        qd = qd0[c].copy()
        out = (
            out_position[c], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5], scratch[6],
            out_applied[c], scratch[8], adaptation,
        )  # fmt: skip
        status, recorded, last = _run_periods(
            step, gains[c], layout, states[c], plants[c], q, qd, 0, n_log, decimation, references[c],
            tables[c, : table_rows[c]], noise[c, : noise_rows[c]], encoder_resolution[c], torque_limit[c], period,
            substeps, max_position_error[c], max_desired_torque[c], out,
        )  # fmt: skip
        out_status[c] = status
        out_recorded[c] = recorded
        out_last[c] = last
        _summarise(
            out[O_REF_POSITION], out[O_POSITION], out[O_APPLIED], out[O_DESIRED], recorded, windows, threshold, time,
            out_summary[c],
        )  # fmt: skip


@njit_on_use(types.void(STEP_FUNCTION_TYPE, *_CHUNK_ARGUMENTS), cache=True, nogil=True, error_model="numpy")
def _chunk_kernel(
    step, gains, layout, states, plants, q0, qd0, references, n_log, decimation, tables, table_rows, noise,
    noise_rows, encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque,
    n_adaptation, windows, threshold, time, out_status, out_recorded, out_last, out_summary, out_applied,
    out_position,
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`_run_configurations` for any controller (``step`` a first-class function)."""
    _run_configurations(
        step, gains, layout, states, plants, q0, qd0, references, n_log, decimation, tables, table_rows, noise,
        noise_rows, encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque,
        n_adaptation, windows, threshold, time, out_status, out_recorded, out_last, out_summary, out_applied,
        out_position,
    )  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy")
def _pid_chunk_kernel(
    gains, layout, states, plants, q0, qd0, references, n_log, decimation, tables, table_rows, noise,
    noise_rows, encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque,
    n_adaptation, windows, threshold, time, out_status, out_recorded, out_last, out_summary, out_applied,
    out_position,
):  # fmt: skip  # pragma: no cover - compiled
    _run_configurations(
        pid_step, gains, layout, states, plants, q0, qd0, references, n_log, decimation, tables, table_rows, noise,
        noise_rows, encoder_resolution, torque_limit, period, substeps, max_position_error, max_desired_torque,
        n_adaptation, windows, threshold, time, out_status, out_recorded, out_last, out_summary, out_applied,
        out_position,
    )  # fmt: skip


_DIRECT = {id(pid_step): _pid_chunk_kernel}  # IEEE-strict steps only (see sim/sampled.py)


# --------------------------------------------------------------------------- any plant (the generic loop)

_PLANT_CHUNK_ARGUMENTS = (
    PLANT_FUNCTION_TYPE,
    *_CHUNK_ARGUMENTS[:3],
    _M,
    _T,
    *_CHUNK_ARGUMENTS[4:23],
    types.int64[:, ::1],
    *_CHUNK_ARGUMENTS[26:],
)
""":data:`_CHUNK_ARGUMENTS` with the plant's ``acceleration`` first, for the plant vectors the
model vectors (C, P) and the dead zone (C, 2, n) (d_r, d_l per joint), and the status, samples
recorded and last control period in one (C, 3) output (a call takes at most 30 arguments: above,
Python passes them as a tuple, which numba cannot inline)."""


@njit(inline="always", cache=True, error_model="numpy")
def _run_plant_configurations(
    step, acceleration, gains, layout, states, models, deadzones, q0, qd0, references, n_log,
    decimation, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, period, substeps,
    max_position_error, max_desired_torque, n_adaptation, windows, threshold, time, out_counts, out_summary,
    out_applied, out_position,
):  # fmt: skip  # pragma: no cover - compiled; exercised through simulate_batch
    """:func:`_run_configurations` through the generic loop (``sim/sampled_plant.py``): one plant
    function, each configuration's own model vector and dead zone."""
    n_configs = gains.shape[0]
    n = q0.shape[1]
    scratch = [np.empty((n_log, n)) for _ in range(len(OUTPUTS) - 1)]
    adaptation = np.empty((n_log, n_adaptation))
    for c in range(n_configs):
        q = q0[c].copy()
        qd = qd0[c].copy()
        out = (
            out_position[c], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5], scratch[6],
            out_applied[c], scratch[8], adaptation,
        )  # fmt: skip
        status, recorded, last = _run_plant_periods(
            step, acceleration, gains[c], layout, states[c], models[c], deadzones[c, 0], deadzones[c, 1], q, qd, 0,
            n_log, decimation, references[c], tables[c, : table_rows[c]], noise[c, : noise_rows[c]],
            encoder_resolution[c], torque_limit[c], period, substeps, max_position_error[c], max_desired_torque[c], out,
        )  # fmt: skip
        out_counts[c, 0] = status
        out_counts[c, 1] = recorded
        out_counts[c, 2] = last
        _summarise(
            out[O_REF_POSITION], out[O_POSITION], out[O_APPLIED], out[O_DESIRED], recorded, windows, threshold, time,
            out_summary[c],
        )  # fmt: skip


@njit_on_use(types.void(STEP_FUNCTION_TYPE, *_PLANT_CHUNK_ARGUMENTS), cache=True, nogil=True, error_model="numpy")
def _plant_chunk_kernel(
    step, acceleration, gains, layout, states, models, deadzones, q0, qd0, references, n_log,
    decimation, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, period, substeps,
    max_position_error, max_desired_torque, n_adaptation, windows, threshold, time, out_counts, out_summary,
    out_applied, out_position,
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`_run_plant_configurations` for any controller (``step`` a first-class function)."""
    _run_plant_configurations(
        step, acceleration, gains, layout, states, models, deadzones, q0, qd0, references, n_log,
        decimation, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, period, substeps,
        max_position_error, max_desired_torque, n_adaptation, windows, threshold, time, out_counts, out_summary,
    out_applied, out_position,
    )  # fmt: skip


@njit_on_use(types.void(*_PLANT_CHUNK_ARGUMENTS), cache=True, nogil=True, error_model="numpy")
def _pid_plant_chunk_kernel(
    acceleration, gains, layout, states, models, deadzones, q0, qd0, references, n_log,
    decimation, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, period, substeps,
    max_position_error, max_desired_torque, n_adaptation, windows, threshold, time, out_counts, out_summary,
    out_applied, out_position,
):  # fmt: skip  # pragma: no cover - compiled
    _run_plant_configurations(
        pid_step, acceleration, gains, layout, states, models, deadzones, q0, qd0, references,
        n_log, decimation, tables, table_rows, noise, noise_rows, encoder_resolution, torque_limit, period, substeps,
        max_position_error, max_desired_torque, n_adaptation, windows, threshold, time, out_counts, out_summary,
    out_applied, out_position,
    )  # fmt: skip


_DIRECT_PLANT = {id(pid_step): _pid_plant_chunk_kernel}  # IEEE-strict steps only (see sim/sampled.py)


def _plant(config: BatchConfig, plant: str) -> Plant | None:
    """The plant contract's plant of a configuration the generic loop runs (None: the fast path),
    as ``sim/loop.py``'s ``_Engine`` chooses."""
    arm_of = config.spec.arm
    return plant_of(arm_of) if plant == "generic" or not isinstance(arm_of, ArmParameters) else None


def _group_key(config: BatchConfig, plant: Plant | None) -> tuple:
    kernel, spec = config.controller, config.spec
    return (
        None if plant is None else (id(plant.acceleration), plant.model.shape),
        id(kernel.step),
        kernel.layout.tobytes(),
        kernel.gains.shape,
        kernel.initial_state.shape,
        len(kernel.adaptation_names),
        spec.n_samples,
        spec.log_decimation,
        spec.control_period,
        spec.plant_substeps,
        len(spec.joint_names),
    )


def _run_chunk(
    configs: Sequence[BatchConfig], windows: Windows, plants: Sequence[Plant | None]
) -> tuple[np.ndarray, ...]:
    """Stack the chunk's inputs (as the loop's ``_Engine`` builds them) and run it: the fast path,
    or the generic loop when the configurations have ``plants`` (a group has one or the other)."""
    first = configs[0]
    spec0, kernel0 = first.spec, first.controller
    n, n_log, decimation = len(spec0.joint_names), spec0.n_samples, spec0.log_decimation
    size = len(configs)
    tables = [disturbance_table(c.spec.disturbances, n) for c in configs]
    stacked_tables = np.zeros((size, max(1, max(t.shape[0] for t in tables)), n + 3))
    for row, table in enumerate(tables):
        stacked_tables[row, : table.shape[0]] = table
    streams = [_NoiseStreams(c.spec.sensor, n, c.seed) for c in configs]
    periods = n_log * decimation
    noise = np.empty((size, periods if any(s.on for s in streams) else 0, 2 * n))
    for row, stream in enumerate(streams):
        if stream.on:
            noise[row] = stream.draw(periods)  # the whole run's draw, in stream order
    status = np.zeros(size, dtype=np.int64)
    recorded = np.zeros(size, dtype=np.int64)
    last = np.zeros(size, dtype=np.int64)
    summary = np.empty((size, len(SUMMARY_NAMES)))
    applied = np.empty((size, n_log, n))
    position = np.empty((size, n_log, n))
    ready(kernel0.step)  # compiled before a loop that calls it (PID's copy types its call against it)
    generic = [plant for plant in plants if plant is not None]
    counts = np.zeros((size, 3), dtype=np.int64)  # the generic kernel's status, recorded, last
    if generic:  # each configuration's own model vector (the chain plant writes a workspace in it)
        kernels, pointer = _DIRECT_PLANT, _plant_chunk_kernel
        acceleration: tuple[object, ...] = (ready(generic[0].acceleration),)
        plant_arguments: tuple[np.ndarray, ...] = (
            np.stack([plant.model for plant in generic]),
            np.stack([np.stack([plant.deadzone_right, plant.deadzone_left]) for plant in generic]),
        )
        outputs: tuple[np.ndarray, ...] = (counts,)
    else:
        kernels, pointer = _DIRECT, _chunk_kernel
        acceleration = ()
        plant_arguments = (np.stack([arm.plant_vector(planar_arm(c.spec.arm, "the batch")) for c in configs]),)
        outputs = (status, recorded, last)
    direct = kernels.get(id(kernel0.step)) if DIRECT else None
    kernel, leading = (ready(direct), ()) if direct is not None else (ready(pointer), (kernel0.step,))
    kernel(
        *leading,
        *acceleration,
        np.stack([c.controller.gains for c in configs]),
        kernel0.layout,
        np.stack([c.controller.initial_state for c in configs]),
        *plant_arguments,
        np.array([c.spec.initial_position for c in configs], dtype=np.float64).reshape(size, n),
        np.array([c.spec.initial_velocity for c in configs], dtype=np.float64).reshape(size, n),
        stacked_reference_tables([c.spec.reference for c in configs]),
        n_log,
        decimation,
        stacked_tables,
        np.array([t.shape[0] for t in tables], dtype=np.int64),
        noise,
        np.array([periods if s.on else 0 for s in streams], dtype=np.int64),
        np.array([c.spec.sensor.encoder_resolution for c in configs], dtype=np.float64),
        np.array([c.spec.torque_limit for c in configs], dtype=np.float64).reshape(size, n),
        float(spec0.control_period),
        int(spec0.plant_substeps),
        np.array([c.spec.max_position_error for c in configs], dtype=np.float64),
        np.array([c.spec.max_desired_torque for c in configs], dtype=np.float64),
        len(kernel0.adaptation_names),
        np.array([windows.window_first, *windows.before, *windows.after], dtype=np.int64),
        float(windows.threshold),
        np.ascontiguousarray(spec0.sample_times(0, n_log)),
        *outputs,
        summary,
        applied,
        position,
    )
    if generic:
        status, recorded, last = counts[:, 0].copy(), counts[:, 1].copy(), counts[:, 2].copy()
    return status, recorded, last, summary, applied, position


def simulate_batch(
    configs: Sequence[BatchConfig],
    windows: Sequence[Windows] | Windows,
    *,
    jobs: int | None = None,
    plant: str = "auto",
) -> BatchResult:
    """Run every configuration (``windows`` per configuration or one for all) in ``jobs`` threads.

    Deterministic: each configuration's numbers depend on it alone, not on the chunking or the
    number of threads. ``plant`` as :func:`rafnn_cli.sim.loop.run_closed_loop`'s: ``auto`` runs the
    paper's arm by its fast path and any other robot by the generic loop, ``generic`` every one
    by the generic loop.
    """
    count = len(configs)
    if any(config.spec.continuous for config in configs):
        raise ValueError("the batch runs the sampled time model only")
    per_config = [windows] * count if isinstance(windows, Windows) else list(windows)
    if len(per_config) != count:
        raise ValueError("one Windows per configuration (or one for all)")
    if plant not in ("auto", "generic"):
        raise ValueError(f"plant must be 'auto' or 'generic', not {plant!r}")
    plants = [_plant(config, plant) for config in configs]
    groups: dict[tuple, list[int]] = {}
    for index, config in enumerate(configs):
        groups.setdefault((_group_key(config, plants[index]), per_config[index]), []).append(index)
    chunks = [members[i : i + CHUNK] for members in groups.values() for i in range(0, len(members), CHUNK)]
    status = np.zeros(count, dtype=np.int64)
    recorded = np.zeros(count, dtype=np.int64)
    last = np.zeros(count, dtype=np.int64)
    summary = np.full((count, len(SUMMARY_NAMES)), np.nan)
    steady: list[np.ndarray | None] = [None] * count
    error: list[np.ndarray | None] = [None] * count

    def work(members: list[int]) -> None:
        chunk_status, chunk_recorded, chunk_last, chunk_summary, applied, position = _run_chunk(
            [configs[i] for i in members], per_config[members[0]], [plants[i] for i in members]
        )
        first = per_config[members[0]].window_first
        error_first = per_config[members[0]].error_first
        for row, index in enumerate(members):
            status[index], recorded[index], last[index] = chunk_status[row], chunk_recorded[row], chunk_last[row]
            summary[index] = chunk_summary[row]
            if chunk_status[row] == STATUS_COMPLETED:
                steady[index] = applied[row, first:]
                if error_first is not None:
                    spec = configs[index].spec
                    times = spec.sample_times(error_first, spec.n_samples - error_first)
                    reference = sample_reference(spec.reference, times)[0]  # the loop's q_d at the log instants
                    error[index] = reference - position[row, error_first:]

    workers = max(1, min(jobs or os.cpu_count() or 1, len(chunks)))
    if workers == 1:
        for chunk in chunks:
            work(chunk)
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for future in [pool.submit(work, chunk) for chunk in chunks]:
                future.result()
    return BatchResult(status, recorded, last, summary, steady, error)
