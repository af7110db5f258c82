"""The continuous time model against an independent plain-Python integrator.

The reference shares no code with rafnn_cli: the Dormand-Prince 5(4) tableau is scipy's
(``scipy.integrate.RK45``), the step-size control is Hairer's DOPRI5 (Hairer, Norsett & Wanner,
*Solving ODEs I*, II.4: the error norm, the PI controller with safety 0.9, step ratio in
[0.2, 10], beta 0.04, after a rejection no growth) with the rules of the loop's docstring (steps
end on log instants, the controller's constraints applied after every accepted step, sensor noise
one draw per log period, the torques logged as their mean over each log period), the PID law
from pid.py's docstring (continuous integral, conditional integration, integral and output
clamps), the actuator (torque limit, then the dead zone), the external torques from the case's
terms, and the arm from the sympy Lagrangian (tests/reference_arm.py).

Two settings: tolerances so loose that every log period is one step (the state is then one
Dormand-Prince step per period: every tableau entry, every stage time and every term of the
right-hand side shows at rounding level), and the default tolerances, where steps are rejected
and the step sequence (the counts the run reports) must be the reference's. Short runs (0.1 s):
they also run with the kernels interpreted (``make mutate``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import RK45, solve_ivp

from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.runner import RunRequest, build_controller, execute
from rafnn_cli.sim import continuous, loop, plant
from rafnn_cli.sim.specs import (
    STATUS_CONTROLLER_FAULT,
    STATUS_NON_FINITE,
    STATUS_STEP_TOO_SMALL,
    STATUS_TEXT,
    STATUS_TORQUE_BOUND,
    STATUS_TRACKING_LOST,
    SensorModel,
    Tolerances,
)
from tests.reference_arm import ArmReference, paper_reference
from tests.sampled_only_controller import failing_continuous_kernel

KP, KI, KD = np.array([6000.0, 4500.0, 1800.0]), np.array([24000.0, 18000.0, 6000.0]), np.array([300.0, 200.0, 80.0])
OUTPUT_LIMIT = 300.0  # data/gains/pid/default.toml
INTEGRAL_LIMIT = 2e-3  # small, so that the clamp binds within the run (the default 1 rad s never does)
DURATION, LOG_PERIOD, SEED = 0.1, 1e-3, 4
SENSOR = SensorModel(position_noise=2e-4, velocity_noise=5e-3)
# every tolerance spelled out, so a change of the defaults does not change what is tested
DOPRI5 = Tolerances(rtol=1e-6, atol=1e-8, max_step=1e-3, initial_step=1e-5, method="dopri5")


class ReferenceLoop:
    """The joined ODE y = [q, q̇, ∫e, ∫τ_d, ∫u, ∫τ, ∫d] of the PID loop, in plain Python."""

    def __init__(self, spec, arm: ArmReference) -> None:
        self.spec = spec
        self.arm = arm
        n_samples = round(spec.duration / LOG_PERIOD)
        self.noise_q = np.random.default_rng(SEED).normal(0.0, spec.sensor.position_noise, (n_samples, 3))
        self.noise_qd = np.random.default_rng([SEED, 1]).normal(0.0, spec.sensor.velocity_noise, (n_samples, 3))

    def external(self, t: float) -> np.ndarray:
        total = np.zeros(3)
        for term in self.spec.disturbances:
            if t >= term.onset:
                total += np.array(term.amplitude) * math.sin(term.angular_frequency * t + term.phase)
        return total

    def rhs(self, t: float, y: np.ndarray, row: int) -> np.ndarray:
        reference = self.spec.reference
        omega = 2.0 * np.pi * np.array(reference.frequency)
        q_ref = np.array(reference.offset) + np.array(reference.amplitude) * np.sin(omega * t)
        qd_ref = np.array(reference.amplitude) * omega * np.cos(omega * t)
        q, qd, integral = y[0:3], y[3:6], y[6:9]
        q_meas, qd_meas = q + self.noise_q[row], qd + self.noise_qd[row]
        error, error_rate = q_ref - q_meas, qd_ref - qd_meas
        unclipped = KP * error + KI * integral + KD * error_rate
        held = ((unclipped >= OUTPUT_LIMIT) & (error > 0)) | ((unclipped <= -OUTPUT_LIMIT) & (error < 0))
        integral_rate = np.where(held, 0.0, error)
        desired = np.clip(unclipped, -OUTPUT_LIMIT, OUTPUT_LIMIT)
        limited = np.clip(desired, -np.array(self.spec.torque_limit), np.array(self.spec.torque_limit))
        right, left = np.array(self.spec.arm.deadzone_right), np.array(self.spec.arm.deadzone_left)
        applied = np.where(limited >= right, limited - right, np.where(limited <= left, limited - left, 0.0))
        external = self.external(t)
        acceleration = self.arm.acceleration(q, qd, applied - external)
        return np.concatenate([qd, acceleration, integral_rate, desired, desired, applied, external])

    def run(self, tolerances: Tolerances) -> dict:
        """DOPRI5 with Hairer's step control, steps ending on the log instants."""
        a, b, c, e = RK45.A, RK45.B, RK45.C, RK45.E
        rtol, atol = tolerances.rtol, tolerances.atol
        y = np.zeros(21)
        y[0:3], y[3:6] = self.spec.initial_position, self.spec.initial_velocity
        h = min(tolerances.max_step, tolerances.initial_step)
        error_old, rejected_last = 1e-4, False
        accepted = rejected = evaluations = 0
        smallest_step = math.inf
        positions, means = [], []
        n_samples = round(self.spec.duration / LOG_PERIOD)
        t = 0.0
        failure = None
        for sample in range(n_samples):
            t, t_end = sample * LOG_PERIOD, (sample + 1) * LOG_PERIOD
            positions.append(y[0:3].copy())
            y[9:] = 0.0  # the torque integrals restart at each log instant
            f0 = self.rhs(t, y, sample)
            evaluations += 1
            failure = self.bounds(t, y, f0)
            while t < t_end and failure is None:
                step = min(h, tolerances.max_step)
                last = t + step >= t_end - max(1e-12 * LOG_PERIOD, 2e-12 * max(1.0, abs(t)))
                if last:
                    step = t_end - t
                stages = np.empty((7, 21))
                stages[0] = f0
                for i in range(1, 6):
                    stages[i] = self.rhs(t + c[i] * step, y + step * (a[i, :i] @ stages[:i]), sample)
                y_new = y + step * (b @ stages[:6])
                t_next = t_end if last else t + step
                stages[6] = self.rhs(t_next, y_new, sample)
                evaluations += 6
                scale = atol + rtol * np.maximum(np.abs(y), np.abs(y_new))
                error = float(np.sqrt(np.mean((step * (e @ stages) / scale) ** 2)))
                factor_11 = error ** (0.2 - 0.75 * 0.04)
                if error <= 1.0:
                    factor = max(0.1, min(5.0, factor_11 / error_old**0.04 / 0.9))
                    h_new = min(step / factor, step) if rejected_last else step / factor
                    error_old, rejected_last = max(error, 1e-4), False
                    accepted += 1
                    smallest_step = min(smallest_step, step)
                    t, y, f0 = t_next, y_new, stages[6]
                    clamped = np.clip(y[6:9], -INTEGRAL_LIMIT, INTEGRAL_LIMIT)
                    if np.any(clamped != y[6:9]):  # the constraint moved the state: f there again
                        y = y.copy()
                        y[6:9] = clamped
                        f0 = self.rhs(t, y, sample)
                        evaluations += 1
                    h = max(h_new, h) if last else h_new
                    failure = self.bounds(t, y, f0)
                else:
                    h = step / min(5.0, factor_11 / 0.9)
                    rejected += 1
                    rejected_last = True
            span = t - sample * LOG_PERIOD
            means.append(y[9:] / span if span > 0 else f0[9:])
            if failure is not None:
                break
        means = np.array(means)
        return {
            "position": np.array(positions),
            "desired": means[:, 0:3],
            "commanded": means[:, 3:6],
            "applied": means[:, 6:9],
            "disturbance": means[:, 9:12],
            "steps_accepted": accepted,
            "steps_rejected": rejected,
            "rhs_evaluations": evaluations,
            "smallest_step": smallest_step,
            "failure": failure,
            "failure_time": t if failure is not None else None,
        }

    def bounds(self, t: float, y: np.ndarray, f: np.ndarray) -> str | None:
        """Why the run stops at (t, y), f = f(t, y) (the loop's docstring), or None."""
        if not (np.all(np.isfinite(y[0:6])) and np.all(np.isfinite(f[9:15]))):
            return STATUS_TEXT[STATUS_NON_FINITE]
        if np.any(np.abs(f[9:12]) > self.spec.max_desired_torque):
            return STATUS_TEXT[STATUS_TORQUE_BOUND]
        reference = self.spec.reference
        q_ref = np.array(reference.offset) + np.array(reference.amplitude) * np.sin(
            2.0 * np.pi * np.array(reference.frequency) * t
        )
        if np.any(np.abs(q_ref - y[0:3]) > self.spec.max_position_error):
            return STATUS_TEXT[STATUS_TRACKING_LOST]
        return None


