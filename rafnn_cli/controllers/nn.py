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

from typing import Annotated

import numpy as np
from msgspec import Meta

from rafnn_cli._tables import Entries, NonNegative, Positive, Table
from rafnn_cli.controllers.base import (
    BacksteppingGains,
    Controller,
    ControllerKernel,
)

# layout (int64)
L_JOINTS, L_NODES, L_G_LAMBDA1, L_G_LAMBDA2, L_G_SCALE, L_G_SCALARS, L_S_WEIGHTS, L_S_CENTRES, L_S_INPUT = range(9)
L_S_ACTIVATION, L_S_INCREMENTS = 9, 10
LAYOUT_SIZE = 11
# scalar gains after L_G_SCALARS
G_INV_WIDTH2, G_RATE, G_LEAKAGE = range(3)

ADAPTATION_NAMES = ("weight_norm", "network_output_norm", "activation_sum")


class NetworkGains(Table, frozen=True, kw_only=True):
    """``[network]``: the RBF network."""

    nodes: Annotated[int, Meta(ge=1, le=4096)]  # L, number of RBF nodes
    # Z_i = raw_i / input_scale_i: one number, one per group (q, qd, alpha1, alpha1_dot) or 4 n
    input_scale: Annotated[tuple[Positive, ...], Entries(4, joints=True)]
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
        from rafnn_cli.controllers import _nn_kernels as kernels  # numba: only when a run is packed
        from rafnn_cli.controllers.signatures import no_projection

        g, rates = self.gains.network, self.gains.adaptation
        n, n_nodes, m = n_joints, g.nodes, 4 * n_joints
        sized = [
            self.joint_vector(key, n) for key in ("backstepping.lambda1", "backstepping.lambda2", "network.input_scale")
        ]
        gains = np.concatenate([*sized, [1.0 / g.width**2, rates.rate, rates.leakage]]).astype(np.float64)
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
        compiled = (n, n_nodes) == kernels.COMPILED_SIZES  # the step compiled for these sizes
        return ControllerKernel(
            step=kernels.nn_step_compiled_sizes if compiled else kernels.nn_step,
            gains=gains,
            layout=layout,
            initial_state=np.concatenate(blocks).astype(np.float64),
            adaptation_names=ADAPTATION_NAMES,
            rate=kernels.nn_rate,
            project=no_projection,
            n_integrated=n_nodes * n,  # W, the first block of the state
        )
