"""The two time models (sampled, continuous) and the log rate apart from the control rate."""

from __future__ import annotations

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest

from rafnn_cli import config, controllers
from rafnn_cli.analysis.metrics import MetricsSettings, metric_value
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs.channels import run_frame
from rafnn_cli.runner import RunRequest, build_controller, execute
from rafnn_cli.sim import arm, loop
from rafnn_cli.sim.specs import CONTINUOUS, Tolerances
from tests.cli_helpers import assert_one_line_error, files_under, invoke
from tests.sampled_only_controller import ramp_kernel

WINDOW = MetricsSettings(window_start=1.0)


def _kernel(name: str, gains: str = "default"):
    return build_controller(load_gain_set(name, gains)).kernel(3, 0.0, 0)


# --------------------------------------------------------------------------- continuous vs sampled


@pytest.mark.parametrize(
    ("controller", "gains", "method"),
    [
        ("rafnn", "default", "ros34pw2"),
        ("rafnn", "paper", "ros34pw2"),
        ("nn", "default", "ros34pw2"),
        ("pid", "default", "ros34pw2"),
        ("rafnn", "paper", "dopri5"),
        ("rafnn", "paper", "rosenbrock23"),
    ],
)
def test_continuous_agrees_with_the_sampled_loop_at_100_khz(controller: str, gains: str, method: str) -> None:
    """2 s of the disturbance case (the d_e onset at 0.5 s included), window [1, 2] s: a 100-kHz
    hold is close to continuous time, so the two models agree within 2 % on RMS error and 5 % on
    torque total variation (measured: < 0.03 % on both). 2 s keeps the 100-kHz run affordable.
    The case file's tolerance (rtol 1e-3, chosen for ros34pw2) for the W-methods; dopri5 at 1e-6."""
    gain_set = load_gain_set(controller, gains)
    values = {}
    tolerance = ["integrator.rtol=1e-6"] if method == "dopri5" else []
    for rate in ("continuous", 100_000.0):
        case = load_case("disturbance", [f"integrator.method={method}", *tolerance], duration=2.0, control_rate=rate)
        run = execute(RunRequest(case, gain_set, 0))
        assert run.completed, run.failure
        frame = run_frame(run)
        values[rate] = (
            metric_value(frame, "window.rms_error", WINDOW),
            metric_value(frame, "window.torque_total_variation", WINDOW),
        )
    (rms_c, tv_c), (rms_s, tv_s) = values["continuous"], values[100_000.0]
    assert abs(rms_c / rms_s - 1) < 0.02, (rms_c, rms_s)
    assert abs(tv_c / tv_s - 1) < 0.05, (tv_c, tv_s)


def test_continuous_run_says_how_it_was_integrated() -> None:
    run = execute(RunRequest(load_case("simulation", duration=0.5, control_rate="continuous"), load_gain_set("pid"), 0))
    info = run.integration
    assert info["time_model"] == "continuous" and info["method"].startswith("Rosenbrock W-method ROS34PW2")
    assert info["steps_accepted"] >= 500  # steps end on every log instant (1 kHz)
    assert info["steps_rejected"] >= 0 and info["rhs_evaluations"] >= 4 * info["steps_accepted"]
    assert len(run.time) == 500
    np.testing.assert_allclose(np.diff(run.time), 1e-3)


@pytest.mark.parametrize("method", ["dopri5", "rosenbrock23", "ros34pw2"])
def test_energy_is_conserved_in_continuous_mode(paper_arm: arm.ArmParameters, method: str) -> None:
    """No torque (a PID with zero gains), no friction, no disturbance: KE + PE stays constant."""
    frictionless = dataclasses.replace(paper_arm, viscous_friction=(0.0,) * 3, coulomb_friction=(0.0,) * 3)
    spec = dataclasses.replace(
        load_case("simulation", duration=2.0).spec,
        arm=frictionless,
        control_rate=CONTINUOUS,
        disturbances=(),
        initial_position=(0.3, 0.2, -0.1),
        max_position_error=math.inf,
        tolerances=Tolerances(method=method, rtol=1e-6),
    )
    zero = dataclasses.replace(
        load_gain_set("pid"),
        table={**load_gain_set("pid").table, "proportional": 0.0, "integral": 0.0, "derivative": 0.0},
    )
    run = loop.run_closed_loop(spec, build_controller(zero).kernel(3, 0.0, 0))
    assert run.completed
    np.testing.assert_array_equal(run.applied, 0.0)
    plant = arm.plant_vector(frictionless)
    energy = np.array(
        [
            arm.kinetic_energy(q, qd, plant) + arm.potential_energy(q, plant)
            for q, qd in zip(run.position, run.velocity, strict=True)
        ]
    )
    assert np.ptp(run.position[:, 0]) > 0.3  # it swings
    # measured at the default tolerances: 2e-14 (dopri5, steps capped at 1 ms), 4e-8 (rosenbrock23, 2nd order)
    bound = 1e-10 if method == "dopri5" else 1e-6
    assert np.max(np.abs(energy - energy[0])) / energy[0] < bound


