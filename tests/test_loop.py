"""The closed loop's own steps, with a probe controller whose output is known in advance.

The probe commands a fixed torque per joint (its gains) and logs what it was given: the time and
the measured q, q̇. So the loop's order of operations can be checked without any control law:
u is clipped to the actuator limit *then* passed through the dead zone (τ = D(sat(u)), module
docstring step 4), the plant is driven by that τ, the controller sees the quantised measurement
of the state at t_k = k / rate.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numba import njit

from rafnn_cli.config import load_case
from rafnn_cli.controllers.base import STEP_SIGNATURE, ControllerKernel
from rafnn_cli.sim import arm, loop
from rafnn_cli.sim.specs import SensorModel


@njit(STEP_SIGNATURE, cache=True)
def probe_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    for j in range(3):
        out_desired[j] = gains[j]
        out_commanded[j] = gains[j]
        out_adaptation[j] = q[j]
        out_adaptation[3 + j] = qd[j]
    out_adaptation[6] = t
    return 0


def probe(commanded: tuple[float, float, float]) -> ControllerKernel:
    return ControllerKernel(
        step=probe_step,
        gains=np.array(commanded, dtype=np.float64),
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(1),
        adaptation_names=("q1", "q2", "q3", "qd1", "qd2", "qd3", "t"),
    )


def spec(duration: float = 0.02, **changes):
    base = load_case("simulation", duration=duration).spec
    return dataclasses.replace(base, **changes)


def test_torque_limit_acts_before_the_dead_zone() -> None:
    """u = 500 / −500 / 305 N m, limit 300, dead zone ±10: τ = D(sat(u)) = 290 / −290 / 290.
    The other order, sat(D(u)), gives 300 / −300 / 295."""
    case = spec(torque_limit=(300.0, 300.0, 300.0))
    run = loop.run_closed_loop(case, probe((500.0, -500.0, 305.0)))
    assert run.completed
    np.testing.assert_array_equal(run.commanded[0], [500.0, -500.0, 305.0])
    np.testing.assert_array_equal(run.applied, np.tile([290.0, -290.0, 290.0], (len(run.time), 1)))


@pytest.mark.parametrize(("command", "expected"), [(10.0, 0.0), (-10.0, 0.0), (9.0, 0.0), (25.0, 15.0), (-25.0, -15.0)])
def test_the_dead_zone_inside_the_limit(command: float, expected: float) -> None:
    run = loop.run_closed_loop(spec(torque_limit=(300.0, 300.0, 300.0)), probe((command, command, command)))
    np.testing.assert_array_equal(run.applied[:, 0], expected)


def test_the_plant_is_driven_by_the_applied_torque_over_each_period() -> None:
    """The loop's trajectory equals rk4_period driven by τ = D(sat(u)) from the recorded state."""
    case = spec(duration=0.05, torque_limit=(300.0, 300.0, 300.0), plant_substeps=2)
    run = loop.run_closed_loop(case, probe((500.0, -40.0, 12.0)))
    plant = arm.plant_vector(case.arm)
    table = loop.disturbance_table(case.disturbances, 3)
    q, qd = np.zeros(3), np.zeros(3)
    for k in range(len(run.time)):
        np.testing.assert_array_equal(run.position[k], q)
        np.testing.assert_array_equal(run.velocity[k], qd)
        loop.rk4_period(q, qd, np.array([290.0, -30.0, 2.0]), k * 1e-3, 1e-3, 2, plant, table)
    assert abs(run.position[-1, 0]) > 1e-4  # it moved


