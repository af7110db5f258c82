"""A run's channels and frame: the one definition of what a run log carries and how it reads.

The channels (:data:`ARRAY_CHANNELS`, plus ``/adaptation``) are per-joint arrays with a frame
column prefix each; the frame has one row per sample and the columns (j = 1..n, joint order)
``time`` [s]; ``position_j`` [rad], ``velocity_j`` [rad/s], ``effort_j`` [N m] (the torque at
the joint); ``ref_position_j``, ``ref_velocity_j``, ``ref_acceleration_j``; ``error_position_j``
(q_d − q), ``error_velocity_j``; ``control_desired_j`` (τ_d), ``control_commanded_j`` (u),
``control_applied_j`` (τ); ``disturbance_j``; ``adaptation.<name>``. ``runlog`` writes these
channels and reads a log back into this frame (or the subset its channels carry);
:func:`run_frame` gives the same frame from a run in memory (what tuning scores).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import polars as pl

    from rafnn_cli.sim.specs import Run

JOINT_STATES_TOPIC = "/joint_states"
REFERENCE_TOPIC = "/reference"
TRACKING_ERROR_TOPIC = "/tracking_error"
CONTROL_TOPIC = "/control"
DISTURBANCE_TOPIC = "/disturbance"
ADAPTATION_TOPIC = "/adaptation"
TF_TOPIC = "/tf"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
ADAPTATION_PREFIX = "adaptation."


@dataclass(frozen=True)
class FieldSpec:
    """One per-joint array field of a channel: JSON name, frame column prefix, unit, meaning."""

    name: str
    column: str
    unit: str
    description: str


@dataclass(frozen=True)
class ChannelSpec:
    """A channel of per-joint arrays: topic, schema name, meaning, fields."""

    topic: str
    schema_name: str
    description: str
    fields: tuple[FieldSpec, ...]


JOINT_STATES = ChannelSpec(
    JOINT_STATES_TOPIC,
    "sensor_msgs/msg/JointState",
    "true joint state (ROS sensor_msgs/JointState shape)",
    (
        FieldSpec("position", "position", "rad", "joint position q"),
        FieldSpec("velocity", "velocity", "rad/s", "joint velocity qd"),
        FieldSpec("effort", "effort", "N m", "torque acting at the joint, after the dead zone (tau)"),
    ),
)
REFERENCE = ChannelSpec(
    REFERENCE_TOPIC,
    "rafnn/Reference",
    "desired trajectory",
    (
        FieldSpec("position", "ref_position", "rad", "desired position q_d"),
        FieldSpec("velocity", "ref_velocity", "rad/s", "desired velocity qd_d"),
        FieldSpec("acceleration", "ref_acceleration", "rad/s^2", "desired acceleration qdd_d"),
    ),
)
TRACKING_ERROR = ChannelSpec(
    TRACKING_ERROR_TOPIC,
    "rafnn/TrackingError",
    "tracking error, reference minus state",
    (
        FieldSpec("position", "error_position", "rad", "q_d - q"),
        FieldSpec("velocity", "error_velocity", "rad/s", "qd_d - qd"),
    ),
)
CONTROL = ChannelSpec(
    CONTROL_TOPIC,
    "rafnn/Control",
    "the controller's torques",
    (
        FieldSpec("desired", "control_desired", "N m", "desired torque tau_d"),
        FieldSpec("commanded", "control_commanded", "N m", "commanded torque u, before limit and dead zone"),
        FieldSpec("applied", "control_applied", "N m", "torque at the joint tau, after the dead zone"),
    ),
)
DISTURBANCE = ChannelSpec(
    DISTURBANCE_TOPIC,
    "rafnn/Disturbance",
    "external joint torque (tau0 and the injected d_e)",
    (FieldSpec("torque", "disturbance", "N m", "external torque"),),
)
ARRAY_CHANNELS = (JOINT_STATES, REFERENCE, TRACKING_ERROR, CONTROL, DISTURBANCE)
# What a rafnn log writes. Nothing is stored twice: /tracking_error is q_d - q of two channels
# that are written, and /control's applied torque is /joint_states' effort, so the reader
# computes them (bit for bit the same values) instead.
WRITTEN_CONTROL = ChannelSpec(CONTROL.topic, CONTROL.schema_name, CONTROL.description, CONTROL.fields[:2])
WRITTEN_CHANNELS = (JOINT_STATES, REFERENCE, WRITTEN_CONTROL, DISTURBANCE)


def channel_arrays(run: Run, written: bool = False) -> dict[str, tuple[np.ndarray, ...]]:
    """Topic → the run's (samples, joints) arrays for the channel's fields, in field order.

    ``written``: only what a log writes (:data:`WRITTEN_CHANNELS`), without the derived tracking
    error (not computed) and the applied torque twice.
    """
    if written:
        return {
            JOINT_STATES_TOPIC: (run.position, run.velocity, run.applied),
            REFERENCE_TOPIC: (run.ref_position, run.ref_velocity, run.ref_acceleration),
            CONTROL_TOPIC: (run.desired, run.commanded),
            DISTURBANCE_TOPIC: (run.disturbance,),
        }
    return {
        JOINT_STATES_TOPIC: (run.position, run.velocity, run.applied),
        REFERENCE_TOPIC: (run.ref_position, run.ref_velocity, run.ref_acceleration),
        TRACKING_ERROR_TOPIC: (run.tracking_error, run.tracking_error_velocity),
        CONTROL_TOPIC: (run.desired, run.commanded, run.applied),
        DISTURBANCE_TOPIC: (run.disturbance,),
    }


def joint_columns(prefix: str, values: np.ndarray) -> dict[str, np.ndarray]:
    """(samples, joints) → ``{prefix_1: ..., prefix_n: ...}`` (1-based joint numbers)."""
    return {f"{prefix}_{j + 1}": np.ascontiguousarray(values[:, j]) for j in range(values.shape[1])}


def run_columns(run: Run) -> dict[str, np.ndarray]:
    """The frame's columns as numpy arrays, in the documented order."""
    columns: dict[str, np.ndarray] = {"time": run.time}
    arrays = channel_arrays(run)
    for channel in ARRAY_CHANNELS:
        for field, values in zip(channel.fields, arrays[channel.topic], strict=True):
            columns.update(joint_columns(field.column, values))
    for index, name in enumerate(run.adaptation_names):
        columns[f"{ADAPTATION_PREFIX}{name}"] = np.ascontiguousarray(run.adaptation[:, index])
    return columns


def run_frame(run: Run) -> pl.DataFrame:
    """The frame of an in-memory run (no files): what tuning scores."""
    import polars as pl

    return pl.DataFrame(run_columns(run))
