"""The loop's run engine (``loop._Engine``): how a run is cut into kernel calls and chunks, the
noise streams it draws from, and what it adds to the kernels' outputs.

The kernels' arithmetic is tested elsewhere (test_loop, test_integrator, the references); here a
probe controller with a known output (test_loop's) drives short sampled runs, so the engine's own
bookkeeping is what can differ: which samples each call is given, when the iteration ends, the
counts it reports, the reference it records in continuous time.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rafnn_cli.sim import loop
from rafnn_cli.sim.specs import CONTINUOUS, Disturbance, SensorModel, Tolerances
from tests.sampled_only_controller import counting_continuous_kernel
from tests.test_loop import probe, spec

FIELDS = ("time", *loop.OUTPUTS)


def _noisy_case(duration: float = 0.2, log_rate: float = 100.0):
    """10 control periods per log sample, both noise streams on and a time-varying external torque:
    every sample depends on the noise drawn for it and on its own time."""
    wave = Disturbance("tau0", (3.0, -2.0, 1.0), 40.0, 0.3)
    sensor = dataclasses.replace(spec().sensor, position_noise=1e-3, velocity_noise=2e-3)
    return spec(duration=duration, log_rate=log_rate, sensor=sensor, disturbances=(wave,))


def _assert_same_run(pieces: list, whole) -> None:
    for name in FIELDS:
        joined = np.concatenate([getattr(piece, name) for piece in pieces])
        np.testing.assert_array_equal(joined, getattr(whole, name), err_msg=name)
    assert pieces[-1].integration == whole.integration


@pytest.mark.parametrize("periods_per_call", [16, 7, 35])
def test_the_numbers_do_not_depend_on_how_many_periods_a_call_runs(
    monkeypatch: pytest.MonkeyPatch, periods_per_call: int
) -> None:
    """The sampled kernel is called on windows of CONTROL_PERIODS_PER_CALL // decimation log
    samples (at least one): 16 and 35 periods give windows of 1 and 3 samples of 10 periods, 7
    periods fewer than one sample (a window of one). Each window starts at its own sample (time,
    reference, external torque, noise rows) and the arrays equal the one-call run exactly."""
    case = _noisy_case()
    controller = probe((20.0, -10.0, 5.0))
    whole = loop.run_closed_loop(case, controller, seed=4)
    assert whole.status == "completed" and len(whole.time) == 20
    calls: list[tuple[int, int]] = []
    original = loop._Engine._call

    def spy(engine, first, size, outputs):
        calls.append((first, size))
        return original(engine, first, size, outputs)

    monkeypatch.setattr(loop._Engine, "_call", spy)
    monkeypatch.setattr(loop, "CONTROL_PERIODS_PER_CALL", periods_per_call)
    cut = loop.run_closed_loop(case, controller, seed=4)
    window = max(1, periods_per_call // 10)
    assert calls == [(first, min(window, 20 - first)) for first in range(0, 20, window)]
    _assert_same_run([cut], whole)


@pytest.mark.parametrize("chunk", [1, 3, 7])
def test_chunks_of_any_size_are_the_run_cut_in_pieces(chunk: int) -> None:
    """iter_run_chunks: each chunk holds only its own samples; together they are the one-chunk run
    bit for bit (noise drawn per chunk), and the last carries the whole run's counts."""
    case = _noisy_case()
    whole = loop.run_closed_loop(case, probe((20.0, -10.0, 5.0)), seed=4)
    pieces = list(loop.iter_run_chunks(case, probe((20.0, -10.0, 5.0)), 4, chunk))
    assert [len(piece.time) for piece in pieces] == [min(chunk, 20 - first) for first in range(0, 20, chunk)]
    assert all(piece.status == "completed" for piece in pieces)
    _assert_same_run(pieces, whole)
    assert whole.integration["control_periods"] == 200


def test_a_failed_run_ends_its_chunks_at_the_failure() -> None:
    """|τ_d| = 101 N m against a bound of 100 at the first sample: one chunk of one sample, which
    carries the failure; the iteration ends there (it does not go on yielding empty chunks)."""
    case = spec(duration=0.05, max_desired_torque=100.0)
    chunks = []
    for chunk in loop.iter_run_chunks(case, probe((0.0, 0.0, 101.0)), 0, 3):
        chunks.append(chunk)
        assert len(chunks) <= 2, "the chunks go on after the failure"
    assert [len(chunk.time) for chunk in chunks] == [1]
    assert chunks[0].status == "diverged" and chunks[0].failure_time == 0.0
    assert chunks[0].integration["control_periods"] == 1


def test_a_run_shorter_than_one_log_sample_has_no_sample_and_no_control_period() -> None:
    """Logging at 100 Hz, 5 ms hold 5 control periods and no whole log sample: the run has no
    sample, calls no kernel and says it ran 0 control periods."""
    case = spec(duration=0.005, log_rate=100.0)
    assert case.n_samples == 0
    run = loop.run_closed_loop(case, probe((1.0, 2.0, 3.0)))
    assert run.status == "completed" and run.time.shape == (0,)
    assert all(getattr(run, name).shape[0] == 0 for name in loop.OUTPUTS)
    assert run.integration["control_periods"] == 0


