"""Robots read from a URDF: robot files, cases sized by the robot, a chain's payload and
perturbations, and the log's URDF and ``/tf``.

The Panda and UR5 tests need example-robot-data (and the forward-kinematics reference,
Pinocchio): ``.ci/run`` installs both; without them those tests are skipped with the reason,
and with ``RAFNN_REQUIRE_SERVICES=1`` (CI) they fail. The others use the paper's arm as a URDF
(the one ``rafnn export --urdf`` writes), which needs neither.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.analysis.comparison import perturbed_case
from rafnn_cli.config import Perturbation, load_case, load_robot, parse_case
from rafnn_cli.errors import InputError
from rafnn_cli.logs import runlog
from rafnn_cli.logs.robot_model import ArmModel, arm_model, urdf
from rafnn_cli.robot_files import locate_urdf, read_urdf_chain
from rafnn_cli.sim.specs import ChainArm, Run, SimulationSpec, SineReference
from tests.robot_support import need_module as _need
from tests.robot_support import robots_share

PANDA_URDF = "package://example-robot-data/robots/panda_description/urdf/panda.urdf"


def _need_robots() -> None:
    _need("cmeel")
    robots_share()


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def paper_chain_file(tmp_path: Path) -> Path:
    """A robot file naming the paper's arm as a URDF beside it (a relative path)."""
    parameters, names, _ = load_robot("paper-3link")
    model = ArmModel("paper-3link", names, tuple(parameters.lengths), tuple(parameters.masses))
    (tmp_path / "urdf").mkdir()
    zero = 'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'
    solid = 'ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.03"'  # so that scaling inertias shows
    _write(tmp_path / "urdf" / "arm.urdf", urdf(model).replace(zero, solid))
    return _write(
        tmp_path / "arm.toml",
        '[robot]\nurdf = "urdf/arm.urdf"\ngravity = [0.0, 0.0, -9.8]\n'
        "[friction]\nviscous = [1.0, 2.0, 3.0]\ncoulomb = 0.5\n[dead_zone]\nright = 2.0\nleft = -2.0\n",
    )


def _case_document(robot: str, **tables: dict) -> dict:
    document: dict = {
        "case": {"robot": robot, "duration": 1.0},
        "reference": {"amplitude": 0.1, "frequency": 1.0},
    }
    document.update(tables)
    return document


# --------------------------------------------------------------------------- robot files


def test_a_robot_file_naming_a_urdf_gives_its_chain(paper_chain_file: Path) -> None:
    arm, names, _ = load_robot(str(paper_chain_file))
    assert isinstance(arm, ChainArm)
    assert names == ("joint1", "joint2", "joint3")
    expected = read_urdf_chain(paper_chain_file.parent / "urdf" / "arm.urdf", gravity=(0.0, 0.0, -9.8))
    np.testing.assert_array_equal(arm.chain.mass, expected.mass)
    np.testing.assert_array_equal(arm.chain.gravity, [0.0, 0.0, -9.8])
    assert arm.viscous_friction == (1.0, 2.0, 3.0)
    assert arm.coulomb_friction == (0.5, 0.5, 0.5)
    assert (arm.deadzone_right, arm.deadzone_left) == ((2.0,) * 3, (-2.0,) * 3)
    assert arm.urdf == str((paper_chain_file.parent / "urdf" / "arm.urdf").resolve())


@pytest.mark.parametrize(
    ("robot", "message"),
    [
        ('urdf = "missing.urdf"', "robot.urdf: 'missing.urdf' is not there"),
        (
            'urdf = "package://nowhere/robot.urdf"',
            "robot.urdf: 'package://nowhere/robot.urdf' is not there (is nowhere installed? "
            "pip install -r requirements-robots.lock)",
        ),
        ('urdf = "urdf/arm.urdf"\nmasses = 1.0', "robot.masses: unknown key"),
        (
            'urdf = "urdf/arm.urdf"\ngravity = 9.8',
            "robot.gravity: must be a list of 3 numbers or one of standard (got 9.8)",
        ),
        ('urdf = "urdf/arm.urdf"\ngravity = [0.0, -9.8]', "robot.gravity: must have 3 entries (got 2)"),
        ('urdf = "urdf/arm.urdf"\ntip = "link9"', "tip: no link named 'link9'"),
    ],
)
def test_a_bad_urdf_robot_file_names_the_key(paper_chain_file: Path, robot: str, message: str) -> None:
    path = _write(paper_chain_file, f"[robot]\n{robot}\n")
    with pytest.raises(InputError) as error:
        load_robot(str(path))
    assert f"{error.value.where}: {error.value.reason}".endswith(message)


