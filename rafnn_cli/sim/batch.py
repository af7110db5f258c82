"""Many closed-loop runs in compiled calls across the cores: headline numbers, no logs.

:func:`simulate_batch` takes B configurations (a spec, a controller kernel and a seed each: a
perturbed plant, a gain set of one controller, a seed) and returns, per configuration, the
run's status and a few summary numbers. Configurations that share a step function, gain and
state sizes, step count and period form a group; a group is cut into chunks, and each chunk is
one call of :func:`_chunk_kernel`, compiled with ``nogil``, so the chunks run in threads on
every core at once without process start-up (``jobs`` threads).

Per configuration the kernel calls :func:`rafnn_cli.sim.loop.sampled_chunk` with the arguments
the single-run path (:func:`rafnn_cli.sim.loop.run_closed_loop`) passes (the whole run in one
call: the loop's numbers do not depend on its chunking), so the logged arrays are identical; it
then reduces them (the error norm ‖e‖, with the reference at the log instants, and the torque norm
‖τ‖ per log sample) over the windows the caller gives into:

- ``rms_error``, ``max_error``, ``rms_torque``, ``peak_torque``, ``torque_total_variation``
  over the steady window (index ``window_first`` to the last recorded sample; the whole run
  when that holds < 2 samples), ``peak_desired_torque`` the peak of finite |τ_d| in it;
- ``convergence_time`` over the whole run, with ``threshold``;
- ``rms_error_before`` / ``rms_error_after`` over two more index windows (a disturbance's).

These follow the formulas of :mod:`rafnn_cli.analysis.metrics` (which turns them into named
metrics and adds the spectrum); summation order differs from polars', so they agree with the
frame path to rounding (tests/test_batch.py: relative 1e-12). The applied torques of the
steady window are returned for the spectrum. This module is pure numerics.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.base import STEP_FUNCTION_TYPE, ControllerKernel
from rafnn_cli.sim import arm
from rafnn_cli.sim.loop import _NoiseStreams, disturbance_table, sampled_chunk, sine_at, sine_table
from rafnn_cli.sim.specs import STATUS_COMPLETED, STATUS_TEXT, SimulationSpec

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
    """Sample-index windows [first, last) of the reductions, and the convergence threshold [rad]."""

    window_first: int
    before: tuple[int, int] = (0, 0)
    after: tuple[int, int] = (0, 0)
    threshold: float = 0.01


@dataclass(frozen=True)
class BatchResult:
    """Per configuration: status code (0 completed), samples recorded, the summary numbers
    (:data:`SUMMARY_NAMES`, over the samples recorded: a stopped run's too) and the applied
    torques of the steady window (samples, joints), None when the run did not complete."""

    status: np.ndarray
    recorded: np.ndarray
    last_period: np.ndarray  # index of the last control period run (a failure's time: × period)
    summary: np.ndarray
    steady_torque: list[np.ndarray | None]

    def failure(self, index: int) -> str | None:
        code = int(self.status[index])
        return None if code == STATUS_COMPLETED else STATUS_TEXT[code]


_V = types.float64[::1]
_M = types.float64[:, ::1]
_T = types.float64[:, :, ::1]
_CHUNK_SIGNATURE = types.void(
    STEP_FUNCTION_TYPE,
    _M,  # gains (C, G)
    types.int64[::1],  # layout (shared)
    _M,  # states (C, S), mutated
    _M,  # plants (C, P)
    _M,  # initial q (C, n)
    _M,  # initial qd (C, n)
    _T,  # sine reference tables (C, n, 4)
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
)


@njit(cache=True, error_model="numpy")
def _rms_of_norm(values, first, last):  # pragma: no cover - compiled
    total = 0.0
    for k in range(first, last):
        square = 0.0
        for j in range(values.shape[1]):
            square += values[k, j] * values[k, j]
        total += square
    return math.sqrt(total / (last - first))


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
    summary[0] = _rms_of_norm(error, first, end)
    summary[3] = _rms_of_norm(applied, first, end)
    peak_error = np.nan
    peak_torque = np.nan
    peak_desired = np.nan
    variation = 0.0
    for k in range(first, end):
        square_e = 0.0
        square_t = 0.0
        square_step = 0.0
        for j in range(n):
            square_e += error[k, j] * error[k, j]
            square_t += applied[k, j] * applied[k, j]
            if k > first:
                change = applied[k, j] - applied[k - 1, j]
                square_step += change * change
            size = abs(desired[k, j])
            if math.isfinite(size) and not size <= peak_desired:
                peak_desired = size
        norm_e = math.sqrt(square_e)
        norm_t = math.sqrt(square_t)
        if not math.isnan(norm_e) and not norm_e <= peak_error:
            peak_error = norm_e
        if not math.isnan(norm_t) and not norm_t <= peak_torque:
            peak_torque = norm_t
        variation += math.sqrt(square_step)
    summary[1] = peak_error
    summary[4] = peak_torque
    summary[5] = variation / (time[end - 1] - time[first])
    summary[6] = peak_desired
    # convergence over the whole run: after the last sample with ‖e‖ >= threshold
    last_above = -1
    for k in range(end):
        square_e = 0.0
        for j in range(n):
            square_e += error[k, j] * error[k, j]
        if math.sqrt(square_e) >= threshold:
            last_above = k
    if last_above < 0:
        summary[2] = 0.0
    elif last_above < end - 1:
        here = 0.0
        there = 0.0
        for j in range(n):
            here += error[last_above, j] * error[last_above, j]
            there += error[last_above + 1, j] * error[last_above + 1, j]
        here = math.sqrt(here)
        there = math.sqrt(there)
        t0 = time[last_above]
        crossing = t0 + (here - threshold) / (here - there) * (time[last_above + 1] - t0)
        summary[2] = crossing - time[0]
    if windows[2] - windows[1] >= 2 and windows[2] <= end:
        summary[7] = _rms_of_norm(error, windows[1], windows[2])
    if windows[4] - windows[3] >= 2 and windows[4] <= end:
        summary[8] = _rms_of_norm(error, windows[3], windows[4])


@njit(_CHUNK_SIGNATURE, cache=True, nogil=True, error_model="numpy")
def _chunk_kernel(
    step,
    gains,
    layout,
    states,
    plants,
    q0,
    qd0,
    references,
    n_log,
    decimation,
    tables,
    table_rows,
    noise,
    noise_rows,
    encoder_resolution,
    torque_limit,
    period,
    substeps,
    max_position_error,
    max_desired_torque,
    n_adaptation,
    windows,
    threshold,
    time,
    out_status,
    out_recorded,
    out_last,
    out_summary,
    out_applied,
):  # pragma: no cover - compiled; exercised through simulate_batch
    n_configs = gains.shape[0]
    n = q0.shape[1]
    position = np.empty((n_log, n))
    velocity = np.empty((n_log, n))
    desired = np.empty((n_log, n))
    commanded = np.empty((n_log, n))
    disturbance = np.empty((n_log, n))
    adaptation = np.empty((n_log, n_adaptation))
    reference = np.empty((n_log, n))
    for c in range(n_configs):
        q = q0[c].copy()
        qd = qd0[c].copy()
        applied = out_applied[c]
        status, recorded, last = sampled_chunk(
            step,
            gains[c],
            layout,
            states[c],
            plants[c],
            q,
            qd,
            0,
            n_log,
            decimation,
            references[c],
            tables[c, : table_rows[c]],
            noise[c, : noise_rows[c]],
            encoder_resolution[c],
            torque_limit[c],
            period,
            substeps,
            max_position_error[c],
            max_desired_torque[c],
            position,
            velocity,
            desired,
            commanded,
            applied,
            disturbance,
            adaptation,
        )
        out_status[c] = status
        out_recorded[c] = recorded
        out_last[c] = last
        for k in range(recorded):  # the reference at the log instants, as Run.ref_position
            for j in range(n):
                reference[k, j] = sine_at(time[k], references[c], j)[0]
        _summarise(reference, position, applied, desired, recorded, windows, threshold, time, out_summary[c])


def _group_key(config: BatchConfig) -> tuple:
    kernel, spec = config.controller, config.spec
    return (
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


def _run_chunk(configs: Sequence[BatchConfig], windows: Windows) -> tuple[np.ndarray, ...]:
    """Stack the chunk's inputs (as the loop's ``_Engine`` builds them) and run it."""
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
    _chunk_kernel(
        kernel0.step,
        np.stack([c.controller.gains for c in configs]),
        kernel0.layout,
        np.stack([c.controller.initial_state for c in configs]),
        np.stack([arm.plant_vector(c.spec.arm) for c in configs]),
        np.array([c.spec.initial_position for c in configs], dtype=np.float64).reshape(size, n),
        np.array([c.spec.initial_velocity for c in configs], dtype=np.float64).reshape(size, n),
        np.stack([sine_table(c.spec.reference) for c in configs]),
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
        status,
        recorded,
        last,
        summary,
        applied,
    )
    return status, recorded, last, summary, applied


def simulate_batch(
    configs: Sequence[BatchConfig], windows: Sequence[Windows] | Windows, *, jobs: int | None = None
) -> BatchResult:
    """Run every configuration (``windows`` per configuration or one for all) in ``jobs`` threads.

    Deterministic: each configuration's numbers depend on it alone, not on the chunking or the
    number of threads.
    """
    count = len(configs)
    if any(config.spec.continuous for config in configs):
        raise ValueError("the batch runs the sampled time model only")
    per_config = [windows] * count if isinstance(windows, Windows) else list(windows)
    if len(per_config) != count:
        raise ValueError("one Windows per configuration (or one for all)")
    groups: dict[tuple, list[int]] = {}
    for index, config in enumerate(configs):
        groups.setdefault((_group_key(config), per_config[index]), []).append(index)
    chunks = [members[i : i + CHUNK] for members in groups.values() for i in range(0, len(members), CHUNK)]
    status = np.zeros(count, dtype=np.int64)
    recorded = np.zeros(count, dtype=np.int64)
    last = np.zeros(count, dtype=np.int64)
    summary = np.full((count, len(SUMMARY_NAMES)), np.nan)
    steady: list[np.ndarray | None] = [None] * count

    def work(members: list[int]) -> None:
        chunk_status, chunk_recorded, chunk_last, chunk_summary, applied = _run_chunk(
            [configs[i] for i in members], per_config[members[0]]
        )
        first = per_config[members[0]].window_first
        for row, index in enumerate(members):
            status[index], recorded[index], last[index] = chunk_status[row], chunk_recorded[row], chunk_last[row]
            summary[index] = chunk_summary[row]
            if chunk_status[row] == STATUS_COMPLETED:
                steady[index] = applied[row, first:]

    workers = max(1, min(jobs or os.cpu_count() or 1, len(chunks)))
    if workers == 1:
        for chunk in chunks:
            work(chunk)
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for future in [pool.submit(work, chunk) for chunk in chunks]:
                future.result()
    return BatchResult(status, recorded, last, summary, steady)
