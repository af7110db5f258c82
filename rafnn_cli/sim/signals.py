"""The signals of a case, as compiled functions of time: the reference and the external torques.

Both time models and the batch evaluate them inside their loops. Tables pack the dataclasses of
``specs`` for the kernels: :func:`reference_table` (joints, width) and :func:`disturbance_table`
(terms, n + 3). The kernels are inlined into their callers (``inline="always"``: no call and no
reference counting per period); none uses fastmath, so inlining does not change a value.

The reference table packs every kind of reference (``specs.Reference``) in one layout, one row
per joint, zero-padded to the widest row (so the tables of several runs stack)::

    [offset, S, P, (amplitude, omega, phase) * S, (t_start, t_end, c0, c1, c2, c3, c4, c5) * P]

q_d,j(t) = offset + sum_i amplitude_i sin(omega_i t + phase_i) + p(t): ``S`` sine terms
(angular frequency ``omega`` [rad/s]) and ``P`` polynomial segments sorted by time, each the
quintic p(t) = c0 + c1 s + ... + c5 s^5 in local time s = t - t_start on [t_start, t_end].
Outside the segments p holds its nearest end's value with zero velocity and acceleration
(before the first: its start; between two or after the last: the end of the one before), found
by binary search. A sine reference is one term and no segment per joint: the paper's reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

from rafnn_cli.sim.specs import (
    Disturbance,
    MinimumJerkReference,
    MultisineReference,
    Reference,
    SampledReference,
    SineReference,
)

N_JOINTS = 3

R_OFFSET, R_TERMS, R_SEGMENTS, R_FIRST = 0, 1, 2, 3
"""Columns of a reference table row: the offset, the counts of sine terms and of segments, and
where the terms begin (3 columns each; the segments follow, :data:`SEGMENT_WIDTH` each)."""
TERM_WIDTH = 3
SEGMENT_WIDTH = 8

# --------------------------------------------------------------------------- reference


@njit(inline="always", cache=True, error_model="numpy")
def _segment_index(t: float, table: np.ndarray, j: int, first: int, count: int) -> int:
    """The last of joint j's ``count`` segments (columns from ``first``) starting at or before
    ``t``, or -1 when ``t`` is before them all: a binary search over their sorted starts."""
    low, high = 0, count  # the answer is in [low - 1, high - 1]
    while low < high:
        middle = (low + high) // 2
        if table[j, first + SEGMENT_WIDTH * middle] <= t:
            low = middle + 1
        else:
            high = middle
    return low - 1


@njit(inline="always", cache=True, error_model="numpy")
def segments_at(t: float, table: np.ndarray, j: int, first: int, count: int) -> tuple[float, float, float]:
    """The polynomial part p(t), p'(t), p''(t) of joint j (``count`` > 0 segments from ``first``)."""
    k = _segment_index(t, table, j, first, count)
    if k < 0:
        return table[j, first + 2], 0.0, 0.0
    at = first + SEGMENT_WIDTH * k
    c0, c1, c2 = table[j, at + 2], table[j, at + 3], table[j, at + 4]
    c3, c4, c5 = table[j, at + 5], table[j, at + 6], table[j, at + 7]
    end = table[j, at + 1] - table[j, at]
    s = t - table[j, at]
    held = s > end
    if held:
        s = end
    position = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    if held:
        return position, 0.0, 0.0
    velocity = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
    acceleration = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
    return position, velocity, acceleration


@njit(inline="always", cache=True, error_model="numpy")
def reference_at(t: float, table: np.ndarray, j: int) -> tuple[float, float, float]:
    """Joint j of the reference at ``t``: q_d, q̇_d and q̈_d (the table's layout: module docstring)."""
    terms, segments = int(table[j, R_TERMS]), int(table[j, R_SEGMENTS])
    position = velocity = acceleration = 0.0
    for i in range(terms):
        at = R_FIRST + TERM_WIDTH * i
        amplitude, omega = table[j, at], table[j, at + 1]
        angle = omega * t + table[j, at + 2]
        sine = amplitude * math.sin(angle)
        position += sine
        velocity += amplitude * omega * math.cos(angle)
        acceleration += -omega * omega * sine
    if segments > 0:
        p, v, a = segments_at(t, table, j, R_FIRST + TERM_WIDTH * terms, segments)
        position += p
        velocity += v
        acceleration += a
    return table[j, R_OFFSET] + position, velocity, acceleration


