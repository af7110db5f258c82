"""References beyond one sine (``sim/signals.py``'s table, ``sim/specs.py``'s kinds,
``logs/trajectories.py``'s reader, ``[reference] kind`` in a case file).

- The sine: ``reference_at`` and ``reference_into`` give exactly (==) what the former sine kernels
  (copied here verbatim, on their (joints, 4) table) gave, shared angles included.
- Multisine: the sum of the terms by hand; velocity and acceleration against central differences.
- Minimum jerk: the textbook quintic by hand (midpoint value and speed), at rest at every point,
  held outside its span, C2 at the waypoint; derivatives against central differences.
- Spline (a file): equal to scipy's clamped ``CubicSpline`` and its derivatives at any time (the
  binary search finds the right one of many segments, knots included), held outside.
- The reader: CSV and MCAP (JointState, CDR) read back, and each bad file one line, exit 2.
- The case file: each kind's keys, a key of another kind and a missing one named; the block
  diagram's label of each kind.
- Closed loops of every kind in both time models (the shipped cases): completed, the logged q_d is
  the reference's, PID follows it; the batch and lockstep summarise every kind as single runs do.
- τ* over a non-sine reference: period means equal an independent quadrature (sign changes of
  q̇_d and segment ends inside periods), and the arm driven by τ* follows the reference.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from numba import njit
from scipy.integrate import IntegrationWarning, quad
from scipy.interpolate import CubicSpline

from rafnn_cli import runner
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.errors import InputError
from rafnn_cli.sim import arm
from rafnn_cli.sim.ideal_torque import ideal_torque_over
from rafnn_cli.sim.loop import run_closed_loop
from rafnn_cli.sim.signals import (
    disturbance_table,
    external_torque,
    reference_at,
    reference_into,
    reference_table,
    sample_reference,
)
from rafnn_cli.sim.specs import (
    MinimumJerkReference,
    MultisineReference,
    SampledReference,
    SimulationSpec,
    SineReference,
)
from rafnn_cli.trajectory_files import read_trajectory
from tests.cli_helpers import assert_one_line_error, invoke
from tests.test_ideal_torque import worst_deviation_driven_by_ideal_torque

JOINTS = ("joint1", "joint2", "joint3")


# --------------------------------------------------------------------------- the former sine kernels


@njit(cache=True, error_model="numpy")
def _former_sine_at(t, table, j):  # pragma: no cover - compiled
    amplitude, omega = table[j, 0], table[j, 1]
    angle = omega * t + table[j, 2]
    sine = amplitude * math.sin(angle)
    return table[j, 3] + sine, amplitude * omega * math.cos(angle), -omega * omega * sine


@njit(cache=True, error_model="numpy")
def _former_reference_into(t, table, position, velocity, acceleration):  # pragma: no cover - compiled
    angle_before = math.nan
    sine_of_angle = cosine_of_angle = 0.0
    for j in range(3):
        amplitude, omega = table[j, 0], table[j, 1]
        angle = omega * t + table[j, 2]
        if angle != angle_before:
            sine_of_angle = math.sin(angle)
            cosine_of_angle = math.cos(angle)
            angle_before = angle
        sine = amplitude * sine_of_angle
        position[j] = table[j, 3] + sine
        velocity[j] = amplitude * omega * cosine_of_angle
        acceleration[j] = -omega * omega * sine


@njit(cache=True, error_model="numpy")
def _at_times(times, table, out):  # pragma: no cover - compiled
    for k in range(times.shape[0]):
        for j in range(table.shape[0]):
            out[k, j, 0], out[k, j, 1], out[k, j, 2] = reference_at(times[k], table, j)


@njit(cache=True, error_model="numpy")
def _into_at_times(times, table, out):  # pragma: no cover - compiled
    p, v, a = np.empty(table.shape[0]), np.empty(table.shape[0]), np.empty(table.shape[0])
    for k in range(times.shape[0]):
        reference_into(times[k], table, p, v, a)
        out[k, :, 0], out[k, :, 1], out[k, :, 2] = p, v, a


@njit(cache=True, error_model="numpy")
def _former_at_times(times, table, out, into):  # pragma: no cover - compiled
    p, v, a = np.empty(3), np.empty(3), np.empty(3)
    for k in range(times.shape[0]):
        for j in range(3):
            out[k, j, 0], out[k, j, 1], out[k, j, 2] = _former_sine_at(times[k], table, j)
        _former_reference_into(times[k], table, p, v, a)
        into[k, :, 0], into[k, :, 1], into[k, :, 2] = p, v, a


def _values(reference, times: np.ndarray, into: bool = False) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(times, joints, 3): q_d, q̇_d, q̈_d of ``reference``, by ``reference_at`` (or ``reference_into``)."""
    table = reference_table(reference)
    out = np.empty((len(times), table.shape[0], 3))
    (_into_at_times if into else _at_times)(np.ascontiguousarray(times, dtype=np.float64), table, out)
    return out


