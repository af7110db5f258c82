"""The continuous time model for any plant: ``sim/continuous.py``'s kernel for any plant and the
lanes of ``sim/lockstep.py``.

- The paper's arm through the kernel for any plant (its step ``paper_arm_acceleration`` through a
  function pointer, n = 3 read from the arrays) gives the fast path's numbers bit for bit: every
  controller, every method, sensor noise and the injected disturbance on, in chunks, and when the
  run stops (each stop reason).
- The paper's arm as a serial chain (its exact URDF, the chain plant, which equals ``sim/arm.py``
  to rounding, tests/test_plant.py) gives the fast path's run to the integrator's tolerance.
- A 2-joint chain (a URDF written here) completes in continuous time under PID with every method,
  and meets its reference; each stop reason ends a chain's run and says why; a plant that cannot
  form q̈ ends it as non-finite; the Franka Panda (example-robot-data, skipped when absent, as in
  tests/test_chain.py) completes a PID run.
- A lane of one chain member is its single run; a lane of the paper's arm through the kernel for
  any plant is the fast lane.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from rafnn_cli import runner
from rafnn_cli.config import load_case, load_gain_set, load_robot, with_spec
from rafnn_cli.controllers import _pid_kernels
from rafnn_cli.controllers.base import RATE_SIGNATURE, ControllerKernel, no_projection
from rafnn_cli.controllers.signatures import ready
from rafnn_cli.logs.robot_model import ArmModel, urdf
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import continuous, lockstep, loop, plant
from rafnn_cli.sim.batch import BatchConfig
from rafnn_cli.sim.signals import disturbance_table, external_torque, external_torque_into
from rafnn_cli.sim.specs import (
    STATUS_CONTROLLER_FAULT,
    STATUS_NON_FINITE,
    STATUS_STEP_TOO_SMALL,
    STATUS_TEXT,
    STATUS_TORQUE_BOUND,
    STATUS_TRACKING_LOST,
    ChainArm,
    Disturbance,
    SensorModel,
    SimulationSpec,
    SineReference,
    Tolerances,
)
from tests.sampled_only_controller import failing_continuous_kernel
from tests.test_chain import _robots, _robots_share

FIELDS = ("position", "velocity", "desired", "commanded", "applied", "disturbance", "adaptation")
CONTROLLERS = {"pid": "default", "rafnn": "default", "nn": "default"}
DURATION = 0.2
SENSOR = SensorModel(position_noise=2e-4, velocity_noise=5e-3)


def _paper_case(method: str, duration: float = DURATION):
    """The paper's disturbance case in continuous time, sensor noise on, the given method."""
    case = load_case("disturbance", duration=duration, control_rate="continuous")
    disturbances = tuple(dataclasses.replace(term, onset=min(term.onset, 0.05)) for term in case.spec.disturbances)
    tolerances = dataclasses.replace(case.spec.tolerances, method=method)
    return with_spec(case, sensor=SENSOR, disturbances=disturbances, tolerances=tolerances)


def _kernel(controller: str, n_joints: int = 3) -> ControllerKernel:
    return runner.build_controller(load_gain_set(controller, CONTROLLERS[controller])).kernel(n_joints, 0.0, 0)


def assert_same_run(first: loop.Run, second: loop.Run) -> None:
    """Every logged array, the status, the failure and the integrator's counts, bit for bit."""
    for name in (*FIELDS, "time", "ref_position"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name), err_msg=name)
    assert (first.status, first.failure, first.failure_time) == (second.status, second.failure, second.failure_time)
    assert first.integration == second.integration


# --------------------------------------------------------------------------- the paper's arm, both paths


@pytest.mark.slow
@pytest.mark.parametrize("method", list(continuous.METHODS))
@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_the_paper_arm_through_the_kernel_for_any_plant_is_the_fast_path(controller: str, method: str) -> None:
    spec = _paper_case(method).spec
    fast = loop.run_closed_loop(spec, _kernel(controller), seed=3)
    generic = loop.run_closed_loop(spec, _kernel(controller), seed=3, plant="generic")
    assert fast.completed and fast.integration["steps_rejected"] > 0
    assert_same_run(fast, generic)


