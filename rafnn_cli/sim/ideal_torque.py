"""τ*, the torque a perfect tracker needs on the true plant, as the log averages torques.

A controller that keeps q = q_d for all t must apply, at the joint (after the dead zone, where
the logged τ is taken), the inverse dynamics of eq. (1) along the reference:

    τ*(t) = M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + G(q_d) + F(q̇_d) + τ_ext(t),

with the run's own plant (masses with payload, lengths, gravity, friction) and its external
torques τ_ext = τ0 + d_e, which enter the plant with a minus sign (``arm.forward_dynamics``),
so τ* adds them. The log holds each torque as its mean over the log period [t_k, t_{k+1}),
and so does :func:`ideal_torque`:

- the smooth part M q̈_d + C q̇_d + G + viscous q̇_d by Gauss–Legendre quadrature on each period
  (:data:`GAUSS_NODES` nodes: exact for polynomials of degree 2·nodes − 1, a relative error of order
  (ω h)^(2·nodes), ~10⁻¹³ for the 1-Hz reference and 1-ms periods), piece by piece between the
  reference's segment ends inside a period (where q_d's third derivative may jump);
- the Coulomb part coulomb_j · sign(q̇_d,j): for a joint whose reference is one sine,
  q̇_d,j = A ω cos(ω t + φ), exactly by ∫ sign(cos x) dx = atan2(sin x, |cos x|), a triangle wave,
  so the sign changes inside a period cost no accuracy; for any other reference, by the sign of
  q̇_d,j at the period's ends and nodes, each change of sign between them found by bisection;
- the external torques exactly (``signals.external_torque_mean_reusing``, the loop's own means).

The dead zone does not enter: τ* is the torque after it, as the logged τ is. Only the analysis
calls this; the controllers never see the plant. This module is pure numerics.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rafnn_cli.sim import arm
from rafnn_cli.sim.signals import (
    R_FIRST,
    R_SEGMENTS,
    R_TERMS,
    disturbance_table,
    external_torque_mean_reusing,
    reference_at,
    reference_breaks,
    reference_into,
    reference_table,
)
from rafnn_cli.sim.specs import SimulationSpec, planar_arm

GAUSS_NODES = 3
"""Gauss–Legendre nodes per log period for the smooth part of τ*."""


@njit(inline="always", cache=True, error_model="numpy")
def _triangle(t: float, amplitude: float, omega: float, phase: float) -> float:
    """An antiderivative of sign(A ω cos(ω t + φ)) at ``t``: sign(A ω) atan2(sin x, |cos x|) / ω,
    x = ω t + φ (a continuous triangle wave); 0 for a joint whose reference is at rest."""
    if amplitude * omega == 0.0:
        return 0.0
    angle = omega * t + phase
    return math.copysign(1.0, amplitude * omega) * math.atan2(math.sin(angle), abs(math.cos(angle))) / omega


@njit(inline="always", cache=True, error_model="numpy")
def _one_sine(reference: np.ndarray, j: int) -> bool:
    """Whether joint j's reference is a single sine (the exact triangle wave serves its Coulomb part)."""
    return reference[j, R_TERMS] == 1.0 and reference[j, R_SEGMENTS] == 0.0


@njit(inline="always", cache=True, error_model="numpy")
def _sign(value: float) -> float:
    return 1.0 if value > 0.0 else (-1.0 if value < 0.0 else 0.0)


@njit(cache=True, error_model="numpy")
def _sign_integral(a: float, b: float, reference: np.ndarray, j: int, nodes: np.ndarray) -> float:  # pragma: no cover
    """∫ sign(q̇_d,j) over [a, b] for any reference: q̇_d's sign at a, the Gauss nodes and b, and
    each change of sign between two of them located by bisection (to the float spacing). A
    velocity that changes sign twice between two of those points (a zero pair closer than about
    a quarter of the interval) is missed."""
    middle, half = 0.5 * (a + b), 0.5 * (b - a)
    total = 0.0
    left = a
    left_sign = _sign(reference_at(a, reference, j)[1])
    for i in range(nodes.shape[0] + 1):
        right = middle + half * nodes[i] if i < nodes.shape[0] else b
        right_sign = _sign(reference_at(right, reference, j)[1])
        if right_sign == left_sign:
            total += left_sign * (right - left)
        else:
            low, high = left, right  # sign(low) == left_sign != sign(high)
            for _ in range(200):
                split = 0.5 * (low + high)
                if split <= low or split >= high:
                    break
                if _sign(reference_at(split, reference, j)[1]) == left_sign:
                    low = split
                else:
                    high = split
            total += left_sign * (high - left) + right_sign * (right - high)
        left, left_sign = right, right_sign
    return total


