"""RAFNN: the paper's robust adaptive fuzzy-neural-network backstepping controller (section 3.1).

Backstepping errors (9)-(12)::

    z1 = q_d - q,   alpha1 = qd_d + lambda1 z1,   z2 = alpha1 - qd
    alpha1_dot = qdd_d + lambda1 (qd_d - qd)

Four-layer FNN (24)-(27) with p inputs s and N membership functions per input. Rule k uses
the k-th membership function of every input, so there are N rules, and the rule-layer weights
omega of (25) are 1::

    mu_ik   = exp(-(s_i - m_ik)^2 / b_ik^2)                      (24)
    delta_k = prod_i mu_ik = exp(-sum_i (s_i - m_ik)^2 / b_ik^2)   (25), one exp per rule
    y_hat   = W^T delta,   W in R^{N x n}                          (26)-(27), (33)

Control law (37) without the unknown analysis terms in D~, sliding term (47), adaptive term
(48) and the dead-zone compensator (34)::

    tau_d = y_hat + lambda2 z2 + z1 + tau_smc + tau_alpha
    tau_smc   = z2 (beta^T Omega0)^2 / (|z2| beta^T Omega0 + S),  Omega0 = [1, |m|, |b|, |W|]
    tau_alpha = z2 alpha / (|z2| + zeta),  zeta(t) = zeta0 exp(-k_zeta t)
    u_j = tau_d,j + eta_j d_r,j + (1 - eta_j) d_l,j,   eta_j = 1 if tau_d,j >= 0 else 0

Update laws (51); ``rafnn_law`` (in :mod:`rafnn_cli.controllers._rafnn_kernels`, with the
other compiled kernels) evaluates them (every rate at the current estimates), the
sampled step integrates them by forward Euler at the control period, the continuous form hands
them to the loop's ODE solver::

    W_dot     = k_W (delta - Upsilon^T m - Gamma^T b) z2^T
    m_dot     = k_m Upsilon W z2,    b_dot = k_b Gamma W z2
    beta_dot  = k_beta |z2| Omega0,  S_dot = -k_S S,  alpha_dot = k_alpha |z2|^2 / (|z2| + zeta)
    d_r,j_dot = k_D (eta_j z2_j - alpha_D d_r,j |z2|),  d_l,j_dot = k_D ((1 - eta_j) z2_j - alpha_D d_l,j |z2|)

Upsilon = d delta / d m and Gamma = d delta / d b are sparse: only rule k depends on m_ik, b_ik::

    d delta_k / d m_ik = delta_k 2 (s_i - m_ik) / b_ik^2
    d delta_k / d b_ik = delta_k 2 (s_i - m_ik)^2 / b_ik^3

Robust-adaptive modifications (``[robust]`` in the gain file, each 0 = off; docs/controllers.md
says what each does and why): a projection of beta that bounds the sliding gain beta^T Omega0,
a floor on the widths, a bound on the centres, sigma-leakage of W, a floor on the boundary
layers S and zeta, and a per-joint cap on the total z2 gain K_j + (47)-(48)'s gain (the sampled
loop's stability limit, ``rafnn sampled-limit``). The beta projection acts before beta is used;
the bounds after each Euler step (sampled) or after each accepted integration step (continuous,
``rafnn_project``, which also projects beta there).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from msgspec import Meta

from rafnn_cli._tables import Entries, NonNegative, Positive, Table
from rafnn_cli.controllers.base import (
    BacksteppingGains,
    Controller,
    ControllerKernel,
    JointNonNegative,
    JointVector,
)

INPUTS_ERRORS = 0  # s = [z1, z2] / scale: 2 n inputs
INPUTS_MODEL = 1  # s = [q, qd, alpha1, alpha1_dot] / scale: 4 n inputs, the arguments of y
INPUT_MODES = {"errors": INPUTS_ERRORS, "model": INPUTS_MODEL}
INPUTS_PER_JOINT = {"errors": 2, "model": 4}

# layout (int64): sizes, then offsets into gains and state
L_JOINTS, L_INPUTS, L_RULES, L_MODE = 0, 1, 2, 3
# gains offsets
(
    L_G_LAMBDA1,
    L_G_LAMBDA2,
    L_G_SCALE,
    L_G_WEIGHT_RATE,
    L_G_CENTRE_RATE,
    L_G_WIDTH_RATE,
    L_G_BETA_RATE,
    L_G_SCALARS,
) = range(4, 12)
# state offsets
(
    L_S_WEIGHTS,
    L_S_CENTRES,
    L_S_WIDTHS,
    L_S_BETA,
    L_S_SCALARS,
    L_S_DEADZONE_RIGHT,
    L_S_DEADZONE_LEFT,
    L_S_INPUT,
    L_S_RULES,
    L_S_OFFSETS,
    L_S_INVERSE_WIDTHS,
    L_S_REGRESSORS,
    L_S_WEIGHTED_Z2,
    L_S_ERRORS,
) = range(12, 26)
LAYOUT_SIZE = 26

# scalar gains, in order after L_G_SCALARS
(
    G_SLIDING_DECAY,  # k_S
    G_ALPHA_RATE,  # k_alpha
    G_ZETA_INITIAL,  # zeta(0)
    G_ZETA_DECAY,  # k_zeta
    G_DEADZONE_RATE,  # k_D
    G_DEADZONE_LEAKAGE,  # alpha_D
    G_SLIDING_GAIN_MAX,  # robust: bound on beta^T Omega0 (0 = off)
    G_WIDTH_MIN,  # robust: floor on b (0 = off)
    G_CENTRE_BOUND,  # robust: |m| <= bound (0 = off)
    G_WEIGHT_LEAKAGE,  # robust: sigma of W leakage (0 = off)
    G_BOUNDARY_MIN,  # robust: floor on S and zeta (0 = off)
    G_Z2_GAIN_MAX,  # robust: per-joint cap on the total z2 gain (n entries from here; 0 = off)
) = range(12)
N_FIXED_SCALAR_GAINS = G_Z2_GAIN_MAX  # the scalar gains before the n of the cap

# scalar state, in order after L_S_SCALARS
STATE_S, STATE_ALPHA = 0, 1
N_SCALAR_STATE = 2


ZEROS: tuple[float, ...] = (0.0,)  # a joint vector of zeros, for any number of joints


class FnnGains(Table, frozen=True, kw_only=True):
    """``[fnn]``: the four-layer FNN (24)-(27) and its initial membership functions."""

    inputs: Literal["errors", "model"]  # s = [z1, z2] or [q, qd, alpha1, alpha1_dot]
    rules: Annotated[int, Meta(ge=1, le=64)]  # N rules (= membership functions per input)
    # s_i = raw_i / input_scale_i, (p,): p = 2 n (errors) or 4 n (model); one number, one per
    # group ([z1, z2] or [q, qd, alpha1, alpha1_dot]) or p
    input_scale: Annotated[tuple[Positive, ...], Entries(per="inputs", counts=INPUTS_PER_JOINT, joints=True)]
    centres: Annotated[tuple[float, ...], Entries(per="rules")]  # initial m_ik = centres[k] (scaled units), (N,)
    widths: Annotated[tuple[Positive, ...], Entries(per="rules")]  # initial b_ik = widths[k] (scaled units), (N,)
    initial_weight: float = 0.0  # W(0) entries [N m]


class AdaptationGains(Table, frozen=True, kw_only=True):
    """``[adaptation]``: the update laws (51) and the switching terms (46)-(49)."""

    weight_rate: Annotated[tuple[NonNegative, ...], Entries(per="fnn.rules")]  # k_W per rule, (N,)
    centre_rate: JointNonNegative  # k_m per joint, applied to that joint's inputs
    width_rate: JointNonNegative  # k_b per joint, applied to that joint's inputs
    beta_rate: Annotated[tuple[NonNegative, ...], Entries(4)]  # k_beta
    beta_initial: Annotated[tuple[NonNegative, ...], Entries(4)]  # beta(0)
    sliding_initial: Positive  # S(0)
    sliding_decay: NonNegative  # k_S [1/s]
    alpha_initial: NonNegative = 0.0  # alpha(0)
    alpha_rate: NonNegative  # k_alpha
    zeta_initial: Positive  # zeta(0)
    zeta_decay: NonNegative  # k_zeta [1/s]: zeta(t) = zeta(0) exp(-k_zeta t)


class DeadzoneGains(Table, frozen=True, kw_only=True):
    """``[deadzone]``: the dead-zone compensator (34) and its estimates' law (51)."""

    rate: NonNegative  # k_D
    leakage: NonNegative  # alpha_D
    right_initial: JointVector = ZEROS  # d_r(0) per joint [N m]
    left_initial: JointVector = ZEROS  # d_l(0) per joint [N m]


