"""The external torques per joint, worked by hand: each joint gets its own amplitude of each term
from its onset on, and the period mean is the exact integral (every case has equal amplitudes on
the three joints, so only distinct ones show a joint taken for another)."""

from __future__ import annotations

import math

import numpy as np

from rafnn_cli.sim.signals import external_torque, external_torque_mean

# rows: amplitude per joint (3), angular frequency, phase, onset
TABLE = np.array([[1.0, 2.0, 4.0, 3.0, 0.5, 0.0], [10.0, 20.0, 40.0, 7.0, -0.2, 0.3]])


def by_hand(t: float) -> list[float]:
    first = math.sin(3.0 * t + 0.5)
    second = math.sin(7.0 * t - 0.2) if t >= 0.3 else 0.0
    return [1.0 * first + 10.0 * second, 2.0 * first + 20.0 * second, 4.0 * first + 40.0 * second]


def test_each_joint_gets_its_own_amplitude_from_the_onset() -> None:
    for t in (0.0, 0.1, 0.29999, 0.3, 0.7, 2.0):
        np.testing.assert_allclose(external_torque(t, TABLE), by_hand(t), rtol=1e-14, atol=1e-14)


def test_the_period_mean_is_the_integral_across_the_onset() -> None:
    a, b = 0.25, 0.4  # the second term starts inside [a, b]
    before, after = np.linspace(a, 0.3, 50_001)[:-1], np.linspace(0.3, b, 100_001)  # the jump at the onset
    first = np.array([by_hand(t) for t in before] + [by_hand(0.3 - 1e-15)])
    second = np.array([by_hand(t) for t in after])
    expected = (np.trapezoid(first, np.append(before, 0.3), axis=0) + np.trapezoid(second, after, axis=0)) / (b - a)
    np.testing.assert_allclose(external_torque_mean(a, b, TABLE), expected, rtol=1e-6)
    np.testing.assert_allclose(external_torque_mean(a, a, TABLE), by_hand(a), rtol=1e-14)
