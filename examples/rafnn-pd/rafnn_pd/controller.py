"""A PD law with the reference's velocity fed forward, as a rafnn controller plug-in.

    τ_d = K_p (q_d − q) + K_d (q̇_d − q̇),  u = clamp(τ_d, ±output_limit)

Everything it uses comes from :mod:`rafnn_cli.controllers.api`, rafnn's public plug-in API.
"""

from __future__ import annotations

from importlib.resources import files

import numpy as np

from rafnn_cli.controllers.api import Controller, ControllerKernel, JointPositive, Positive, Table


class PdGains(Table, frozen=True, kw_only=True):
    """The gain file's keys besides ``controller`` and ``description`` (a bad value names the key)."""

    proportional: JointPositive  # K_p per joint [N m/rad]
    derivative: JointPositive  # K_d per joint [N m s/rad]
    output_limit: Positive = 300.0  # [N m] the controller's own output clamp


class PdController(Controller):
    name = "pd"
    label = "PD"
    summary = "a PD law (example plug-in)"
    gains_model = PdGains
    gain_sets = files(__package__) / "gains"
    search_spaces = files(__package__) / "search-spaces"

    def __init__(self, gains: PdGains) -> None:
        self.gains = gains

    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        from rafnn_pd._kernel import pd_step  # numba only when a run is built

        # a joint vector holds one number (every joint) or one per joint: sized for this robot here
        proportional = self.joint_vector("proportional", n_joints)
        derivative = self.joint_vector("derivative", n_joints)
        return ControllerKernel(
            step=pd_step,
            gains=np.array([*proportional, *derivative, self.gains.output_limit]),
            layout=np.array([n_joints], dtype=np.int64),
            initial_state=np.zeros(1),
            adaptation_names=(),
        )
