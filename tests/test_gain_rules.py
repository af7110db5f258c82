"""The gain rule (rafnn_cli/gain_rules.py): its formulas, the files it wrote, and that its gains
hold the robots it was derived for.

The Panda and UR5 come from example-robot-data: without it these tests are skipped with the
reason, and with ``RAFNN_REQUIRE_SERVICES=1`` (CI) they fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli import gain_rules
from rafnn_cli.config import GainSet, load_case, load_gain_set
from rafnn_cli.runner import RunRequest, build_controller, execute
from rafnn_cli.sim.specs import ArmParameters
from tests.robot_support import robots_share

ROBOTS = ("panda", "ur5")


def _need_robots() -> None:
    robots_share()


def _inputs(robot: str) -> gain_rules.RuleInputs:
    if robot != "paper-3link":
        _need_robots()
    return gain_rules.rule_inputs(load_case(gain_rules.nominal_case(robot)), robot)


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_committed_gain_files_are_what_the_rule_writes(robot: str) -> None:
    """data/gains/<controller>/<robot>.toml is, byte for byte, what the command writes now:
    nobody typed a number, and a change of the rule or its inputs shows here."""
    for path, text in gain_rules.gain_files(robot).items():
        assert path.is_file(), f"{path} is missing: run python -m rafnn_cli.gain_rules --robot {robot}"
        assert path.read_text() == text, f"{path} is not what the rule gives: run python -m rafnn_cli.gain_rules"


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_robots_gain_sets_build_for_their_joint_count(robot: str) -> None:
    n = len(_inputs(robot).inertia)
    for controller in gain_rules.CONTROLLERS:
        kernel = build_controller(load_gain_set(controller, robot)).kernel(n, 1e-3, 0)
        assert kernel.gains.size > 0


def test_the_pid_rule_places_the_stated_poles() -> None:
    """m s³ + K_d s² + K_p s + K_i is m (s² + 2ζω s + ω²)(s + ω_i): the damped pair of the
    bandwidth and the integral pole (to the 4 digits written; a double root moves more)."""
    inputs = _inputs("paper-3link")
    pid = gain_rules.pid_gains(inputs)
    w, z, wi = gain_rules.BANDWIDTH, gain_rules.DAMPING, gain_rules.BANDWIDTH / gain_rules.INTEGRAL_RATIO
    wanted = np.polymul([1.0, 2 * z * w, w**2], [1.0, wi])
    for j, m in enumerate(inputs.inertia):
        written = np.array([m, pid["derivative"][j], pid["proportional"][j], pid["integral"][j]]) / m
        np.testing.assert_allclose(written, wanted, rtol=1e-3)
    assert pid["output_limit"] == list(inputs.torque_limit)


def test_the_linear_part_of_nn_and_rafnn_is_the_pd_part_of_the_poles() -> None:
    """K = 2ζω m and λK = ω² m (RAFNN's and NN's tau = K z2 + z1), the same in both sets."""
    inputs = _inputs("paper-3link")
    w, z = gain_rules.BANDWIDTH, gain_rules.DAMPING
    for table in (gain_rules.nn_gains(inputs), gain_rules.rafnn_gains(inputs)):
        back = table["backstepping"]
        for j, m in enumerate(inputs.inertia):
            assert back["lambda2"][j] == pytest.approx(2 * z * w * m, rel=1e-3)
            assert back["lambda1"] * back["lambda2"][j] == pytest.approx(w**2 * m, rel=1e-3)


def _gravity_stiffness(robot: str, q0: np.ndarray) -> np.ndarray:
    """∂g/∂q at q0, by central differences of the robot's gravity torques."""
    case = load_case(gain_rules.nominal_case(robot))
    arm = case.unloaded_arm
    n, h = len(q0), 1e-6
    out = np.empty((n, n))
    for j in range(n):
        step = np.zeros(n)
        step[j] = h
        out[:, j] = (_gravity(arm, q0 + step) - _gravity(arm, q0 - step)) / (2 * h)
    return out


def _gravity(arm: object, q: np.ndarray) -> np.ndarray:
    out = np.empty(len(q))
    position = np.ascontiguousarray(q)
    if isinstance(arm, ArmParameters):
        from rafnn_cli.sim import arm as paper_arm

        paper_arm.gravity_vector(position, paper_arm.plant_vector(arm), out)
    else:
        from rafnn_cli.sim import chain

        c = arm.chain  # type: ignore[attr-defined]
        zero = np.zeros(len(q))
        chain.inverse_dynamics(chain.pack(c), np.ascontiguousarray(position, dtype=np.float64), zero, zero, out)
    return out


@pytest.mark.parametrize("robot", ["paper-3link", *ROBOTS])
def test_the_rule_pid_holds_the_full_nominal_robot_about_its_posture(robot: str) -> None:
    """Linearised about q0 with the full (coupled) M(q0) and gravity's stiffness, no friction to
    help: every closed-loop eigenvalue of the rule's PID is in the left half plane."""
    inputs = _inputs(robot)
    q0 = np.asarray(inputs.posture)
    n = len(q0)
    pid = gain_rules.pid_gains(inputs)
    kp, ki, kd = (np.diag(pid[key]) for key in ("proportional", "integral", "derivative"))
    m_inverse = np.linalg.inv(gain_rules.mass_matrix(load_case(gain_rules.nominal_case(robot)).unloaded_arm, q0))
    stiffness = _gravity_stiffness(robot, q0)
    zero, one = np.zeros((n, n)), np.eye(n)
    # state (∫e, e, ė) of the error e = q0 - q, with g(q) = g(q0) - ∂g/∂q e (g(q0) held by the
    # integral): M q̈ + g = τ gives ë = -M⁻¹ ((K_p + ∂g/∂q) e + K_i ∫e + K_d ė)
    system = np.block(
        [
            [zero, one, zero],
            [zero, zero, one],
            [-m_inverse @ ki, -m_inverse @ (kp + stiffness), -m_inverse @ kd],
        ]
    )
    assert np.max(np.linalg.eigvals(system).real) < 0.0


def test_the_rule_pid_runs_the_paper_arm_to_a_bounded_error() -> None:
    """On the paper's arm (its dead zone and friction unknown to the rule) the rule's PID runs the
    10-s simulation case to the end with an error that does not grow: the last 2 s no worse than
    the first 2 s on every joint."""
    inputs = _inputs("paper-3link")
    case = load_case("simulation")
    table = {"controller": "pid", **gain_rules.pid_gains(inputs)}
    run = execute(RunRequest(case, GainSet("pid", "rule", "rule", table), 0))
    assert run.status == "completed"
    error, time = run.tracking_error, run.time
    first = np.sqrt(np.mean(error[time < 2.0] ** 2, axis=0))
    last = np.sqrt(np.mean(error[time >= case.spec.duration - 2.0] ** 2, axis=0))
    assert np.all(last <= first), (first, last)
    assert np.all(np.abs(error[time >= 1.0]) < 0.6)


def test_a_robot_without_a_nominal_case_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert gain_rules.main(["--robot", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("error: --robot: 'nope' has no nominal case 'nope-nominal' (robots: ")