def _case(tolerances: Tolerances):
    case = load_case("disturbance", duration=DURATION, control_rate="continuous")
    disturbances = tuple(
        dataclasses.replace(term, onset=0.0372) if term.onset > 0 else term for term in case.spec.disturbances
    )
    return with_spec(
        case,
        disturbances=disturbances,
        sensor=SENSOR,
        tolerances=tolerances,
        initial_position=(0.05, -0.04, 0.03),
        initial_velocity=(0.2, -0.3, 0.5),
    )


def _gains():
    gain_set = load_gain_set("pid")
    return dataclasses.replace(gain_set, table={**gain_set.table, "integral_limit": INTEGRAL_LIMIT})


# one step per log period (error far below 1); the default tolerances (steps rejected and resized)
SETTINGS = {
    "one_step_per_period": dataclasses.replace(
        DOPRI5, rtol=1e3, atol=1e3, max_step=LOG_PERIOD, initial_step=LOG_PERIOD
    ),
    "adaptive": DOPRI5,
}


@pytest.mark.slow
@pytest.mark.parametrize("setting", SETTINGS)
def test_dopri5_run_equals_the_independent_reference(setting: str) -> None:
    tolerances = SETTINGS[setting]
    case = _case(tolerances)
    run = execute(RunRequest(case, _gains(), SEED))
    assert run.completed, run.failure
    expected = ReferenceLoop(case.spec, paper_reference()).run(tolerances)
    assert np.max(np.abs(expected["position"])) > 0.01  # it moves
    # one step per period: rounding only; adaptive: 1e-11 rad differences where a step crosses the
    # d_e onset or a clamp switches (the two arms differ in the last bits), times the PID's gains
    position_atol, torque_rtol = (1e-11, 1e-9) if setting == "one_step_per_period" else (1e-9, 1e-6)
    np.testing.assert_allclose(run.position, expected["position"], rtol=0, atol=position_atol)
    for name in ("desired", "commanded", "applied", "disturbance"):
        np.testing.assert_allclose(getattr(run, name), expected[name], rtol=torque_rtol, atol=1e-8, err_msg=name)
    # the integral clamp binds (the projection acts), and the disturbance starts within the run
    assert np.max(np.abs(run.adaptation)) == pytest.approx(INTEGRAL_LIMIT, rel=1e-12)
    info = run.integration
    for key in ("steps_accepted", "steps_rejected", "rhs_evaluations"):
        assert info[key] == expected[key], key
    assert info["smallest_step"] == pytest.approx(expected["smallest_step"], rel=1e-9)
    if setting == "one_step_per_period":
        assert info["steps_accepted"] == len(run.time) and info["steps_rejected"] == 0
    else:
        assert info["steps_rejected"] > 0 and info["steps_accepted"] > 2 * len(run.time)