@njit(inline="always", cache=True, error_model="numpy")
def reference_into(t: float, table: np.ndarray, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray):
    """Every joint of the reference at ``t`` into (n,) arrays, the values of :func:`reference_at`.

    A sine term whose angle omega t + phase equals the one evaluated just before (the paper's
    cases: one sine for every joint) shares its sine and cosine: one evaluation instead of n, the
    same numbers. A table of one term per joint and no segment (a sine reference) takes a
    straight path without the counts.
    """
    angle_before = math.nan
    sine_of_angle = cosine_of_angle = 0.0
    if table.shape[1] == R_FIRST + TERM_WIDTH:  # at most one sine per joint, no segment: a sine reference
        for j in range(position.shape[0]):  # (a joint without its term reads zeros: amplitude 0 adds 0)
            amplitude, omega = table[j, R_FIRST], table[j, R_FIRST + 1]
            angle = omega * t + table[j, R_FIRST + 2]
            if angle != angle_before:
                sine_of_angle = math.sin(angle)
                cosine_of_angle = math.cos(angle)
                angle_before = angle
            sine = amplitude * sine_of_angle
            position[j] = table[j, R_OFFSET] + sine
            velocity[j] = amplitude * omega * cosine_of_angle
            acceleration[j] = -omega * omega * sine
        return
    for j in range(position.shape[0]):
        terms, segments = int(table[j, R_TERMS]), int(table[j, R_SEGMENTS])
        p = v = a = 0.0
        for i in range(terms):
            at = R_FIRST + TERM_WIDTH * i
            amplitude, omega = table[j, at], table[j, at + 1]
            angle = omega * t + table[j, at + 2]
            if angle != angle_before:
                sine_of_angle = math.sin(angle)
                cosine_of_angle = math.cos(angle)
                angle_before = angle
            sine = amplitude * sine_of_angle
            p += sine
            v += amplitude * omega * cosine_of_angle
            a += -omega * omega * sine
        if segments > 0:
            sp, sv, sa = segments_at(t, table, j, R_FIRST + TERM_WIDTH * terms, segments)
            p += sp
            v += sv
            a += sa
        position[j] = table[j, R_OFFSET] + p
        velocity[j] = v
        acceleration[j] = a


@njit(cache=True, error_model="numpy")
def _sample_reference(time, table, position, velocity, acceleration):  # pragma: no cover
    for k in range(time.shape[0]):
        for j in range(table.shape[0]):
            position[k, j], velocity[k, j], acceleration[k, j] = reference_at(time[k], table, j)


Row = tuple[
    float, list[tuple[float, float, float]], list[tuple[float, float, float, float, float, float, float, float]]
]
"""One joint of a reference: its offset, sine terms (amplitude, omega, phase) and segments
(t_start, t_end, c0 .. c5)."""


def _minimum_jerk_rows(reference: MinimumJerkReference) -> list[Row]:
    """Quintic segments between consecutive points, each over an equal share of the duration:
    p = p_k + (p_{k+1} - p_k)(10 s^3 - 15 s^4 + 6 s^5), s = local time / T, zero velocity and
    acceleration at both ends (the minimum-jerk move between two points at rest)."""
    points = [reference.start, *reference.waypoints, reference.goal]
    span = reference.duration / (len(points) - 1)
    rows: list[Row] = []
    for j in range(len(reference.start)):
        segments = []
        for k in range(len(points) - 1):
            begin = reference.start_time + k * span
            end = (
                reference.start_time + (k + 1) * span
                if k < len(points) - 2
                else reference.start_time + reference.duration
            )
            length = end - begin
            change = points[k + 1][j] - points[k][j]
            segments.append(
                (begin, end, points[k][j], 0.0, 0.0, 10.0 * change / length**3, -15.0 * change / length**4,
                 6.0 * change / length**5)
            )  # fmt: skip
        rows.append((0.0, [], segments))
    return rows


def _spline_rows(reference: SampledReference) -> list[Row]:
    """Per joint, the cubic spline through the samples (scipy's ``CubicSpline``, clamped: zero
    velocity at both ends, where the reference then holds still), one segment per interval."""
    time = np.asarray(reference.time, dtype=np.float64)
    rows: list[Row] = []
    for values in reference.position:
        spline = CubicSpline(time, np.asarray(values, dtype=np.float64), bc_type="clamped")
        c = spline.c  # (4, intervals): highest power first
        segments = [
            (
                float(time[k]),
                float(time[k + 1]),
                float(c[3, k]),
                float(c[2, k]),
                float(c[1, k]),
                float(c[0, k]),
                0.0,
                0.0,
            )
            for k in range(len(time) - 1)
        ]
        rows.append((0.0, [], segments))
    return rows


