"""NN: RBF neural-network adaptive backstepping controller, a documented *reconstruction*.

It stands in for the paper's comparator, ref. [26] (Wu, Huang, Li, Liu, Neurocomputing 323,
2019), whose full text is not at hand. It follows that work's lineage with the standard
RBF-NN adaptive law of Ge, Lee & Harris (1998): backstepping with an RBF network that learns
the lumped unknown dynamics, and a sigma-modified weight update::

    z1 = q_d - q,  alpha1 = qd_d + lambda1 z1,  z2 = alpha1 - qd      (same as RAFNN, (9)-(12))
    Z = [q, qd, alpha1, alpha1_dot] / scale                          (4 n inputs)
    S_l(Z) = exp(-|Z - c_l|^2 / width^2),   l = 1..L                 (Gaussian RBF nodes)
    tau_d = W^T S(Z) + K z2 + z1,   u = tau_d                        (no dead-zone compensation)
    W_dot = Gamma (S(Z) z2^T - sigma W)                              (sampled: forward Euler at dt)

The node centres c_l are drawn uniformly from [-spread, spread]^(4n) with the ``seed`` given
to :meth:`NnController.kernel`; node count, spread, width, Gamma and sigma are gain-file values
(``data/gains/nn/default.toml``). lambda1 and K are RAFNN's, for a fair comparison.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from msgspec import Meta
from numba import njit

from rafnn_cli._tables import Entries, NonNegative, Positive, Table
from rafnn_cli.controllers.base import (
    FAST,
    N_JOINTS,
    RATE_SIGNATURE,
    STEP_SIGNATURE,
    BacksteppingGains,
    Controller,
    ControllerKernel,
    no_projection,
)

# layout (int64)
L_JOINTS, L_NODES, L_G_LAMBDA1, L_G_LAMBDA2, L_G_SCALE, L_G_SCALARS, L_S_WEIGHTS, L_S_CENTRES, L_S_INPUT = range(9)
L_S_ACTIVATION, L_S_INCREMENTS = 9, 10
LAYOUT_SIZE = 11
# scalar gains after L_G_SCALARS
G_INV_WIDTH2, G_RATE, G_LEAKAGE = range(3)

ADAPTATION_NAMES = ("weight_norm", "network_output_norm", "activation_sum")


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def rbf_activations_at(
    values: np.ndarray, m: int, n_nodes: int, z_at: int, centres_at: int, out_at: int, inv_width2: float
) -> float:
    """S_l(Z) = exp(-|Z - c_l|^2 / width^2) for every node into ``values[out_at:]``; returns sum S.

    Z (m,) at ``z_at``; centres (L, m) row-major at ``centres_at``.
    """
    total = 0.0
    for node in range(n_nodes):
        distance2 = 0.0
        row = centres_at + node * m
        for i in range(m):
            offset = values[z_at + i] - values[row + i]
            distance2 += offset * offset
        activation = math.exp(-distance2 * inv_width2)
        values[out_at + node] = activation
        total += activation
    return total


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
    state,
    out_rate,
    rate_at,
    out_desired,
    out_commanded,
    out_adaptation,
):  # pragma: no cover - compiled
    """The NN law at the current state: tau_d, u, the adaptation values, and the W law's
    ``scale`` * W_dot into ``out_rate[rate_at:]`` (entry (l, j) at ``l * n + j``). ``scale`` = dt
    gives the sampled step's Euler increment, 1 the derivative of the continuous form."""
    n = layout[L_JOINTS]
    n_nodes = layout[L_NODES]
    m = 4 * n
    g_lambda1 = layout[L_G_LAMBDA1]
    g_lambda2 = layout[L_G_LAMBDA2]
    g_scale = layout[L_G_SCALE]
    g_scalars = layout[L_G_SCALARS]
    x_weights = layout[L_S_WEIGHTS]  # W (L, n) row-major
    x_centres = layout[L_S_CENTRES]  # c (L, m) row-major (fixed)
    x_z = layout[L_S_INPUT]  # scratch: Z (m,), then z2 (n,) after it
    x_act = layout[L_S_ACTIVATION]  # scratch: S(Z) (L,)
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
    activation_sum = rbf_activations_at(state, m, n_nodes, x_z, x_centres, x_act, gains[g_scalars + G_INV_WIDTH2])
    rate = scale * gains[g_scalars + G_RATE]
    sigma = gains[g_scalars + G_LEAKAGE]
    output_norm2 = 0.0
    weight_norm2 = 0.0
    for j in range(n):
        output = 0.0
        for node in range(n_nodes):
            output += state[x_weights + node * n + j] * state[x_act + node]
        output_norm2 += output * output
        out_desired[j] += output
        out_commanded[j] = out_desired[j]
        z2 = state[x_z2 + j]
        for node in range(n_nodes):
            weight = state[x_weights + node * n + j]
            weight_norm2 += weight * weight
            out_rate[rate_at + node * n + j] = rate * (state[x_act + node] * z2 - sigma * weight)
    out_adaptation[0] = math.sqrt(weight_norm2)
    out_adaptation[1] = math.sqrt(output_norm2)
    out_adaptation[2] = activation_sum