@pytest.mark.parametrize("method", ["dopri5", "rosenbrock23"])
def test_chunks_carry_the_integrator(method: str) -> None:
    """The run in chunks of 7 log samples is the whole run bit for bit: the step, the PI
    controller's previous error, the counts and the
    Rosenbrock Jacobian and its age carry over (sensor noise on: its rows are drawn per chunk)."""
    case = _case(dataclasses.replace(DOPRI5, method=method))
    kernel = build_controller(_gains()).kernel(3, 0.0, 0)
    whole = loop.run_closed_loop(case.spec, kernel, seed=SEED)
    chunks = list(loop.iter_run_chunks(case.spec, build_controller(_gains()).kernel(3, 0.0, 0), SEED, 7))
    for name in ("position", "velocity", "desired", "applied", "disturbance", "adaptation"):
        np.testing.assert_array_equal(np.concatenate([getattr(c, name) for c in chunks]), getattr(whole, name))
    assert chunks[-1].integration == whole.integration
    assert whole.integration["steps_rejected"] > 0


@pytest.mark.parametrize(
    ("bound", "value"),
    [("max_desired_torque", 250.0), ("max_position_error", 0.0502), ("max_position_error", 0.1)],
    ids=["torque-at-start", "tracking-4ms", "tracking-40ms"],
)
def test_a_bound_crossed_ends_the_run_where_the_reference_says(bound: str, value: float) -> None:
    """The desired torque above the case's bound (here at t = 0: the PID saturates at once, and the
    last sample holds the values at that instant), or the tracking error above its bound (crossed
    within the run): the run stops at the end of the step where the reference first sees it, says
    which, and its last log sample holds the means over the part of its period that was run."""
    case = with_spec(_case(DOPRI5), **{bound: value})
    run = execute(RunRequest(case, _gains(), SEED))
    expected = ReferenceLoop(case.spec, paper_reference()).run(DOPRI5)
    assert run.status == "diverged" and expected["failure"] is not None
    assert run.failure == expected["failure"]
    # the end of a step; 1e-9 s apart at 40 ms where the step sequences differ in the last bits after the d_e onset
    assert run.failure_time == pytest.approx(expected["failure_time"], rel=1e-6, abs=1e-15)
    assert len(run.time) == len(expected["position"])
    np.testing.assert_allclose(run.position, expected["position"], rtol=0, atol=1e-9)
    for name in ("desired", "commanded", "applied", "disturbance"):  # at t = 0: the values there, per joint
        np.testing.assert_allclose(getattr(run, name), expected[name], rtol=1e-6, atol=1e-8, err_msg=name)


