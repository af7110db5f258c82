"""The numba signatures of the controller contract (:mod:`rafnn_cli.controllers.base` describes it).

Kept apart from ``base.py`` so that importing a controller plug-in and reading its gains does
not import numba; kernel modules and the loop import these.
"""

from __future__ import annotations

from numba import njit, types

_VECTOR = types.float64[::1]
STEP_SIGNATURE = types.int64(
    types.float64,  # t
    types.float64,  # dt
    _VECTOR,  # q
    _VECTOR,  # qd
    _VECTOR,  # q_ref
    _VECTOR,  # qd_ref
    _VECTOR,  # qdd_ref
    _VECTOR,  # gains
    types.int64[::1],  # layout
    _VECTOR,  # state
    _VECTOR,  # out_desired
    _VECTOR,  # out_commanded
    _VECTOR,  # out_adaptation
)
STEP_FUNCTION_TYPE = types.FunctionType(STEP_SIGNATURE)

RATE_SIGNATURE = types.int64(
    types.float64,  # t
    _VECTOR,  # q
    _VECTOR,  # qd
    _VECTOR,  # q_ref
    _VECTOR,  # qd_ref
    _VECTOR,  # qdd_ref
    _VECTOR,  # gains
    types.int64[::1],  # layout
    _VECTOR,  # state (read only in its integrated part; scratch may be written)
    _VECTOR,  # out_rate (n_integrated,)
    _VECTOR,  # out_desired
    _VECTOR,  # out_commanded
    _VECTOR,  # out_adaptation
)
RATE_FUNCTION_TYPE = types.FunctionType(RATE_SIGNATURE)
PROJECT_SIGNATURE = types.int64(_VECTOR, types.int64[::1], _VECTOR)  # gains, layout, state
PROJECT_FUNCTION_TYPE = types.FunctionType(PROJECT_SIGNATURE)


@njit(PROJECT_SIGNATURE, cache=True)
def no_projection(gains, layout, state):  # pragma: no cover - compiled
    """The ``project`` of a law without constraints."""
    return 0
