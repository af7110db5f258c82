"""τ*, the torque a perfect tracker needs on the true plant (``rafnn_cli/sim/ideal_torque.py``).

- Its period means equal an independent computation: the pointwise inverse dynamics from the
  matrix forms of the arm (M, the Christoffel matrix C, G, F) and the pointwise external torque,
  averaged by adaptive quadrature (``scipy.integrate.quad``), on a perturbed plant with a payload,
  over periods that hold a zero of q̇_d (the Coulomb step) and the disturbance's onset.
- The arm driven by τ* (RK4, the plant's own forward dynamics with the external torques entering
  as the plant takes them) from the reference's initial state stays on the reference.
- A perfect tracker's residual: the total variation per second of τ* at the log's periods minus
  τ* by a 16 times finer quadrature is negligible beside the claim's resolution.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import quad

from rafnn_cli.config import load_case
from rafnn_cli.sim import arm
from rafnn_cli.sim.ideal_torque import ideal_torque, ideal_torque_over
from rafnn_cli.sim.signals import disturbance_table, external_torque, reference_rows
from rafnn_cli.sim.specs import SimulationSpec


def _perturbed_spec() -> SimulationSpec:
    """The disturbance case (τ0 and d_e from 0.5 s) on a plant unlike the nominal one."""
    spec = load_case("disturbance", duration=2.0).spec
    loaded = spec.arm.with_payload((0.0, 0.0, 0.7))
    plant = dataclasses.replace(
        loaded,
        masses=tuple(m * scale for m, scale in zip(loaded.masses, (0.93, 1.08, 1.02), strict=True)),
        viscous_friction=tuple(v * 1.17 for v in spec.arm.viscous_friction),
        coulomb_friction=(0.2, 0.35, 0.41),
    )
    reference = dataclasses.replace(spec.reference, phase=(0.0, 0.3, -0.2), amplitude=(0.5, 0.4, -0.3))
    return dataclasses.replace(spec, arm=plant, reference=reference)


def _pointwise(spec: SimulationSpec, t: float) -> np.ndarray:
    """τ*(t) from the matrix forms (a code path apart from the kernel's scalar entries)."""
    p = arm.plant_vector(spec.arm)
    ref = spec.reference
    angle = 2 * np.pi * np.asarray(ref.frequency) * t + np.asarray(ref.phase)
    omega = 2 * np.pi * np.asarray(ref.frequency)
    amplitude = np.asarray(ref.amplitude)
    q = np.asarray(ref.offset) + amplitude * np.sin(angle)
    qd = amplitude * omega * np.cos(angle)
    qdd = -amplitude * omega**2 * np.sin(angle)
    mass, coriolis, dm = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3, 3))
    gravity, friction = np.empty(3), np.empty(3)
    arm.mass_matrix(q, p, mass)
    arm.coriolis_matrix(q, qd, p, dm, coriolis)
    arm.gravity_vector(q, p, gravity)
    arm.friction_vector(qd, p, friction)
    external = np.asarray(external_torque(t, disturbance_table(spec.disturbances, 3)))
    return mass @ qdd + coriolis @ qd + gravity + friction + external


def _breaks(spec: SimulationSpec, a: float, b: float) -> list[float]:
    """The zeros of q̇_d,j and the onsets inside (a, b): where the integrand jumps."""
    points = [d.onset for d in spec.disturbances if a < d.onset < b]
    for _, ((amplitude, omega, phase),), _ in reference_rows(spec.reference):
        if amplitude * omega:
            for n in range(int((omega * a + phase) / np.pi) - 2, int((omega * b + phase) / np.pi) + 3):
                t = ((n + 0.5) * np.pi - phase) / omega
                if a < t < b:
                    points.append(t)
    return sorted(points)


def test_period_means_equal_an_independent_quadrature() -> None:
    spec = _perturbed_spec()
    starts = [0.0, 0.2495, 0.3, 0.4995, 0.5, 0.7123, 1.0, 1.2495, 1.7499]
    edges = []
    for start in starts:
        edges.append((start, start + 1e-3))
    got = np.vstack([ideal_torque_over(spec, np.array(edge)) for edge in edges])
    crossings = 0
    for (a, b), row in zip(edges, got, strict=True):
        points = _breaks(spec, a, b)
        crossings += bool(points)
        for j in range(3):
            value, _ = quad(lambda t, j=j: _pointwise(spec, t)[j], a, b, points=points or None, epsabs=1e-13)
            assert row[j] == pytest.approx(value / (b - a), rel=1e-10, abs=1e-9), (a, j)
    assert crossings >= 3  # the Coulomb steps and the onset were inside some periods


def worst_deviation_driven_by_ideal_torque(spec: SimulationSpec, h: float, steps: int) -> float:
    """The largest |q − q_d| [rad], every 40 steps, of the arm driven by τ* alone (RK4, step ``h``)."""
    p = arm.plant_vector(spec.arm)
    table = disturbance_table(spec.disturbances, 3)
    width = 1e-8  # τ*(t) as its mean over [t, t + width]: the side the plant's external torque takes at an onset
    stages = np.arange(2 * steps + 1) * (h / 2)  # every RK4 stage's time, in one call
    edges = np.column_stack([stages, stages + width]).ravel()
    ideal = dict(zip(stages.tolist(), ideal_torque_over(spec, edges)[::2], strict=True))

    def rate(t: float, state: np.ndarray) -> np.ndarray:
        qdd = np.empty(3)
        arm.forward_dynamics(state[:3], state[3:], ideal[t], np.asarray(external_torque(t, table)), p, qdd)
        return np.concatenate([state[3:], qdd])

    position, velocity, _ = spec.reference.sample(np.array([0.0]))
    state = np.concatenate([position[0], velocity[0]])
    worst = 0.0
    for k in range(steps):
        t, middle, end = stages[2 * k], stages[2 * k + 1], stages[2 * k + 2]
        k1 = rate(t, state)
        k2 = rate(middle, state + h / 2 * k1)
        k3 = rate(middle, state + h / 2 * k2)
        k4 = rate(end, state + h * k3)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if k % 40 == 39:
            position, _, _ = spec.reference.sample(np.array([end]))
            worst = max(worst, float(np.max(np.abs(state[:3] - position[0]))))
    return worst


def test_the_arm_driven_by_the_ideal_torque_stays_on_the_reference() -> None:
    worst = worst_deviation_driven_by_ideal_torque(_perturbed_spec(), 2.5e-4, 3200)  # 0.8 s, through the onset at 0.5 s
    assert worst < 1e-6  # 0.3 N m of Coulomb friction or 3 N m of τ0 left out moves it by > 1e-3 rad


def test_a_perfect_trackers_residual_variation_is_negligible() -> None:
    spec = dataclasses.replace(_perturbed_spec(), duration=4.0)
    coarse = ideal_torque(spec)
    edges = spec.sample_times(0, spec.n_samples + 1)
    fine_edges = (edges[:-1, None] + np.arange(16) / 16 * np.diff(edges)[:, None]).ravel()
    fine = ideal_torque_over(spec, np.append(fine_edges, edges[-1])).reshape(spec.n_samples, 16, 3).mean(axis=1)
    window = spec.sample_times(0, spec.n_samples) >= 1.0
    residual = (coarse - fine)[window]
    variation = np.linalg.norm(np.diff(residual, axis=0), axis=1).sum() / 3.0
    assert coarse.shape == (spec.n_samples, 3)
    assert variation < 1e-6  # N m/s; the claim's resolution is 5 % of a variation of ~10^3 N m/s