def test_a_chain_robot_files_joint_tables_are_sized_by_its_urdf(paper_chain_file: Path) -> None:
    path = _write(paper_chain_file, '[robot]\nurdf = "urdf/arm.urdf"\n[friction]\nviscous = [1.0, 2.0]\n')
    with pytest.raises(InputError) as error:
        load_robot(str(path))
    assert error.value.where == f"{path}: friction.viscous"
    assert error.value.reason == "must have 3 entries, one per joint of the robot (got 2)"


def test_the_shipped_robots_load_with_their_friction_and_dead_zone() -> None:
    _need_robots()
    for name, joints in (("panda", 7), ("ur5", 6)):
        arm, names, _ = load_robot(name)
        assert isinstance(arm, ChainArm) and len(names) == joints == arm.n_joints
        assert len(arm.viscous_friction) == len(arm.deadzone_left) == joints
        assert all(r > 0 > left for r, left in zip(arm.deadzone_right, arm.deadzone_left, strict=True))
        assert arm.urdf.startswith("package://example-robot-data/")
    panda, names, _ = load_robot("panda")
    assert names[-1] == "panda_joint7"
    # the hand and fingers (1.7 kg in the URDF) ride on link 7
    assert panda.chain.mass[-1] > 1.4


# --------------------------------------------------------------------------- cases sized by the robot


def test_a_cases_joint_vectors_are_sized_by_its_robot(tmp_path: Path) -> None:
    two_links = ArmModel("two", ("shoulder", "elbow"), (0.5, 0.4), (2.0, 1.0))
    _write(tmp_path / "two.urdf", urdf(two_links))
    robot = str(_write(tmp_path / "two.toml", '[robot]\nurdf = "two.urdf"\n[friction]\nviscous = [1.0, 2.0]\n'))
    case = parse_case(_case_document(robot, initial_state={"position": [0.1, 0.2]}), "x.toml")
    assert case.spec.joint_names == ("shoulder", "elbow")
    assert case.spec.reference.amplitude == (0.1, 0.1)
    assert case.spec.reference.phase == (0.0, 0.0)  # defaults: one per joint
    assert case.spec.torque_limit == (float("inf"),) * 2
    assert case.spec.initial_position == (0.1, 0.2)
    assert case.spec.initial_velocity == (0.0, 0.0)
    assert case.spec.arm.deadzone_right == (0.0, 0.0)
    with pytest.raises(InputError) as error:
        parse_case(_case_document(robot, initial_state={"position": [0.1, 0.2, 0.3]}), "x.toml")
    assert error.value.where == "x.toml: initial_state.position"
    assert error.value.reason == "must have 2 entries, one per joint of the robot (got 3)"
    disturbance = {"disturbance": [{"amplitude": [1.0, 2.0, 3.0], "angular_frequency": 1.0}]}
    with pytest.raises(InputError) as error:
        parse_case(_case_document(robot, **disturbance), "x.toml")
    assert error.value.where == "x.toml: disturbance[0].amplitude"


def test_a_panda_cases_vectors_have_seven_entries() -> None:
    _need_robots()
    case = load_case("panda-nominal")
    assert len(case.spec.joint_names) == 7
    for vector in (case.spec.torque_limit, case.spec.reference.offset, case.spec.initial_velocity):
        assert len(vector) == 7
    assert len(case.spec.disturbances[0].amplitude) == 7
    with pytest.raises(InputError) as error:
        load_case("panda-nominal", ["reference.amplitude=[0.1, 0.2, 0.3]"])
    assert error.value.where == "pipelines/panda-nominal.toml: reference.amplitude"
    assert error.value.reason == "must have 7 entries, one per joint of the robot (got 3)"


