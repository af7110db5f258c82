"""A whole closed-loop run against an independent re-implementation in plain Python.

The reference shares no code with rafnn_cli: the PID law written from pid.py's docstring
(conditional-integration anti-windup, integral clamp, output clamp), the actuator written from
the loop's docstring (torque limit, then the dead zone (7)-(8), held over the period), the arm
from the sympy Lagrangian (tests/reference_arm.py), τ0 = 3 sin(πt) and d_e = 100 sin(100 t) from
the paper (section 4.1, Fig. 9), and a textbook RK4 with the external torque at the stage times.
Same algorithm, independent code: the two runs agree to rounding (1e-9 rad over 0.3 s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute
from tests.reference_arm import paper_reference

KP, KI, KD = (6000.0, 4500.0, 1800.0), (24000.0, 18000.0, 6000.0), (300.0, 200.0, 80.0)  # data/gains/pid/default.toml
OUTPUT_LIMIT, INTEGRAL_LIMIT = 300.0, 1.0
TORQUE_LIMIT, DEAD_ZONE = 300.0, 10.0  # the cases' actuator and the paper's d_r = −d_l = 10 N m
PERIOD, DURATION = 1e-3, 0.3


def external_torque(t: float, onset: float | None) -> np.ndarray:
    tau0 = 3.0 * math.sin(math.pi * t)
    injected = 100.0 * math.sin(100.0 * t) if onset is not None and t >= onset else 0.0
    return np.full(3, tau0 + injected)


def reference_run(onset: float | None) -> tuple[np.ndarray, np.ndarray]:
    arm = paper_reference()
    q, qd, integral = np.zeros(3), np.zeros(3), np.zeros(3)
    positions, applied_all = [], []
    for k in range(round(DURATION / PERIOD)):
        t = k * PERIOD
        q_ref = 0.5 * math.sin(2 * math.pi * t)
        qd_ref = 0.5 * 2 * math.pi * math.cos(2 * math.pi * t)
        applied = np.empty(3)
        for j in range(3):
            error, rate = q_ref - q[j], qd_ref - qd[j]
            unclipped = KP[j] * error + KI[j] * integral[j] + KD[j] * rate
            held = (unclipped >= OUTPUT_LIMIT and error > 0) or (unclipped <= -OUTPUT_LIMIT and error < 0)
            if not held:
                integral[j] = min(max(integral[j] + error * PERIOD, -INTEGRAL_LIMIT), INTEGRAL_LIMIT)
            u = min(max(KP[j] * error + KI[j] * integral[j] + KD[j] * rate, -OUTPUT_LIMIT), OUTPUT_LIMIT)
            u = min(max(u, -TORQUE_LIMIT), TORQUE_LIMIT)
            applied[j] = u - DEAD_ZONE if u > DEAD_ZONE else u + DEAD_ZONE if u < -DEAD_ZONE else 0.0
        positions.append(q.copy())
        applied_all.append(applied)

        def slope(time: float, x: np.ndarray, applied: np.ndarray = applied) -> np.ndarray:
            return np.concatenate([x[3:], arm.acceleration(x[:3], x[3:], applied - external_torque(time, onset))])

        x = np.concatenate([q, qd])
        k1 = slope(t, x)
        k2 = slope(t + PERIOD / 2, x + PERIOD / 2 * k1)
        k3 = slope(t + PERIOD / 2, x + PERIOD / 2 * k2)
        k4 = slope(t + PERIOD, x + PERIOD * k3)
        x = x + PERIOD / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q, qd = x[:3], x[3:]
    return np.array(positions), np.array(applied_all)


@pytest.mark.parametrize(("case", "onset"), [("simulation", None), ("disturbance", 0.1)])
def test_pid_run_equals_the_independent_reference(case: str, onset: float | None) -> None:
    spec_case = load_case(case, duration=DURATION)
    if onset is not None:
        from dataclasses import replace

        disturbances = tuple(
            replace(term, onset=onset) if term.onset > 0 else term for term in spec_case.spec.disturbances
        )
        spec_case = replace(spec_case, spec=replace(spec_case.spec, disturbances=disturbances))
    run = execute(RunRequest(spec_case, load_gain_set("pid"), 0))
    positions, applied = reference_run(onset)
    assert run.completed
    assert np.abs(applied).max() == pytest.approx(290.0)  # the PID saturates: the limit and dead zone both act
    np.testing.assert_allclose(run.applied, applied, rtol=0, atol=1e-6)
    np.testing.assert_allclose(run.position, positions, rtol=0, atol=1e-9)
