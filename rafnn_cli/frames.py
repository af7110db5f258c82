"""A run's frame: one row per sample, the table every metric and figure reads.

Columns (j = 1..n, joint order): ``time`` [s]; ``position_j`` [rad], ``velocity_j`` [rad/s],
``effort_j`` [N m] (the torque at the joint); ``ref_position_j``, ``ref_velocity_j``,
``ref_acceleration_j``; ``error_position_j`` (q_d − q), ``error_velocity_j``;
``control_desired_j`` (τ_d), ``control_commanded_j`` (u), ``control_applied_j`` (τ);
``disturbance_j``; ``adaptation.<name>``. A log read from disk (``runlog.read_run_log``) has
the same columns, or the subset its channels carry.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import polars as pl

    from rafnn_cli.simulate import Run


def run_columns(run: Run) -> dict[str, np.ndarray]:
    """The frame's columns as numpy arrays, in the documented order."""
    columns: dict[str, np.ndarray] = {"time": run.time}
    per_joint = {
        "position": run.position,
        "velocity": run.velocity,
        "effort": run.applied,
        "ref_position": run.ref_position,
        "ref_velocity": run.ref_velocity,
        "ref_acceleration": run.ref_acceleration,
        "error_position": run.tracking_error,
        "error_velocity": run.tracking_error_velocity,
        "control_desired": run.desired,
        "control_commanded": run.commanded,
        "control_applied": run.applied,
        "disturbance": run.disturbance,
    }
    for prefix, values in per_joint.items():
        for j in range(values.shape[1]):
            columns[f"{prefix}_{j + 1}"] = values[:, j]
    for index, name in enumerate(run.adaptation_names):
        columns[f"adaptation.{name}"] = run.adaptation[:, index]
    return columns


def run_frame(run: Run) -> pl.DataFrame:
    """The frame of an in-memory run (no files): what tuning scores."""
    import polars as pl

    return pl.DataFrame({name: np.ascontiguousarray(values) for name, values in run_columns(run).items()})