@njit(STEP_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def nn_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """Sampled form: the law with scale dt, then W += its increments (forward Euler)."""
    x_weights = layout[L_S_WEIGHTS]
    x_increments = layout[L_S_INCREMENTS]
    size = layout[L_NODES] * layout[L_JOINTS]
    nn_law(
        dt,
        q,
        qd,
        q_ref,
        qd_ref,
        qdd_ref,
        gains,
        layout,
        state,
        state,
        x_increments,
        out_desired,
        out_commanded,
        out_adaptation,
    )
    for i in range(size):
        state[x_weights + i] = state[x_weights + i] + state[x_increments + i]
    return 0


@njit(RATE_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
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
        state,
        out_rate,
        0,
        out_desired,
        out_commanded,
        out_adaptation,
    )
    return 0


class NetworkGains(Table, frozen=True, kw_only=True):
    """``[network]``: the RBF network."""

    nodes: Annotated[int, Meta(ge=1, le=4096)]  # L, number of RBF nodes
    input_scale: Annotated[tuple[Positive, ...], Entries(4 * N_JOINTS)]  # Z_i = raw_i / input_scale_i, (4 n,)
    centre_spread: NonNegative  # centres uniform in [-spread, spread]^(4 n) (scaled units), from the seed
    width: Positive  # RBF width (scaled units)
    initial_weight: float = 0.0  # W(0) entries [N m]


class NnAdaptationGains(Table, frozen=True, kw_only=True):
    """``[adaptation]``: W_dot = Gamma (S(Z) z2^T - sigma W)."""

    rate: NonNegative  # Gamma
    leakage: NonNegative  # sigma


class NnGains(Table, frozen=True, kw_only=True):
    """A validated NN gain set; ``data/gains/nn/default.toml`` documents each key."""

    backstepping: BacksteppingGains  # RAFNN's lambda1 and K, for a fair comparison
    network: NetworkGains
    adaptation: NnAdaptationGains


class NnController(Controller):
    name = "nn"
    label = "NN"
    summary = "RBF-NN adaptive backstepping with sigma-modification (reconstruction standing in for ref. [26])"

    gains_model = NnGains

    def __init__(self, gains: NnGains) -> None:
        self.gains = gains

    def centres(self, n_joints: int, seed: int) -> np.ndarray:
        """The node centres (L, 4 n) drawn from ``seed`` (scaled units)."""
        g = self.gains.network
        rng = np.random.default_rng(seed)
        return rng.uniform(-g.centre_spread, g.centre_spread, (g.nodes, 4 * n_joints))

    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        g, back, rates = self.gains.network, self.gains.backstepping, self.gains.adaptation
        if n_joints != N_JOINTS:
            raise ValueError(f"NN gains are for {N_JOINTS} joints, not {n_joints}")
        n, n_nodes, m = n_joints, g.nodes, 4 * n_joints
        gains = np.concatenate(
            [back.lambda1, back.lambda2, g.input_scale, [1.0 / g.width**2, rates.rate, rates.leakage]]
        ).astype(np.float64)
        blocks = [
            np.full(n_nodes * n, g.initial_weight),
            self.centres(n, seed).ravel(),
            np.zeros(m + n),
            np.zeros(n_nodes),
            np.zeros(n_nodes * n),  # scratch: the sampled step's increments of W
        ]
        state_offsets = np.cumsum([0, *(b.size for b in blocks[:-1])])
        layout = np.array([n, n_nodes, 0, n, 2 * n, 2 * n + m, *state_offsets], dtype=np.int64)
        assert layout.size == LAYOUT_SIZE
        return ControllerKernel(
            step=nn_step,
            gains=gains,
            layout=layout,
            initial_state=np.concatenate(blocks).astype(np.float64),
            adaptation_names=ADAPTATION_NAMES,
            rate=nn_rate,
            project=no_projection,
            n_integrated=n_nodes * n,  # W, the first block of the state
        )