def test_the_kernel_for_any_plant_carries_its_integrator_across_chunks() -> None:
    """In chunks of 7 log samples (ROS34PW2: the Jacobian of 2n columns and its age carried)."""
    spec = _paper_case("ros34pw2").spec
    whole = loop.run_closed_loop(spec, _kernel("rafnn"), seed=3)
    engine = loop._Engine(spec, _kernel("rafnn"), 3, plant="generic")
    assert engine.continuous_kernel is continuous.plant_continuous_chunk  # not the fast path
    assert loop._Engine(spec, _kernel("rafnn"), 3).continuous_kernel is continuous.continuous_chunk
    chunks = []
    while not engine.finished:
        chunks.append(engine.advance(7))
    for name in FIELDS:
        np.testing.assert_array_equal(np.concatenate([getattr(c, name) for c in chunks]), getattr(whole, name))
    assert chunks[-1].integration == whole.integration


# the stops every plant reaches the same way: (spec changes, failing controller, status)
PLANT_INDEPENDENT_STOPS = {
    "step too small": (
        {"tolerances": Tolerances(rtol=1e-13, atol=1e-16, method="dopri5")},
        None,
        STATUS_STEP_TOO_SMALL,
    ),
    "controller fault": ({}, {"fault_at": 0.0105}, STATUS_CONTROLLER_FAULT),
    "non-finite": ({}, {"infinite_command_at": 0.0105}, STATUS_NON_FINITE),
}
STOPS = {
    "torque bound": ({"max_desired_torque": 250.0}, None, STATUS_TORQUE_BOUND),
    "tracking lost": ({"max_position_error": 0.0502}, None, STATUS_TRACKING_LOST),
    **PLANT_INDEPENDENT_STOPS,
}


@pytest.mark.parametrize("stop", list(STOPS))
def test_each_stop_reason_is_the_fast_paths_on_the_kernel_for_any_plant(stop: str) -> None:
    changes, failing, status = STOPS[stop]
    case = _paper_case("dopri5", duration=0.05)
    spec = dataclasses.replace(case.spec, **changes)

    def kernel() -> ControllerKernel:
        return failing_continuous_kernel(**failing) if failing else _kernel("pid")

    fast = loop.run_closed_loop(spec, kernel(), seed=3)
    generic = loop.run_closed_loop(spec, kernel(), seed=3, plant="generic")
    assert fast.failure == STATUS_TEXT[status]
    assert_same_run(fast, generic)


@pytest.fixture(scope="module")
def paper_chain(tmp_path_factory: pytest.TempPathFactory) -> ChainArm:
    """The paper's arm as a serial chain, by its exact URDF (as tests/test_plant.py builds it)."""
    paper, names, _ = load_robot("paper-3link")
    path = Path(tmp_path_factory.mktemp("urdf")) / "paper.urdf"
    path.write_text(urdf(ArmModel("paper-3link", names, tuple(paper.lengths), tuple(paper.masses))))
    serial = read_urdf_chain(path, gravity=(0.0, 0.0, -paper.gravity))
    return ChainArm(
        serial, paper.viscous_friction, paper.coulomb_friction, paper.deadzone_right, paper.deadzone_left, str(path)
    )


@pytest.mark.parametrize("method", list(continuous.METHODS))
def test_the_paper_arm_as_a_chain_runs_as_the_fast_path_to_the_tolerance(paper_chain: ChainArm, method: str) -> None:
    """Two plants equal to rounding, two step sequences: the runs agree to the integrator's
    tolerance (rtol max|q| + atol on q, 1e-2 relative on the mean torques)."""
    case = _paper_case(method)
    fast = loop.run_closed_loop(case.spec, _kernel("pid"), seed=3)
    as_chain = loop.run_closed_loop(dataclasses.replace(case.spec, arm=paper_chain), _kernel("pid"), seed=3)
    assert fast.completed and as_chain.completed
    tolerances = case.spec.tolerances
    bound = 10 * (tolerances.rtol * float(np.abs(fast.position).max()) + tolerances.atol)
    np.testing.assert_allclose(as_chain.position, fast.position, rtol=0, atol=bound)
    scale = float(np.abs(fast.applied).max())
    np.testing.assert_allclose(as_chain.applied, fast.applied, rtol=0, atol=1e-2 * scale)


