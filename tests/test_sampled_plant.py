"""The generic sampled loop (``sim/sampled_plant.py``): any plant through the plant contract.

The paper's arm through the generic loop gives the fast path's log to the bit (its plant function
is ``arm.acceleration`` over arrays, and the loop keeps the fast path's arithmetic order), and to
~1e-9 through the chain plant of its exact URDF; a serial chain (a 2-link arm written here, the
Franka Panda of example-robot-data) runs under PID and tracks; the loop's stop reasons.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from rafnn_cli.config import load_case, load_gain_set, load_robot
from rafnn_cli.controllers.base import STEP_SIGNATURE, ControllerKernel
from rafnn_cli.errors import InputError
from rafnn_cli.logs.robot_model import ArmModel, urdf
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import loop, plant, sampled_plant
from rafnn_cli.sim.specs import ChainArm, Disturbance, Run, SensorModel, SimulationSpec, SineReference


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


def _robots_share() -> Path:
    roots = sorted(Path(sys.prefix).glob("lib/python*/site-packages/cmeel.prefix/share/example-robot-data/robots"))
    if not roots:
        reason = "example-robot-data is not installed (.ci/run installs it)"
        if os.environ.get("RAFNN_REQUIRE_SERVICES") == "1":
            pytest.fail(f"RAFNN_REQUIRE_SERVICES=1: {reason}")
        pytest.skip(reason)
    return roots[0]


def panda() -> ChainArm:
    """The Franka Panda of example-robot-data, its 7 arm joints (base to hand), light joint friction."""
    path = _robots_share() / "panda_description/urdf/panda.urdf"
    serial = read_urdf_chain(path, tip="panda_hand")
    n = serial.n_joints
    return ChainArm(serial, (0.1,) * n, (0.0,) * n, (0.0,) * n, (0.0,) * n, str(path))


PANDA_HOME = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


def panda_spec_and_pid(duration: float = 10.0) -> tuple[SimulationSpec, ControllerKernel]:
    """A 10-s 1-kHz run of the Panda around its home pose under PID from its inertia at home
    (K_p = M_jj ω², K_d = 2 M_jj ω, K_i = K_p ω / 10, ω = 30 rad/s): the test's and the benchmark's."""
    robot = panda()
    n = robot.n_joints
    model = robot.chain
    from rafnn_cli.sim import chain

    mass = np.empty((n, n))
    chain.mass_matrix(*model.arrays()[:6], np.array(PANDA_HOME), mass)
    inertia = np.diag(mass).copy()
    omega = 30.0
    controller = _pid(inertia * omega**2, 2.0 * inertia * omega, inertia * omega**3 / 10.0, limit=87.0)
    spec = _chain_spec(
        robot,
        duration=duration,
        reference=SineReference((0.2,) * n, (0.5,) * n, (0.0,) * n, PANDA_HOME),
        initial_position=PANDA_HOME,
        torque_limit=(87.0,) * n,
    )
    return spec, controller


def test_the_panda_tracks_under_pid() -> None:
    spec, controller = panda_spec_and_pid(duration=3.0)
    run = loop.run_closed_loop(spec, controller)
    assert run.completed and run.position.shape == (3000, 7)
    assert _steady_rms(run) < 0.05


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


def test_a_chain_refuses_the_continuous_time_model(tmp_path: Path) -> None:
    spec = _chain_spec(_two_link(tmp_path), control_rate=math.inf)
    with pytest.raises(InputError, match="not yet for serial-chain robots"):
        loop.run_closed_loop(spec, _probe((0.0, 0.0)))


def test_the_plant_path_is_checked() -> None:
    spec = load_case("simulation", duration=0.01).spec
    with pytest.raises(ValueError, match="plant must be one of"):
        loop.run_closed_loop(spec, _probe((0.0, 0.0, 0.0)), plant="chain")
    loop.run_closed_loop(dataclasses.replace(spec, sensor=SensorModel()), _probe((0.0, 0.0, 0.0)), plant="generic")
