"""Every default controller on every case: tracking bounds and 60-s runs without NaN.

The bounds are RMS tracking error per joint over the last 5 s of the 10-s simulation case,
documented in docs/controllers.md ("Closed-loop bounds") with the values measured when they
were set; they leave about a factor of two of margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute

TRACKING_BOUND = {  # [rad] per joint; measured 8.8/6.4/11.9, 26.0/11.4/4.4, 22.6/13.2/12.9 mrad
    "rafnn": (0.020, 0.020, 0.020),
    "nn": (0.050, 0.025, 0.010),
    "pid": (0.045, 0.030, 0.030),
}
TORQUE_BOUND = 300.0  # [N m] the cases' actuator limit: the applied torque never exceeds it


@pytest.mark.parametrize("controller", sorted(TRACKING_BOUND))
def test_default_tracks_the_simulation_case(controller: str) -> None:
    run = execute(RunRequest(load_case("simulation"), load_gain_set(controller), 0))
    assert run.completed
    last = run.tracking_error[run.time >= run.time[-1] - 5.0]
    rms = np.sqrt(np.mean(last**2, axis=0))
    assert np.all(rms < np.array(TRACKING_BOUND[controller])), rms
    assert np.all(rms > 0)


@pytest.mark.parametrize("case", ["simulation", "payload", "disturbance"])
@pytest.mark.parametrize("controller", sorted(TRACKING_BOUND))
def test_default_runs_60_s_on_every_case(controller: str, case: str) -> None:
    run = execute(RunRequest(load_case(case, duration=60.0), load_gain_set(controller), 0))
    assert run.completed, run.failure
    assert run.time[-1] == pytest.approx(60.0 - 1e-3)
    for values in (run.position, run.velocity, run.desired, run.commanded, run.applied, run.adaptation):
        assert np.all(np.isfinite(values))
    assert np.max(np.abs(run.applied)) <= TORQUE_BOUND
    assert np.max(np.abs(run.tracking_error[run.time >= 5.0])) < 0.5