def test_continuous_chattering_costs_steps_not_accuracy() -> None:
    """Tightening the tolerance changes the result by less than the tolerance's scale (a tenth of
    rtol x the largest |q|; measured at the case's rtol 1e-3 with ros34pw2: 1.4e-5 rad, a quarter of it)."""
    case = load_case("simulation", duration=1.0, control_rate="continuous")
    tight = config.with_spec(case, tolerances=Tolerances(rtol=1e-9, atol=1e-11))
    a = loop.run_closed_loop(case.spec, _kernel("rafnn"))
    b = loop.run_closed_loop(tight.spec, _kernel("rafnn"))
    scale = case.spec.tolerances.rtol * np.max(np.abs(b.position))
    assert np.max(np.abs(a.position - b.position)) < 0.1 * scale
    assert b.integration["steps_accepted"] > a.integration["steps_accepted"]


# --------------------------------------------------------------------------- controllers without the form


@pytest.fixture
def sampled_only(tmp_path, monkeypatch):
    """Register the test-only plug-in and a gain set for it."""
    monkeypatch.setitem(controllers.BUILTIN, "sampled-only", "tests.sampled_only_controller:SampledOnlyController")
    folder = tmp_path / "gains" / "sampled-only"
    folder.mkdir(parents=True)
    (folder / "default.toml").write_text('controller = "sampled-only"\ngain = 50.0\n')
    original = config.gains_folder
    monkeypatch.setattr(config, "gains_folder", lambda name: folder if name == "sampled-only" else original(name))
    return tmp_path


def test_a_controller_without_the_continuous_form_runs_sampled(sampled_only) -> None:
    out = sampled_only / "runs"
    result = invoke("simulate", "--controller", "sampled-only", "--duration", "0.2", "--runs", out)
    assert result.exit_code == 0, result.stderr


@pytest.mark.parametrize("command", ["simulate", "compare"])
def test_rate_continuous_with_a_controller_without_the_form_is_one_line(sampled_only, command: str) -> None:
    out = sampled_only / "runs"
    where = ("--runs", out) if command == "simulate" else ("--runs", out, "--case", "simulation")
    result = invoke(command, "--controller", "pid,sampled-only", "--rate", "continuous", *where)
    assert_one_line_error(result, "--rate", "sampled-only", "continuous form")
    assert files_under(out) == []  # checked before any run, so no log of pid either


@pytest.mark.parametrize(
    ("value", "fragment"), [("fast", "expected a rate in Hz or 'continuous'"), ("-5", "must be > 0")]
)
def test_bad_rate_is_one_line(tmp_path, value: str, fragment: str) -> None:
    assert_one_line_error(invoke("simulate", "--rate", value, "--runs", tmp_path), "--rate", fragment)


def test_case_file_takes_continuous_and_integrator_keys(tmp_path) -> None:
    case = load_case(
        "simulation",
        ["case.control_rate=continuous", "case.log_rate=500", "integrator.rtol=1e-7", "integrator.max_step=2e-4"],
        duration=1.0,
    )
    spec = case.spec
    assert spec.continuous and spec.log_rate == 500.0 and spec.n_samples == 500
    assert spec.tolerances == Tolerances(rtol=1e-7, atol=Tolerances().atol, max_step=2e-4)


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("case.control_rate=fast", "must be one of"),
        ("case.log_rate=300", "control_rate / log_rate must be a whole number"),
        ("integrator.rtol=0", "must be > 0"),
        ("integrator.order=5", "unknown"),
    ],
)
def test_bad_time_model_keys(override: str, fragment: str) -> None:
    with pytest.raises(config.InputError) as error:
        load_case("simulation", [override], duration=1.0)
    assert fragment in str(error.value)