def test_a_controller_fault_ends_the_continuous_run() -> None:
    """A controller that reports a fault from t = 10.5 ms: the run stops in the step whose stages
    reach it (its failure time is that step's start), says why, and keeps the log samples it began."""
    run = loop.run_closed_loop(_case(DOPRI5).spec, failing_continuous_kernel(fault_at=0.0105), seed=SEED)
    assert run.status == "diverged" and run.failure == STATUS_TEXT[STATUS_CONTROLLER_FAULT]
    assert 0.0105 - DOPRI5.max_step <= run.failure_time < 0.0105 and len(run.time) == 11
    assert np.all(np.isfinite(run.position)) and np.all(np.isfinite(run.desired))


def test_an_infinite_command_with_a_finite_desired_torque_is_non_finite() -> None:
    """u = +inf while tau_d stays finite (the applied torque is clipped, so the plant stays finite):
    the run stops at once, non-finite, with the one log sample."""
    run = loop.run_closed_loop(_case(DOPRI5).spec, failing_continuous_kernel(infinite_command_at=0.0), seed=SEED)
    assert run.status == "diverged" and run.failure == STATUS_TEXT[STATUS_NON_FINITE]
    assert run.failure_time == 0.0 and len(run.time) == 1 and np.all(np.isfinite(run.desired))


@pytest.mark.parametrize("method", ["dopri5", "ros34pw2"])
def test_an_infinite_command_inside_a_step_is_non_finite(method: str) -> None:
    """u = +inf from t = 10.5 ms, inside a log period: every step whose stages reach it is
    rejected for a non-finite error estimate and the step shrinks towards that instant until the
    clock cannot resolve it; the run then says non-finite (what made the step shrink), not that the
    step fell below its minimum, at the step's start just before 10.5 ms. Each of those rejections
    counts once: DOPRI5's evaluations are one per log instant and 6 per attempt (this plug-in
    has no projection), so they fix accepted + rejected."""
    tolerances = dataclasses.replace(DOPRI5, method=method)
    run = loop.run_closed_loop(_case(tolerances).spec, failing_continuous_kernel(infinite_command_at=0.0105), seed=SEED)
    assert run.status == "diverged" and run.failure == STATUS_TEXT[STATUS_NON_FINITE]
    assert 0.0105 - tolerances.max_step <= run.failure_time < 0.0105 and len(run.time) == 11
    assert np.all(np.isfinite(run.position)) and np.all(np.isfinite(run.desired))
    info = run.integration
    assert info["steps_rejected"] > 10  # the step shrank through the non-finite estimates
    if method == "dopri5":
        assert info["rhs_evaluations"] == len(run.time) + 6 * (info["steps_accepted"] + info["steps_rejected"])


def test_a_step_below_the_clock_resolution_ends_the_run() -> None:
    """A tolerance the integrator cannot meet across the PID's switch (conditional integration)
    shrinks the step below what the clock resolves: the run stops there, says why and when, and
    keeps the log sample it was in (measured: at t = 0.9 ms, after ~25 rejections)."""
    case = _case(dataclasses.replace(DOPRI5, rtol=1e-13, atol=1e-16))
    run = execute(RunRequest(case, _gains(), SEED))
    assert run.status == "diverged"
    assert run.failure == STATUS_TEXT[STATUS_STEP_TOO_SMALL]
    assert 0.0 < run.failure_time < LOG_PERIOD and len(run.time) == 1
    assert run.integration["steps_rejected"] > 10 and run.integration["smallest_step"] < 1e-11
    np.testing.assert_array_equal(run.position[0], case.spec.initial_position)
    assert np.all(np.isfinite(run.desired)) and np.all(np.abs(run.desired) <= OUTPUT_LIMIT)


# --------------------------------------------------------------------------- Rosenbrock 2(3)

STIFF_VISCOUS = 1e4  # [N m s/rad]: the arm's velocity modes decay at ~1e5 /s, stiff for an explicit method


