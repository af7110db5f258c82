"""The generic sampled loop (``sim/sampled_plant.py``): any plant through the plant contract.

The paper's arm through the generic loop gives the fast path's log to the bit (its plant function
is ``arm.acceleration`` over arrays, and the loop keeps the fast path's arithmetic order), and to
~1e-9 through the chain plant of its exact URDF; a serial chain (a 2-link arm written here, the
Franka Panda of example-robot-data) runs under PID and tracks; the loop's stop reasons.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from rafnn_cli.config import load_case, load_gain_set, load_robot
from rafnn_cli.controllers.base import STEP_SIGNATURE, ControllerKernel
from rafnn_cli.logs.robot_model import ArmModel, urdf
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import loop, plant, sampled_plant
from rafnn_cli.sim.specs import ChainArm, Disturbance, Run, SensorModel, SimulationSpec, SineReference
from tests.robot_support import robots_share


def _same_runs(one: Run, other: Run) -> None:
    for field in (*loop.OUTPUTS, "time"):
        np.testing.assert_array_equal(getattr(one, field), getattr(other, field), err_msg=field)
    assert (one.status, one.failure_time) == (other.status, other.failure_time)


def _kernel(name: str, spec: SimulationSpec) -> ControllerKernel:
    from rafnn_cli import runner

    return runner.build_controller(load_gain_set(name)).kernel(3, spec.control_period, 1)


# --------------------------------------------------------------------------- the paper's arm


@pytest.mark.parametrize("name", ["pid", "rafnn"])
def test_the_paper_arm_through_the_generic_loop_is_the_fast_path_to_the_bit(name: str) -> None:
    """Noise, encoder, a disturbance, log decimation, two RK4 substeps, and a run that stops:
    PID through its direct copy of each loop, RAFNN through the function pointer."""
    noisy = ["sensor.position_noise=0.001", "sensor.velocity_noise=0.01", "sensor.encoder_resolution=0.0001"]
    cases = [
        load_case("disturbance", [*noisy, "case.log_rate=500.0"], duration=0.6, control_rate=2000.0).spec,
        dataclasses.replace(
            load_case("simulation", ["case.max_position_error=0.05"], duration=0.5).spec, plant_substeps=2
        ),
    ]
    for spec in cases:
        kernel = _kernel(name, spec)
        fast = loop.run_closed_loop(spec, kernel, seed=1)
        generic = loop.run_closed_loop(spec, kernel, seed=1, plant="generic")
        _same_runs(fast, generic)
        assert generic.integration["plant"] == "paper-arm (generic loop)" and "plant" not in fast.integration
    assert not loop.run_closed_loop(cases[1], _kernel(name, cases[1]), plant="generic").completed


def _paper_chain(tmp_path: Path) -> ChainArm:
    """The paper's arm as a serial chain, by its exact URDF (point masses at the link tips)."""
    parameters, names, _ = load_robot("paper-3link")
    path = tmp_path / "paper.urdf"
    path.write_text(urdf(ArmModel("paper-3link", names, tuple(parameters.lengths), tuple(parameters.masses))))
    serial = read_urdf_chain(path, gravity=(0.0, 0.0, -parameters.gravity))
    return ChainArm(
        serial,
        parameters.viscous_friction,
        parameters.coulomb_friction,
        parameters.deadzone_right,
        parameters.deadzone_left,
        str(path),
    )


def test_the_chain_plant_of_the_paper_arms_urdf_gives_the_fast_paths_log(tmp_path: Path) -> None:
    spec = load_case("disturbance", ["sensor.encoder_resolution=0.0001"], duration=1.0).spec
    kernel = _kernel("pid", spec)
    fast = loop.run_closed_loop(spec, kernel)
    chain = loop.run_closed_loop(dataclasses.replace(spec, arm=_paper_chain(tmp_path)), kernel)
    assert chain.completed and chain.integration["plant"] == "serial-chain (generic loop)"
    for field in ("position", "velocity", "desired", "applied", "disturbance"):
        scale = max(1.0, float(np.max(np.abs(getattr(fast, field)))))
        assert np.max(np.abs(getattr(chain, field) - getattr(fast, field))) <= 1e-9 * scale, field


