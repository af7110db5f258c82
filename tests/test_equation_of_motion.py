"""Every time model's logs satisfy the arm's equation of motion from the logged signals alone.

A run is made, written to its MCAP log, read back with the project's reader, and the log's
signals are put into the arm's equation of motion (eq. (1) of the paper, external torque d):

    M(q) q̈ + C(q, q̇) q̇ + G(q) + F(q̇) + d = τ

with the arm derived independently (``tests/reference_arm.py``: Lagrange's equations by sympy).
The log holds q and q̇ at the instants t_k and the torques τ (``effort``) and d (``/disturbance``)
as their means over [t_k, t_k+1) (docs/log-schema.md). In momentum form, with p = M(q) q̇ and
g(q, q̇) = ∂T/∂q − G(q) − F(q̇) (C q̇ = Ṁ q̇ − ∂T/∂q), the equation integrated over one log period
is exact without q̈:

    p(t_k+1) − p(t_k) = ∫ g dt + h (τ̄_k − d̄_k)

p at both ends is computed from logged instants, τ̄ and d̄ are logged as exactly these means; only
∫ g needs a quadrature, the trapezoid h (g_k + g_k+1) / 2, whose error is h³/12 g̈ (second order
in the mean: g is a smooth function of the state, but for the Coulomb term's sign change, where
the error is up to the Coulomb level for the period it happens in). So the residual

    r_k = (p_k+1 − p_k) / h − (g_k + g_k+1) / 2 − (τ̄_k − d̄_k)

is small for a log that means what the schema says; a log whose torque were the value at the
instant (chattering, a 100-rad/s disturbance: several N m apart from the mean), whose means were
over another window (off by a period or half of one), or whose plant were another (the payload
left out) leaves O(1) N m (the checks at the end show the residual sees each of these).

The continuous time model's W-methods integrate the torque means as extra ODE states. Planted:
the integrals' rows left out of their Jacobian (the plant alone linearly implicit: the plant takes
the stiff feedback's implicit correction, the integrals do not), the paper's RAFNN leaves 0.44 %
of joint 3's RMS torque unexplained within 3 s and fails here (0.95 N m RMS on joint 3 over 10 s,
growing with the run to 1.4 N m in the last second).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs.runlog import read_run_log, write_run_log
from rafnn_cli.runner import RunRequest, execute
from rafnn_cli.sim.specs import ArmParameters
from tests.reference_arm import ArmReference

DURATION = 3.0  # [s]: the disturbance (from 0.5 s) and its transient included; the measured run time ~1 s each
# RMS residual per joint below this fraction of the joint's RMS torque. Measured (3 s): the sampled
# logs <= 0.16 % (the d_e onset's period, see docs/log-schema.md), the continuous ones <= 0.14 %
# (the trapezoid in the first period, where q̇ rises from rest); with the integrals' rows left out of
# the W-methods' Jacobian the paper's RAFNN continuous disturbance log 0.44 % on joint 3 (0.11 % / 0.08 %
# on joints 1 / 2).
RELATIVE_TOLERANCE = 0.25e-2
JOINTS = (1, 2, 3)
# (controller, gain set) per time model: the paper's world runs RAFNN's literal law in continuous
# time, a 1-kHz rig its default set; NN and PID their default sets in both.
TIME_MODELS = {"1000 Hz": 1000.0, "continuous": "continuous"}
GAINS = {("rafnn", "continuous"): "paper"}


@functools.cache
def _plant(arm: ArmParameters) -> ArmReference:
    assert len(set(arm.viscous_friction)) == 1 and len(set(arm.coulomb_friction)) == 1  # the reference's form
    return ArmReference(
        masses=arm.masses,
        lengths=arm.lengths,
        gravity=arm.gravity,
        viscous=arm.viscous_friction[0],
        coulomb=arm.coulomb_friction[0],
    )


def _columns(frame: pl.DataFrame, prefix: str) -> np.ndarray:
    return np.column_stack([frame[f"{prefix}_{j}"].to_numpy() for j in JOINTS])


def equation_of_motion_residual(frame: pl.DataFrame, plant: ArmReference) -> np.ndarray:
    """r_k (samples − 1, joints) [N m] of a log's frame (module docstring): what the logged torques
    leave unexplained of the logged motion over each log period."""
    return plant.unexplained_torque(
        frame["time"].to_numpy(),
        _columns(frame, "position"),
        _columns(frame, "velocity"),
        _columns(frame, "effort"),
        _columns(frame, "disturbance"),
    )


@functools.cache
def _logged(case_name: str, controller: str, time_model: str, folder: Path) -> tuple[pl.DataFrame, ArmParameters]:
    """The frame of the run's log as the project's reader gives it, and the run's arm (payload on)."""
    case = load_case(case_name, duration=DURATION, control_rate=TIME_MODELS[time_model])
    gain_set = load_gain_set(controller, GAINS.get((controller, time_model), "default"))
    run = execute(RunRequest(case, gain_set, 0))
    assert run.completed, run.failure
    path = write_run_log(folder / f"{case_name}-{controller}-{time_model}.mcap", run, {"case": case_name})
    return read_run_log(path).frame, case.spec.arm


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("equation-of-motion")