def _stiff_case(tolerances: Tolerances):
    """PID off (zero gains), no dead zone, no Coulomb friction, strong viscous friction: a smooth,
    stiff plant decaying from an initial velocity under the external torques."""
    case = load_case("disturbance", duration=0.05, control_rate="continuous")
    arm = dataclasses.replace(
        case.spec.arm,
        viscous_friction=(STIFF_VISCOUS,) * 3,
        coulomb_friction=(0.0,) * 3,
        deadzone_right=(0.0,) * 3,
        deadzone_left=(0.0,) * 3,
    )
    return with_spec(
        case, arm=arm, tolerances=tolerances, initial_velocity=(3.0, -2.0, 4.0), max_position_error=math.inf
    )


def _zero_pid():
    gain_set = load_gain_set("pid")
    zero = {"proportional": 0.0, "integral": 0.0, "derivative": 0.0}
    return dataclasses.replace(gain_set, table={**gain_set.table, **zero})


def _stiff_reference(spec) -> np.ndarray:
    """LSODA at rtol 1e-10 on the sympy arm (5e-13 rad from Radau at 1e-12): the positions at the log instants."""
    arm = ArmReference(viscous=STIFF_VISCOUS, coulomb=0.0)
    plain = ReferenceLoop(dataclasses.replace(spec, sensor=SensorModel()), arm)
    times = np.arange(round(spec.duration / LOG_PERIOD)) * LOG_PERIOD

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        external = plain.external(t)
        return np.concatenate([x[3:], arm.acceleration(x[:3], x[3:], -external)])

    x0 = np.concatenate([spec.initial_position, spec.initial_velocity])
    solution = solve_ivp(rhs, (0.0, times[-1]), x0, method="LSODA", t_eval=times, rtol=1e-10, atol=1e-13)
    return solution.y[:3].T


def test_rosenbrock23_is_accurate_and_takes_long_steps_on_a_stiff_plant() -> None:
    """The W-method's reason to exist: on a stiff plant it meets the tolerance with a few steps per
    log period (measured: 141 accepted in 50 periods; DOPRI5 needs 2961 on the same run, its
    stability, not its accuracy, limiting the step), and its positions are those of a
    high-accuracy solution to the tolerance's scale (measured: 6e-7 rad)."""
    tolerances = dataclasses.replace(DOPRI5, rtol=1e-4, atol=1e-6, method="rosenbrock23")
    case = _stiff_case(tolerances)
    run = execute(RunRequest(case, _zero_pid(), 0))
    assert run.completed, run.failure
    expected = _stiff_reference(case.spec)
    assert np.ptp(run.position) > 1e-3  # it moves
    np.testing.assert_allclose(run.position, expected, rtol=0, atol=5e-6)
    info = run.integration
    assert info["steps_accepted"] <= 4 * len(run.time), info


def _driven_arm_reference(spec, times: np.ndarray):  # type: ignore[no-untyped-def]
    """The arm with its controller's torque zero (PID off), driven only by the case's external
    torques: DOP853 at rtol 1e-12 on the sympy arm (no Coulomb friction), sampled at ``times``."""
    arm = ArmReference(coulomb=0.0)
    plain = ReferenceLoop(dataclasses.replace(spec, sensor=SensorModel()), arm)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[3:], arm.acceleration(x[:3], x[3:], -plain.external(t))])

    x0 = np.concatenate([spec.initial_position, spec.initial_velocity])
    return solve_ivp(rhs, (0.0, times[-1]), x0, method="DOP853", t_eval=times, rtol=1e-12, atol=1e-14)


def test_rosenbrock23_is_second_order() -> None:
    """One step per log period (loose tolerances): halving the period divides the error against
    the reference by ~4 (a 2nd-order method; a wrong stage weight or stage time makes it 1st)."""
    errors = []
    for period in (2e-3, 1e-3):
        tolerances = dataclasses.replace(
            DOPRI5, rtol=1e3, atol=1e3, max_step=period, initial_step=period, method="rosenbrock23"
        )
        case = _stiff_case(tolerances)
        case = with_spec(
            case,
            log_rate=1.0 / period,
            arm=dataclasses.replace(case.spec.arm, viscous_friction=(5.0,) * 3),
            duration=0.04,
        )
        run = execute(RunRequest(case, _zero_pid(), 0))
        assert run.completed and run.integration["steps_accepted"] == len(run.time)
        solution = _driven_arm_reference(case.spec, run.time)
        errors.append(np.max(np.abs(run.position - solution.y[:3].T)))
    ratio = errors[0] / errors[1]
    assert 3.0 < ratio < 5.5, (errors, ratio)