@pytest.mark.parametrize(("position_noise", "velocity_noise"), [(0.0, 0.0), (1e-3, 0.0), (0.0, 2e-3), (1e-3, 2e-3)])
def test_the_noise_streams_draw_what_their_sensor_has(position_noise: float, velocity_noise: float) -> None:
    """A noiseless sensor draws nothing: no rows, which tells the kernels to add no noise (the
    width of an empty draw is read by nothing). Otherwise the position rows come from
    default_rng(seed), the velocity rows from default_rng([seed, 1]), each with its own std, and a
    channel without noise is exactly 0."""
    sensor = SensorModel(position_noise=position_noise, velocity_noise=velocity_noise)
    drawn = loop._NoiseStreams(sensor, 3, 11).draw(5)
    if position_noise == velocity_noise == 0.0:
        assert drawn.shape[0] == 0
        return
    assert drawn.shape == (5, 6)
    position = np.random.default_rng(11).normal(0.0, position_noise, (5, 3))
    velocity = np.random.default_rng([11, 1]).normal(0.0, velocity_noise, (5, 3))
    np.testing.assert_array_equal(drawn[:, :3], position if position_noise else 0.0)
    np.testing.assert_array_equal(drawn[:, 3:], velocity if velocity_noise else 0.0)


def test_a_continuous_run_records_the_reference_at_its_log_instants() -> None:
    """The continuous kernel logs no reference; the engine adds it, q_d(t) = offset + a sin(2π f t
    + φ) and its two derivatives at each log instant (written out here, not the loop's sampler)."""
    loose = Tolerances(rtol=1e-3, atol=1e-6, max_step=1e-3, method="dopri5")  # cheap interpreted
    case = spec(duration=0.03, control_rate=CONTINUOUS, log_rate=1000.0, tolerances=loose)
    run = loop.run_closed_loop(case, counting_continuous_kernel())
    assert run.status == "completed" and len(run.time) == 30
    reference = case.reference
    for j in range(3):
        omega = 2.0 * math.pi * reference.frequency[j]
        angle = omega * run.time + reference.phase[j]
        amplitude = reference.amplitude[j]
        np.testing.assert_allclose(run.ref_position[:, j], reference.offset[j] + amplitude * np.sin(angle), atol=1e-14)
        np.testing.assert_allclose(run.ref_velocity[:, j], amplitude * omega * np.cos(angle), atol=1e-13)
        np.testing.assert_allclose(run.ref_acceleration[:, j], -amplitude * omega**2 * np.sin(angle), atol=1e-12)


@pytest.mark.parametrize("chunk", [0, -1])
def test_chunks_of_no_sample_are_refused(chunk: int) -> None:
    """A chunk of 0 samples would never advance the run: iter_run_chunks refuses it at the first
    chunk asked for, instead of yielding empty chunks without end."""
    chunks = loop.iter_run_chunks(spec(duration=0.01), probe((1.0, 2.0, 3.0)), 0, chunk)
    with pytest.raises(ValueError, match="chunk_samples must be >= 1"):
        next(chunks)


class _Clock:
    """A stand-in for time.perf_counter that only moves when told (no wall time is read)."""

    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize("periods_per_call", [16, 35, 7])
def test_the_bench_timers_add_up_what_the_clock_says(monkeypatch: pytest.MonkeyPatch, periods_per_call: int) -> None:
    """rafnn bench's timers, on a clock that moves 1 s while the engine is set up and 0.25 s in
    each kernel call: run_split_seconds gives (the whole run, the calls' part), loop_seconds the
    calls alone. A timing of the bookkeeping, not of the machine: no real time is read."""
    import time

    clock = _Clock(10.0)
    monkeypatch.setattr(time, "perf_counter", clock)
    setup, call = loop._Engine.__init__, loop._Engine._call

    def slow_setup(engine, *args, **kwargs):
        setup(engine, *args, **kwargs)
        clock.now += 1.0

    def slow_call(engine, first, size, outputs):
        clock.now += 0.25
        return call(engine, first, size, outputs)

    monkeypatch.setattr(loop._Engine, "__init__", slow_setup)
    monkeypatch.setattr(loop._Engine, "_call", slow_call)
    monkeypatch.setattr(loop, "CONTROL_PERIODS_PER_CALL", periods_per_call)
    case, controller = _noisy_case(), probe((20.0, -10.0, 5.0))
    calls = math.ceil(20 / max(1, periods_per_call // 10))  # 20 log samples of 10 periods: 20, 7, 20 calls
    assert loop.run_split_seconds(case, controller) == (1.0 + 0.25 * calls, 0.25 * calls)
    assert loop.loop_seconds(case, controller) == 0.25 * calls
    # 300 samples (more than CPython's cached small ints) in one call: the loop ends when the
    # samples written reach the count by value, not by identity
    monkeypatch.setattr(loop, "CONTROL_PERIODS_PER_CALL", 1 << 16)
    assert loop.loop_seconds(spec(duration=0.3), controller) == 0.25


def test_a_run_made_without_a_seed_is_the_seed_0_run() -> None:
    """The entry points' default seed is 0: with the sensor noise on, another seed gives the probe
    (which logs what it measures) other measurements."""
    case, controller = _noisy_case(), probe((20.0, -10.0, 5.0))
    seeded = loop.run_closed_loop(case, controller, seed=0)
    assert not np.array_equal(seeded.adaptation, loop.run_closed_loop(case, controller, seed=1).adaptation)
    *_, segmented = loop.run_in_segments(case, controller, segment=0.05)
    _assert_same_run([segmented], seeded)
    _assert_same_run(list(loop.iter_run_chunks(case, controller, chunk_samples=6)), seeded)