def test_the_controller_sees_the_quantised_state_at_t_k() -> None:
    resolution = 1e-3
    case = spec(duration=0.05, sensor=SensorModel(encoder_resolution=resolution))
    run = loop.run_closed_loop(case, probe((60.0, -40.0, 30.0)))
    seen_q, seen_qd, seen_t = run.adaptation[:, :3], run.adaptation[:, 3:6], run.adaptation[:, 6]
    np.testing.assert_array_equal(seen_t, np.arange(len(run.time)) * 1e-3)
    np.testing.assert_allclose(seen_q, resolution * np.floor(run.position / resolution + 0.5), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(seen_qd, run.velocity)  # velocities are not quantised
    assert np.any(seen_q != run.position)


def test_segments_carry_the_time_and_state_across() -> None:
    """Each segment starts at its own sample index: the probe's t continues, the run equals one run."""
    case = spec(duration=0.05)
    whole = loop.run_closed_loop(case, probe((60.0, -40.0, 30.0)))
    *_, last = loop.run_in_segments(case, probe((60.0, -40.0, 30.0)), segment=0.007)
    np.testing.assert_array_equal(last.adaptation, whole.adaptation)
    np.testing.assert_array_equal(last.position, whole.position)


def test_bounds_stop_the_run_at_the_sample_that_breaks_them() -> None:
    torque_bound = loop.run_closed_loop(spec(max_desired_torque=100.0), probe((100.0, 0.0, 101.0)))
    assert torque_bound.status == "diverged" and len(torque_bound.time) == 1
    assert torque_bound.failure == "the controller's desired torque exceeded the case's max_desired_torque"
    at_bound = loop.run_closed_loop(spec(max_desired_torque=100.0), probe((100.0, -100.0, 0.0)))
    assert at_bound.completed  # |τ_d| = bound is allowed
    lost = loop.run_closed_loop(spec(duration=1.0, max_position_error=0.2), probe((0.0, 0.0, 0.0)))
    # with zero torque the arm hangs while q_d = 0.5 sin(2πt) leaves: |e| first exceeds 0.2 rad
    # when 0.5 |sin(2πt)| > 0.2 + (the small sag), i.e. shortly after t = asin(0.4)/(2π) = 65.5 ms
    assert lost.status == "diverged" and 0.06 < lost.failure_time < 0.08
    assert np.all(np.abs(lost.ref_position[:-1] - lost.position[:-1]) <= 0.2)


@pytest.mark.parametrize("name", ["rafnn", "nn", "pid"])
def test_a_built_in_controller_called_directly_equals_its_first_class_call(name: str) -> None:
    """PID's own copy of the loop (a direct call of its step) gives the arrays of the loop that
    calls through the function pointer (what a plug-in gets), to the bit, with noise, encoder, a
    disturbance, log decimation and a run that stops; RAFNN and NN (fastmath steps, which no loop
    may call by name: tests/test_kernel_determinism.py) run the first-class loop both ways."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_gain_set

    noisy = ["sensor.position_noise=0.001", "sensor.velocity_noise=0.01", "sensor.encoder_resolution=0.0001"]
    cases = [
        load_case("disturbance", [*noisy, "case.log_rate=500.0"], duration=1.0, control_rate=2000.0),
        load_case("simulation", ["case.max_position_error=0.05"], duration=0.5),
    ]
    controller = runner.build_controller(load_gain_set(name))
    for case in cases:
        kernel = controller.kernel(3, case.spec.control_period, 1)
        direct = loop.run_closed_loop(case.spec, kernel, seed=1)
        pointer = loop.run_closed_loop(case.spec, kernel, seed=1, direct=False)
        for field in (*loop.OUTPUTS, "time"):
            np.testing.assert_array_equal(getattr(direct, field), getattr(pointer, field), err_msg=field)
        assert (direct.status, direct.failure_time) == (pointer.status, pointer.failure_time)
    if name == "pid":  # the IEEE-strict step has a direct copy; fastmath steps go through the pointer
        assert loop.chunk_kernel(controller.kernel(3, 1e-3, 0).step)[1] == ()


def test_run_closed_loop_defaults_to_seed_0_and_the_direct_pid_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a seed a noisy run is seed 0's (the probe logs the measured q it was given), and
    PID goes through its own copy of the loop that calls its step directly unless asked not to."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_gain_set

    noisy = spec(sensor=SensorModel(position_noise=1e-3, velocity_noise=1e-2))
    default, zero = (
        loop.run_closed_loop(noisy, probe((1.0, 2.0, 3.0))),
        loop.run_closed_loop(noisy, probe((1.0, 2.0, 3.0)), 0),
    )
    np.testing.assert_array_equal(default.adaptation, zero.adaptation)
    assert np.any(default.adaptation[:, :3] != default.position)  # the noise is on
    asked: list[bool] = []
    original = loop.chunk_kernel

    def spy(step, direct=True):  # type: ignore[no-untyped-def]
        asked.append(direct)
        return original(step, direct)

    monkeypatch.setattr(loop, "chunk_kernel", spy)
    pid = runner.build_controller(load_gain_set("pid")).kernel(3, noisy.control_period, 0)
    loop.run_closed_loop(noisy, pid)
    loop.run_closed_loop(noisy, pid, direct=False)
    assert asked == [True, False]


@pytest.mark.parametrize(("fails", "log_rate"), [(False, 1000.0), (True, 1000.0), (False, 50.0)])
def test_loop_seconds_runs_every_sample_once_and_stops_at_a_failure(
    monkeypatch: pytest.MonkeyPatch, fails: bool, log_rate: float
) -> None:
    """``rafnn bench``'s loop time: the engine is called on consecutive windows from sample 0 to
    the run's end (its samples written once each), and not again after the run fails. A log
    sample of more control periods than a call may run (20 at 50 Hz, with 16 per call) is one
    sample per call."""
    calls: list[tuple[int, int, int]] = []
    original = loop._Engine._call

    def spy(engine, first, size, outputs):
        status, got = original(engine, first, size, outputs)
        calls.append((first, size, got))
        return status, got

    monkeypatch.setattr(loop._Engine, "_call", spy)
    monkeypatch.setattr(loop, "CONTROL_PERIODS_PER_CALL", 16)  # 50 samples in windows of 16
    case = spec(duration=0.05 if log_rate == 1000.0 else 0.1, max_desired_torque=100.0, log_rate=log_rate)
    commanded = (0.0, 0.0, 101.0) if fails else (10.0, 0.0, 0.0)
    seconds = loop.loop_seconds(case, probe(commanded))
    assert seconds >= 0.0
    if log_rate == 50.0:  # 5 samples of 20 periods each
        assert calls == [(k, 1, 1) for k in range(5)]
    elif fails:  # |τ_d| = 101 > 100 at the first sample: one call, one sample written
        assert calls == [(0, 16, 1)]
    else:
        assert [(first, size) for first, size, _ in calls] == [(0, 16), (16, 16), (32, 16), (48, 2)]
        assert all(got == size for _, size, got in calls)


@pytest.mark.parametrize("bound", [0.1, 0.2, 0.3])
def test_a_failure_inside_a_log_period_records_that_periods_means_so_far(bound: float) -> None:
    """Logging at 100 Hz (10 control periods per sample), a run that loses tracking: the last
    sample holds the means over the periods run before the failure. The torques and the
    external torque are constant here (the probe's command; an ω = 0 term at phase π/2), so
    every mean is that constant, the partial one too."""
    from rafnn_cli.sim.specs import STATUS_TEXT, STATUS_TRACKING_LOST, Disturbance

    constant = Disturbance("tau0", (2.0, -1.0, 0.5), 0.0, math.pi / 2)
    case = spec(duration=1.0, max_position_error=bound, log_rate=100.0, disturbances=(constant,))
    run = loop.run_closed_loop(case, probe((10.0, -5.0, 2.0)))
    assert run.failure == STATUS_TEXT[STATUS_TRACKING_LOST]
    failed_period = round(run.failure_time / case.control_period)
    assert failed_period % 10 != 9, "the failure must fall inside a log period"
    assert len(run.time) == failed_period // 10 + 1
    for name in ("desired", "commanded", "applied"):
        values = getattr(run, name)
        np.testing.assert_allclose(values, np.broadcast_to(values[0], values.shape), rtol=1e-12, err_msg=name)
    np.testing.assert_array_equal(run.desired[-1], run.commanded[-1])
    np.testing.assert_allclose(run.desired[-1], [10.0, -5.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(run.disturbance, np.broadcast_to([2.0, -1.0, 0.5], run.disturbance.shape), rtol=1e-12)


def test_a_plant_state_that_becomes_non_finite_ends_the_run_there() -> None:
    """Two external torques of 1e308 N m from t = 30.5 ms add to inf: the plant's state becomes
    non-finite in the period holding the onset (30 .. 31 ms), and the run stops there as
    non-finite, not later on a bound the NaN state no longer trips."""
    from rafnn_cli.sim.specs import STATUS_NON_FINITE, STATUS_TEXT, Disturbance

    huge = Disturbance("huge", (1e308, 1e308, 1e308), 0.0, math.pi / 2, onset=0.0305)
    case = spec(duration=0.1, disturbances=(huge, dataclasses.replace(huge, name="again")))
    run = loop.run_closed_loop(case, probe((0.0, 0.0, 0.0)))
    assert run.failure == STATUS_TEXT[STATUS_NON_FINITE]
    assert run.failure_time == pytest.approx(0.030, abs=1e-12)
    assert len(run.time) == 31 and np.all(np.isfinite(run.position))
