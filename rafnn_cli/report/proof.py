"""The quantities the paper's stability argument is about, computed from a RAFNN run's frame.

The paper's proof (section 3) rests on a Lyapunov function whose computable part is
``V1 = ½ z1ᵀz1 + ½ z2ᵀ M(q) z2`` (z1 = q_d − q, z2 = α1 − q̇ = ė + λ1 z1), on the adaptive
estimates staying bounded and converging, and on the dead-zone estimates D̂ of law (51). This is
analysis, not control: it may use the true inertia M(q) of the plant the run simulated (the
controller never sees it). With leakage α_D the D̂ law rests where η z2 = α_D D̂ |z2|, so
|D̂| ≤ 1/α_D: :func:`deadzone_bound`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rafnn_cli.sim.specs import ArmParameters

ADAPTATION_PANELS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("adaptation.weight_norm",), "‖Ŵ‖ (FNN weights)"),
    (("adaptation.centre_norm",), "‖m̂‖ (centres, scaled)"),
    (("adaptation.width_norm",), "‖b̂‖ (widths, scaled)"),
    (("adaptation.width_min",), "min b̂_ik (scaled)"),
    (("adaptation.S",), "S (boundary layer of (47))"),
    (tuple(f"adaptation.beta_{i}" for i in range(1, 5)), "β̂ᵢ (sliding-gain estimates of (51))"),
    (("adaptation.sliding_gain",), "β̂ᵀΩ0 [N m] (sliding gain)"),
    (("adaptation.alpha",), "α (adaptive gain of (48))"),
    (("adaptation.zeta",), "ζ(t) (boundary layer of (48))"),
)
"""The panels drawn: the ``/adaptation`` fields of each (one line per field) and what they are."""


@dataclass(frozen=True)
class LyapunovTrace:
    """V1 along a run and where its time derivative is positive."""

    time: np.ndarray  # [s]
    value: np.ndarray  # V1 [rad², or kg m² rad²/s² for the z2 part: mixed, as in the paper]
    rising: np.ndarray  # bool per sample: dV1/dt > 0 (finite differences of the logged samples)

    @property
    def rising_fraction(self) -> float:
        """The share of samples where V1 rises."""
        return float(np.mean(self.rising)) if self.rising.size else math.nan


def z2_errors(error: np.ndarray, error_velocity: np.ndarray, lambda1: np.ndarray) -> np.ndarray:
    """z2 = α1 − q̇ = (q̇_d − q̇) + λ1 z1, per sample (samples, joints)."""
    return error_velocity + error * np.asarray(lambda1)[None, :]


def lyapunov_v1(
    time: np.ndarray,
    position: np.ndarray,
    error: np.ndarray,
    error_velocity: np.ndarray,
    lambda1: np.ndarray,
    arm: ArmParameters,
) -> LyapunovTrace:
    """V1 = ½ z1ᵀz1 + ½ z2ᵀ M(q) z2 per sample, with the plant's M (``sim.arm.mass_matrix``)."""
    from rafnn_cli.sim.arm import mass_matrix, plant_vector

    z2 = z2_errors(error, error_velocity, lambda1)
    parameters = plant_vector(arm)
    inertia = np.empty((3, 3))
    kinetic = np.empty(len(time))
    for index in range(len(time)):
        mass_matrix(np.ascontiguousarray(position[index]), parameters, inertia)
        kinetic[index] = z2[index] @ inertia @ z2[index]
    value = 0.5 * np.sum(error * error, axis=1) + 0.5 * kinetic
    rising = np.diff(value, prepend=value[:1]) > 0.0
    return LyapunovTrace(np.asarray(time, dtype=float), value, rising)


def rising_share(trace: LyapunovTrace, bin_seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres [s], share of each bin's samples where V1 rises)."""
    if trace.time.size == 0:
        return np.empty(0), np.empty(0)
    start = float(trace.time[0])
    bins = np.floor((trace.time - start) / bin_seconds).astype(int)
    count = int(bins.max()) + 1
    totals = np.bincount(bins, minlength=count)
    rising = np.bincount(bins, weights=trace.rising.astype(float), minlength=count)
    keep = totals > 0
    centres = start + (np.arange(count) + 0.5) * bin_seconds
    return centres[keep], rising[keep] / totals[keep]


def deadzone_bound(leakage: float) -> float:
    """|D̂| at which law (51) rests: 1/α_D (inf without leakage)."""
    return math.inf if leakage <= 0.0 else 1.0 / leakage