def _assert_derivatives(reference, times: np.ndarray, rtol: float = 1e-6) -> None:  # type: ignore[no-untyped-def]
    """q̇_d and q̈_d equal central differences of q_d and q̇_d (step 1e-5 s)."""
    h = 1e-5
    here, ahead, behind = _values(reference, times), _values(reference, times + h), _values(reference, times - h)
    for order in (1, 2):
        difference = (ahead[..., order - 1] - behind[..., order - 1]) / (2 * h)
        scale = np.max(np.abs(here[..., order]), axis=0) + 1e-3  # per joint
        assert np.max(np.abs(difference - here[..., order]) / scale) < rtol, order


# --------------------------------------------------------------------------- sine


def test_the_sine_is_bit_identical_to_the_former_kernels() -> None:
    rng = np.random.default_rng(3)
    times = np.concatenate([np.arange(0, 10_000) * 1e-3, rng.uniform(-5, 50, 2_000)])
    references = [
        SineReference((0.5,) * 3, (1.0,) * 3),  # the paper's: one angle for every joint
        SineReference((0.5, 0.8, 1.2), (0.3, 0.5, 0.5), (0.3, -0.4, -0.4), (0.1, 0.0, -0.2)),  # joints 2, 3 share
        SineReference(
            tuple(rng.uniform(-1, 1, 3)),
            tuple(rng.uniform(0, 3, 3)),
            tuple(rng.uniform(-3, 3, 3)),
            tuple(rng.uniform(-1, 1, 3)),
        ),
    ]
    for reference in references:
        former = np.column_stack(
            [reference.amplitude, 2.0 * np.pi * np.asarray(reference.frequency), reference.phase, reference.offset]
        )
        expected, expected_into = np.empty((len(times), 3, 3)), np.empty((len(times), 3, 3))
        _former_at_times(times, np.ascontiguousarray(former), expected, expected_into)
        assert np.array_equal(_values(reference, times), expected)
        assert np.array_equal(_values(reference, times, into=True), expected_into)
        position, velocity, acceleration = sample_reference(reference, times)
        assert np.array_equal(np.stack([position, velocity, acceleration], axis=-1), expected)


# --------------------------------------------------------------------------- multisine


MULTISINE = MultisineReference(
    offset=(0.1, -0.2, 0.0),
    terms=(
        ((0.4, 0.5, 0.0), (0.1, 2.0, 0.3)),
        ((0.3, 0.7, 1.0),),
        ((0.2, 1.0, 0.0), (0.0, 9.0, 0.0), (0.05, 3.0, -1.0)),
    ),
)


