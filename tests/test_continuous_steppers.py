"""The continuous model's steppers have the order they claim (rafnn_cli/sim/continuous.py).

A smooth test problem through the real kernel: the frictionless arm swinging freely (a PID with
zero gains, no dead zone reached, no disturbance) from an offset start, 0.4 s. Fixed steps (the
error control switched off by a huge tolerance, ``max_step`` = the step), the end state compared
with a fine Dormand-Prince solution; halving the step must divide the error by about 2^p. A wrong
coefficient in a tableau drops the observed order (planted: ROS34PW2's g32 or b3 changed in
its 3rd digit; each failed this test).
The Rosenbrock methods reuse a Jacobian over several steps, so this checks their W-method
property (order kept with an old Jacobian) too.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import build_controller
from rafnn_cli.sim import continuous, loop
from rafnn_cli.sim.specs import CONTINUOUS, Tolerances

LOG_RATE = 100.0  # steps end on log instants: every step size below divides the 10-ms log period


def _end_state(method: str, step: float, tolerance: float = 1e6) -> np.ndarray:
    case = load_case("simulation", duration=0.4)
    spec = case.spec
    frictionless = dataclasses.replace(spec.arm, viscous_friction=(0.0,) * 3, coulomb_friction=(0.0,) * 3)
    spec = dataclasses.replace(
        spec,
        arm=frictionless,
        control_rate=CONTINUOUS,
        log_rate=LOG_RATE,
        disturbances=(),
        initial_position=(0.3, 0.2, -0.1),
        max_position_error=math.inf,
        tolerances=Tolerances(method=method, rtol=tolerance, atol=tolerance, max_step=step, initial_step=step),
    )
    pid = load_gain_set("pid")
    zero = dataclasses.replace(pid, table={**pid.table, "proportional": 0.0, "integral": 0.0, "derivative": 0.0})
    run = loop.run_closed_loop(spec, build_controller(zero).kernel(3, 0.0, 0))
    assert run.completed
    if tolerance > 1.0:  # fixed steps: none rejected, exactly 0.4 s / step of them
        assert run.integration["steps_rejected"] == 0
        assert run.integration["steps_accepted"] == round(0.4 / step)
    return np.concatenate([run.position[-1], run.velocity[-1]])


@pytest.fixture(scope="module")
def reference_state() -> np.ndarray:
    return _end_state("dopri5", 1e-3)  # 5th order at 1 ms: ~1e-13 from the exact solution (measured)


@pytest.mark.parametrize(
    ("method", "steps"),
    [
        ("rosenbrock23", (5e-3, 2.5e-3, 1.25e-3)),
        ("ros34pw2", (5e-3, 2.5e-3, 1.25e-3)),
        ("dopri5", (1e-2, 5e-3)),
    ],
)
def test_observed_order_is_the_methods_order(reference_state, method: str, steps: tuple[float, ...]) -> None:
    """Measured: rosenbrock23 1.98 / 1.99, ros34pw2 3.02 / 3.01, dopri5 4.9."""
    errors = [np.max(np.abs(_end_state(method, h) - reference_state)) for h in steps]
    orders = [math.log2(a / b) for a, b in itertools.pairwise(errors)]
    expected = continuous.METHOD_ORDER[method]
    assert all(expected - 0.3 < p < expected + 0.6 for p in orders), (errors, orders)


def test_every_method_is_listed_with_its_order_and_text() -> None:
    assert set(continuous.METHODS) == set(continuous.METHOD_ORDER) == set(loop._METHOD_TEXT)
