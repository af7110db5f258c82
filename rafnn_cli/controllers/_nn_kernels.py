"""NN's compiled kernels (numba): the law and its sampled and continuous forms.

The controller class and its gain tables live in :mod:`rafnn_cli.controllers.nn` (the
equations are in its docstring); its ``kernel()`` imports this module, so reading and hashing
gains never imports numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rafnn_cli.controllers._elementary import exp_strict
from rafnn_cli.controllers.base import FAST
from rafnn_cli.controllers.nn import (
    G_INV_WIDTH2,
    G_LEAKAGE,
    G_RATE,
    L_G_LAMBDA1,
    L_G_LAMBDA2,
    L_G_SCALARS,
    L_G_SCALE,
    L_JOINTS,
    L_NODES,
    L_S_ACTIVATION,
    L_S_CENTRES,
    L_S_INCREMENTS,
    L_S_INPUT,
    L_S_WEIGHTS,
)
from rafnn_cli.controllers.signatures import RATE_SIGNATURE, STEP_SIGNATURE, njit_on_use


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def rbf_activations_at(
    values: np.ndarray, m: int, n_nodes: int, z_at: int, centres_at: int, out_at: int, inv_width2: float
) -> float:
    """S_l(Z) = exp(-|Z - c_l|^2 / width^2) for every node into ``values[out_at:]``; returns sum S.

    Z (m,) at ``z_at``; centres (L, m) row-major at ``centres_at``. The exponents first, then
    the exponentials in a loop of their own, which vectorises
    (:func:`~rafnn_cli.controllers._elementary.exp_strict`: inline, IEEE-strict; not libm's).
    """
    for node in range(n_nodes):
        distance2 = 0.0
        row = centres_at + node * m
        for i in range(m):
            offset = values[z_at + i] - values[row + i]
            distance2 += offset * offset
        values[out_at + node] = -distance2 * inv_width2
    total = 0.0
    for node in range(n_nodes):
        activation = exp_strict(values[out_at + node])
        values[out_at + node] = activation
        total += activation
    return total


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def nn_inputs(q, qd, q_ref, qd_ref, qdd_ref, gains, layout, n, state, out_desired):  # pragma: no cover - compiled
    """Backstepping errors (9)-(12) of the ``n`` joints and the scaled network input Z into the
    state's scratch; ``out_desired`` gets K z2 + z1 (the network's W^T S is added after)."""
    m = 4 * n
    g_lambda1 = layout[L_G_LAMBDA1]
    g_lambda2 = layout[L_G_LAMBDA2]
    g_scale = layout[L_G_SCALE]
    x_z = layout[L_S_INPUT]  # scratch: Z (m,), then z2 (n,) after it
    x_z2 = x_z + m
    for j in range(n):
        lambda1 = gains[g_lambda1 + j]
        z1 = q_ref[j] - q[j]
        alpha1 = qd_ref[j] + lambda1 * z1
        alpha1_dot = qdd_ref[j] + lambda1 * (qd_ref[j] - qd[j])
        state[x_z2 + j] = alpha1 - qd[j]
        state[x_z + j] = q[j] / gains[g_scale + j]
        state[x_z + n + j] = qd[j] / gains[g_scale + n + j]
        state[x_z + 2 * n + j] = alpha1 / gains[g_scale + 2 * n + j]
        state[x_z + 3 * n + j] = alpha1_dot / gains[g_scale + 3 * n + j]
        out_desired[j] = gains[g_lambda2 + j] * state[x_z2 + j] + z1  # K z2 + z1; W^T S added below


# nn_law's parameters are those of rafnn_law (controllers/_rafnn_kernels.py): the calling convention
# of a law that both the sampled and the continuous form call. The two laws compute different things
# and a compiled function takes its arrays as parameters, so the list repeats, not the code.
@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def nn_law(
    scale,
    q,
    qd,
    q_ref,
    qd_ref,
    qdd_ref,
    gains,
    layout,
    sizes,
    state,
    out_rate,
    rate_at,
    out_desired,
    out_commanded,
    out_adaptation,
):  # pragma: no cover - compiled
    """The NN law at the current state: tau_d, u, the adaptation values, and the W law's
    ``scale`` * W_dot into ``out_rate[rate_at:]`` (entry (l, j) at ``l * n + j``). ``scale`` = dt
    gives the sampled step's Euler increment, 1 the derivative of the continuous form.
    ``sizes`` = (joints, nodes): :func:`layout_sizes`, or constants (:data:`COMPILED_SIZES`)."""
    n, n_nodes = sizes
    m = 4 * n
    g_scalars = layout[L_G_SCALARS]
    x_weights = layout[L_S_WEIGHTS]  # W (L, n) row-major
    x_centres = layout[L_S_CENTRES]  # c (L, m) row-major (fixed)
    x_z = layout[L_S_INPUT]  # scratch: Z (m,), then z2 (n,) after it
    x_act = layout[L_S_ACTIVATION]  # scratch: S(Z) (L,)
    x_z2 = x_z + m
    nn_inputs(q, qd, q_ref, qd_ref, qdd_ref, gains, layout, n, state, out_desired)
    activation_sum = rbf_activations_at(state, m, n_nodes, x_z, x_centres, x_act, gains[g_scalars + G_INV_WIDTH2])
    rate = scale * gains[g_scalars + G_RATE]
    sigma = gains[g_scalars + G_LEAKAGE]
    # One pass over W in its row-major order (node by node): W^T S accumulates in out_commanded,
    # |W|^2 and the W law's rates on the way. (Joint by joint, W's column is strided: gathers.)
    for j in range(n):
        out_commanded[j] = 0.0
    weight_norm2 = 0.0
    for node in range(n_nodes):
        activation = state[x_act + node]
        row = x_weights + node * n
        for j in range(n):
            weight = state[row + j]
            out_commanded[j] += weight * activation
            weight_norm2 += weight * weight
            out_rate[rate_at + node * n + j] = rate * (activation * state[x_z2 + j] - sigma * weight)
    output_norm2 = 0.0
    for j in range(n):
        output = out_commanded[j]
        output_norm2 += output * output
        out_desired[j] += output
        out_commanded[j] = out_desired[j]
    out_adaptation[0] = math.sqrt(weight_norm2)
    out_adaptation[1] = math.sqrt(output_norm2)
    out_adaptation[2] = activation_sum


COMPILED_SIZES = (3, 32)
"""(joints, nodes) of the default gain set: :func:`nn_step_compiled_sizes` is the sampled step
with these as compile-time constants (loops of known length, unrolled and vectorised)."""


@njit(inline="always", cache=True, error_model="numpy")
def layout_sizes(layout) -> tuple[int, int]:  # pragma: no cover - compiled
    """(joints, nodes) from the packed layout."""
    return layout[L_JOINTS], layout[L_NODES]


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def _sampled_step(
    dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, sizes, state, out_desired, out_commanded, out_adaptation
):  # pragma: no cover - compiled
    x_weights = layout[L_S_WEIGHTS]
    x_increments = layout[L_S_INCREMENTS]
    nn_law(
        dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, sizes, state, state, x_increments,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    for i in range(sizes[0] * sizes[1]):
        state[x_weights + i] = state[x_weights + i] + state[x_increments + i]


@njit_on_use(STEP_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def nn_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """Sampled form: the law with scale dt, then W += its increments (forward Euler); any
    sizes (read from the layout)."""
    _sampled_step(
        dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, layout_sizes(layout), state,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    return 0


# Each entry point spells out the contract's parameters (STEP_SIGNATURE, RATE_SIGNATURE): numba
# compiles a kernel for a signature from its own parameter list, so the lists and the calls that
# pass them on repeat; what the entry points share is the law (_sampled_step, nn_law) they call.
@njit_on_use(STEP_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def nn_step_compiled_sizes(
    t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation
):  # pragma: no cover - compiled
    """:func:`nn_step` with the sizes :data:`COMPILED_SIZES` as constants, for a layout of these
    sizes only (:meth:`NnController.kernel` picks it only then; other sizes would index out of
    the arrays). No check here: a branch before the law keeps reference counts in every step."""
    _sampled_step(
        dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, COMPILED_SIZES, state,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    return 0


@njit_on_use(RATE_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def nn_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """Continuous form: W_dot (the integrated state is W) and the outputs."""
    nn_law(
        1.0,
        q,
        qd,
        q_ref,
        qd_ref,
        qdd_ref,
        gains,
        layout,
        layout_sizes(layout),
        state,
        out_rate,
        0,
        out_desired,
        out_commanded,
        out_adaptation,
    )
    return 0