def test_a_multisine_is_the_sum_of_its_terms() -> None:
    times = np.linspace(-1.0, 7.0, 301)
    got = _values(MULTISINE, times)
    got_into = _values(MULTISINE, times, into=True)
    for j, terms in enumerate(MULTISINE.terms):
        position = np.full_like(times, MULTISINE.offset[j])
        velocity, acceleration = np.zeros_like(times), np.zeros_like(times)
        for amplitude, frequency, phase in terms:
            omega = 2 * np.pi * frequency
            position += amplitude * np.sin(omega * times + phase)
            velocity += amplitude * omega * np.cos(omega * times + phase)
            acceleration -= amplitude * omega**2 * np.sin(omega * times + phase)
        for out in (got, got_into):
            np.testing.assert_allclose(out[:, j, 0], position, rtol=1e-13, atol=1e-14)
            np.testing.assert_allclose(out[:, j, 1], velocity, rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(out[:, j, 2], acceleration, rtol=1e-13, atol=1e-12)
    _assert_derivatives(MULTISINE, times)


# --------------------------------------------------------------------------- minimum jerk


MOVE = MinimumJerkReference(
    start=(0.0, 0.1, -0.2), goal=(0.5, -0.4, 0.3), start_time=1.0, duration=4.0, waypoints=((0.9, 0.1, 0.6),)
)


def test_a_minimum_jerk_move_by_hand() -> None:
    points = [MOVE.start, MOVE.waypoints[0], MOVE.goal]
    span = MOVE.duration / 2
    for k in range(2):
        begin = MOVE.start_time + k * span
        change = np.subtract(points[k + 1], points[k])
        at = _values(MOVE, np.array([begin, begin + span / 2, begin + span, begin + span / 4]))
        np.testing.assert_allclose(at[0, :, 0], points[k], atol=1e-15)  # at rest on each point
        np.testing.assert_allclose(at[2, :, 0], points[k + 1], atol=1e-14)
        np.testing.assert_allclose(at[[0, 2], :, 1:], 0.0, atol=1e-13)
        np.testing.assert_allclose(at[1, :, 0], np.add(points[k], change / 2), atol=1e-14)
        np.testing.assert_allclose(at[1, :, 1], 1.875 * change / span, rtol=1e-13)  # the peak speed 15/8 Δ/T
        np.testing.assert_allclose(at[1, :, 2], 0.0, atol=1e-13)
        s = 0.25  # p = p0 + Δ (10 s³ − 15 s⁴ + 6 s⁵)
        np.testing.assert_allclose(at[3, :, 0], points[k] + change * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-14)
    before_after = _values(MOVE, np.array([-3.0, 0.0, 0.999, 5.0, 5.5, 100.0]))
    np.testing.assert_allclose(before_after[:3, :, 0], np.tile(MOVE.start, (3, 1)), atol=1e-12)
    np.testing.assert_allclose(before_after[3:, :, 0], np.tile(MOVE.goal, (3, 1)), atol=1e-14)
    np.testing.assert_allclose(before_after[[0, 1, 3, 4, 5], :, 1:], 0.0, atol=1e-12)
    _assert_derivatives(MOVE, np.linspace(0.5, 5.5, 211) + 0.003)  # off the segment ends (the jerk jumps there)


def test_the_minimum_jerk_reference_is_c2_at_its_segment_ends() -> None:
    for t in (MOVE.start_time, MOVE.start_time + MOVE.duration / 2, MOVE.start_time + MOVE.duration):
        left, right = _values(MOVE, np.array([t - 1e-9, t + 1e-9]))
        np.testing.assert_allclose(left, right, atol=1e-7)


# --------------------------------------------------------------------------- spline


def _sampled() -> tuple[SampledReference, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    time = np.cumsum(np.concatenate([[0.0], rng.uniform(0.005, 0.03, 300)]))
    position = np.column_stack([np.sin(time), 0.3 * np.cos(2 * time) + rng.normal(0, 1e-3, time.size), time**2 / 10])
    reference = SampledReference(tuple(time), tuple(tuple(c) for c in position.T), "x.csv")
    return reference, time, position


def test_a_sampled_reference_is_the_clamped_cubic_spline() -> None:
    reference, time, position = _sampled()
    rng = np.random.default_rng(2)
    times = np.concatenate([time, rng.uniform(0, time[-1], 2_000), [time[1] - 1e-12, time[-2] + 1e-12]])
    got = _values(reference, times)
    for j in range(3):
        spline = CubicSpline(time, position[:, j], bc_type="clamped")
        for order in range(3):
            expected = spline(times, order)
            np.testing.assert_allclose(got[:, j, order], expected, rtol=1e-11, atol=1e-11 * (1 + 10**order))
    outside = _values(reference, np.array([-1.0, time[-1] + 0.5]))
    np.testing.assert_allclose(outside[0, :, 0], position[0], atol=1e-15)
    np.testing.assert_allclose(outside[1, :, 0], position[-1], rtol=1e-13)
    assert np.all(outside[:, :, 1:] == 0.0)


# --------------------------------------------------------------------------- the reader


def _csv(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_csv_trajectory_reads_back(tmp_path: Path) -> None:
    path = _csv(tmp_path / "t.csv", "time,joint3,joint1,joint2\n2.0,3,1,2\n2.5,6,4,5\n3.0,9,7,8\n")
    time, position = read_trajectory(path, JOINTS)
    np.testing.assert_array_equal(time, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(position, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    spreadsheet = _csv(tmp_path / "s.csv", "\ufefftime,joint1,joint2,joint3\r\n0,1,2,3\r\n1,4,5,6\r\n")  # BOM, CRLF
    np.testing.assert_array_equal(read_trajectory(spreadsheet, JOINTS)[1], [[1, 2, 3], [4, 5, 6]])


def _write_joint_states(path: Path, topic: str, names: list[str], rows: list[list[float]], start: float) -> None:
    from mcap_ros2.writer import Writer

    from rafnn_cli.logs import ros2

    with path.open("wb") as handle:
        writer = Writer(handle)
        schema = writer.register_msgdef(ros2.JOINT_STATE, ros2.MESSAGE_DEFINITIONS[ros2.JOINT_STATE])
        for k, row in enumerate(rows):
            t = start + 0.01 * k
            sec, nanosec = int(t), round((t - int(t)) * 1e9)
            message = {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""}, "name": names,
                       "position": row, "velocity": [], "effort": []}  # fmt: skip
            writer.write_message(topic, schema, message, log_time=int(t * 1e9), publish_time=int(t * 1e9))
        writer.finish()


def test_an_mcap_joint_state_topic_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "bag.mcap"
    rows = [[0.1 * k, -0.1 * k, 0.01 * k, 5.0] for k in range(20)]
    _write_joint_states(path, "/arm/joint_states", ["joint2", "joint1", "joint3", "gripper"], rows, 12.0)
    time, position = read_trajectory(path, JOINTS, "/arm/joint_states")
    np.testing.assert_allclose(time, 0.01 * np.arange(20), atol=2e-9)
    np.testing.assert_allclose(position, np.array(rows)[:, [1, 0, 2]], rtol=0, atol=0)
    with pytest.raises(InputError, match="no message on topic '/joint_states' \\(topics: /arm/joint_states\\)"):
        read_trajectory(path, JOINTS)
    with pytest.raises(InputError, match="message 1: no joint 'elbow'"):
        read_trajectory(path, ("joint1", "elbow", "joint3"), "/arm/joint_states")


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("a.csv", "time,joint1,joint2\n0,1,2\n1,2,3\n", "no column 'joint3'"),
        ("a.csv", "time,joint1,joint2,joint3,joint4\n0,1,2,3,4\n1,2,3,4,5\n", "unknown column 'joint4'"),
        ("a.csv", "time,joint1,joint2,joint3\n0,1,2,3\n1,2,x,4\n", "line 3: joint2 is not a number ('x')"),
        ("a.csv", "time,joint1,joint2,joint3\n0,1,2,3\n1,2,3\n", "line 3: 3 values for 4 columns"),
        ("a.csv", "time,joint1,joint2,joint3\n0,1,2,3\n0,2,3,4\n", "times must increase (sample 2 at 0 s follows 0 s)"),
        ("a.csv", "time,joint1,joint2,joint3\n0,1,2,3\n", "at least 2 samples (got 1)"),
        ("a.csv", "time,joint1,joint2,joint3\n0,1,2,3\n1,nan,3,4\n", "sample 2 is not finite"),
        ("a.csv", "", "empty file"),
        ("a.txt", "time,joint1\n", "a trajectory file is .csv or .mcap"),
        ("a.mcap", "not an mcap", "not a readable MCAP file"),
    ],
)
def test_a_bad_trajectory_file_is_one_error_naming_it(tmp_path: Path, name: str, text: str, message: str) -> None:
    path = _csv(tmp_path / name, text)
    with pytest.raises(InputError) as caught:
        read_trajectory(path, JOINTS)
    assert caught.value.where == str(path)
    assert message in caught.value.reason


def test_a_missing_trajectory_file_exits_2_with_one_line(tmp_path: Path) -> None:
    case = tmp_path / "case.toml"
    case.write_text('[case]\nduration = 0.1\n[reference]\nkind = "file"\npath = "gone.csv"\n')
    result = invoke("simulate", "--case", case, "--controller", "pid", "--runs", tmp_path / "runs", "-q")
    assert_one_line_error(result, str(tmp_path / "gone.csv"), "trajectory file not found")
    assert not (tmp_path / "runs").exists()


# --------------------------------------------------------------------------- the case file


def _case(tmp_path: Path, reference: str):  # type: ignore[no-untyped-def]
    path = tmp_path / "case.toml"
    path.write_text("[case]\nduration = 1.0\n[reference]\n" + reference)
    return load_case(str(path))


def test_each_kind_of_reference_from_a_case_file(tmp_path: Path) -> None:
    sine = _case(tmp_path, "amplitude = 0.5\nfrequency = 1.0\n").spec.reference
    assert sine == SineReference((0.5,) * 3, (1.0,) * 3)
    multisine = _case(
        tmp_path,
        'kind = "multisine"\noffset = 0.1\n[[reference.term]]\namplitude = [0.1, 0.2, 0.3]\nfrequency = 1.0\n'
        "[[reference.term]]\namplitude = 0.05\nfrequency = [2.0, 3.0, 4.0]\nphase = 0.5\n",
    ).spec.reference
    assert multisine == MultisineReference(
        (0.1,) * 3,
        (((0.1, 1.0, 0.0), (0.05, 2.0, 0.5)), ((0.2, 1.0, 0.0), (0.05, 3.0, 0.5)), ((0.3, 1.0, 0.0), (0.05, 4.0, 0.5))),
    )
    move = _case(tmp_path, 'kind = "minimum-jerk"\ngoal = [0.1, 0.2, 0.3]\nduration = 2.0\nwaypoints = [[1, 2, 3]]\n')
    assert move.spec.reference == MinimumJerkReference((0.0,) * 3, (0.1, 0.2, 0.3), 0.0, 2.0, ((1.0, 2.0, 3.0),))
    path = tmp_path / "case.toml"
    path.write_text(
        "[case]\n[initial_state]\nposition = [0.2, 0.1, 0.0]\n"
        '[reference]\nkind = "minimum-jerk"\ngoal = 1\nduration = 1\n'
    )
    assert load_case(str(path)).spec.reference.start == (0.2, 0.1, 0.0)  # start left out: the initial position
    _csv(tmp_path / "t.csv", "time,joint1,joint2,joint3\n0,1,2,3\n1,2,3,4\n")
    read = _case(tmp_path, 'kind = "file"\npath = "t.csv"\n').spec.reference
    assert read == SampledReference((0.0, 1.0), ((1.0, 2.0), (2.0, 3.0), (3.0, 4.0)), "t.csv")


@pytest.mark.parametrize(
    ("reference", "message"),
    [
        (
            'kind = "minimum-jerk"\ngoal = 0.1\nduration = 1.0\namplitude = 0.5\n',
            "reference.amplitude: not a key of kind 'minimum-jerk'",
        ),
        (
            'kind = "minimum-jerk"\ngoal = 0.1\n',
            "reference.duration: missing (kind 'minimum-jerk' needs goal, duration)",
        ),
        (
            'kind = "minimum-jerk"\ngoal = 0.1\nduration = 1\nwaypoints = [[1, 2]]\n',
            "reference.waypoints[0]: must have 3",
        ),
        ('kind = "multisine"\nterm = []\n', "reference.term: a multisine needs at least one"),
        ('kind = "file"\n', "reference.path: missing"),
        ('kind = "sines"\n', "reference.kind"),
        ("frequency = 1.0\n", "reference.amplitude: missing (kind 'sine' needs amplitude, frequency)"),
    ],
)
def test_a_bad_reference_table_names_the_key(tmp_path: Path, reference: str, message: str) -> None:
    with pytest.raises(InputError) as caught:
        _case(tmp_path, reference)
    assert message in str(caught.value)


# --------------------------------------------------------------------------- closed loops


CASES = ("multisine", "minimum-jerk", "trajectory")


@pytest.mark.parametrize("rate", ["1000", "continuous"])
@pytest.mark.parametrize("name", CASES)
def test_a_closed_loop_follows_every_kind_of_reference(name: str, rate: str) -> None:
    case = load_case(name, duration=3.0, control_rate=rate)
    gain_set = load_gain_set("pid")
    kernel = runner.controller_kernel(runner.RunRequest(case, gain_set, 0), runner.build_controller(gain_set))
    run = run_closed_loop(case.spec, kernel)
    assert run.status == "completed"
    position, velocity, acceleration = case.spec.reference.sample(run.time)
    np.testing.assert_allclose(run.ref_position, position, rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.ref_velocity, velocity, rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.ref_acceleration, acceleration, rtol=0, atol=1e-15)
    assert np.ptp(position[run.time >= 1.0], axis=0).max() > 0.05  # the reference moves in the window
    error = np.abs(run.ref_position - run.position)[run.time >= 1.0]
    assert error.max() < 0.05  # PID follows q_d, not some other trajectory


@pytest.mark.slow
def test_the_batch_and_lockstep_take_every_kind_in_one_call() -> None:
    from rafnn_cli.sim.batch import BatchConfig, Windows, simulate_batch
    from rafnn_cli.sim.lockstep import simulate_lockstep

    gain_set = load_gain_set("pid")
    controller = runner.build_controller(gain_set)
    for rate in ("1000", "continuous"):
        cases = [load_case(name, duration=1.5, control_rate=rate) for name in ("simulation", *CASES)]
        configs = [BatchConfig(c.spec, controller.kernel(3, c.spec.control_period, 0), 0) for c in cases]
        windows = Windows(window_first=500, threshold=0.05, error_first=0)
        result = (simulate_batch if rate == "1000" else simulate_lockstep)(configs, windows, jobs=1)
        for config, error in zip(configs, result.error, strict=True):
            run = run_closed_loop(config.spec, config.controller)
            assert error is not None
            tolerance = 0.0 if rate == "1000" else 1e-3  # lockstep: the lane's steps, not the run's
            np.testing.assert_allclose(error, run.ref_position - run.position, rtol=0, atol=tolerance)


# --------------------------------------------------------------------------- τ*


def _spec_with(reference) -> SimulationSpec:  # type: ignore[no-untyped-def]
    spec = load_case("disturbance", duration=3.0).spec
    plant = dataclasses.replace(spec.arm, coulomb_friction=(0.2, 0.35, 0.41))
    return dataclasses.replace(spec, arm=plant, reference=reference)


def _pointwise(spec: SimulationSpec, t: float) -> np.ndarray:
    """τ*(t) from the matrix forms of the arm and the reference sampled at t."""
    p = arm.plant_vector(spec.arm)
    q, qd, qdd = (x[0] for x in spec.reference.sample(np.array([t])))
    mass, coriolis, dm = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3, 3))
    gravity, friction = np.empty(3), np.empty(3)
    arm.mass_matrix(q, p, mass)
    arm.coriolis_matrix(q, qd, p, dm, coriolis)
    arm.gravity_vector(q, p, gravity)
    arm.friction_vector(qd, p, friction)
    external = np.asarray(external_torque(t, disturbance_table(spec.disturbances, 3)))
    return mass @ qdd + coriolis @ qd + gravity + friction + external


