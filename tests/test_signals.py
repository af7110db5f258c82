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


def test_the_sine_reference_and_its_derivatives_by_hand() -> None:
    """q_d = offset + A sin(ω t + φ), q̇_d = A ω cos(ω t + φ), q̈_d = −A ω² sin(ω t + φ), per joint
    (distinct amplitude, frequency, phase and offset on each joint; joints 2 and 3 share an angle,
    so the shared-sine shortcut is used too), from ``reference_at`` and ``reference_into`` alike."""
    from rafnn_cli.sim.signals import reference_at, reference_into

    sines = np.array([[0.5, 2.0, 0.3, 0.1], [0.8, 3.0, -0.4, 0.0], [1.2, 3.0, -0.4, -0.2]])
    # the reference table's layout: offset, 1 term, 0 segments, (amplitude, omega, phase)
    table = np.column_stack([sines[:, 3], np.ones(3), np.zeros(3), sines[:, :3]])
    for t in (0.0, 0.37, 2.5):
        position, velocity, acceleration = np.empty(3), np.empty(3), np.empty(3)
        reference_into(t, table, position, velocity, acceleration)
        for j, (amplitude, omega, phase, offset) in enumerate(sines):
            angle = omega * t + phase
            expected = (offset + amplitude * math.sin(angle), amplitude * omega * math.cos(angle),
                        -amplitude * omega**2 * math.sin(angle))  # fmt: skip
            np.testing.assert_allclose(reference_at(t, table, j), expected, rtol=1e-14, atol=1e-15)
            np.testing.assert_allclose((position[j], velocity[j], acceleration[j]), expected, rtol=1e-14, atol=1e-15)


def test_the_sampled_reference_at_many_times_by_hand() -> None:
    """``sample_reference`` (the continuous runs' logged reference, ``SineReference.sample``):
    every joint at every time, the formulas above; two references of the same shape one after
    the other (so a result left unwritten cannot pass as the memory of the last one)."""
    from rafnn_cli.sim.signals import sample_reference
    from rafnn_cli.sim.specs import SineReference

    time = np.linspace(0.0, 2.0, 41)
    for sign in (1.0, -1.0):
        reference = SineReference((0.5, 0.8 * sign, 1.2), (0.3, 0.5, 0.5), (0.3, -0.4, -0.4), (0.1, 0.0, -0.2 * sign))
        position, velocity, acceleration = sample_reference(reference, time)
        omega = 2.0 * np.pi * np.array(reference.frequency)
        angle = np.outer(time, omega) + np.array(reference.phase)
        amplitude = np.array(reference.amplitude)
        np.testing.assert_allclose(position, reference.offset + amplitude * np.sin(angle), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(velocity, amplitude * omega * np.cos(angle), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(acceleration, -amplitude * omega**2 * np.sin(angle), rtol=1e-14, atol=1e-14)


def test_the_reusing_mean_equals_the_plain_mean_over_consecutive_periods() -> None:
    """``external_torque_mean_reusing`` over consecutive 1-ms periods (as the loop calls it, the
    cosine carried from one period's end to the next's start) equals ``external_torque_mean``; with
    a constant term (ω = 0: A sin φ from its onset), a zero-length period (the value at a), and the
    constant term's mean by hand across its onset."""
    from rafnn_cli.sim.signals import external_torque_mean_reusing

    table = np.vstack([TABLE, [0.5, 1.5, 2.5, 0.0, 0.7, 0.2005]])  # a constant term from t = 0.2005 s
    known = np.full((table.shape[0], 2), np.nan)
    for k in range(195, 310):
        a, b = k * 1e-3, (k + 1) * 1e-3
        np.testing.assert_allclose(
            external_torque_mean_reusing(a, b, table, known), external_torque_mean(a, b, table), rtol=1e-12
        )
    constant = np.array([0.5, 1.5, 2.5]) * math.sin(0.7) * (0.201 - 0.2005) / 1e-3  # the onset inside [0.2, 0.201]
    only = table[2:]
    np.testing.assert_allclose(external_torque_mean(0.2, 0.201, only), constant, rtol=1e-12)
    np.testing.assert_allclose(
        external_torque_mean_reusing(0.2, 0.201, only, np.full((1, 2), np.nan)), constant, rtol=1e-12
    )
    np.testing.assert_allclose(
        external_torque_mean_reusing(0.25, 0.25, table, known),
        by_hand(0.25) + np.array([0.5, 1.5, 2.5]) * math.sin(0.7),
        rtol=1e-14,
    )


def test_a_period_of_no_length_or_reversed_gives_the_value_at_its_start() -> None:
    """b <= a, as the docstrings say: the value at a, for b equal to a (another float object of the
    same value, as a computed end would be) and for b before a; both means."""
    from rafnn_cli.sim.signals import external_torque_mean_reusing

    for a, b in ((0.25, float(np.float64(0.25))), (0.4, 0.25)):
        np.testing.assert_allclose(external_torque_mean(a, b, TABLE), by_hand(a), rtol=1e-14)
        known = np.full((TABLE.shape[0], 2), np.nan)
        np.testing.assert_allclose(external_torque_mean_reusing(a, b, TABLE, known), by_hand(a), rtol=1e-14)


def test_the_period_mean_of_a_term_with_a_negative_frequency_is_its_integral() -> None:
    """sin(ω t + φ) with ω < 0 is a sine like any other: its mean over [a, b] is the integral,
    not the ω = 0 term's A sin φ (both means)."""
    from rafnn_cli.sim.signals import external_torque_mean_reusing

    table = np.array([[1.0, 2.0, 4.0, -7.0, 0.5, 0.0]])
    a, b = 0.1, 0.35
    grid = np.linspace(a, b, 200_001)
    values = np.array([external_torque(t, table) for t in grid])
    expected = np.trapezoid(values, grid, axis=0) / (b - a)
    np.testing.assert_allclose(external_torque_mean(a, b, table), expected, rtol=1e-8)
    known = np.full((1, 2), np.nan)
    np.testing.assert_allclose(external_torque_mean_reusing(a, b, table, known), expected, rtol=1e-8)


def test_a_period_that_does_not_start_where_the_last_ended_computes_its_own_cosine() -> None:
    """The reusing mean carries a term's cosine only to a period starting exactly at the last one's
    end; after a gap, or going back, it equals the plain mean."""
    from rafnn_cli.sim.signals import external_torque_mean_reusing

    known = np.full((TABLE.shape[0], 2), np.nan)
    for a, b in ((0.5, 0.501), (0.501, 0.502), (0.6, 0.601), (0.4, 0.401), (0.401, 0.402), (0.39, 0.391)):
        np.testing.assert_allclose(
            external_torque_mean_reusing(a, b, TABLE, known), external_torque_mean(a, b, TABLE), rtol=1e-12
        )
