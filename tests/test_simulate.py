"""The closed loop: sampling, zero-order hold, segments, divergence, sensor model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.runner import build_controller
from rafnn_cli.sim import loop


def pid_kernel():
    return build_controller(load_gain_set("pid", "default")).kernel(3, 1e-3, 0)


def test_run_shapes_and_time_base() -> None:
    case = load_case("simulation", duration=0.5)
    run = loop.run_closed_loop(case.spec, pid_kernel())
    assert run.completed and run.failure is None
    assert run.time.shape == (500,) and run.position.shape == (500, 3)
    np.testing.assert_allclose(np.diff(run.time), 1e-3)
    assert run.time[0] == 0.0
    np.testing.assert_allclose(run.ref_position[:, 0], 0.5 * np.sin(2 * np.pi * run.time))
    np.testing.assert_array_equal(run.position[0], [0.0, 0.0, 0.0])


def test_applied_torque_is_dead_zone_of_saturated_command() -> None:
    case = load_case("simulation", duration=1.0)
    run = loop.run_closed_loop(case.spec, pid_kernel())
    limit = np.asarray(case.spec.torque_limit)
    u = np.clip(run.commanded, -limit, limit)
    expected = np.where(u > 10, u - 10, np.where(u < -10, u + 10, 0.0))
    np.testing.assert_allclose(run.applied, expected)


def _disturbance(t: np.ndarray) -> np.ndarray:
    return 3 * np.sin(np.pi * t) + np.where(t >= 0.5, 100 * np.sin(100 * t), 0.0)


def test_disturbance_record_is_the_mean_over_each_log_period() -> None:
    """tau0 + d_e averaged over [t_k, t_k + 1 ms), by a fine midpoint rule (independent of the kernel)."""
    case = load_case("disturbance", duration=1.0)
    run = loop.run_closed_loop(case.spec, pid_kernel())
    fine = (np.arange(1000 * 400) + 0.5) * (1e-3 / 400)
    expected = _disturbance(fine).reshape(1000, 400).mean(axis=1)
    np.testing.assert_allclose(run.disturbance[:, 0], expected, atol=2e-6)


def test_segments_equal_one_run() -> None:
    case = load_case("disturbance", duration=2.0)
    whole = loop.run_closed_loop(case.spec, pid_kernel())
    pieces = list(loop.run_in_segments(case.spec, pid_kernel(), segment=0.3))
    assert len(pieces) == 7
    last = pieces[-1]
    for field in ("position", "velocity", "desired", "applied", "adaptation"):
        np.testing.assert_array_equal(getattr(last, field), getattr(whole, field))


def test_divergence_is_detected_with_time_and_reason() -> None:
    case = load_case("simulation", duration=2.0)
    unstable = build_controller(
        dataclasses.replace(
            load_gain_set("pid", "default"),
            table={
                **load_gain_set("pid", "default").table,
                "proportional": [0.0, 0.0, 0.0],
                "integral": 0.0,
                "derivative": 0.0,
            },
        )
    )
    tight = with_spec(case, max_position_error=0.2)
    run = loop.run_closed_loop(tight.spec, unstable.kernel(3, 1e-3, 0))
    assert run.status == "diverged"
    assert "tracking error" in (run.failure or "")
    assert run.failure_time is not None and 0 < run.failure_time < 2.0
    assert len(run.time) == round(run.failure_time * 1000) + 1
    assert np.max(np.abs(run.tracking_error[-1])) > 0.2


def test_sensor_noise_is_seeded_and_changes_the_run() -> None:
    case = load_case("simulation", ["sensor.position_noise=1e-3", "sensor.encoder_resolution=1e-4"], duration=0.5)
    first = loop.run_closed_loop(case.spec, pid_kernel(), seed=1)
    again = loop.run_closed_loop(case.spec, pid_kernel(), seed=1)
    other = loop.run_closed_loop(case.spec, pid_kernel(), seed=2)
    np.testing.assert_array_equal(first.applied, again.applied)
    assert not np.array_equal(first.applied, other.applied)


def test_substeps_converge() -> None:
    """RK4 at 1 ms is already accurate to microradians (friction's sign() limits the order)."""
    coarse = load_case("simulation", duration=1.0)
    fine = load_case("simulation", ["case.plant_substeps=8"], duration=1.0)
    a = loop.run_closed_loop(coarse.spec, pid_kernel())
    b = loop.run_closed_loop(fine.spec, pid_kernel())
    assert 0 < np.max(np.abs(a.position - b.position)) < 1e-5


@pytest.mark.parametrize("rate", [500.0, 2000.0])
def test_control_rate_sets_the_period(rate: float) -> None:
    case = load_case("simulation", duration=0.2, control_rate=rate)
    run = loop.run_closed_loop(case.spec, pid_kernel())
    assert run.integration["control_periods"] == int(0.2 * rate)
    assert len(run.time) == int(0.2 * min(rate, 1000.0))  # the log rate (1 kHz) at most