# --------------------------------------------------------------------------- payload


def test_a_chains_payload_is_a_point_mass_on_its_link(paper_chain_file: Path) -> None:
    robot = str(paper_chain_file)
    unloaded = parse_case(_case_document(robot), "x.toml").spec.arm
    assert isinstance(unloaded, ChainArm)
    payload = {"mass": 0.5, "link": "link2", "point": [0.0, 0.0, -0.2]}  # link2 is joint2's child
    case = parse_case(_case_document(robot, payload=payload), "x.toml")
    expected = unloaded.with_point_mass(1, 0.5, (0.0, 0.0, -0.2))
    assert isinstance(case.spec.arm, ChainArm)
    np.testing.assert_array_equal(case.spec.arm.chain.mass, expected.chain.mass)
    np.testing.assert_array_equal(case.spec.arm.chain.inertia, expected.chain.inertia)
    assert isinstance(case.unloaded_arm, ChainArm)
    np.testing.assert_array_equal(case.unloaded_arm.chain.mass, unloaded.chain.mass)
    by_joint = parse_case(_case_document(robot, payload={**payload, "link": "joint2"}), "x.toml").spec.arm
    np.testing.assert_array_equal(by_joint.chain.com, expected.chain.com)
    last = parse_case(_case_document(robot, payload={"mass": 0.5}), "x.toml").spec.arm
    np.testing.assert_array_equal(last.chain.mass, unloaded.with_point_mass(2, 0.5, (0, 0, 0)).chain.mass)


@pytest.mark.parametrize(
    ("payload", "where", "reason"),
    [
        ({"mass": [0.1, 0.2, 0.3]}, "payload.mass", "a chain's payload is one point mass: give one number [kg]"),
        ({"mass": 1.0, "link": "hand"}, "payload.link", "'hand' is not a joint of the robot (known: joint1 (link1)"),
        ({"mass": 1.0, "point": [0.0, 1.0]}, "payload.point", "must have 3 entries (got 2)"),
    ],
)
def test_a_bad_chain_payload_names_the_key(paper_chain_file: Path, payload: dict, where: str, reason: str) -> None:
    with pytest.raises(InputError) as error:
        parse_case(_case_document(str(paper_chain_file), payload=payload), "x.toml")
    assert error.value.where == f"x.toml: {where}"
    assert error.value.reason.startswith(reason)


def test_the_planar_arm_refuses_a_payload_link() -> None:
    with pytest.raises(InputError) as error:
        parse_case(_case_document("paper-3link", payload={"mass": 0.5, "link": "joint3"}), "x.toml")
    assert error.value.where == "x.toml: payload.link"


# --------------------------------------------------------------------------- perturbations