# --------------------------------------------------------------------------- any chain

TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two-link">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>
  </link>
  <link name="fore">
    <inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="5"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="fore"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="5"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def two_link(tmp_path_factory: pytest.TempPathFactory) -> ChainArm:
    path = Path(tmp_path_factory.mktemp("urdf")) / "two-link.urdf"
    path.write_text(TWO_LINK_URDF)
    return ChainArm(read_urdf_chain(path), (0.5, 0.3), (0.2, 0.1), (0.05, 0.02), (-0.04, -0.03), str(path))


def chain_spec(robot: ChainArm, duration: float = 0.5, **changes: object) -> SimulationSpec:
    """A sine on every joint of ``robot``, continuous time, an injected disturbance from 0.2 s."""
    n = robot.n_joints
    spec = SimulationSpec(
        arm=robot,
        reference=SineReference(amplitude=(0.3,) * n, frequency=(0.5,) * n, phase=(0.0,) * n, offset=(0.1,) * n),
        duration=duration,
        control_rate=math.inf,
        torque_limit=(200.0,) * n,
        initial_position=(0.1,) * n,
        initial_velocity=(0.0,) * n,
        disturbances=(Disturbance("bump", tuple(0.5 * (j + 1) for j in range(n)), 2.0 * np.pi, 0.0, 0.2),),
        sensor=SENSOR,
        max_position_error=1.0,
        max_desired_torque=1e4,
        joint_names=robot.chain.joint_names,
    )
    return dataclasses.replace(spec, **changes)


def chain_pid(robot: ChainArm, bandwidth: float = 30.0) -> ControllerKernel:
    """PID for ``robot``: per joint k_p = M_jj ω², k_d = 2 M_jj ω, k_i = k_p ω / 5 from M(0)'s diagonal."""
    n = robot.n_joints
    model = plant.pack_chain(robot.chain, np.zeros(n), np.zeros(n))
    ready(plant.chain_inverse)
    diagonal = np.empty(n)
    for j in range(n):
        qdd, tau = np.zeros(n), np.empty(n)
        qdd[j] = 1.0
        gravity = np.empty(n)
        plant.chain_inverse(np.zeros(n), np.zeros(n), np.zeros(n), model, gravity)
        plant.chain_inverse(np.zeros(n), np.zeros(n), qdd, model, tau)
        diagonal[j] = tau[j] - gravity[j]
    kp = diagonal * bandwidth**2
    gains = np.concatenate([kp, kp * bandwidth / 5.0, 2.0 * diagonal * bandwidth, np.full(n, 150.0), np.ones(n)])
    return ControllerKernel(
        step=_pid_kernels.pid_step,
        gains=gains,
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(2 * n),
        adaptation_names=tuple(f"integral_{j + 1}" for j in range(n)),
        rate=_pid_kernels.pid_rate,
        project=_pid_kernels.pid_project,
        n_integrated=n,
    )


@pytest.mark.parametrize("method", list(continuous.METHODS))
def test_a_two_link_chain_completes_under_pid_and_tracks(two_link: ChainArm, method: str) -> None:
    spec = chain_spec(two_link, tolerances=Tolerances(method=method))
    run = loop.run_closed_loop(spec, chain_pid(two_link), seed=1)
    assert run.completed, run.failure
    assert run.position.shape == (500, 2) and run.adaptation.shape == (500, 2)
    info = run.integration
    assert info["steps_accepted"] >= 500 and info["rhs_evaluations"] > info["steps_accepted"]
    late = run.time >= 0.25
    assert np.abs(run.tracking_error[late]).max() < 0.05  # PID at 30 rad/s follows the 0.3-rad sine
    assert np.abs(run.disturbance[run.time < 0.19]).max() == 0.0 and np.abs(run.disturbance[:, 1]).max() > 0.9