@pytest.mark.parametrize(
    ("method", "low", "high", "ceiling"), [("rosenbrock23", 3.0, 5.5, 1.2e-3), ("ros34pw2", 6.0, 11.0, 2.5e-5)]
)
def test_the_rosenbrock_methods_keep_their_order_with_a_fast_time_varying_torque(
    method: str, low: float, high: float, ceiling: float
) -> None:
    """The W-methods' ∂f/∂t terms (f depends on t through the external torque): a 60 N m torque
    at 50 rad/s drives the arm (PID off), one step per log period; halving the period divides the
    error of (q, q̇) against DOP853 on the sympy arm by ~2^p (p = 2, 3). A wrong γ_i weight of
    the time column drops the order (planted: ROS34PW2's γ_2 and γ_4 weights); the free-arm
    order test (autonomous, ∂f/∂t = 0) cannot show it. Leaving the time column out altogether keeps
    the order (a W-method's is kept with any Jacobian): that costs steps on stiff runs instead, and
    accuracy: the error at the 1-ms period stays under ``ceiling`` (measured: rosenbrock23 9.6e-4,
    1.5e-3 with its ∂f/∂t by differences wrong, ``(f1 - f0) - δt``; ros34pw2 2.0e-5)."""
    errors = []
    for period in (2e-3, 1e-3):
        tolerances = dataclasses.replace(
            DOPRI5, rtol=1e3, atol=1e3, max_step=period, initial_step=period, method=method
        )
        case = _stiff_case(tolerances)
        fast = loop.Disturbance("fast", (60.0, -40.0, 20.0), 50.0, 0.3)
        case = with_spec(
            case,
            log_rate=1.0 / period,
            arm=dataclasses.replace(case.spec.arm, viscous_friction=(5.0,) * 3),
            duration=0.04,
            disturbances=(fast,),
            initial_velocity=(0.0, 0.0, 0.0),
        )
        run = execute(RunRequest(case, _zero_pid(), 0))
        assert run.completed and run.integration["steps_accepted"] == len(run.time)
        solution = _driven_arm_reference(case.spec, run.time)
        assert np.ptp(solution.y[:3]) > 1e-3  # it moves
        state = np.hstack([run.position, run.velocity])
        errors.append(np.max(np.abs(state - solution.y.T)))
    ratio = errors[0] / errors[1]
    assert low < ratio < high, (errors, ratio)
    assert errors[1] < ceiling, errors
    assert round(math.log2(ratio)) == continuous.METHOD_ORDER[method]  # the order the module declares


@pytest.mark.parametrize("method", ["dopri5", "rosenbrock23", "ros34pw2"])
@pytest.mark.parametrize("setting", ["one_step_per_period", "adaptive"])
def test_the_reported_evaluations_are_the_right_hand_sides_evaluated(method: str, setting: str) -> None:
    """``rhs_evaluations`` (the run's integration info) counts every evaluation of f: checked per
    log period against a controller that counts its own calls (the Rosenbrock methods refresh
    their Jacobian by differences every few steps, so the per-period counts vary)."""
    from tests.sampled_only_controller import counting_continuous_kernel

    tolerances = dataclasses.replace(SETTINGS[setting], method=method)
    spec = with_spec(_case(tolerances), duration=0.03, sensor=SensorModel()).spec
    chunks = list(loop.iter_run_chunks(spec, counting_continuous_kernel(), 0, 1))
    assert all(chunk.completed for chunk in chunks)
    # calls up to and including the evaluation at each log instant k; period k's own (that one
    # and its steps') are then counted[k + 1] - counted[k]
    counted = np.diff([chunk.adaptation[0, 0] for chunk in chunks])
    reported = np.diff([chunk.integration["rhs_evaluations"] for chunk in chunks])  # period k: [k - 1]
    assert len(counted) > 20
    np.testing.assert_array_equal(reported[:-1], counted[1:])
    assert len(set(counted[1:])) > 1 or method == "dopri5"  # Jacobian refreshes (and resized steps) show
    if setting == "one_step_per_period" and method != "dopri5":
        # one accepted step per period, none rejected: the Jacobian is formed by differences at
        # the first step and then every JACOBIAN_REUSE (8) accepted steps, its periods the costly ones
        refreshed = [k for k, count in enumerate(counted) if count > min(counted)]
        assert refreshed == list(range(0, len(counted), 8)), counted


def _w_method_step_counts(c: float, atol: float, size: int, n_log: int, exponent: float) -> tuple[int, int]:
    """Accepted and rejected steps of the W-methods' step-size control (the loop's docstring: the
    plain controller, no PI term; steps end on the log instants) when the scaled RMS error of a step
    h is c h³ / (12 atol √size), first try one log period."""
    t, h, accepted, rejected, rejected_last = 0.0, LOG_PERIOD, 0, 0, False
    for index in range(n_log):
        t, t_end = index * LOG_PERIOD, (index + 1) * LOG_PERIOD
        while t < t_end:
            step, last = min(h, LOG_PERIOD), False
            if t + step >= t_end - max(1e-12 * LOG_PERIOD, 2e-12 * max(1.0, t)):
                step, last = t_end - t, True
            error = c * step**3 / 12.0 / atol / math.sqrt(size)
            if error > 1.0:  # shrink by (error / 0.9^3)^exponent, at most 5 times
                h, rejected, rejected_last = step / min(5.0, error**exponent / 0.9), rejected + 1, True
                continue
            h_new = step / max(0.1, min(5.0, error**exponent / 0.9))
            h_new = min(h_new, step) if rejected_last else h_new
            accepted, rejected_last, t = accepted + 1, False, t_end if last else t + step
            h = max(h_new, h) if last else h_new
    return accepted, rejected