def test_a_perturbed_chain_scales_link_masses_and_inertias_not_the_payload(paper_chain_file: Path) -> None:
    payload = {"mass": 0.5, "point": [0.0, 0.0, -0.1]}
    case = parse_case(_case_document(str(paper_chain_file), payload=payload), "x.toml")
    ranges = Perturbation(mass_scale=(1.2, 1.2), viscous_scale=(0.5, 0.5), deadzone_scale=(2.0, 2.0))
    drawn = perturbed_case(case, ranges, np.random.default_rng(0)).spec.arm
    robot = case.unloaded_arm
    assert isinstance(drawn, ChainArm) and isinstance(robot, ChainArm)
    scaled = ChainArm(
        type(robot.chain)(
            robot.chain.joint_names,
            robot.chain.rotation,
            robot.chain.translation,
            robot.chain.axis,
            robot.chain.mass * 1.2,
            robot.chain.com,
            robot.chain.inertia * 1.2,
            robot.chain.gravity,
        ),
        robot.viscous_friction,
        robot.coulomb_friction,
        robot.deadzone_right,
        robot.deadzone_left,
    ).with_point_mass(2, 0.5, (0.0, 0.0, -0.1))
    np.testing.assert_allclose(drawn.chain.mass, scaled.chain.mass, rtol=1e-15)
    np.testing.assert_allclose(drawn.chain.inertia, scaled.chain.inertia, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(drawn.viscous_friction, np.multiply(robot.viscous_friction, 0.5))
    np.testing.assert_allclose(drawn.deadzone_left, np.multiply(robot.deadzone_left, 2.0))
    redrawn = perturbed_case(case, Perturbation(payload=(2.0, 2.0)), np.random.default_rng(0)).spec.arm
    np.testing.assert_allclose(redrawn.chain.mass[:2], robot.chain.mass[:2])
    np.testing.assert_allclose(redrawn.chain.mass[2], robot.chain.mass[2] + 2.0)


# --------------------------------------------------------------------------- the log


def _posed_run(spec: SimulationSpec, positions: np.ndarray) -> Run:
    samples, joints = positions.shape
    zeros = np.zeros((samples, joints))
    return Run(
        time=np.arange(samples) * 0.01,
        position=positions,
        velocity=zeros,
        ref_position=positions,
        ref_velocity=zeros,
        ref_acceleration=zeros,
        desired=zeros,
        commanded=zeros,
        applied=zeros,
        disturbance=zeros,
        adaptation=np.zeros((samples, 0)),
        adaptation_names=(),
        joint_names=spec.joint_names,
    )


def _world_poses(message: dict) -> dict[str, np.ndarray]:
    """Each child frame's 4x4 pose in the root, composed from one FrameTransforms message."""
    poses: dict[str, np.ndarray] = {}
    for transform in message["transforms"]:
        t, r = transform["translation"], transform["rotation"]
        x, y, z, w = r["x"], r["y"], r["z"], r["w"]
        local = np.eye(4)
        local[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        local[:3, 3] = [t["x"], t["y"], t["z"]]
        parent = poses.get(transform["parent_frame_id"], np.eye(4))
        poses[transform["child_frame_id"]] = parent @ local
    return poses


def _logged(tmp_path: Path, arm: ChainArm, names: tuple[str, ...], positions: np.ndarray) -> tuple[list, list, list]:
    """(URDF attachments, /robot_description messages, /tf messages) of a log of ``positions``."""
    from mcap.reader import make_reader

    zeros = (0.0,) * len(names)
    spec = SimulationSpec(arm, SineReference(zeros, zeros), duration=0.05, control_rate=100.0, joint_names=names)
    model = arm_model(spec, "robot")
    path = runlog.write_run_log_stream(tmp_path / "run.mcap", [_posed_run(spec, positions)], {}, arm=model, tf_rate=1e9)
    with path.open("rb") as stream:
        attachments = [a.data for a in make_reader(stream).iter_attachments() if a.name == runlog.URDF_ATTACHMENT]
        stream.seek(0)
        messages: dict[str, list] = {"/tf": [], "/robot_description": []}
        for _, channel, message in make_reader(stream).iter_messages(topics=list(messages)):
            messages[channel.topic].append(json.loads(message.data))
    return attachments, messages["/robot_description"], messages["/tf"]


def _check_tf_against_pinocchio(urdf_path: Path, names: tuple[str, ...], positions: np.ndarray, tf: list) -> None:
    """Every link's pose composed from each /tf message is Pinocchio's forward kinematics of the
    URDF (joints off the chain at zero)."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path))
    data = model.createData()
    links = {frame.name for frame in model.frames if frame.type == pin.FrameType.BODY}
    assert len(tf) == len(positions)
    for q, message in zip(positions, tf, strict=True):
        full = pin.neutral(model)
        for name, angle in zip(names, q, strict=True):
            full[model.joints[model.getJointId(name)].idx_q] = angle
        pin.framesForwardKinematics(model, data, full)
        poses = _world_poses(message)
        root = next(link for link in links if link not in poses)
        assert set(poses) == links - {root}  # every link but the root
        for link, pose in poses.items():
            expected = data.oMf[model.getFrameId(link, pin.FrameType.BODY)]
            np.testing.assert_allclose(pose[:3, 3], expected.translation, atol=1e-12)
            np.testing.assert_allclose(pose[:3, :3], expected.rotation, atol=1e-12)


@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_a_logged_runs_tf_is_pinocchios_forward_kinematics(tmp_path: Path, robot: str) -> None:
    _need_robots()
    _need("pinocchio")
    arm, names, _ = load_robot(robot)
    assert isinstance(arm, ChainArm)
    positions = np.random.default_rng(7).uniform(-2.0, 2.0, size=(5, len(names)))
    attachments, description, tf = _logged(tmp_path, arm, names, positions)
    located = locate_urdf(arm.urdf)
    assert located is not None
    assert attachments == [located.read_bytes()]  # the URDF in the log is the file's
    assert description[0]["data"].encode() == located.read_bytes()
    _check_tf_against_pinocchio(located, names, positions, tf)
    if robot == "panda":  # the fixed hand and the fingers off the chain have frames too
        assert {"panda_hand", "panda_leftfinger", "panda_hand_tcp", "panda_link8"} <= set(_world_poses(tf[0]))


def test_tf_of_a_urdf_with_turned_origins_and_axes_is_pinocchios(tmp_path: Path) -> None:
    """Random origin rotations and axes (every quaternion component in play)."""
    _need("pinocchio")
    rng = np.random.default_rng(11)
    lines = ['<robot name="random">', '<link name="base"/>']
    for j in range(4):
        rpy = " ".join(map(repr, rng.uniform(-3.0, 3.0, 3).tolist()))
        xyz = " ".join(map(repr, rng.uniform(-0.5, 0.5, 3).tolist()))
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        kind = "fixed" if j == 2 else "revolute"
        lines += [
            f'<link name="l{j}"><inertial><mass value="1"/>'
            '<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>',
            f'<joint name="j{j}" type="{kind}"><parent link="{"base" if j == 0 else f"l{j - 1}"}"/>'
            f'<child link="l{j}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{" ".join(map(repr, axis.tolist()))}"/>'
            '<limit lower="-4" upper="4" effort="1" velocity="1"/></joint>',
        ]
    path = _write(tmp_path / "random.urdf", "\n".join([*lines, "</robot>"]))
    robot = _write(tmp_path / "random.toml", '[robot]\nurdf = "random.urdf"\n')
    arm, names, _ = load_robot(str(robot))
    assert isinstance(arm, ChainArm) and names == ("j0", "j1", "j3")
    positions = rng.uniform(-3.0, 3.0, size=(6, 3))
    _check_tf_against_pinocchio(path, names, positions, _logged(tmp_path, arm, names, positions)[2])


def test_the_chain_logs_tf_template_is_the_per_message_writers(paper_chain_file: Path) -> None:
    from rafnn_cli.logs.robot_model import frame_transforms, frame_transforms_json

    case = parse_case(_case_document(str(paper_chain_file)), "x.toml")
    model = arm_model(case.spec, "arm")
    poses = np.random.default_rng(3).normal(size=(4, 3))
    stamps = [(k, 1000 * k) for k in range(4)]
    import orjson

    expected = [
        orjson.dumps(frame_transforms(model, s, n, q.tolist())) for (s, n), q in zip(stamps, poses, strict=True)
    ]
    assert frame_transforms_json(model, stamps, poses) == expected


def test_the_ideal_torque_of_the_paper_arm_as_a_chain_is_the_fast_paths(tmp_path: Path) -> None:
    """τ* through the chain plant's inverse dynamics equals the hand-written arm's, on a case with
    friction, a payload and both disturbances."""
    import dataclasses

    from rafnn_cli.sim.ideal_torque import ideal_torque

    case = load_case("disturbance", ["payload.mass=[0.5, 0.2, 0.1]"])
    planar = case.spec.arm
    model = ArmModel("arm", case.spec.joint_names, tuple(planar.lengths), tuple(planar.masses))
    path = _write(tmp_path / "arm.urdf", urdf(model))
    chain = read_urdf_chain(path, gravity=(0.0, 0.0, -planar.gravity))
    as_chain = ChainArm(
        chain, planar.viscous_friction, planar.coulomb_friction, planar.deadzone_right, planar.deadzone_left
    )
    fast = ideal_torque(case.spec, 0, 1500)
    generic = ideal_torque(dataclasses.replace(case.spec, arm=as_chain), 0, 1500)
    np.testing.assert_allclose(generic, fast, rtol=1e-10, atol=1e-10 * np.abs(fast).max())


# --------------------------------------------------------------------------- commands on a robot's cases


def test_a_case_report_on_the_panda_runs_its_own_gain_sets_without_a_diagram() -> None:
    _need_robots()
    from rafnn_cli.report.pipeline import pipeline_for_cases

    pipeline = pipeline_for_cases(("panda-nominal", "panda-disturbance"))
    assert {name: g.name for name, g in pipeline.gain_sets.items()} == {"rafnn": "panda", "nn": "panda", "pid": "panda"}
    assert [(f.number, f.case, f.counterpart) for f in pipeline.figures] == [
        (1, "panda-nominal", False),
        (2, "panda-disturbance", False),
    ]
    assert pipeline.figures[1].zooms == ((0.0, 1.0), (0.4, 0.8))  # and the injected disturbance's onset
    assert pipeline.diagram_cases == ()  # drawn from the planar arm's parameters only
    assert (pipeline.proof, pipeline.ablation, pipeline.sweep, pipeline.rate_study, pipeline.worlds) == (
        None,
        None,
        None,
        None,
        (),
    )


def test_a_case_report_on_the_paper_arm_keeps_its_diagram_and_default_gains() -> None:
    from rafnn_cli.report.pipeline import pipeline_for_cases

    pipeline = pipeline_for_cases(("simulation", "payload"))
    assert {g.name for g in pipeline.gain_sets.values()} == {"default"}
    assert pipeline.diagram_cases == ("simulation", "payload")
    with pytest.raises(InputError, match="named twice"):
        pipeline_for_cases(("simulation", "simulation"))


def test_a_case_report_is_on_one_robot(paper_chain_file: Path, tmp_path: Path) -> None:
    from rafnn_cli.report.pipeline import pipeline_for_cases

    case_file = tmp_path / "chain-case.toml"
    case_file.write_text(
        f'[case]\nrobot = "{paper_chain_file}"\nduration = 1.0\n[reference]\namplitude = 0.1\nfrequency = 1.0\n'
    )
    with pytest.raises(InputError) as error:
        pipeline_for_cases(("simulation", str(case_file)))
    assert error.value.where == "--case"
    assert "different robots (arm, paper-3link)" in error.value.reason


def test_without_gains_a_robots_cases_run_its_own_gain_sets() -> None:
    _need_robots()
    from rafnn_cli import runner
    from rafnn_cli.commands.compare import _default_worlds

    panda, paper = load_case("panda-payload"), load_case("payload")
    assert {c: g.name for c, g in runner.resolve_gain_sets(["pid", "rafnn"], (), [panda]).items()} == {
        "pid": "panda",
        "rafnn": "panda",
    }
    assert runner.resolve_gain_sets(["pid"], ("pid=default",), [panda])["pid"].name == "default"  # --gains wins
    assert runner.default_gain_set("nn", [paper]) == "default"
    assert runner.default_gain_set("nn", [paper, panda]) == "default"  # two robots: no robot's own
    assert (_default_worlds([panda]), _default_worlds([paper]), _default_worlds([paper, panda])) == (
        "none",
        "all",
        "none",
    )


def test_report_refuses_a_pipeline_and_cases_together(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from rafnn_cli.cli import app

    result = CliRunner().invoke(app, ["report", "--pipeline", "other", "--case", "simulation", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert result.output.strip().splitlines()[-1].startswith("error: --case: a report is on a pipeline or on cases")


def test_a_whole_report_on_a_chain_says_whose_robot_it_is(paper_chain_file: Path, tmp_path: Path) -> None:
    """``report --case`` on a robot read from a URDF renders every section: each figure drawn, the
    loop's note instead of the planar arm's diagram, and of the reading of the paper only what holds
    for any robot (the paper's arm's model, gain sets and findings left out, and the page says so)."""
    from typer.testing import CliRunner

    from rafnn_cli.cli import app
    from rafnn_cli.config import reading_of_the_paper

    case = _write(
        tmp_path / "chain-case.toml",
        f'[case]\nrobot = "{paper_chain_file}"\nduration = 0.3\n[reference]\namplitude = 0.1\nfrequency = 1.0\n',
    )
    out = tmp_path / "report"
    arguments = ["report", "--case", str(case), "--out", str(out), "--runs", str(tmp_path / "runs"), "--quiet"]
    result = CliRunner().invoke(app, [*arguments, "--jobs", "1"])
    assert result.exit_code == 0, result.output
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Reproduction of" not in page and "on a robot read from a URDF, not the paper's arm" in page
    assert "this report's robot is a serial chain read from a URDF" in page  # no planar-arm diagram
    assert page.count("<svg") >= 1 and 'id="fig1"' in page
    entries = reading_of_the_paper()
    arm_only = [e.topic for e in entries if e.scope == "the paper's arm"]
    shared = [e.topic for e in entries if e.scope == "any robot"]
    assert arm_only and shared
    reading = page.split('<section id="reading">', 1)[1].split("</section>", 1)[0]
    assert "This report's robot is not the paper's arm" in reading
    rows = [html.unescape(row) for row in reading.split("<tbody>", 1)[1].split("<tr><th>")[1:]]
    assert [row.split("</th>", 1)[0] for row in rows] == shared
    metrics = json.loads((out / "metrics.json").read_text())
    assert sorted({record["controller"] for record in metrics["records"]}) == ["nn", "pid", "rafnn"]


def test_the_paper_report_keeps_every_reading_of_the_paper() -> None:
    from rafnn_cli.config import reading_of_the_paper
    from rafnn_cli.report.build import on_the_paper_arm
    from rafnn_cli.report.build import reading_of_the_paper as shown
    from rafnn_cli.report.pipeline import load_pipeline

    assert on_the_paper_arm(load_pipeline())
    assert [row["topic"] for row in shown(True)] == [entry.topic for entry in reading_of_the_paper()]


def test_a_chain_spec_is_a_value(paper_chain_file: Path) -> None:
    """Equal chains are equal and hash alike (the batch caches τ* by spec); another payload is not."""
    document = _case_document(str(paper_chain_file))
    first, second = parse_case(document, "x.toml").spec, parse_case(document, "x.toml").spec
    assert first == second and hash(first) == hash(second)
    loaded = parse_case(_case_document(str(paper_chain_file), payload={"mass": 0.5}), "x.toml").spec
    assert loaded != first


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (
            ('type="revolute"', 'type="prismatic"'),
            "is prismatic; the chain takes revolute, continuous and fixed joints",
        ),
        (('type="revolute"', 'type="floating"'), "is floating; the chain takes revolute, continuous and fixed joints"),
        (("<inertial>", "<inertial_gone>"), "moves with the chain but has no <inertial>"),
        (("<visual>", '<visual><geometry><mesh filename="missing.stl"/></geometry>'), "'missing.stl' is not there"),
    ],
)
def test_simulate_with_a_bad_urdf_robot_says_one_line(
    paper_chain_file: Path, tmp_path: Path, edit: tuple[str, str], reason: str
) -> None:
    from typer.testing import CliRunner

    from rafnn_cli.cli import app

    urdf_path = paper_chain_file.parent / "urdf" / "arm.urdf"
    text = urdf_path.read_text()
    if edit[0] == "<inertial>":
        text = text.replace("</inertial>", "</inertial_gone>", 1)
    urdf_path.write_text(text.replace(*edit, 1))
    case = _write(
        tmp_path / "case.toml",
        f'[case]\nrobot = "{paper_chain_file}"\nduration = 0.1\n[reference]\namplitude = 0.1\nfrequency = 1.0\n',
    )
    result = CliRunner().invoke(app, ["simulate", "--case", str(case), "--controller", "pid", "--runs", str(tmp_path)])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {urdf_path}") and reason in lines[0]