# --------------------------------------------------------------------------- log rate


def test_sampled_torques_are_period_means_hand_checked() -> None:
    """tau_d,j = (j+1) 1000 t held at 10 kHz, logged at 1 kHz: the mean of the 10 held values of
    log period L is (j+1) 1000 (L 1e-3 + 4.5e-4); u = tau_d + 20 (outside the 10-N m dead zone,
    so tau = u - 10); the adaptation value (t) is the one at the log instant."""
    spec = dataclasses.replace(
        load_case("simulation", duration=0.05, control_rate=10_000.0).spec, max_position_error=math.inf
    )
    run = loop.run_closed_loop(spec, ramp_kernel(1000.0, 20.0))
    assert len(run.time) == 50
    t_log = np.arange(50) * 1e-3
    expected = np.outer(1000.0 * (t_log + 4.5e-4), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(run.desired, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(run.commanded, expected + 20.0, rtol=1e-12)
    np.testing.assert_allclose(run.applied, expected + 10.0, rtol=1e-12)
    np.testing.assert_allclose(run.adaptation[:, 0], t_log, atol=1e-15)


def test_one_run_logged_at_two_rates() -> None:
    """The same 10-kHz run logged at 10 kHz and at 1 kHz: the states are the same at the shared
    instants, each 1-kHz torque is the mean of ten 10-kHz ones."""
    fine = load_case("disturbance", ["case.log_rate=10000"], duration=0.3, control_rate=10_000.0)
    coarse = load_case("disturbance", duration=0.3, control_rate=10_000.0)
    a = loop.run_closed_loop(fine.spec, _kernel("rafnn"))
    b = loop.run_closed_loop(coarse.spec, _kernel("rafnn"))
    assert len(a.time) == 3000 and len(b.time) == 300
    np.testing.assert_array_equal(a.position[::10], b.position)
    np.testing.assert_array_equal(a.adaptation[::10], b.adaptation)
    for name in ("desired", "commanded", "applied", "disturbance"):
        means = getattr(a, name).reshape(300, 10, 3).mean(axis=1)
        np.testing.assert_allclose(getattr(b, name), means, rtol=1e-12, atol=1e-9)


def test_continuous_torques_are_period_means() -> None:
    """Continuous run logged at 10 kHz and at 1 kHz: 1-kHz means = means of ten 10-kHz means (the
    two take different steps, so a tight tolerance makes them comparable)."""
    tight = ["integrator.rtol=1e-10", "integrator.atol=1e-12"]
    fine = load_case("disturbance", [*tight, "case.log_rate=10000"], duration=0.3, control_rate="continuous")
    coarse = load_case("disturbance", tight, duration=0.3, control_rate="continuous")
    a = loop.run_closed_loop(fine.spec, _kernel("pid"))
    b = loop.run_closed_loop(coarse.spec, _kernel("pid"))
    np.testing.assert_allclose(a.position[::10], b.position, atol=1e-9)
    for name in ("desired", "commanded", "applied", "disturbance"):
        means = getattr(a, name).reshape(300, 10, 3).mean(axis=1)
        np.testing.assert_allclose(getattr(b, name), means, rtol=1e-7, atol=1e-6)


def test_100_khz_run_is_logged_at_1_khz_in_bounded_memory() -> None:
    """10 s at 100 kHz (10^6 control periods): a 1-kHz-sized run, and memory that does not
    grow with the control rate (a 1-kHz-per-sample layout of 10^6 periods would need > 100 MB)."""
    case = load_case("simulation", duration=10.0, control_rate=100_000.0)
    kernel = _kernel("pid")
    loop.run_closed_loop(load_case("simulation", duration=0.01, control_rate=100_000.0).spec, kernel)  # compile
    tracemalloc.start()
    run = loop.run_closed_loop(case.spec, kernel)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert run.completed and len(run.time) == 10_000
    assert run.integration["control_periods"] == 1_000_000
    assert peak < 20e6, peak


# --------------------------------------------------------------------------- chunks


@pytest.mark.parametrize(
    ("rate", "method"),
    [(2000.0, "dopri5"), ("continuous", "dopri5"), ("continuous", "rosenbrock23"), ("continuous", "ros34pw2")],
)
def test_chunks_are_the_run_whatever_their_size(rate, method: str) -> None:
    """Non-cumulative chunks; concatenated they are the whole run, bit for bit, for any chunk size
    (with sensor noise on, drawn per chunk; the integrator's state, its Jacobian included, carries over)."""
    case = load_case(
        "disturbance",
        ["sensor.position_noise=1e-4", "sensor.velocity_noise=1e-3", f"integrator.method={method}"],
        duration=0.4,
        control_rate=rate,
    )
    whole = loop.run_closed_loop(case.spec, _kernel("rafnn"), seed=3)
    for size in (1, 7, 150):
        chunks = list(loop.iter_run_chunks(case.spec, _kernel("rafnn"), 3, size))
        assert all(len(c.time) <= size for c in chunks) and sum(len(c.time) for c in chunks) == 400
        for name in ("time", "position", "velocity", "desired", "applied", "disturbance", "adaptation", "ref_position"):
            np.testing.assert_array_equal(np.concatenate([getattr(c, name) for c in chunks]), getattr(whole, name))
        assert chunks[-1].integration == whole.integration


def test_a_failure_ends_the_chunks_and_the_last_carries_it() -> None:
    case = config.with_spec(load_case("simulation", duration=2.0), max_position_error=0.05)
    unstable = dataclasses.replace(
        load_gain_set("pid"),
        table={**load_gain_set("pid").table, "proportional": 0.0, "integral": 0.0, "derivative": 0.0},
    )
    kernel = build_controller(unstable).kernel(3, 1e-3, 0)
    chunks = list(loop.iter_run_chunks(case.spec, kernel, 0, 100))
    assert [c.status for c in chunks[:-1]] == ["completed"] * (len(chunks) - 1)
    assert chunks[-1].status == "diverged" and chunks[-1].failure_time is not None
    whole = loop.run_closed_loop(case.spec, kernel)
    assert sum(len(c.time) for c in chunks) == len(whole.time)
    assert chunks[-1].failure_time == whole.failure_time


def test_sensor_noise_streams_do_not_depend_on_the_draw_size() -> None:
    sensor = load_case("simulation", ["sensor.position_noise=1e-3", "sensor.velocity_noise=2e-3"]).spec.sensor
    one = loop._NoiseStreams(sensor, 3, 5).draw(1000)
    streams = loop._NoiseStreams(sensor, 3, 5)
    pieces = np.concatenate([streams.draw(n) for n in (1, 10, 300, 689)])
    np.testing.assert_array_equal(one, pieces)
    # the position stream is default_rng(seed), as before the log rate existed
    np.testing.assert_array_equal(one[:, :3], np.random.default_rng(5).normal(0.0, 1e-3, (1000, 3)))


_NO_JIT_SCRIPT = """
import json, sys
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute
out = {}
for method in ("dopri5", "rosenbrock23", "ros34pw2"):
    case = load_case("disturbance", [f"integrator.method={method}"], duration=0.05, control_rate="continuous")
    for name in ("rafnn", "nn", "pid"):
        out[f"{method}/{name}"] = execute(RunRequest(case, load_gain_set(name), 0)).position.tolist()
json.dump(out, sys.stdout)
"""


def test_continuous_kernels_run_without_the_jit() -> None:
    """NUMBA_DISABLE_JIT=1: the continuous loop runs as plain Python and gives the same states."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", _NO_JIT_SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    for key, position in json.loads(done.stdout).items():
        method, name = key.split("/")
        case = load_case("disturbance", [f"integrator.method={method}"], duration=0.05, control_rate="continuous")
        compiled = execute(RunRequest(case, load_gain_set(name), 0)).position
        np.testing.assert_allclose(np.array(position), compiled, rtol=1e-6, atol=1e-9)


def test_a_long_continuous_run_keeps_stepping_late_in_the_run() -> None:
    """Past t ≈ 32 s the clock's rounding of t + step left remainders before a log instant that
    were below the smallest step allowed there, and every continuous run stopped ("step too small").
    A 40-s PID run (the cheapest controller) must complete."""
    case = load_case("simulation", duration=40.0, control_rate="continuous")
    gain_set = load_gain_set("pid", "default")
    run = execute(RunRequest(case, gain_set, 0), build_controller(gain_set))
    assert run.completed, run.failure
    assert run.time[-1] == pytest.approx(40.0 - 1e-3)
