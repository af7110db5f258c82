"""τ*, the torque a perfect tracker needs on the true plant, as the log averages torques.

A controller that keeps q = q_d for all t must apply, at the joint (after the dead zone, where
the logged τ is taken), the inverse dynamics of eq. (1) along the reference:

    τ*(t) = M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + G(q_d) + F(q̇_d) + τ_ext(t),

with the run's own plant (the paper's arm or a serial chain, through the plant contract's rigid-body
``inverse``: masses with payload, geometry, gravity, friction) and its external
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
- the external torques exactly (``signals.external_torque_mean_over_into``, the loop's own means).

The dead zone does not enter: τ* is the torque after it, as the logged τ is. Only the analysis
calls this; the controllers never see the plant. This module is pure numerics.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.signatures import njit_on_use, ready
from rafnn_cli.sim.plant import PLANT_FUNCTION_TYPE, plant_of
from rafnn_cli.sim.signals import (
    R_FIRST,
    R_SEGMENTS,
    R_TERMS,
    disturbance_table,
    external_torque_mean_over_into,
    reference_at,
    reference_breaks,
    reference_into,
    reference_table,
)
from rafnn_cli.sim.specs import SimulationSpec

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


@njit(inline="always", cache=True, error_model="numpy")
def _smooth_sum(
    a, b, scale, reference, inverse, model, viscous, nodes, weights, q, w, v, tau, sums
):  # pragma: no cover
    """``scale`` times the Gauss–Legendre sum of M q̈_d + C q̇_d + G + viscous q̇_d over [a, b],
    added into ``sums`` (n,); ``scale`` = 1 over a whole period."""
    middle, half = 0.5 * (a + b), 0.5 * (b - a)
    for i in range(nodes.shape[0]):
        reference_into(middle + half * nodes[i], reference, q, w, v)
        inverse(q, w, v, model, tau)
        weight = weights[i] * scale
        for j in range(sums.shape[0]):
            sums[j] += weight * (tau[j] + viscous[j] * w[j])


_V, _M = types.float64[::1], types.float64[:, ::1]


@njit_on_use(types.void(_V, _M, _V, PLANT_FUNCTION_TYPE, _V, _V, _V, _M, _V, _V, _M), cache=True, error_model="numpy")
def _ideal_means(
    edges, reference, breaks, inverse, model, viscous, coulomb, table, nodes, weights, out
):  # pragma: no cover - compiled
    """The mean of τ* over each period [edges[k], edges[k + 1]) into ``out[k]`` (n joints).

    A period holding some of ``breaks`` (sorted: where q_d's third derivative may jump, the
    reference's segment ends) is integrated piece by piece between them.
    """
    n = out.shape[1]
    q, w, v, tau = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    sums, signs, external = np.empty(n), np.empty(n), np.empty(n)
    triangle_at_end = np.zeros(n)  # each period's end is the next one's start: evaluated once
    known = np.full((table.shape[0], 2), np.nan)  # the same for the disturbance terms' cosines
    for j in range(n):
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
        sums[:] = 0.0
        signs[:] = 0.0
        start = a
        for piece in range(next_break, last_break + 1):
            end = breaks[piece] if piece < last_break else b
            scale = 1.0 if last_break == next_break else (end - start) / span
            _smooth_sum(start, end, scale, reference, inverse, model, viscous, nodes, weights, q, w, v, tau, sums)
            for j in range(n):
                if not _one_sine(reference, j):
                    signs[j] += _sign_integral(start, end, reference, j, nodes)
            start = end
        external_torque_mean_over_into(a, b, table, known, external)
        for j in range(n):
            if _one_sine(reference, j):
                start_value = triangle_at_end[j]
                triangle_at_end[j] = _triangle(
                    b, reference[j, R_FIRST], reference[j, R_FIRST + 1], reference[j, R_FIRST + 2]
                )
                sign_mean = (triangle_at_end[j] - start_value) / span  # the mean of sign(q̇_d,j) over the period
            else:
                sign_mean = signs[j] / span
            out[k, j] = sums[j] * 0.5 + coulomb[j] * sign_mean + external[j]  # the weights sum to 2


def ideal_torque(spec: SimulationSpec, first: int = 0, count: int | None = None) -> np.ndarray:
    """τ* of ``spec`` averaged over the log periods of samples ``first`` .. ``first + count - 1``:
    (count, n) [N m], row k the mean over [t_k, t_k + log period), t_k = ``spec.sample_times``.

    ``count`` None: to the end of the run.
    """
    count = spec.n_samples - first if count is None else count
    edges = np.ascontiguousarray(spec.sample_times(first, count + 1), dtype=np.float64)
    return ideal_torque_over(spec, edges)


def ideal_torque_over(spec: SimulationSpec, edges: np.ndarray) -> np.ndarray:
    """The mean of τ* of ``spec`` over each period [edges[k], edges[k + 1]): (len(edges) − 1, n) [N m]."""
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    nodes, weights = np.polynomial.legendre.leggauss(GAUSS_NODES)
    plant = plant_of(spec.arm)
    reference = reference_table(spec.reference)
    out = np.empty((max(0, edges.shape[0] - 1), plant.n_joints))
    ready(_ideal_means)(
        edges,
        reference,
        reference_breaks(reference),
        ready(plant.inverse),
        plant.model.copy(),  # a chain's workspace lives in its model vector
        np.ascontiguousarray(plant.viscous),
        np.ascontiguousarray(plant.coulomb),
        disturbance_table(spec.disturbances, plant.n_joints),
        np.ascontiguousarray(nodes),
        np.ascontiguousarray(weights),
        out,
    )
    return out
