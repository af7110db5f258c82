"""The numba signatures of the controller contract (:mod:`rafnn_cli.controllers.base` describes it).

Kept apart from ``base.py`` so that importing a controller plug-in and reading its gains does
not import numba; kernel modules and the loop import these.

:func:`njit_on_use` compiles a kernel for its one signature when a run first needs it
(:func:`ready`), not when its module is imported: numba's ``njit(signature)`` compiles at the
decorator, so importing the loop compiled (or loaded from the cache) every controller's sampled
and continuous kernels and both loops, whatever the command ran. The kernel is the same
(the same signature, flags and cache entry); only the moment changes.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable
from typing import Any

from numba import njit, types
from numba.core.dispatcher import Dispatcher
from numba.core.errors import NumbaExperimentalFeatureWarning

# The contract's steps and the plants are first-class functions by design: numba's notice that the
# feature is experimental, printed at each compile (its text starts with terminal colour codes), says
# nothing a user can act on.
warnings.filterwarnings(
    "ignore", message=".*First-class function type feature is experimental", category=NumbaExperimentalFeatureWarning
)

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

_PENDING: dict[int, tuple[Dispatcher, Any]] = {}  # id(dispatcher) -> (dispatcher, its signature), until ready
_COMPILING = threading.Lock()  # the batch's threads ask for the same kernels at once


def njit_on_use(signature: Any, **options: Any) -> Callable[[Callable[..., Any]], Dispatcher]:
    """``njit(signature, **options)``, compiled by :func:`ready` instead of at import."""

    def decorate(function: Callable[..., Any]) -> Dispatcher:
        dispatcher = njit(**options)(function)
        if isinstance(dispatcher, Dispatcher):  # not the plain function of NUMBA_DISABLE_JIT=1
            _PENDING[id(dispatcher)] = (dispatcher, signature)
        return dispatcher

    return decorate


def ready(dispatcher: Any) -> Any:
    """``dispatcher`` compiled for its signature (loaded from numba's cache when there) and closed
    to any other, as ``njit(signature)`` leaves it; a no-op for a kernel compiled already (a
    plug-in's, decorated with its signature)."""
    if id(dispatcher) not in _PENDING:
        return dispatcher
    with _COMPILING:  # a second thread waits here: called before it is closed, it would compile for its arguments
        pending = _PENDING.get(id(dispatcher))
        if pending is not None:
            kernel, signature = pending
            kernel.compile(signature)
            kernel.disable_compile()
            del _PENDING[id(dispatcher)]
    return dispatcher


def is_ready(dispatcher: Any) -> bool:
    """Whether ``dispatcher`` is compiled (not waiting for :func:`ready`)."""
    return id(dispatcher) not in _PENDING


@njit_on_use(PROJECT_SIGNATURE, cache=True)
def no_projection(gains, layout, state):  # pragma: no cover - compiled
    """The ``project`` of a law without constraints."""
    return 0