def test_rk4_period_any_is_the_fast_paths_rk4_period() -> None:
    spec = load_case("disturbance", duration=0.1).spec
    robot = plant.plant_of(spec.arm)
    table = loop.disturbance_table(spec.disturbances, 3)
    q, qd = np.array([0.3, -0.2, 0.1]), np.array([0.5, 1.0, -2.0])
    q_any, qd_any = q.copy(), qd.copy()
    for k in range(40):
        applied = np.array([20.0 * math.sin(k), -5.0, 3.0])
        loop.rk4_period(q, qd, applied, 0.5 + k * 1e-3, 1e-3, 3, robot.model, table)
        status = sampled_plant.rk4_period_any(
            robot.acceleration, robot.model, q_any, qd_any, applied, 0.5 + k * 1e-3, 1e-3, 3, table
        )
        assert status == 0
        np.testing.assert_array_equal(q_any, q)
        np.testing.assert_array_equal(qd_any, qd)


# --------------------------------------------------------------------------- a serial chain


def _two_link(tmp_path: Path, masses: tuple[float, float] = (2.0, 1.0)) -> ChainArm:
    path = tmp_path / "two-link.urdf"
    path.write_text(urdf(ArmModel("two-link", ("shoulder", "elbow"), (0.5, 0.4), masses)))
    return ChainArm(read_urdf_chain(path), (0.2, 0.1), (0.5, 0.3), (1.0, 0.5), (-1.0, -0.5), str(path))


def _chain_spec(robot: ChainArm, duration: float = 2.0, **changes: object) -> SimulationSpec:
    n = robot.n_joints
    base = SimulationSpec(
        arm=robot,
        reference=SineReference(amplitude=(0.3,) * n, frequency=(0.5,) * n, phase=(0.0,) * n, offset=(0.0,) * n),
        duration=duration,
        control_rate=1000.0,
        torque_limit=(200.0,) * n,
        initial_position=(0.0,) * n,
        initial_velocity=(0.0,) * n,
        joint_names=robot.chain.joint_names,
    )
    return dataclasses.replace(base, **changes)


def _pid(
    proportional: np.ndarray, derivative: np.ndarray, integral: np.ndarray, limit: float = 200.0
) -> ControllerKernel:
    """PID for n joints (the kernel reads n from its arrays): K_p, K_i, K_d, output and integral limits."""
    from rafnn_cli.controllers import _pid_kernels

    n = proportional.shape[0]
    gains = np.concatenate([proportional, integral, derivative, np.full(n, limit), np.full(n, 10.0)])
    return ControllerKernel(
        step=_pid_kernels.pid_step,
        gains=gains.astype(np.float64),
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(2 * n),
        adaptation_names=tuple(f"integral_{j + 1}" for j in range(n)),
    )


def _steady_rms(run: Run) -> float:
    error = run.tracking_error
    half = error.shape[0] // 2
    return float(np.sqrt(np.mean(np.sum(error[half:] ** 2, axis=1))))


def test_a_two_link_chain_tracks_under_pid(tmp_path: Path) -> None:
    robot = _two_link(tmp_path)
    spec = _chain_spec(robot, disturbances=(Disturbance("push", (3.0, -2.0), 7.0, 0.0, 0.5),))
    controller = _pid(np.array([400.0, 200.0]), np.array([40.0, 20.0]), np.array([200.0, 100.0]))
    run = loop.run_closed_loop(spec, controller)
    assert run.completed and run.position.shape == (2000, 2)
    assert run.joint_names == ("shoulder", "elbow")
    assert _steady_rms(run) < 0.02  # 0.3-rad sines, gravity, friction, a disturbance
    free = loop.run_closed_loop(spec, _pid(np.zeros(2), np.zeros(2), np.zeros(2)))
    assert _steady_rms(free) > 0.1  # the controller does the tracking
    # the dead zone of the plant: |u| ≤ d_r gives no torque; the disturbance's exact mean is logged
    assert np.all(np.abs(run.applied) <= np.maximum(np.abs(run.commanded) - 0.5, 0.0) + 1e-12)
    assert np.all(run.disturbance[:500] == 0.0) and np.any(run.disturbance[600:, 0] != 0.0)
    pointer = loop.run_closed_loop(spec, controller, direct=False)  # PID's direct copy = the pointer loop
    _same_runs(run, pointer)


