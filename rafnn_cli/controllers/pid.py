"""PID per joint with anti-windup (the paper's third comparator; it gives no gains).

    e = q_d - q,  tau = K_p e + K_i int(e) dt + K_d (qd_d - qd)

The derivative acts on the measured velocity error, so no differentiation of noisy positions.
Anti-windup by conditional integration: the integrator holds while the output is at the
controller's ``output_limit`` and the error would push it further. The integral is also
clamped to ``integral_limit`` [rad s]. There is no dead-zone compensation: u = tau_d.
"""

from __future__ import annotations

import numpy as np

from rafnn_cli._tables import Table
from rafnn_cli.controllers.base import (
    Controller,
    ControllerKernel,
    JointNonNegative,
    JointPositive,
)


class PidGains(Table, frozen=True, kw_only=True):
    """A PID gain set (one table: the gain file's top level), per joint (one number: every joint)."""

    proportional: JointNonNegative  # K_p [N m/rad]
    integral: JointNonNegative  # K_i [N m/(rad s)]
    derivative: JointNonNegative  # K_d [N m s/rad]
    output_limit: JointPositive  # [N m]
    integral_limit: JointPositive  # [rad s]


class PidController(Controller):
    name = "pid"
    label = "PID"
    summary = "PID per joint with conditional-integration anti-windup (gains chosen by rafnn)"

    gains_model = PidGains

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains

    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        from rafnn_cli.controllers import _pid_kernels as kernels  # numba: only when a run is packed

        keys = ("proportional", "integral", "derivative", "output_limit", "integral_limit")
        packed = np.concatenate([self.joint_vector(key, n_joints) for key in keys])
        return ControllerKernel(
            step=kernels.pid_step,
            gains=packed.astype(np.float64),
            layout=np.zeros(1, dtype=np.int64),
            initial_state=np.zeros(2 * n_joints),  # the integral, then scratch for its increments
            adaptation_names=tuple(f"integral_{j + 1}" for j in range(n_joints)),
            rate=kernels.pid_rate,
            project=kernels.pid_project,
            n_integrated=n_joints,
        )
