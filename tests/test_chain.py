"""The serial-chain dynamics (``sim/chain.py``) and the URDF reader (``robot_files.py``).

References that share no code with them: Pinocchio's RNEA, CRBA and ABA on the same URDF
(the UR5 and the Franka Panda of example-robot-data, and the paper's arm as ``rafnn export
--urdf`` writes it), and the hand-written arm of ``sim/arm.py``. Pinocchio and example-robot-data
are heavy (≈ 800 MB with every robot's meshes), so ``.ci/run`` installs them; without them
these tests are skipped with the reason, and with ``RAFNN_REQUIRE_SERVICES=1`` (CI) they fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.config import load_robot
from rafnn_cli.controllers.signatures import ready
from rafnn_cli.errors import InputError
from rafnn_cli.logs.robot_model import ArmModel, urdf
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import arm, chain, plant
from rafnn_cli.sim.specs import ChainArm
from tests.robot_support import need_module as _need
from tests.robot_support import robots_share

STATES = 200


def _robots_share() -> Path:
    _need("cmeel")
    return robots_share()


@pytest.fixture(scope="module")
def paper_urdf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    parameters, names, _ = load_robot("paper-3link")
    path = tmp_path_factory.mktemp("urdf") / "paper-3link.urdf"
    path.write_text(urdf(ArmModel("paper-3link", names, tuple(parameters.lengths), tuple(parameters.masses))))
    return path


def _robots() -> dict[str, tuple[str, str | None, tuple[str, ...]]]:
    """name → (URDF below the robots folder, the chain's tip, joints Pinocchio must lock)."""
    return {
        "ur5": ("ur_description/urdf/ur5_robot.urdf", None, ()),
        "panda": ("panda_description/urdf/panda.urdf", "panda_hand", ("panda_finger_joint1", "panda_finger_joint2")),
    }


def _kernels(model: chain.SerialChain, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> dict[str, np.ndarray]:
    n = model.n_joints
    packed = chain.pack(model)
    zero = np.zeros(n)
    mass = np.empty((n, n))
    gravity, bias, qdd = np.empty(n), np.empty(n), np.empty(n)
    chain.mass_matrix(packed, q, mass)
    chain.inverse_dynamics(packed, q, zero, zero, gravity)
    chain.inverse_dynamics(packed, q, qd, zero, bias)
    assert chain.forward_dynamics(packed, q, qd, tau, qdd) == 0
    return {"M": mass, "g": gravity, "C qd": bias - gravity, "qdd": qdd}


def _pinocchio(model, data, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> dict[str, np.ndarray]:
    import pinocchio as pin

    mass = pin.crba(model, data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    gravity = pin.computeGeneralizedGravity(model, data, q).copy()
    bias = pin.nonLinearEffects(model, data, q, qd).copy()
    return {"M": mass, "g": gravity, "C qd": bias - gravity, "qdd": pin.aba(model, data, q, qd, tau).copy()}


def _relative(ours: np.ndarray, theirs: np.ndarray) -> float:
    return float(np.abs(ours - theirs).max() / max(float(np.abs(theirs).max()), 1e-300))


def _both(path: Path, tip: str | None, locked: tuple[str, ...], gravity: tuple[float, ...]):  # type: ignore[no-untyped-def]
    """Our chain and Pinocchio's model (with its data) of one URDF."""
    _need("pinocchio")
    import pinocchio as pin

    ours = read_urdf_chain(path, tip=tip, gravity=gravity)
    model = pin.buildModelFromUrdf(str(path))
    if locked:
        model = pin.buildReducedModel(model, [model.getJointId(name) for name in locked], pin.neutral(model))
    model.gravity.linear = np.asarray(gravity)
    assert model.nq == model.nv == ours.n_joints
    assert tuple(model.names[1:]) == ours.joint_names
    return ours, model, model.createData()


def _worst_against_pinocchio(path: Path, tip: str | None, locked: tuple[str, ...], gravity: tuple[float, ...]) -> dict:
    ours, model, data = _both(path, tip, locked, gravity)
    rng = np.random.default_rng(20261224)
    worst = {"M": 0.0, "g": 0.0, "C qd": 0.0, "qdd": 0.0}
    for _ in range(STATES):
        q = rng.uniform(-np.pi, np.pi, ours.n_joints)
        qd = rng.normal(0.0, 2.0, ours.n_joints)
        tau = rng.normal(0.0, 20.0, ours.n_joints)
        theirs = _pinocchio(model, data, q, qd, tau)
        for name, value in _kernels(ours, q, qd, tau).items():
            worst[name] = max(worst[name], _relative(value, theirs[name]))
    return worst


@pytest.mark.parametrize("robot", sorted(_robots()))
def test_the_chain_of_an_ecosystem_robot_is_pinocchios_to_1e_9(robot: str) -> None:
    relative, tip, locked = _robots()[robot]
    worst = _worst_against_pinocchio(_robots_share() / relative, tip, locked, (0.0, 0.0, -9.81))

    assert max(worst.values()) <= 1e-9, worst


def test_the_exported_paper_arm_read_by_pinocchio_is_the_chain_to_1e_9(paper_urdf: Path) -> None:
    worst = _worst_against_pinocchio(paper_urdf, None, (), (0.0, 0.0, -9.8))

    assert max(worst.values()) <= 1e-9, worst


def _plant_against_pinocchio(path: Path, tip: str | None, locked: tuple[str, ...], gravity: tuple[float, ...]) -> dict:
    """The worst relative gaps of the chain plant (friction inside) from Pinocchio: its q̈ from
    pin.aba of the net torque τ − F(q̇), its inverse from pin.rnea. One plant serves every state."""
    import pinocchio as pin

    serial, model, data = _both(path, tip, locked, gravity)
    n = serial.n_joints
    rng = np.random.default_rng(23)
    viscous, coulomb = rng.uniform(0.5, 5.0, n), rng.uniform(0.2, 3.0, n)
    robot = plant.plant_of(ChainArm(serial, tuple(viscous), tuple(coulomb), (0.0,) * n, (0.0,) * n))
    acceleration, inverse = ready(robot.acceleration), ready(robot.inverse)
    worst = {"qdd": 0.0, "tau": 0.0}
    out = np.empty(n)
    for _ in range(STATES):
        q, qd, tau = rng.uniform(-np.pi, np.pi, n), rng.normal(0.0, 2.0, n), rng.normal(0.0, 20.0, n)
        assert acceleration(q, qd, tau, robot.model, out) == 0
        theirs = pin.aba(model, data, q, qd, tau - viscous * qd - coulomb * np.sign(qd))
        worst["qdd"] = max(worst["qdd"], _relative(out, theirs))
        assert inverse(q, qd, theirs, robot.model, out) == 0
        worst["tau"] = max(worst["tau"], _relative(out, pin.rnea(model, data, q, qd, theirs)))
    return worst


@pytest.mark.parametrize("robot", sorted(_robots()))
def test_the_chain_plant_of_an_ecosystem_robot_is_pinocchios_aba_of_the_net_torque(robot: str) -> None:
    relative, tip, locked = _robots()[robot]
    worst = _plant_against_pinocchio(_robots_share() / relative, tip, locked, (0.0, 0.0, -9.81))

    assert max(worst.values()) <= 1e-9, worst


def test_the_chain_plant_of_the_exported_paper_arm_is_pinocchios_aba_of_the_net_torque(paper_urdf: Path) -> None:
    worst = _plant_against_pinocchio(paper_urdf, None, (), (0.0, 0.0, -9.8))

    assert max(worst.values()) <= 1e-9, worst


def test_the_exported_paper_arm_is_sim_arm_to_1e_12(paper_urdf: Path) -> None:
    parameters, _, _ = load_robot("paper-3link")
    p = arm.plant_vector(parameters)
    model = read_urdf_chain(paper_urdf, gravity=(0.0, 0.0, -parameters.gravity))
    rng = np.random.default_rng(7)
    for _ in range(STATES):
        q, qd = rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 3.0, 3)
        ours = _kernels(model, q, qd, np.zeros(3))
        mass, coriolis, gravity = np.empty((3, 3)), np.empty(3), np.empty(3)
        arm.mass_matrix(q, p, mass)
        arm.coriolis_vector(q, qd, p, coriolis)
        arm.gravity_vector(q, p, gravity)
        for name, theirs in (("M", mass), ("C qd", coriolis), ("g", gravity)):
            assert _relative(ours[name], theirs) <= 1e-12, (name, q, qd)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    return path


def _two_links(second_joint: str = 'type="revolute"', second_inertial: str | None = None, visual: str = "") -> str:
    inertial = (
        '<inertial><origin xyz="0 0 -0.5"/><mass value="1.0"/>'
        '<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>'
    )
    return f"""<?xml version="1.0"?>
<robot name="two">
  <link name="base"/>
  <link name="a">{inertial}{visual}</link>
  <link name="b">{second_inertial if second_inertial is not None else inertial}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" {second_joint}><parent link="a"/><child link="b"/><origin xyz="0 0 -1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
</robot>
"""


def test_a_well_formed_two_link_urdf_reads(tmp_path: Path) -> None:
    model = read_urdf_chain(_write(tmp_path, _two_links()))

    assert model.joint_names == ("j1", "j2")
    np.testing.assert_array_equal(model.translation[1], [0.0, 0.0, -1.0])
    np.testing.assert_array_equal(model.com, [[0.0, 0.0, -0.5], [0.0, 0.0, -0.5]])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            _two_links('type="prismatic"'),
            "joint 'j2': is prismatic; the chain takes revolute, continuous and fixed joints",
        ),
        (_two_links('type="floating"'), "joint 'j2': is floating"),
        (_two_links(second_inertial=""), "link 'b': moves with the chain but has no <inertial>"),
        (
            _two_links(visual='<visual><geometry><mesh filename="package://nowhere/arm.stl"/></geometry></visual>'),
            "link 'a' visual mesh: 'package://nowhere/arm.stl' is not there",
        ),
        (
            _two_links(
                second_inertial='<inertial><mass value="1"/>'
                '<inertia ixx="-1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
            ),
            "link 'b' inertial: mass and inertia must be physical",
        ),
        ("<robot name='x'><link name='a'/><joint", "not a URDF: XML"),
    ],
)
def test_a_bad_urdf_is_one_line_naming_the_file_and_the_part(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text)

    with pytest.raises(InputError) as raised:
        read_urdf_chain(path)

    assert str(raised.value).startswith(f"{path}: ")
    assert message in str(raised.value)
    assert "\n" not in str(raised.value)