def test_the_chain_loop_is_driven_by_the_applied_torque_over_each_period(tmp_path: Path) -> None:
    """The loop's trajectory equals rk4_period_any driven by τ = D(sat(u)) from the recorded state."""
    robot = _two_link(tmp_path)
    spec = _chain_spec(robot, duration=0.05, plant_substeps=2, torque_limit=(30.0, 30.0))
    run = loop.run_closed_loop(spec, _probe((50.0, -10.0)))
    robot_plant = plant.plant_of(robot)
    table = loop.disturbance_table((), 2)
    q, qd = np.zeros(2), np.zeros(2)
    expected_applied = np.array([29.0, -9.5])  # sat to ±30, then the dead zone (1.0, −0.5)
    np.testing.assert_array_equal(run.applied, np.tile(expected_applied, (len(run.time), 1)))
    for k in range(len(run.time)):
        np.testing.assert_array_equal(run.position[k], q)
        np.testing.assert_array_equal(run.velocity[k], qd)
        sampled_plant.rk4_period_any(
            robot_plant.acceleration, robot_plant.model, q, qd, expected_applied, k * 1e-3, 1e-3, 2, table
        )
    assert abs(run.position[-1, 0]) > 1e-4


@pytest.mark.parametrize("name", ["pid", "rafnn", "nn"])
def test_the_panda_tracks_with_its_gain_sets(name: str) -> None:
    """The shipped ``panda-nominal`` case (7 joints, the chain plant from example-robot-data, its
    dead zone and friction, a small τ0) under the ``panda`` gain sets the robot's rule derives."""
    from rafnn_cli import runner

    robots_share()
    spec = load_case("panda-nominal", duration=3.0).spec
    kernel = runner.build_controller(load_gain_set(name, "panda")).kernel(7, spec.control_period, 0)
    run = loop.run_closed_loop(spec, kernel)
    assert run.completed and run.position.shape == (3000, 7)
    assert run.integration["plant"] == "serial-chain (generic loop)"
    motion = run.ref_position[1500:] - run.ref_position[0]
    # steady RMS of ‖e‖ under 15 % of the reference's motion (0.70 rad: 0.3-rad sines on 7 joints);
    # PID's worst joint is the light wrist, whose dead zone its derived gains barely overcome
    assert _steady_rms(run) < 0.15 * float(np.sqrt(np.mean(np.sum(motion**2, axis=1))))


# --------------------------------------------------------------------------- stop reasons


@njit(STEP_SIGNATURE, cache=True)
def probe_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """A fixed command per joint (its gains), a fault from ``layout[0]`` seconds on (0: never)."""
    for j in range(q.shape[0]):
        out_desired[j] = gains[j]
        out_commanded[j] = gains[j]
        out_adaptation[j] = q[j]
    return 1 if layout[0] > 0 and t >= layout[0] * 1e-3 else 0


def _probe(commanded: tuple[float, ...], fault_at_ms: int = 0) -> ControllerKernel:
    return ControllerKernel(
        step=probe_step,
        gains=np.array(commanded, dtype=np.float64),
        layout=np.array([fault_at_ms], dtype=np.int64),
        initial_state=np.zeros(1),
        adaptation_names=tuple(f"q{j + 1}" for j in range(len(commanded))),
    )


def test_the_generic_loop_stops_and_says_why(tmp_path: Path) -> None:
    robot = _two_link(tmp_path)
    fault = loop.run_closed_loop(_chain_spec(robot, duration=0.1), _probe((1.0, 1.0), fault_at_ms=30))
    assert fault.failure == "the controller reported a fault" and len(fault.time) == 31
    assert fault.failure_time == pytest.approx(0.030)
    torque = loop.run_closed_loop(_chain_spec(robot, duration=0.1, max_desired_torque=5.0), _probe((1.0, 5.5)))
    assert torque.failure == "the controller's desired torque exceeded the case's max_desired_torque"
    assert len(torque.time) == 1
    lost = loop.run_closed_loop(_chain_spec(robot, duration=1.0, max_position_error=0.1), _probe((0.0, 0.0)))
    assert lost.failure == "the tracking error exceeded the case's max_position_error"
    assert 0.107 < lost.failure_time < 0.111  # the arm hangs at rest; 0.3 sin(πt) passes 0.1 rad at t = 0.1082 s
    infinite = loop.run_closed_loop(_chain_spec(robot, duration=0.1), _probe((math.inf, 0.0)))
    assert infinite.failure == "a state or torque became non-finite (NaN or inf)" and len(infinite.time) == 1
    # a massless second link: M is singular, the plant cannot form q̈ and the state is not finite
    singular = loop.run_closed_loop(_chain_spec(_two_link(tmp_path, (2.0, 0.0)), duration=0.1), _probe((1.0, 1.0)))
    assert singular.failure == "a state or torque became non-finite (NaN or inf)"
    assert singular.failure_time == 0.0


