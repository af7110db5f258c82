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
  (ω h)^(2·nodes), ~10⁻¹³ for the 1-Hz reference and 1-ms periods);
- the Coulomb part coulomb_j · sign(q̇_d,j) exactly: for q̇_d,j = A ω cos(ω t + φ),
  ∫ sign(cos x) dx = atan2(sin x, |cos x|), a triangle wave, so the sign changes inside a
  period cost no accuracy;
- the external torques exactly (``signals.external_torque_mean_reusing``, the loop's own means).

The dead zone does not enter: τ* is the torque after it, as the logged τ is. Only the analysis
calls this; the controllers never see the plant. This module is pure numerics.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from rafnn_cli.controllers.signatures import njit_on_use, ready
from rafnn_cli.sim import arm
from rafnn_cli.sim.plant import PLANT_FUNCTION_TYPE, plant_of
from rafnn_cli.sim.signals import (
    disturbance_table,
    external_torque_mean_over_into,
    external_torque_mean_reusing,
    reference_into,
    sine_table,
)
from rafnn_cli.sim.specs import ArmParameters, SimulationSpec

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


@njit(cache=True, error_model="numpy")
def _ideal_means(edges, reference, plant, table, nodes, weights, out):  # pragma: no cover - compiled
    """The mean of τ* over each period [edges[k], edges[k + 1]) into ``out[k]`` (3 joints)."""
    q, w, v = np.empty(3), np.empty(3), np.empty(3)
    triangle_at_end = np.empty(3)  # each period's end is the next one's start: evaluated once
    known = np.full((table.shape[0], 2), np.nan)  # the same for the disturbance terms' cosines
    for j in range(3):
        triangle_at_end[j] = _triangle(edges[0], reference[j, 0], reference[j, 1], reference[j, 2])
    for k in range(edges.shape[0] - 1):
        a, b = edges[k], edges[k + 1]
        middle, half = 0.5 * (a + b), 0.5 * (b - a)
        r1 = r2 = r3 = 0.0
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
            weight = weights[i]
            r1 += weight * (m11 * v1 + m12 * v2 + m13 * v3 + h1 + g1 + plant[arm.P_VISCOUS] * w1)
            r2 += weight * (m12 * v1 + m22 * v2 + m23 * v3 + h2 + g2 + plant[arm.P_VISCOUS + 1] * w2)
            r3 += weight * (m13 * v1 + m23 * v2 + m33 * v3 + h3 + g3 + plant[arm.P_VISCOUS + 2] * w3)
        span = b - a
        e1, e2, e3 = external_torque_mean_reusing(a, b, table, known)
        smooth = (r1 * 0.5, r2 * 0.5, r3 * 0.5)  # the weights sum to 2 on [-1, 1]
        external = (e1, e2, e3)
        for j in range(3):
            start = triangle_at_end[j]
            triangle_at_end[j] = _triangle(b, reference[j, 0], reference[j, 1], reference[j, 2])
            coulomb = (triangle_at_end[j] - start) / span  # the mean of sign(q̇_d,j) over the period
            out[k, j] = smooth[j] + plant[arm.P_COULOMB + j] * coulomb + external[j]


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
    if not isinstance(spec.arm, ArmParameters):
        return _plant_ideal_over(spec, edges, nodes, weights)
    out = np.empty((max(0, edges.shape[0] - 1), arm.N_JOINTS))
    _ideal_means(
        edges,
        sine_table(spec.reference),
        arm.plant_vector(spec.arm),
        disturbance_table(spec.disturbances, arm.N_JOINTS),
        np.ascontiguousarray(nodes),
        np.ascontiguousarray(weights),
        out,
    )
    return out


_V, _M = types.float64[::1], types.float64[:, ::1]


@njit_on_use(types.void(_V, _M, PLANT_FUNCTION_TYPE, _V, _V, _V, _M, _V, _V, _M), cache=True, error_model="numpy")
def _plant_ideal_means(
    edges, reference, inverse, model, viscous, coulomb, table, nodes, weights, out
):  # pragma: no cover - compiled
    """:func:`_ideal_means` for any plant and n joints: the smooth part from the plant's
    ``inverse`` (M q̈ + C q̇ + g) plus viscous friction, the Coulomb part and the external torques
    exactly, as there."""
    n = out.shape[1]
    q, w, v, tau = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    smooth, external, triangle_at_end = np.empty(n), np.empty(n), np.empty(n)
    known = np.full((table.shape[0], 2), np.nan)
    for j in range(n):
        triangle_at_end[j] = _triangle(edges[0], reference[j, 0], reference[j, 1], reference[j, 2])
    for k in range(edges.shape[0] - 1):
        a, b = edges[k], edges[k + 1]
        middle, half = 0.5 * (a + b), 0.5 * (b - a)
        for j in range(n):
            smooth[j] = 0.0
        for i in range(nodes.shape[0]):
            reference_into(middle + half * nodes[i], reference, q, w, v)
            inverse(q, w, v, model, tau)
            for j in range(n):
                smooth[j] += weights[i] * (tau[j] + viscous[j] * w[j])
        external_torque_mean_over_into(a, b, table, known, external)
        span = b - a
        for j in range(n):
            start = triangle_at_end[j]
            triangle_at_end[j] = _triangle(b, reference[j, 0], reference[j, 1], reference[j, 2])
            out[k, j] = smooth[j] * 0.5 + coulomb[j] * (triangle_at_end[j] - start) / span + external[j]


def _plant_ideal_over(spec: SimulationSpec, edges: np.ndarray, nodes: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """:func:`ideal_torque_over` of a robot that is not the paper's arm, through its plant's inverse dynamics."""
    plant = plant_of(spec.arm)
    n = plant.n_joints
    out = np.empty((max(0, edges.shape[0] - 1), n))
    ready(_plant_ideal_means)(
        edges,
        sine_table(spec.reference),
        ready(plant.inverse),
        plant.model.copy(),  # the plant's workspace may live in its model vector
        np.ascontiguousarray(plant.viscous),
        np.ascontiguousarray(plant.coulomb),
        disturbance_table(spec.disturbances, n),
        np.ascontiguousarray(nodes),
        np.ascontiguousarray(weights),
        out,
    )
    return out