def test_a_chain_uses_its_own_dead_zone(two_link: ChainArm) -> None:
    """A constant command inside joint 2's dead zone (0.015 < d_r = 0.02) applies nothing there, and
    a command outside joint 1's applies u − d_r: the dead zone is the chain's, per joint."""
    spec = chain_spec(two_link, duration=0.01, sensor=SensorModel(), disturbances=())
    kernel = _constant_kernel((0.5, 0.015))
    run = loop.run_closed_loop(spec, kernel, seed=0)
    assert run.completed
    np.testing.assert_allclose(run.applied[:, 0], 0.5 - 0.05, rtol=1e-12)
    np.testing.assert_array_equal(run.applied[:, 1], 0.0)


@njit(RATE_SIGNATURE, cache=True)
def _constant_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):  # pragma: no cover - compiled
    """tau_d = u = gains[j] on joint j; logs t."""
    for j in range(q.shape[0]):
        out_desired[j] = gains[j]
        out_commanded[j] = gains[j]
    out_adaptation[0] = t
    return 0


def _constant_kernel(torques: tuple[float, ...]) -> ControllerKernel:
    return ControllerKernel(
        step=_pid_kernels.pid_step,
        gains=np.array(torques, dtype=np.float64),
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(1),
        adaptation_names=("time",),
        rate=_constant_rate,
        project=no_projection,
        n_integrated=0,
    )


CHAIN_STOPS = {
    "torque bound": ({"max_desired_torque": 1.0}, None, STATUS_TORQUE_BOUND),
    "tracking lost": ({"max_position_error": 1e-3}, None, STATUS_TRACKING_LOST),
    **PLANT_INDEPENDENT_STOPS,
}


@pytest.mark.parametrize("stop", list(CHAIN_STOPS))
def test_each_stop_reason_ends_a_chains_run(two_link: ChainArm, stop: str) -> None:
    changes, failing, status = CHAIN_STOPS[stop]
    spec = chain_spec(two_link, duration=0.05, **changes)
    kernel = failing_continuous_kernel(**failing) if failing else chain_pid(two_link)
    run = loop.run_closed_loop(spec, kernel, seed=1)
    assert run.status == "diverged" and run.failure == STATUS_TEXT[status]
    assert run.failure_time is not None and 0.0 <= run.failure_time < 0.05
    assert np.all(np.isfinite(run.position))


def _failing_plant(limit: float) -> plant.Plant:
    """The 2-link chain's plant, except that it cannot form q̈ once |q_1| > ``limit``: it then
    returns 1 and leaves finite numbers in its output (what a non-positive-definite M can do)."""
    chain_acceleration = plant.chain_acceleration

    @njit(plant.PLANT_SIGNATURE, cache=False)
    def acceleration(q, qd, tau, model, out_qdd):  # pragma: no cover - compiled
        status = chain_acceleration(q, qd, tau, model, out_qdd)
        return 1 if abs(q[0] - 0.1) > limit else status

    return acceleration


