"""The signals of a case, as compiled functions of time: the sine reference and the external torques.

Both time models and the batch evaluate them inside their loops. Tables pack the dataclasses of
``specs`` for the kernels: :func:`sine_table` (joints, 4) and :func:`disturbance_table`
(terms, n + 3). The kernels are inlined into their callers (``inline="always"``: no call and no
reference counting per period); none uses fastmath, so inlining does not change a value.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rafnn_cli.sim.specs import Disturbance, SineReference

N_JOINTS = 3

# --------------------------------------------------------------------------- reference


@njit(inline="always", cache=True, error_model="numpy")
def sine_at(t: float, table: np.ndarray, j: int) -> tuple[float, float, float]:
    """Joint j of the sine reference at ``t``: offset + A sin(omega t + phase) and its two derivatives.

    ``table`` rows per joint: amplitude, angular frequency, phase, offset (:func:`sine_table`).
    """
    amplitude, omega = table[j, 0], table[j, 1]
    angle = omega * t + table[j, 2]
    sine = amplitude * math.sin(angle)
    return table[j, 3] + sine, amplitude * omega * math.cos(angle), -omega * omega * sine


@njit(inline="always", cache=True, error_model="numpy")
def reference_into(t: float, table: np.ndarray, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray):
    """The 3 joints of the sine reference at ``t`` into (3,) arrays, the values of :func:`sine_at`.

    Joints whose angle omega t + phase equals the previous joint's (the paper's cases: one sine for
    every joint) share its sine and cosine: one evaluation instead of three, the same numbers.
    """
    angle_before = math.nan
    sine_of_angle = cosine_of_angle = 0.0
    for j in range(N_JOINTS):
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
def _sample_sines(time, table, position, velocity, acceleration):  # pragma: no cover
    for k in range(time.shape[0]):
        for j in range(table.shape[0]):
            position[k, j], velocity[k, j], acceleration[k, j] = sine_at(time[k], table, j)


def sine_table(reference: SineReference) -> np.ndarray:
    """Pack a sine reference into the kernels' (joints, 4) table."""
    return np.ascontiguousarray(
        np.column_stack(
            [
                np.asarray(reference.amplitude, dtype=np.float64),
                2.0 * np.pi * np.asarray(reference.frequency, dtype=np.float64),
                np.asarray(reference.phase, dtype=np.float64),
                np.asarray(reference.offset, dtype=np.float64),
            ]
        )
    )


def sample_sine_reference(reference: SineReference, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at ``time`` (n,), each (n, joints)."""
    n_samples, n_joints = len(time), len(reference.amplitude)
    position, velocity, acceleration = (np.empty((n_samples, n_joints)) for _ in range(3))
    _sample_sines(np.ascontiguousarray(time, dtype=np.float64), sine_table(reference), position, velocity, acceleration)
    return position, velocity, acceleration


# --------------------------------------------------------------------------- external torques


@njit(inline="always", cache=True, error_model="numpy")
def external_torque(t: float, table: np.ndarray) -> tuple[float, float, float]:
    """The sum of the disturbance terms active at ``t`` on the 3 joints [N m], as scalars.

    ``table`` rows: amplitude per joint (3), angular frequency, phase, onset (see
    :func:`disturbance_table`).
    """
    e1 = e2 = e3 = 0.0
    for row in range(table.shape[0]):
        if t >= table[row, 5]:
            wave = math.sin(table[row, 3] * t + table[row, 4])
            e1 += table[row, 0] * wave
            e2 += table[row, 1] * wave
            e3 += table[row, 2] * wave
    return e1, e2, e3


@njit(inline="always", cache=True, error_model="numpy")
def external_torque_into(t: float, table: np.ndarray, out: np.ndarray) -> None:
    """The sum of the disturbance terms active at ``t`` into ``out`` (n,) [N m]: :func:`external_torque`
    for any n (``table`` (terms, n + 3), see :func:`disturbance_table`), the same numbers for n = 3."""
    n = out.shape[0]
    for j in range(n):
        out[j] = 0.0
    for row in range(table.shape[0]):
        if t >= table[row, n + 2]:
            wave = math.sin(table[row, n] * t + table[row, n + 1])
            for j in range(n):
                out[j] += table[row, j] * wave


@njit(inline="always", cache=True, error_model="numpy")
def external_torque_mean(a: float, b: float, table: np.ndarray) -> tuple[float, float, float]:
    """The exact mean of :func:`external_torque` over [a, b] (its value at ``a`` when b <= a)."""
    if b <= a:
        return external_torque(a, table)
    e1 = e2 = e3 = 0.0
    for row in range(table.shape[0]):
        start = max(a, table[row, 5])
        if start >= b:
            continue
        omega, phase = table[row, 3], table[row, 4]
        if omega == 0.0:
            integral = math.sin(phase) * (b - start)
        else:
            integral = (math.cos(omega * start + phase) - math.cos(omega * b + phase)) / omega
        e1 += table[row, 0] * integral
        e2 += table[row, 1] * integral
        e3 += table[row, 2] * integral
    span = b - a
    return e1 / span, e2 / span, e3 / span


@njit(inline="always", cache=True, error_model="numpy")
def external_torque_mean_reusing(
    a: float, b: float, table: np.ndarray, known: np.ndarray
) -> tuple[float, float, float]:
    """:func:`external_torque_mean` over [a, b] for consecutive periods, with the same numbers.

    ``known`` (terms, 2) carries, per term, a time and cos(omega t + phase) there (NaN: none yet);
    a period that starts where the last one of that term ended reuses its cosine instead of
    evaluating it again, and leaves its own end behind.
    """
    if b <= a:
        return external_torque(a, table)
    return external_torque_mean_over(a, b, table, known)


@njit(inline="always", cache=True, error_model="numpy")
def external_torque_mean_over(a: float, b: float, table: np.ndarray, known: np.ndarray) -> tuple[float, float, float]:
    """:func:`external_torque_mean_reusing` over a period of length b - a > 0 (the sampled loop's).

    One exit, every array used on every path: compiled on its own, it keeps no reference count.
    """
    e1 = e2 = e3 = 0.0
    for row in range(table.shape[0]):
        start = max(a, table[row, 5])
        if start < b:
            omega, phase = table[row, 3], table[row, 4]
            if omega == 0.0:
                integral = math.sin(phase) * (b - start)
            else:
                cos_start = known[row, 1] if start == known[row, 0] else math.cos(omega * start + phase)
                cos_end = math.cos(omega * b + phase)
                known[row, 0], known[row, 1] = b, cos_end
                integral = (cos_start - cos_end) / omega
            e1 += table[row, 0] * integral
            e2 += table[row, 1] * integral
            e3 += table[row, 2] * integral
    span = b - a
    return e1 / span, e2 / span, e3 / span


def disturbance_table(disturbances: tuple[Disturbance, ...], n_joints: int) -> np.ndarray:
    """Pack disturbance terms into the kernel's (terms, n + 3) table."""
    table = np.zeros((len(disturbances), n_joints + 3))
    for row, term in enumerate(disturbances):
        table[row, :n_joints] = term.amplitude
        table[row, n_joints] = term.angular_frequency
        table[row, n_joints + 1] = term.phase
        table[row, n_joints + 2] = term.onset
    return table
