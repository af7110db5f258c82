"""The kernels' own exp: inline and vectorisable, IEEE-strict.

libm's ``exp`` is a call the compiler can neither inline nor vectorise: NN's 32 exponentials a
step were a sixth of its run. This is Cephes' ``exp`` (S. L. Moshier, *Methods and Programs for
Mathematical Functions*, 1989: a Cody-Waite reduction by ln 2 in two parts and a Padé form) in
plain arithmetic that numba inlines, so a loop over values vectorises. Within 2 ulp of libm's
(tests/test_elementary.py); it is not libm's bits, so a kernel moved onto it changes its
numbers in the last digits.

No fastmath, ever (reassociation would undo the reduction's split constant): callers
compiled with fastmath call :func:`exp_strict` (a compiled function of its own, IEEE-strict
wherever it is inlined, since LLVM keeps each instruction's flags) rather than inline
:func:`exp`. A sincos of the same kind for the plant was tried and measured slower than libm's
(its polynomial's latency, on the RK4 stages' dependency chain; docs/performance.md#where-the-time-goes).
"""

from __future__ import annotations

import math

from llvmlite import ir  # type: ignore[import-untyped]
from numba import config as numba_config
from numba import njit, types
from numba.extending import intrinsic

# --------------------------------------------------------------------------- helpers


@intrinsic
def _power_of_two_bits(typingctx, exponent):
    """2.0 ** exponent for an int64 exponent in [-1022, 1023] (a normal float), from its bits."""
    signature = types.float64(types.int64)

    def codegen(context, builder, sig, args):
        biased = builder.add(args[0], ir.Constant(ir.IntType(64), 1023))
        bits = builder.shl(biased, ir.Constant(ir.IntType(64), 52))
        return builder.bitcast(bits, ir.DoubleType())

    return signature, codegen


def _power_of_two_python(exponent: int) -> float:
    """The same as plain Python, for NUMBA_DISABLE_JIT=1 (an intrinsic compiles only)."""
    return math.ldexp(1.0, exponent)


_power_of_two = _power_of_two_python if numba_config.DISABLE_JIT else _power_of_two_bits


# --------------------------------------------------------------------------- exp

_LOG2E = 1.4426950408889634073599
_LN2_1 = 6.93145751953125e-1  # ln 2 in two parts (Cephes C1, C2)
_LN2_2 = 1.42860682030941723212e-6
EXP_UNDERFLOW = -708.3
"""Below this :func:`exp` is 0 (libm's values there are subnormal, < 2.5e-308)."""
EXP_OVERFLOW = 709.7
"""Above this :func:`exp` is inf (as libm's, whose overflow is at 709.78)."""


@njit(inline="always", cache=True, error_model="numpy")
def exp(x: float) -> float:
    """e ** x within 2 ulp of libm's for EXP_UNDERFLOW <= x <= EXP_OVERFLOW; 0 below (a
    subnormal flushed), inf above, NaN for NaN. Branch-free: a loop over values vectorises."""
    clamped = x if x > EXP_UNDERFLOW else EXP_UNDERFLOW  # a NaN goes to the bound: n stays finite
    clamped = clamped if clamped < EXP_OVERFLOW else EXP_OVERFLOW
    n = math.floor(clamped * _LOG2E + 0.5)
    r = (x - n * _LN2_1) - n * _LN2_2
    rr = r * r
    odd = r * ((1.26177193074810590878e-4 * rr + 3.02994407707441961300e-2) * rr + 9.99999999999999999910e-1)
    even = ((3.00198505138664455042e-6 * rr + 2.52448340349684104192e-3) * rr + 2.27265548208155028766e-1) * rr
    # 2 ** n in two normal factors: n runs from -1023 to 1024 between the bounds
    whole = int(n)
    half = whole >> 1
    fraction = 1.0 + 2.0 * (odd / (even + 2.00000000000000000009e0 - odd))
    value = fraction * _power_of_two(half) * _power_of_two(whole - half)
    value = 0.0 if x < EXP_UNDERFLOW else value
    return math.inf if x > EXP_OVERFLOW else value


@njit(cache=True, error_model="numpy", fastmath=False)
def exp_strict(x: float) -> float:  # pragma: no cover - compiled
    """:func:`exp` as a compiled function of its own, without fastmath, for kernels compiled
    with fastmath: LLVM inlines it into them (and vectorises their loops over it) keeping each
    instruction's flags, so its arithmetic stays IEEE-strict wherever it is compiled. Scalars
    only: an array passed to a call that numba does not inline is reference-counted per call.

    ``fastmath=False`` must be explicit: a compiled function that does not set it *inherits*
    the fastmath of the caller that first compiles it (numba's ``inherit_if_not_set``), and
    numba's cache keeps that copy for every later process, whoever calls it there."""
    return exp(x)