def test_the_plant_path_is_checked() -> None:
    spec = load_case("simulation", duration=0.01).spec
    with pytest.raises(ValueError, match="plant must be one of"):
        loop.run_closed_loop(spec, _probe((0.0, 0.0, 0.0)), plant="chain")
    loop.run_closed_loop(dataclasses.replace(spec, sensor=SensorModel()), _probe((0.0, 0.0, 0.0)), plant="generic")


# --------------------------------------------------------------------------- the batch


def _assert_batch_is_single_runs(configs: list, result: object, windows: object, plant: str = "auto") -> set[str]:  # type: ignore[type-arg]
    """Per configuration: the batch's status, samples, last period and steady torques equal a
    single run's, its RMS error the run's to rounding."""
    statuses = set()
    for index, config in enumerate(configs):
        run = loop.run_closed_loop(config.spec, config.controller, config.seed, plant=plant)
        statuses.add(run.status)
        assert result.failure(index) == run.failure  # type: ignore[attr-defined]
        assert result.recorded[index] == len(run.time)  # type: ignore[attr-defined]
        if not run.completed:
            assert result.last_period[index] * config.spec.control_period == run.failure_time  # type: ignore[attr-defined]
            continue
        first = windows.window_first  # type: ignore[attr-defined]
        np.testing.assert_array_equal(result.steady_torque[index], run.applied[first:])  # type: ignore[attr-defined]
        error = run.tracking_error[first:]
        rms = np.sqrt(np.mean(np.sum(error**2, axis=1)))
        assert result.summary[index, 0] == pytest.approx(rms, rel=1e-12)  # type: ignore[attr-defined]
    return statuses


def test_the_batch_of_chains_equals_single_runs(tmp_path: Path) -> None:
    from rafnn_cli.sim import batch

    robot = _two_link(tmp_path)
    noisy = SensorModel(position_noise=1e-3, velocity_noise=1e-2, encoder_resolution=1e-4)
    push = (Disturbance("push", (3.0, -2.0), 7.0, 0.0, 0.3),)
    controller = _pid(np.array([400.0, 200.0]), np.array([40.0, 20.0]), np.array([200.0, 100.0]))
    configs = [
        batch.BatchConfig(_chain_spec(robot, duration=1.0), controller, 0),
        batch.BatchConfig(_chain_spec(robot.with_point_mass(1, 0.5, (0.0, 0.0, -0.4)), duration=1.0), controller, 0),
        batch.BatchConfig(_chain_spec(robot, duration=1.0, sensor=noisy, disturbances=push), controller, 3),
        batch.BatchConfig(_chain_spec(robot, duration=1.0, sensor=noisy), controller, 4),
        batch.BatchConfig(_chain_spec(robot, duration=1.0, max_position_error=0.002), controller, 0),
    ]
    windows = batch.Windows(500)
    result = batch.simulate_batch(configs, windows, jobs=2)
    assert _assert_batch_is_single_runs(configs, result, windows) == {"completed", "diverged"}
    again = batch.simulate_batch(configs[::-1], windows, jobs=1)
    np.testing.assert_array_equal(again.summary[::-1], result.summary)


def test_the_batch_runs_the_paper_arm_through_the_generic_loop_as_its_fast_path() -> None:
    from rafnn_cli.sim import batch

    spec = load_case("disturbance", ["sensor.position_noise=0.001"], duration=0.5).spec
    configs = [batch.BatchConfig(spec, _kernel(name, spec), 2) for name in ("pid", "rafnn")]
    windows = batch.Windows(200)
    fast = batch.simulate_batch(configs, windows, jobs=1)
    generic = batch.simulate_batch(configs, windows, jobs=1, plant="generic")
    np.testing.assert_array_equal(generic.summary, fast.summary)
    np.testing.assert_array_equal(generic.status, fast.status)
    for one, other in zip(generic.steady_torque, fast.steady_torque, strict=True):
        np.testing.assert_array_equal(one, other)