def test_the_w_method_step_control_on_an_error_it_knows() -> None:
    """rosenbrock23's step-size control against a plain-Python replica, on an error the method
    makes known: a controller state with z' = c t² (no torque; outside the plant block, so W is the
    identity there) has the embedded estimate h/6 (f(t) − 2 f(t + h/2) + f(t + h)) = c h³/12 for
    every t, and with c = 4.77e9 it dominates the scaled RMS error over the 19 components (the
    free arm's share is ~1e-6 of it; rtol ~0, so every scale is atol). The counts of accepted and
    rejected steps over 3 log periods are then the replica's with the exponent 1/3 (153, 3); with
    1/2 they would be (147, 6) (the W-methods' exponent had no test until now)."""
    from tests.sampled_only_controller import quadratic_rate_kernel

    c, atol = 4.77e9, 1e-6
    tolerances = Tolerances(rtol=1e-300, atol=atol, max_step=LOG_PERIOD, initial_step=LOG_PERIOD, method="rosenbrock23")
    case = load_case("simulation", duration=3 * LOG_PERIOD, control_rate="continuous")
    arm = dataclasses.replace(case.spec.arm, coulomb_friction=(0.0,) * 3)
    spec = with_spec(
        case, tolerances=tolerances, sensor=SensorModel(), disturbances=(), max_position_error=math.inf, arm=arm
    ).spec
    run = loop.run_closed_loop(spec, quadratic_rate_kernel(c), 0)
    assert run.completed, run.failure
    counts = (run.integration["steps_accepted"], run.integration["steps_rejected"])
    assert counts == _w_method_step_counts(c, atol, 6 + 1 + 12, 3, 1.0 / 3.0) == (153, 3)
    assert _w_method_step_counts(c, atol, 19, 3, 0.5) != counts  # the exponent shows


def test_a_controllers_rates_do_not_overwrite_its_inputs() -> None:
    """A controller whose integrated states are z_j' = q̈_d of joint j + 1 (mod 3), written in
    turn while it reads its inputs: z_j(t) = q̇_d,j+1(t) - q̇_d,j+1(0) from the sine reference's
    own derivative, at the tolerance (a rate buffer overlapping the reference's would feed back)."""
    from tests.sampled_only_controller import reference_integrating_kernel

    tolerances = dataclasses.replace(DOPRI5, rtol=1e-9, atol=1e-11)  # _rhs (every method's f)
    reference = loop.SineReference((0.5, 0.3, 0.2), (1.0, 2.0, 3.0), (0.0, 0.5, 1.0))  # a different one per joint
    spec = with_spec(_case(tolerances), duration=0.05, sensor=SensorModel(), reference=reference).spec
    run = loop.run_closed_loop(spec, reference_integrating_kernel(), 0)
    assert run.completed, run.failure
    omega = 2.0 * np.pi * np.array(reference.frequency)
    velocity = np.array(reference.amplitude) * omega * np.cos(np.outer(run.time, omega) + np.array(reference.phase))
    expected = np.roll(velocity - velocity[0], -1, axis=1)
    assert np.ptp(expected) > 0.1
    np.testing.assert_allclose(run.adaptation, expected, rtol=0, atol=1e-7)


def test_ros34pw2_takes_long_steps_when_a_stiff_gain_multiplies_the_reference() -> None:
    """τ = K_d (q̇_d(t) − q̇) with K_d = 1e5 N m s/rad: the loop is stiff and its forcing depends on
    t through the reference, which the Jacobian's time column carries into the W-method. With it
    ROS34PW2 meets rtol 1e-3 in a few steps per log period (measured: 345 accepted in 50); without
    it (the column left at 0) it needed 2294 — the bound is 10 per period."""
    pid = load_gain_set("pid")
    stiff = {"proportional": 0.0, "integral": 0.0, "derivative": 1e5, "output_limit": 1e9}
    gains = dataclasses.replace(pid, table={**pid.table, **stiff})
    tolerances = dataclasses.replace(DOPRI5, method="ros34pw2", rtol=1e-3, atol=1e-8)
    case = with_spec(
        _case(tolerances), duration=0.05, sensor=SensorModel(), max_desired_torque=1e12, max_position_error=math.inf
    )
    run = execute(RunRequest(case, gains, 0))
    assert run.completed, run.failure
    assert run.integration["steps_accepted"] <= 10 * len(run.time), run.integration