class RobustGains(Table, frozen=True, kw_only=True):
    """``[robust]``: the robust-adaptive modifications, each 0 = off (docs/controllers.md)."""

    sliding_gain_max: NonNegative  # bound on beta^T Omega0
    width_min: NonNegative  # floor on every b_ik
    centre_bound: NonNegative  # |m_ik| <= centre_bound
    weight_leakage: NonNegative  # sigma in W_dot = k_W (... - sigma W)
    boundary_min: NonNegative  # floor on S and zeta in (47)-(48)
    z2_gain_max: JointNonNegative = ZEROS  # per-joint cap on K + the (47)-(48) gain


class RafnnGains(Table, frozen=True, kw_only=True):
    """A validated RAFNN gain set, one table per part of the law; ``data/gains/rafnn/default.toml``
    gives each key's source."""

    backstepping: BacksteppingGains
    fnn: FnnGains
    adaptation: AdaptationGains
    deadzone: DeadzoneGains
    robust: RobustGains

    def n_inputs(self, n_joints: int) -> int:
        """p, the FNN's inputs for an ``n_joints`` robot: 2 n or 4 n."""
        return INPUTS_PER_JOINT[self.fnn.inputs] * n_joints

    @property
    def n_rules(self) -> int:
        return len(self.fnn.centres)