def test_a_mesh_next_to_the_urdf_is_found(tmp_path: Path) -> None:
    (tmp_path / "arm.stl").write_bytes(b"solid arm\nendsolid arm\n")
    text = _two_links(visual='<visual><geometry><mesh filename="arm.stl"/></geometry></visual>')

    assert read_urdf_chain(_write(tmp_path, text)).n_joints == 2


def test_a_fixed_joint_joins_its_link_to_the_one_before(tmp_path: Path) -> None:
    """A fixed j2 makes one body of a and b: 2 kg, its centre of mass between theirs."""
    model = read_urdf_chain(_write(tmp_path, _two_links('type="fixed"')))

    assert model.joint_names == ("j1",)
    assert model.mass[0] == 2.0
    np.testing.assert_allclose(model.com[0], [0.0, 0.0, -1.0])
    # each 0.1 about its own centre, plus 1 kg at 0.5 m from the joint body's centre (x and y axes)
    np.testing.assert_allclose(np.diag(model.inertia[0]), [0.7, 0.7, 0.2])


def test_forward_dynamics_solves_the_equation_of_motion(paper_urdf: Path) -> None:
    """q̈ of the articulated-body algorithm satisfies M q̈ = τ − C q̇ − g to rounding, at random states."""
    model = read_urdf_chain(paper_urdf, gravity=(0.0, 0.0, -9.8))
    rng = np.random.default_rng(11)
    for _ in range(50):
        q, qd, tau = rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 3.0, 3), rng.normal(0.0, 50.0, 3)
        values = _kernels(model, q, qd, tau)
        np.testing.assert_allclose(
            values["M"] @ values["qdd"], tau - values["C qd"] - values["g"], rtol=1e-12, atol=1e-9
        )