def test_a_plant_that_cannot_form_the_acceleration_ends_the_run_as_non_finite(
    two_link: ChainArm, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = plant.plant_of(two_link)
    ready(original.acceleration)
    failing = dataclasses.replace(original, acceleration=_failing_plant(0.02))
    monkeypatch.setattr(loop, "plant_of", lambda robot: failing)
    run = loop.run_closed_loop(chain_spec(two_link, duration=0.3), chain_pid(two_link), seed=1)
    assert run.status == "diverged" and run.failure == STATUS_TEXT[STATUS_NON_FINITE]
    assert 0.0 < run.failure_time < 0.3
    assert np.abs(run.position[:, 0] - 0.1).max() <= 0.02 + 1e-3  # stopped where the plant gave up


def test_the_panda_completes_a_continuous_pid_run() -> None:
    share = _robots_share()
    relative, tip, _ = _robots()["panda"]
    panda = read_urdf_chain(share / relative, tip=tip)
    n = panda.n_joints
    robot = ChainArm(panda, (0.1,) * n, (0.01,) * n, (0.0,) * n, (0.0,) * n, str(share / relative))
    spec = chain_spec(robot, duration=0.3, sensor=SensorModel(), disturbances=())  # a light wrist: no bump
    run = loop.run_closed_loop(spec, chain_pid(robot), seed=1)
    assert run.completed, run.failure
    assert run.position.shape == (300, 7)
    assert np.abs(run.tracking_error[run.time >= 0.2]).max() < 0.05


# --------------------------------------------------------------------------- lanes


def test_a_lane_of_one_chain_member_is_its_single_run(two_link: ChainArm) -> None:
    spec = chain_spec(two_link, duration=0.2)
    single = loop.run_closed_loop(spec, chain_pid(two_link), seed=2)
    lane = lockstep.simulate_lane([BatchConfig(spec, chain_pid(two_link), 2)])
    assert lane.status[0] == 0 and lane.recorded[0] == len(single.time)
    for name in FIELDS:
        np.testing.assert_array_equal(lane.outputs[name][0], getattr(single, name), err_msg=name)
    assert lane.counts[0, lockstep.C_ACCEPTED] == single.integration["steps_accepted"]


def test_the_paper_arms_lane_through_the_kernel_for_any_plant_is_the_fast_lane() -> None:
    spec = _paper_case("ros34pw2").spec
    configs = [
        BatchConfig(dataclasses.replace(spec, initial_position=(0.01 * i, 0.0, 0.0)), _kernel("rafnn"), i)
        for i in range(3)
    ]
    paper_plant = plant.plant_of(spec.arm)
    assert lockstep.lane_kernel_for(paper_plant)[0] is lockstep.lane_kernel
    assert lockstep.lane_kernel_for(paper_plant, generic=True)[0] is lockstep.plant_lane_kernel
    fast = lockstep.simulate_lane(configs)
    generic = lockstep.simulate_lane(configs, generic=True)
    np.testing.assert_array_equal(fast.status, generic.status)
    np.testing.assert_array_equal(fast.counts, generic.counts)
    for name in FIELDS:
        np.testing.assert_array_equal(fast.outputs[name], generic.outputs[name], err_msg=name)


# --------------------------------------------------------------------------- the external torques, n joints


@njit(cache=True)
def _external_into(t, table, n):  # pragma: no cover - compiled
    out = np.full(n, np.nan)
    external_torque_into(t, table, out)
    return out


@pytest.mark.parametrize("n", [2, 3, 7])
def test_external_torque_into_sums_the_active_terms_of_n_joints(n: int) -> None:
    """Per joint, the sum of amplitude_j sin(ω t + φ) over the terms whose onset has passed; for
    n = 3 the numbers of the 3-joint ``external_torque``, bit for bit."""
    terms = (
        Disturbance("a", tuple(0.5 + j for j in range(n)), 3.0, 0.2, 0.0),
        Disturbance("b", tuple(-1.5 * j for j in range(n)), 11.0, -0.7, 0.25),
    )
    table = disturbance_table(terms, n)
    for t in (0.0, 0.1, 0.25, 0.3):
        expected = np.zeros(n)
        for term in terms:
            if t >= term.onset:
                expected += np.array(term.amplitude) * math.sin(term.angular_frequency * t + term.phase)
        got = _external_into(t, table, n)
        np.testing.assert_allclose(got, expected, rtol=1e-15, atol=0)
        if n == 3:
            np.testing.assert_array_equal(got, np.array(_external_three(t, table)))


@njit(cache=True)
def _external_three(t, table):  # pragma: no cover - compiled
    return external_torque(t, table)