def _sign_changes(spec: SimulationSpec, a: float, b: float, j: int) -> list[float]:
    fine = np.linspace(a, b, 4001)
    velocity = spec.reference.sample(fine)[1][:, j]
    return [float(fine[i]) for i in np.flatnonzero(np.diff(np.sign(velocity)) != 0)]


@pytest.mark.parametrize("reference", [MULTISINE, MOVE], ids=["multisine", "minimum-jerk"])
def test_period_means_of_tau_star_on_any_reference(reference) -> None:  # type: ignore[no-untyped-def]
    spec = _spec_with(reference)
    edges = [(t, t + 1e-3) for t in np.linspace(0.0, 2.9, 59)]
    edges += [(MOVE.start_time - 4e-4, MOVE.start_time + 6e-4), (2.9996, 3.0006)]  # a segment end inside
    breaks = 0
    for a, b in edges:
        got = ideal_torque_over(spec, np.array([a, b]))[0]
        for j in range(3):
            points = _sign_changes(spec, a, b, j) + [
                t for t in (1.0, 3.0, *(d.onset for d in spec.disturbances)) if a < t < b
            ]
            breaks += bool(points)
            # q̇_d vanishes to second order at a waypoint: within ~1e-8 s of it its sign is rounding,
            # the integrand's Coulomb term flips there at random, and quad says it ran out of subdivisions
            # (expected: the tolerance below is what that costs)
            near_a_stop = any(a < t < b for t in (1.0, 3.0)) and isinstance(reference, MinimumJerkReference)
            with warnings.catch_warnings():
                if near_a_stop:
                    warnings.simplefilter("ignore", IntegrationWarning)
                value, _ = quad(lambda t, j=j: _pointwise(spec, t)[j], a, b, points=points or None, epsabs=1e-13,
                                epsrel=1e-13, limit=200)  # fmt: skip
            assert got[j] == pytest.approx(value / (b - a), rel=1e-10, abs=3e-5 if near_a_stop else 1e-9), (a, j)
    assert breaks >= 3


