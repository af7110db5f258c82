"""The numba signatures of the controller contract (:mod:`rafnn_cli.controllers.base` describes it).

Kept apart from ``base.py`` so that importing a controller plug-in and reading its gains does
not import numba; kernel modules and the loop import these.
"""

from __future__ import annotations

from numba import njit, types

_VECTOR = types.float64[::1]
_MEASURED = (_VECTOR,) * 5  # q, qd, q_ref, qd_ref, qdd_ref
_PACKED = (_VECTOR, types.int64[::1])  # gains, layout
_OUTPUTS = (_VECTOR,) * 3  # out_desired, out_commanded, out_adaptation
STEP_SIGNATURE = types.int64(
    types.float64,  # t
    types.float64,  # dt
    *_MEASURED,
    *_PACKED,
    _VECTOR,  # state
    *_OUTPUTS,
)
STEP_FUNCTION_TYPE = types.FunctionType(STEP_SIGNATURE)

RATE_SIGNATURE = types.int64(
    types.float64,  # t
    *_MEASURED,
    *_PACKED,
    _VECTOR,  # state (read only in its integrated part; scratch may be written)
    _VECTOR,  # out_rate (n_integrated,)
    *_OUTPUTS,
)
RATE_FUNCTION_TYPE = types.FunctionType(RATE_SIGNATURE)
PROJECT_SIGNATURE = types.int64(*_PACKED, _VECTOR)  # gains, layout, state
PROJECT_FUNCTION_TYPE = types.FunctionType(PROJECT_SIGNATURE)


@njit(PROJECT_SIGNATURE, cache=True)
def no_projection(gains, layout, state):  # pragma: no cover - compiled
    """The ``project`` of a law without constraints."""
    return 0