@njit(cache=True, error_model="numpy")
def _smooth_sum(a, b, scale, reference, plant, nodes, weights, q, w, v, out3):  # pragma: no cover - compiled
    """``scale`` times the Gauss–Legendre sum of M q̈_d + C q̇_d + G + viscous q̇_d over [a, b],
    added into ``out3`` (3,); ``scale`` = 1 over a whole period."""
    middle, half = 0.5 * (a + b), 0.5 * (b - a)
    r1, r2, r3 = out3[0], out3[1], out3[2]
    for i in range(nodes.shape[0]):
        reference_into(middle + half * nodes[i], reference, q, w, v)
        q1, q2, q3, w1, w2, w3, v1, v2, v3 = q[0], q[1], q[2], w[0], w[1], w[2], v[0], v[1], v[2]
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s3, c3 = math.sin(q3), math.cos(q3)
        s12 = s1 * c2 + c1 * s2
        c12 = c1 * c2 - s1 * s2
        s23 = s2 * c3 + c2 * s3
        c23 = c2 * c3 - s2 * s3
        s123 = s12 * c3 + c12 * s3
        m11, m12, m13, m22, m23, m33 = arm._mass_entries(c2, c3, c23, plant)
        h1, h2, h3 = arm._coriolis_entries(arm._mass_partial_entries(s2, s3, s23, plant), w1, w2, w3)
        g1, g2, g3 = arm._gravity_entries(s1, s12, s123, plant)
        weight = weights[i] * scale
        r1 += weight * (m11 * v1 + m12 * v2 + m13 * v3 + h1 + g1 + plant[arm.P_VISCOUS] * w1)
        r2 += weight * (m12 * v1 + m22 * v2 + m23 * v3 + h2 + g2 + plant[arm.P_VISCOUS + 1] * w2)
        r3 += weight * (m13 * v1 + m23 * v2 + m33 * v3 + h3 + g3 + plant[arm.P_VISCOUS + 2] * w3)
    out3[0], out3[1], out3[2] = r1, r2, r3


@njit(cache=True, error_model="numpy")
def _ideal_means(edges, reference, breaks, plant, table, nodes, weights, out):  # pragma: no cover - compiled
    """The mean of τ* over each period [edges[k], edges[k + 1]) into ``out[k]`` (3 joints).

    A period holding some of ``breaks`` (sorted: where q_d's third derivative may jump, the
    reference's segment ends) is integrated piece by piece between them.
    """
    q, w, v = np.empty(3), np.empty(3), np.empty(3)
    sums, coulomb = np.empty(3), np.empty(3)
    triangle_at_end = np.empty(3)  # each period's end is the next one's start: evaluated once
    known = np.full((table.shape[0], 2), np.nan)  # the same for the disturbance terms' cosines
    for j in range(3):
        triangle_at_end[j] = 0.0
        if _one_sine(reference, j):
            triangle_at_end[j] = _triangle(
                edges[0], reference[j, R_FIRST], reference[j, R_FIRST + 1], reference[j, R_FIRST + 2]
            )
    next_break = 0
    for k in range(edges.shape[0] - 1):
        a, b = edges[k], edges[k + 1]
        span = b - a
        while next_break < breaks.shape[0] and breaks[next_break] <= a:
            next_break += 1
        last_break = next_break
        while last_break < breaks.shape[0] and breaks[last_break] < b:
            last_break += 1
        sums[0] = sums[1] = sums[2] = 0.0
        coulomb[0] = coulomb[1] = coulomb[2] = 0.0
        if last_break == next_break:
            _smooth_sum(a, b, 1.0, reference, plant, nodes, weights, q, w, v, sums)
            for j in range(3):
                if not _one_sine(reference, j):
                    coulomb[j] = _sign_integral(a, b, reference, j, nodes)
        else:
            start = a
            for piece in range(next_break, last_break + 1):
                end = breaks[piece] if piece < last_break else b
                _smooth_sum(start, end, (end - start) / span, reference, plant, nodes, weights, q, w, v, sums)
                for j in range(3):
                    if not _one_sine(reference, j):
                        coulomb[j] += _sign_integral(start, end, reference, j, nodes)
                start = end
        e1, e2, e3 = external_torque_mean_reusing(a, b, table, known)
        external = (e1, e2, e3)
        for j in range(3):
            if _one_sine(reference, j):
                start_value = triangle_at_end[j]
                triangle_at_end[j] = _triangle(
                    b, reference[j, R_FIRST], reference[j, R_FIRST + 1], reference[j, R_FIRST + 2]
                )
                sign_mean = (triangle_at_end[j] - start_value) / span  # the mean of sign(q̇_d,j) over the period
            else:
                sign_mean = coulomb[j] / span
            out[k, j] = sums[j] * 0.5 + plant[arm.P_COULOMB + j] * sign_mean + external[j]  # the weights sum to 2


def ideal_torque(spec: SimulationSpec, first: int = 0, count: int | None = None) -> np.ndarray:
    """τ* of ``spec`` averaged over the log periods of samples ``first`` .. ``first + count - 1``:
    (count, 3) [N m], row k the mean over [t_k, t_k + log period), t_k = ``spec.sample_times``.

    ``count`` None: to the end of the run.
    """
    count = spec.n_samples - first if count is None else count
    edges = np.ascontiguousarray(spec.sample_times(first, count + 1), dtype=np.float64)
    return ideal_torque_over(spec, edges)


def ideal_torque_over(spec: SimulationSpec, edges: np.ndarray) -> np.ndarray:
    """The mean of τ* of ``spec`` over each period [edges[k], edges[k + 1]): (len(edges) − 1, 3) [N m]."""
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    nodes, weights = np.polynomial.legendre.leggauss(GAUSS_NODES)
    out = np.empty((max(0, edges.shape[0] - 1), arm.N_JOINTS))
    reference = reference_table(spec.reference)
    _ideal_means(
        edges,
        reference,
        reference_breaks(reference),
        arm.plant_vector(planar_arm(spec.arm, "the ideal torque")),
        disturbance_table(spec.disturbances, arm.N_JOINTS),
        np.ascontiguousarray(nodes),
        np.ascontiguousarray(weights),
        out,
    )
    return out
