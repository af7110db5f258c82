"""Sensor noise on one channel alone: the position noise without velocity noise, and the other
way round, each changes the run (both time models), and the same seed gives the same run."""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute


@pytest.mark.parametrize("rate", [1000.0, "continuous"])
@pytest.mark.parametrize("noise", [["sensor.position_noise=1e-3"], ["sensor.velocity_noise=1e-2"]])
def test_noise_on_one_channel_changes_the_run(rate, noise: list[str]) -> None:
    quiet = execute(RunRequest(load_case("simulation", duration=0.05, control_rate=rate), load_gain_set("pid"), 3))
    case = load_case("simulation", noise, duration=0.05, control_rate=rate)
    noisy = execute(RunRequest(case, load_gain_set("pid"), 3))
    again = execute(RunRequest(case, load_gain_set("pid"), 3))
    assert quiet.completed and noisy.completed
    assert np.max(np.abs(noisy.desired - quiet.desired)) > 0.1  # [N m]: PID gains of 1e3-1e4 on the noise
    np.testing.assert_array_equal(noisy.position, again.position)