ADAPTATION_NAMES_FIXED = (
    "weight_norm",  # |W| (Frobenius)
    "centre_norm",  # |m|
    "width_norm",  # |b|
    "width_min",  # min b_ik
    "sliding_gain",  # beta^T Omega0
    "S",  # S (after any boundary floor)
    "alpha",  # alpha
    "zeta",  # zeta(t) (after any boundary floor)
    "fnn_output_norm",  # |y_hat|
    "beta_1",  # beta_1..beta_4 of (51), used in the step (after any projection)
    "beta_2",
    "beta_3",
    "beta_4",
)


def _pack(blocks: list[np.ndarray]) -> tuple[np.ndarray, list[int]]:
    """Concatenate 1-D blocks; return the vector and each block's offset."""
    offsets = []
    position = 0
    for block in blocks:
        offsets.append(position)
        position += block.size
    return np.concatenate([b.ravel() for b in blocks]).astype(np.float64), offsets


class RafnnController(Controller):
    name = "rafnn"
    label = "RAFNN"
    summary = "the paper's robust adaptive FNN backstepping controller with dead-zone compensation (eqs. 9-51)"

    gains_model = RafnnGains

    def __init__(self, gains: RafnnGains) -> None:
        self.gains = gains

    def adaptation_names(self, n_joints: int) -> tuple[str, ...]:
        return (
            *ADAPTATION_NAMES_FIXED,
            *(f"deadzone_right_{j + 1}" for j in range(n_joints)),
            *(f"deadzone_left_{j + 1}" for j in range(n_joints)),
        )

    def packed_gains(self, n_joints: int) -> tuple[np.ndarray, list[int]]:
        """The gains vector (lambda1, lambda2, input scales, rates, the scalar gains) for an
        ``n_joints`` robot and each block's offset."""
        g = self.gains
        rates, dead, robust = g.adaptation, g.deadzone, g.robust
        input_joint = np.arange(g.n_inputs(n_joints)) % n_joints  # input i = (group, joint i mod n)
        scalars = np.zeros(N_FIXED_SCALAR_GAINS + n_joints)
        scalars[G_SLIDING_DECAY] = rates.sliding_decay
        scalars[G_ALPHA_RATE] = rates.alpha_rate
        scalars[G_ZETA_INITIAL] = rates.zeta_initial
        scalars[G_ZETA_DECAY] = rates.zeta_decay
        scalars[G_DEADZONE_RATE] = dead.rate
        scalars[G_DEADZONE_LEAKAGE] = dead.leakage
        scalars[G_SLIDING_GAIN_MAX] = robust.sliding_gain_max
        scalars[G_WIDTH_MIN] = robust.width_min
        scalars[G_CENTRE_BOUND] = robust.centre_bound
        scalars[G_WEIGHT_LEAKAGE] = robust.weight_leakage
        scalars[G_BOUNDARY_MIN] = robust.boundary_min
        scalars[G_Z2_GAIN_MAX : G_Z2_GAIN_MAX + n_joints] = self.joint_vector("robust.z2_gain_max", n_joints)
        return _pack(
            [
                self.joint_vector("backstepping.lambda1", n_joints),
                self.joint_vector("backstepping.lambda2", n_joints),
                self.joint_vector("fnn.input_scale", n_joints),
                np.asarray(rates.weight_rate),
                self.joint_vector("adaptation.centre_rate", n_joints)[input_joint],
                self.joint_vector("adaptation.width_rate", n_joints)[input_joint],
                np.asarray(rates.beta_rate),
                scalars,
            ]
        )

    def initial_state(self, n_joints: int) -> tuple[np.ndarray, list[int]]:
        """The state vector (the integrated estimates W, m, b, beta, S, alpha, D_hat, then the
        step's scratch) for an ``n_joints`` robot and each block's offset."""
        g = self.gains
        fnn, rates = g.fnn, g.adaptation
        n, p, n_rules = n_joints, g.n_inputs(n_joints), g.n_rules
        scalar_state = np.zeros(N_SCALAR_STATE)
        scalar_state[STATE_S] = rates.sliding_initial
        scalar_state[STATE_ALPHA] = rates.alpha_initial
        return _pack(
            [
                np.full((n_rules, n), fnn.initial_weight),
                np.repeat(np.asarray(fnn.centres), p),  # m, rule-major: rule k's p entries together
                np.repeat(np.asarray(fnn.widths), p),
                np.asarray(rates.beta_initial),
                scalar_state,
                self.joint_vector("deadzone.right_initial", n),
                self.joint_vector("deadzone.left_initial", n),
                np.zeros(p),  # scratch: s
                np.zeros(n_rules),  # scratch: delta
                np.zeros(n_rules * p),  # scratch: scaled offsets d_ik, rule-major
                np.zeros(n_rules * p),  # scratch: inverse widths 1 / b_ik, rule-major
                np.zeros(n_rules),  # scratch: regressors of the W law
                np.zeros(n_rules),  # scratch: W z2
                np.zeros(4 * n),  # scratch: z1, z2, alpha1, alpha1_dot
            ]
        )

    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        """Pack for the loop; RAFNN's initial state is deterministic (``seed`` is unused)."""
        from rafnn_cli.controllers import _rafnn_kernels as kernels  # numba: only when a run is packed

        g = self.gains
        n, p, n_rules = n_joints, g.n_inputs(n_joints), g.n_rules
        gains, gain_offsets = self.packed_gains(n)
        state, state_offsets = self.initial_state(n)
        n_integrated = n_rules * n + 2 * n_rules * p + 4 + N_SCALAR_STATE + 2 * n  # W, m, b, beta, S, alpha, D_hat
        layout = np.array([n, p, n_rules, INPUT_MODES[g.fnn.inputs], *gain_offsets, *state_offsets], dtype=np.int64)
        assert layout.size == LAYOUT_SIZE and state_offsets[7] == n_integrated  # scratch after the integrated part
        # where the kernels write beta_1 and the first dead-zone estimate
        assert ADAPTATION_NAMES_FIXED.index("beta_1") == kernels.ADAPTATION_BETA_AT
        assert len(ADAPTATION_NAMES_FIXED) == kernels.ADAPTATION_DEADZONE_AT
        compiled = (n, p, n_rules) == kernels.COMPILED_SIZES  # the step compiled for these sizes
        return ControllerKernel(
            step=kernels.rafnn_step_compiled_sizes if compiled else kernels.rafnn_step,
            gains=gains,
            layout=layout,
            initial_state=state,
            adaptation_names=self.adaptation_names(n),
            rate=kernels.rafnn_rate,
            project=kernels.rafnn_project,
            n_integrated=n_integrated,
        )
