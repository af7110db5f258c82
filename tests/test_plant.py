"""The plant contract (``sim/plant.py``): both plants through one function type, the same numbers as
``sim/arm.py``, and ``inverse`` the inverse of ``acceleration``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from rafnn_cli.config import load_robot
from rafnn_cli.controllers.signatures import ready
from rafnn_cli.logs.robot_model import ArmModel, urdf
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import arm, chain, plant
from rafnn_cli.sim.specs import ArmParameters, ChainArm


@pytest.fixture(scope="module")
def paper() -> ArmParameters:
    parameters, _, _ = load_robot("paper-3link")
    return parameters


@pytest.fixture(scope="module")
def paper_chain(paper: ArmParameters, tmp_path_factory: pytest.TempPathFactory) -> ChainArm:
    """The paper's arm as a serial chain, by its exact URDF."""
    path = Path(tmp_path_factory.mktemp("urdf")) / "paper.urdf"
    names = ("joint1", "joint2", "joint3")
    path.write_text(urdf(ArmModel("paper-3link", names, tuple(paper.lengths), tuple(paper.masses))))
    serial = read_urdf_chain(path, gravity=(0.0, 0.0, -paper.gravity))
    return ChainArm(
        serial, paper.viscous_friction, paper.coulomb_friction, paper.deadzone_right, paper.deadzone_left, str(path)
    )


@njit(cache=False)
def _through_pointer(function, q, qd, tau, model, out):  # pragma: no cover - compiled
    return function(q, qd, tau, model, out)


def _call(function, q, qd, tau, model) -> np.ndarray:  # type: ignore[no-untyped-def]
    out = np.empty(q.shape[0])
    assert _through_pointer(ready(function), q, qd, tau, model, out) == 0
    return out


def _states(count: int, seed: int = 7) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3), rng.uniform(-50, 50, 3)) for _ in range(count)]


def test_the_paper_arm_plant_is_sim_arm_bit_for_bit(paper: ArmParameters) -> None:
    robot = plant.plant_of(paper)
    for q, qd, tau in _states(50):
        expected = np.array(arm.acceleration(*q, *qd, *tau, robot.model))
        assert np.array_equal(_call(robot.acceleration, q, qd, tau, robot.model), expected)


def test_the_chain_plant_on_the_paper_arm_is_sim_arm_to_1e_12(paper: ArmParameters, paper_chain: ChainArm) -> None:
    fast, generic = plant.plant_of(paper), plant.plant_of(paper_chain)
    assert generic.n_joints == 3 and generic.name == "serial-chain"
    for q, qd, tau in _states(200):
        expected = _call(fast.acceleration, q, qd, tau, fast.model)
        got = _call(generic.acceleration, q, qd, tau, generic.model)
        assert np.max(np.abs(got - expected)) <= 1e-12 * max(1.0, np.max(np.abs(expected)))


@pytest.mark.parametrize("robot_of", ["paper", "paper_chain"])
def test_inverse_undoes_acceleration(robot_of: str, request: pytest.FixtureRequest) -> None:
    robot = plant.plant_of(request.getfixturevalue(robot_of))
    for q, qd, tau in _states(50, seed=3):
        qdd = _call(robot.acceleration, q, qd, tau, robot.model)
        rigid = _call(robot.inverse, q, qd, qdd, robot.model)
        friction = robot.viscous * qd + robot.coulomb * np.sign(qd)
        np.testing.assert_allclose(rigid + friction, tau, rtol=1e-10, atol=1e-9)


def test_the_plants_carry_their_dead_zone_and_friction(paper: ArmParameters) -> None:
    robot = plant.plant_of(paper)
    assert robot.deadzone_right.tolist() == list(paper.deadzone_right)
    assert robot.deadzone_left.tolist() == list(paper.deadzone_left)
    assert robot.coulomb.tolist() == list(paper.coulomb_friction)


def test_a_point_mass_payload_moves_the_chain_like_the_paper_arms_tip_mass(
    paper: ArmParameters, paper_chain: ChainArm
) -> None:
    """2 kg at link 3's tip, on the chain, is the paper arm with m3 + 2 kg."""
    tip = (0.0, 0.0, -paper.lengths[2])
    heavier = plant.plant_of(paper_chain.with_point_mass(2, 2.0, tip))
    reference = plant.plant_of(paper.with_payload((0.0, 0.0, 2.0)))
    for q, qd, tau in _states(50, seed=11):
        expected = _call(reference.acceleration, q, qd, tau, reference.model)
        got = _call(heavier.acceleration, q, qd, tau, heavier.model)
        assert np.max(np.abs(got - expected)) <= 1e-11 * max(1.0, np.max(np.abs(expected)))


def test_a_chain_plant_call_depends_on_its_arguments_only_not_on_its_workspace(paper_chain: ChainArm) -> None:
    """The model vector's workspace carries nothing from one call to the next: q̈ and τ at a state
    after calls of the same step at other states are those of a fresh vector, bit for bit."""
    states = _states(20, seed=5)
    for step in ("acceleration", "inverse"):
        used = plant.plant_of(paper_chain)
        for q, qd, tau in states:
            fresh = plant.plant_of(paper_chain)
            expected = _call(getattr(fresh, step), q, qd, tau, fresh.model)
            assert np.array_equal(_call(getattr(used, step), q, qd, tau, used.model), expected), step


def test_a_chain_plant_whose_last_link_has_no_inertia_is_not_positive_definite(paper_chain: ChainArm) -> None:
    serial = paper_chain.chain
    mass, inertia = serial.mass.copy(), serial.inertia.copy()
    mass[2], inertia[2] = 0.0, 0.0
    empty = replace(serial, mass=mass, inertia=inertia)
    robot = plant.plant_of(replace(paper_chain, chain=empty))
    q, qd, tau = _states(1)[0]
    out = np.empty(3)

    assert _through_pointer(ready(robot.acceleration), q, qd, tau, robot.model, out) == 1
    assert chain.forward_dynamics(chain.pack(empty), q, qd, tau, out) == 1
