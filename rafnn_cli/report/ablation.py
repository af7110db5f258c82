"""The dead-zone ablation: what the compensation of the paper's title buys, per world.

Three variants of a world's RAFNN gain set, each a configuration value and nothing the
controller sees of the plant: the compensation off (k_D = 0, D̂ = 0), D̂ fixed at the plant's
dead zone (k_D = 0, D̂(0) = the robot file's d_r, d_l: the configuration hands the controller the
truth, as a rig's calibration would), and another leakage α_D (law (51) rests at 1/α_D).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rafnn_cli.config import Case, GainSet


@dataclass(frozen=True)
class Variant:
    """One ablation run's gain set and what it is."""

    key: str  # short id, in file and figure names
    label: str
    gain_set: GainSet


def _with(base: GainSet, key: str, label: str, deadzone: dict[str, Any]) -> Variant:
    table = copy.deepcopy(dict(base.table))
    table["deadzone"] = {**table.get("deadzone", {}), **deadzone}
    table["description"] = f"{base.name} with {label}"
    return Variant(key, label, GainSet(base.controller, f"{base.name}-{key}", f"{base.source} ({label})", table))


def ablation_variants(base: GainSet, case: Case, leakages: Sequence[float]) -> list[Variant]:
    """The variants of ``base`` for ``case``'s plant: compensation off, D̂ fixed at the plant's true
    dead zone, and one per leakage α_D in ``leakages``."""
    arm = case.spec.arm
    return [
        _with(
            base,
            "kd0",
            "k_D = 0 (no compensation)",
            {"rate": 0.0, "right_initial": [0.0] * 3, "left_initial": [0.0] * 3},
        ),
        _with(
            base,
            "truth",
            "D̂ fixed at the true dead zone (k_D = 0)",
            {"rate": 0.0, "right_initial": list(arm.deadzone_right), "left_initial": list(arm.deadzone_left)},
        ),
        *(
            _with(
                base, f"alpha{leakage:g}", f"α_D = {leakage:g} (rests at {1.0 / leakage:g} N m)", {"leakage": leakage}
            )
            for leakage in leakages
        ),
    ]


def joint_summary(
    time: np.ndarray, error: np.ndarray, desired: np.ndarray, applied: np.ndarray, window_start: float, right: float
) -> dict[str, float]:
    """One joint over t ≥ ``window_start``: RMS and peak |e|, the torque's total variation per
    second and the share of time |τ_d| is inside the dead zone's right edge."""
    keep = time >= window_start
    if not keep.any():
        return {"rms": float("nan"), "peak": float("nan"), "tv": float("nan"), "inside": float("nan")}
    span = float(time[keep][-1] - time[keep][0]) or 1.0
    return {
        "rms": float(np.sqrt(np.mean(error[keep] ** 2))),
        "peak": float(np.max(np.abs(error[keep]))),
        "tv": float(np.sum(np.abs(np.diff(applied[keep]))) / span),
        "inside": float(np.mean(np.abs(desired[keep]) < right)),
    }