def _relative_rms(residual: np.ndarray, frame: pl.DataFrame) -> np.ndarray:
    torque = _columns(frame, "effort")[:-1]
    return np.sqrt(np.mean(residual**2, axis=0)) / np.sqrt(np.mean(torque**2, axis=0))


@pytest.mark.parametrize("time_model", list(TIME_MODELS))
@pytest.mark.parametrize("controller", ["rafnn", "nn", "pid"])
@pytest.mark.parametrize("case_name", ["disturbance", "simulation", "payload"])
def test_a_log_satisfies_the_equation_of_motion(case_name: str, controller: str, time_model: str, folder: Path) -> None:
    """The RMS residual of every joint is below 0.25 % of its RMS torque (see RELATIVE_TOLERANCE)."""
    frame, arm = _logged(case_name, controller, time_model, folder)
    relative = _relative_rms(equation_of_motion_residual(frame, _plant(arm)), frame)
    assert np.all(relative < RELATIVE_TOLERANCE), f"unexplained RMS torque per joint: {np.round(100 * relative, 3)} %"


# ----------------------------------------------------------------------- the residual sees a wrong log


def test_the_residual_sees_a_torque_logged_at_the_instant(folder: Path) -> None:
    """The disturbance at the period's start instead of its mean (100 sin(100 t) moves by up to
    10 N m over a 1-ms period): the residual leaves far more than the tolerance unexplained."""
    frame, arm = _logged("disturbance", "rafnn", "1000 Hz", folder)
    case = load_case("disturbance", duration=DURATION)
    time = frame["time"].to_numpy()
    instant = np.zeros((len(time), 3))
    for term in case.spec.disturbances:
        active = time >= term.onset
        wave = np.sin(term.angular_frequency * time + term.phase)
        instant += np.where(active, wave, 0.0)[:, None] * np.array(term.amplitude)
    wrong = frame.with_columns([pl.Series(f"disturbance_{j}", instant[:, j - 1]) for j in JOINTS])
    assert np.all(_relative_rms(equation_of_motion_residual(wrong, _plant(arm)), wrong) > 4 * RELATIVE_TOLERANCE)


def test_the_residual_sees_torques_a_period_late(folder: Path) -> None:
    """Every torque mean moved one period later: far more than the tolerance is left unexplained."""
    frame, arm = _logged("disturbance", "rafnn", "continuous", folder)
    shifted = frame.with_columns(
        [pl.col(f"{name}_{j}").shift(1).fill_null(0.0) for name in ("effort", "disturbance") for j in JOINTS]
    )
    assert np.all(_relative_rms(equation_of_motion_residual(shifted, _plant(arm)), shifted) > 4 * RELATIVE_TOLERANCE)


def test_the_residual_sees_the_payload_left_out(folder: Path) -> None:
    """The payload log checked against the arm without its 0.5 kg per link: the tolerance is exceeded."""
    frame, arm = _logged("payload", "pid", "1000 Hz", folder)
    nominal = load_case("simulation", duration=DURATION).spec.arm
    assert nominal.masses != arm.masses
    assert np.any(_relative_rms(equation_of_motion_residual(frame, _plant(nominal)), frame) > 4 * RELATIVE_TOLERANCE)