@pytest.mark.parametrize("name", ["multisine", "minimum-jerk", "trajectory"])
def test_the_arm_driven_by_tau_star_follows_any_reference(name: str) -> None:
    spec = dataclasses.replace(_spec_with(load_case(name).spec.reference), duration=2.0)
    worst = worst_deviation_driven_by_ideal_torque(spec, 2.5e-4, 6000)  # 1.5 s, through the move's start at 1 s
    assert worst < 1e-4  # at rest (a hold), RK4 steps across sign(q̇) = 0 and chatter by ~2e-5 rad


def test_the_block_diagram_names_each_kind_of_reference() -> None:
    from rafnn_cli.report.blockdiagram import reference_label

    labels = [reference_label(load_case(name).spec.reference) for name in ("simulation", *CASES)]
    assert labels == [
        "q_d = 0.5 sin(2π·1 t) rad",
        "q_d = 0 / 0.2 / -0.1 rad + a sum of 2 sines per joint",
        "q_d: minimum jerk 0 → 0.2 / 0.3 / -0.2 rad via 1 waypoint, t = 1–7 s",
        "q_d: wave.csv, 1001 samples splined",
    ]


@pytest.mark.slow
def test_long_periods_of_tau_star_are_integrated_between_the_segment_ends() -> None:
    """Over 0.1-s periods of a splined trajectory (a knot every 10 ms, where q_d's third derivative
    jumps), τ* integrated piece by piece between the knots equals an independent quadrature; over
    the whole period at once three Gauss nodes would miss by ~1e-3 relative."""
    spec = _spec_with(load_case("trajectory").spec.reference)
    knots = np.asarray(spec.reference.time)
    for a, b in ((2.005, 2.105), (3.333, 3.433)):
        got = ideal_torque_over(spec, np.array([a, b]))[0]
        for j in range(3):
            points = sorted(_sign_changes(spec, a, b, j) + [float(t) for t in knots if a < t < b])
            value, _ = quad(lambda t, j=j: _pointwise(spec, t)[j], a, b, points=points, epsabs=1e-12, limit=400)
            assert got[j] == pytest.approx(value / (b - a), rel=1e-5), (a, j)