def reference_rows(reference: Reference) -> list[Row]:
    """Each joint's offset, sine terms and segments (:data:`Row`) of any reference."""
    if isinstance(reference, SineReference):
        return [
            (offset, [(amplitude, 2.0 * np.pi * frequency, phase)], [])
            for amplitude, frequency, phase, offset in zip(
                reference.amplitude, reference.frequency, reference.phase, reference.offset, strict=True
            )
        ]
    if isinstance(reference, MultisineReference):
        return [
            (offset, [(a, 2.0 * np.pi * f, phase) for a, f, phase in terms if a != 0.0], [])
            for offset, terms in zip(reference.offset, reference.terms, strict=True)
        ]
    if isinstance(reference, MinimumJerkReference):
        return _minimum_jerk_rows(reference)
    return _spline_rows(reference)


def reference_table(reference: Reference) -> np.ndarray:
    """Pack any reference into the kernels' (joints, width) table (layout: module docstring)."""
    rows = reference_rows(reference)
    width = max(R_FIRST + TERM_WIDTH * len(terms) + SEGMENT_WIDTH * len(segments) for _, terms, segments in rows)
    table = np.zeros((len(rows), width))
    for j, (offset, terms, segments) in enumerate(rows):
        table[j, R_OFFSET], table[j, R_TERMS], table[j, R_SEGMENTS] = offset, len(terms), len(segments)
        at = R_FIRST
        for term in terms:
            table[j, at : at + TERM_WIDTH] = term
            at += TERM_WIDTH
        for segment in segments:
            table[j, at : at + SEGMENT_WIDTH] = segment
            at += SEGMENT_WIDTH
    return table


def stacked_reference_tables(references: list[Reference]) -> np.ndarray:
    """The tables of several runs' references, zero-padded to the widest: (runs, joints, width)."""
    tables = [reference_table(reference) for reference in references]
    width = max(table.shape[1] for table in tables)
    stacked = np.zeros((len(tables), tables[0].shape[0], width))
    for index, table in enumerate(tables):
        stacked[index, :, : table.shape[1]] = table
    return stacked


def reference_breaks(table: np.ndarray) -> np.ndarray:
    """The sorted distinct segment ends of every joint: where q_d's derivatives of order 3 may jump."""
    times: list[float] = []
    for j in range(table.shape[0]):
        terms, segments = int(table[j, R_TERMS]), int(table[j, R_SEGMENTS])
        first = R_FIRST + TERM_WIDTH * terms
        for k in range(segments):
            times.extend(table[j, first + SEGMENT_WIDTH * k : first + SEGMENT_WIDTH * k + 2])
    return np.unique(np.asarray(times, dtype=np.float64))


def sample_reference(reference: Reference, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at ``time`` (n,), each (n, joints)."""
    table = reference_table(reference)
    n_samples, n_joints = len(time), table.shape[0]
    position, velocity, acceleration = (np.empty((n_samples, n_joints)) for _ in range(3))
    _sample_reference(np.ascontiguousarray(time, dtype=np.float64), table, position, velocity, acceleration)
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


@njit(inline="always", cache=True, error_model="numpy")
def external_torque_mean_over_into(a: float, b: float, table: np.ndarray, known: np.ndarray, out: np.ndarray) -> None:
    """:func:`external_torque_mean_over` on n joints, into ``out`` (n,): the same numbers for 3."""
    n = out.shape[0]
    for j in range(n):
        out[j] = 0.0
    for row in range(table.shape[0]):
        start = max(a, table[row, n + 2])
        if start < b:
            omega, phase = table[row, n], table[row, n + 1]
            if omega == 0.0:
                integral = math.sin(phase) * (b - start)
            else:
                cos_start = known[row, 1] if start == known[row, 0] else math.cos(omega * start + phase)
                cos_end = math.cos(omega * b + phase)
                known[row, 0], known[row, 1] = b, cos_end
                integral = (cos_start - cos_end) / omega
            for j in range(n):
                out[j] += table[row, j] * integral
    span = b - a
    for j in range(n):
        out[j] = out[j] / span


def disturbance_table(disturbances: tuple[Disturbance, ...], n_joints: int) -> np.ndarray:
    """Pack disturbance terms into the kernel's (terms, n + 3) table."""
    table = np.zeros((len(disturbances), n_joints + 3))
    for row, term in enumerate(disturbances):
        table[row, :n_joints] = term.amplitude
        table[row, n_joints] = term.angular_frequency
        table[row, n_joints + 1] = term.phase
        table[row, n_joints + 2] = term.onset
    return table