def test_a_controller_fault_at_the_first_instant_ends_the_run_there() -> None:
    """A fault from t = 0: the first evaluation (at the first log instant) reports it; the run
    stops at t = 0 as a controller fault with that one sample."""
    run = loop.run_closed_loop(_case(DOPRI5).spec, failing_continuous_kernel(fault_at=0.0), seed=SEED)
    assert run.failure == STATUS_TEXT[STATUS_CONTROLLER_FAULT]
    assert run.failure_time == 0.0 and len(run.time) == 1


def test_the_controller_measures_the_position_through_the_encoder() -> None:
    """With an encoder of 1 mrad (no noise) the controller is given q rounded to the nearest
    multiple of the resolution: the measuring plug-in logs what it was given at each log instant,
    which must be resolution × floor(q / resolution + 0.5) of the logged position, bit for bit."""
    from tests.sampled_only_controller import measuring_continuous_kernel

    resolution = 1e-3
    case = _case(SETTINGS["one_step_per_period"])
    spec = with_spec(case, duration=0.02, sensor=SensorModel(encoder_resolution=resolution)).spec
    run = loop.run_closed_loop(spec, measuring_continuous_kernel(), 0)
    assert run.completed, run.failure
    expected = resolution * np.floor(run.position / resolution + 0.5)
    np.testing.assert_array_equal(run.adaptation, expected)
    assert np.any(run.adaptation != run.position) and np.ptp(expected) >= 10 * resolution  # rounded, and it moves


@pytest.mark.parametrize(("block_size", "size"), [(6, 6), (6, 10), (4, 9), (14, 20)])
@pytest.mark.parametrize("matrix", ["random", "cyclic", "reversed"])
def test_the_plant_block_solve_is_a_linear_solve(matrix: str, block_size: int, size: int) -> None:
    """The W-methods' linear solve: W is the identity but for its leading 2n x 2n block (the
    paper's arm 6, its size fixed when compiled; a 2-joint chain 4, a 7-joint one 14, the size
    from the arrays: any plant's step as ``acceleration``); the result equals numpy's solve for a
    general block and for blocks that need row swaps (a cyclic shift: each column's only non-zero
    is one row below the diagonal; the reversed identity). Also for the block alone (size 6): the
    back substitution must stop at row 0 (one row more, r = -1, writes the last entry, which for a
    longer vector the identity part overwrites afterwards)."""
    rng = np.random.default_rng(5)
    m = block_size
    block = {
        "random": rng.normal(size=(m, m)) + 3.0 * np.eye(m),
        "cyclic": np.roll(np.diag(rng.uniform(1.0, 2.0, m)), 1, axis=0),
        "reversed": np.fliplr(np.diag(rng.uniform(1.0, 2.0, m))),
    }[matrix]
    rhs = rng.normal(size=size)
    out = np.full(size, np.nan)
    continuous._solve_plant_block(block.copy(), rhs.copy(), out, size, None if m == 6 else plant.chain_acceleration)
    np.testing.assert_allclose(out[:m], np.linalg.solve(block, rhs[:m]), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(out[m:], rhs[m:])


@pytest.mark.parametrize("n", [3, 2, 7])
def test_the_w_solve_couples_the_torque_integrals_to_the_plant(n: int) -> None:
    """The W-methods' solve with the torque integrals' rows: W = I − hγ J, J's columns the plant's
    2 n states and its rows the plant's and the last 4 n entries' (the integrals), the controller's
    entries in between the identity's. The result equals numpy's solve of the full W."""
    rng = np.random.default_rng(7)
    rows, m = continuous.jacobian_rows(n), 2 * n
    integrals = continuous.N_TORQUE_INTEGRALS * n
    assert rows == m + integrals
    size, h_gamma = m + 5 + integrals, 2.5e-4
    jacobian = rng.normal(size=(rows, m)) * 1e3
    full = np.zeros((size, size))
    full[:m, :m] = jacobian[:m]
    full[size - integrals :, :m] = jacobian[m:]
    w = np.eye(size) - h_gamma * full
    rhs = rng.normal(size=size)
    out = np.full(size, np.nan)
    continuous._solve_w(
        w[:m, :m].copy(), jacobian, h_gamma, rhs.copy(), out, size, None if n == 3 else plant.chain_acceleration
    )
    np.testing.assert_allclose(out, np.linalg.solve(w, rhs), rtol=1e-12, atol=1e-14)
