"""The PD step kernel, compiled with rafnn's step signature (cached on disk like the built-ins)."""

from __future__ import annotations

from numba import njit

from rafnn_cli.controllers.api import STEP_SIGNATURE


@njit(STEP_SIGNATURE, cache=True)
def pd_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    n = layout[0]
    limit = gains[2 * n]
    for j in range(n):
        desired = gains[j] * (q_ref[j] - q[j]) + gains[n + j] * (qd_ref[j] - qd[j])
        out_desired[j] = desired
        out_commanded[j] = min(max(desired, -limit), limit)
    return 0
