"""Every default controller on every case: tracking bounds from a linear estimate, 60-s runs without NaN.

The bounds on the RMS tracking error (per joint, last 5 s of the 10-s simulation case) come from
an estimate that uses none of the simulator: the torque the trajectory q_d = 0.5 sin(2πt) needs,
by inverse dynamics of the sympy arm (tests/reference_arm.py) plus τ0 and the 10-N m dead zone
every uncompensated controller must push through, divided by the loop gain |C(jω)| at ω = 2π of
the controller's linear part: e_rms ≈ rms(u_needed) / |C(j2π)|.

- PID is linear: C = K_p + K_i/(jω) + K_d jω, estimate 21.5 / 12.6 / 12.5 mrad; its run must lie
  within [0.8, 1.25] × the estimate (measured 22.6 / 13.2 / 12.9 mrad when this was written).
- RAFNN and NN learn the dynamics on top of the backstepping part C = K (λ + jω) + 1, which alone
  would give 156 / 63 / 27 mrad: learning must at least halve that (measured: RAFNN 8.8 / 6.4 /
  11.9, NN 26.0 / 11.4 / 4.4 mrad).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute
from tests.reference_arm import paper_reference

OMEGA = 2.0 * math.pi  # [rad/s] q_d = 0.5 sin(2πt)
DEAD_ZONE = 10.0  # [N m] d_r = −d_l (section 4.1)
PID_GAINS = ((6000.0, 4500.0, 1800.0), (24000.0, 18000.0, 6000.0), (300.0, 200.0, 80.0))  # data/gains/pid
BACKSTEPPING = ((6.0, 6.0, 6.0), (100.0, 110.0, 100.0))  # λ, K of section 4.1 (RAFNN's and NN's)
TORQUE_BOUND = 300.0  # [N m] the cases' actuator limit: the applied torque never exceeds it


@functools.cache
def needed_torque_rms() -> np.ndarray:
    """rms over one period of M q̈_d + C q̇_d + G + F + τ0, plus the dead zone's 10 N m in its sign."""
    arm = paper_reference()
    rows = []
    for t in np.arange(1000) * 1e-3:
        q = np.full(3, 0.5 * math.sin(OMEGA * t))
        qd = np.full(3, 0.5 * OMEGA * math.cos(OMEGA * t))
        qdd = np.full(3, -0.5 * OMEGA**2 * math.sin(OMEGA * t))
        tau = arm.mass(q) @ qdd + arm.coriolis_times_velocity(q, qd) + arm.gravity(q) + arm.friction(qd)
        tau = tau + 3.0 * math.sin(math.pi * t)
        rows.append(tau + DEAD_ZONE * np.sign(tau))
    return np.sqrt(np.mean(np.square(rows), axis=0))


def pid_estimate() -> np.ndarray:
    kp, ki, kd = (np.array(g) for g in PID_GAINS)
    return needed_torque_rms() / np.abs(kp + ki / (1j * OMEGA) + kd * 1j * OMEGA)


def linear_part_estimate() -> np.ndarray:
    lam, k = (np.array(g) for g in BACKSTEPPING)
    return needed_torque_rms() / np.abs(k * (lam + 1j * OMEGA) + 1.0)


def steady_rms(controller: str) -> np.ndarray:
    run = execute(RunRequest(load_case("simulation"), load_gain_set(controller), 0))
    assert run.completed
    last = run.tracking_error[run.time >= run.time[-1] - 5.0]
    return np.sqrt(np.mean(last**2, axis=0))


def test_the_estimates_use_the_shipped_gains() -> None:
    pid = load_gain_set("pid").table
    assert (tuple(pid["proportional"]), tuple(pid["integral"]), tuple(pid["derivative"])) == PID_GAINS
    for name in ("rafnn", "nn"):
        back = load_gain_set(name).table["backstepping"]
        assert (tuple(back["lambda1"]), tuple(back["lambda2"])) == BACKSTEPPING


def test_pid_tracks_as_its_loop_gain_predicts() -> None:
    rms, estimate = steady_rms("pid"), pid_estimate()
    assert np.all(rms > 0.8 * estimate) and np.all(rms < 1.25 * estimate), (rms, estimate)


@pytest.mark.parametrize("controller", ["rafnn", "nn"])
def test_learning_controllers_beat_their_linear_part(controller: str) -> None:
    rms, estimate = steady_rms(controller), linear_part_estimate()
    assert np.all(rms < 0.5 * estimate), (rms, estimate)


@pytest.mark.parametrize("case", ["simulation", "payload", "disturbance"])
@pytest.mark.parametrize("controller", ["nn", "pid", "rafnn"])
def test_default_runs_60_s_on_every_case(controller: str, case: str) -> None:
    run = execute(RunRequest(load_case(case, duration=60.0), load_gain_set(controller), 0))
    assert run.completed, run.failure
    assert run.time[-1] == pytest.approx(60.0 - 1e-3)
    for values in (run.position, run.velocity, run.desired, run.commanded, run.applied, run.adaptation):
        assert np.all(np.isfinite(values))
    assert np.max(np.abs(run.applied)) <= TORQUE_BOUND
    assert np.max(np.abs(run.tracking_error[run.time >= 5.0])) < 0.5
