"""RAFNN's compiled kernels: the law (37), (34), (51) and its sampled and continuous forms.

The controller class, its gain tables and the packed layout live in :mod:`rafnn_cli.controllers.rafnn`
(the equations are in its docstring); this module holds only numba code, imported by
:meth:`RafnnController.kernel <rafnn_cli.controllers.rafnn.RafnnController.kernel>` (and the loop),
so reading and hashing gains never imports numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rafnn_cli.controllers.base import FAST
from rafnn_cli.controllers.rafnn import (
    G_ALPHA_RATE,
    G_BOUNDARY_MIN,
    G_CENTRE_BOUND,
    G_DEADZONE_LEAKAGE,
    G_DEADZONE_RATE,
    G_SLIDING_DECAY,
    G_SLIDING_GAIN_MAX,
    G_WEIGHT_LEAKAGE,
    G_WIDTH_MIN,
    G_Z2_GAIN_MAX,
    G_ZETA_DECAY,
    G_ZETA_INITIAL,
    INPUTS_MODEL,
    L_G_BETA_RATE,
    L_G_CENTRE_RATE,
    L_G_LAMBDA1,
    L_G_LAMBDA2,
    L_G_SCALARS,
    L_G_SCALE,
    L_G_WEIGHT_RATE,
    L_G_WIDTH_RATE,
    L_INPUTS,
    L_JOINTS,
    L_MODE,
    L_RULES,
    L_S_BETA,
    L_S_CENTRES,
    L_S_DEADZONE_LEFT,
    L_S_DEADZONE_RIGHT,
    L_S_ERRORS,
    L_S_INPUT,
    L_S_INVERSE_WIDTHS,
    L_S_OFFSETS,
    L_S_REGRESSORS,
    L_S_RULES,
    L_S_SCALARS,
    L_S_WEIGHTED_Z2,
    L_S_WEIGHTS,
    L_S_WIDTHS,
    STATE_ALPHA,
    STATE_S,
)
from rafnn_cli.controllers.signatures import PROJECT_SIGNATURE, RATE_SIGNATURE, STEP_SIGNATURE, njit_on_use


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def fnn_forward_at(
    values: np.ndarray,
    p: int,
    n_rules: int,
    s_at: int,
    centres_at: int,
    widths_at: int,
    rules_at: int,
    offsets_at: int,
    inverse_widths_at: int,
    regressors_at: int,
) -> tuple[float, float, float]:
    """Rule strengths (24)-(25) and the regressor of the W law (51), in one pass over m and b.

    Works in place on ``values`` (the controller state) at the given offsets, so the step
    creates no array views: inputs s (p,) at ``s_at``; centres m and widths b stored rule by
    rule (entry (i, k) at ``k * p + i``: a rule's p entries are contiguous). Writes, per entry, the scaled offset
    d_ik = (s_i - m_ik) / b_ik and 1 / b_ik, and per rule::

        delta_k     = exp(-sum_i d_ik^2)                                   (one exp per rule)
        regressor_k = delta_k - (Upsilon^T m)_k - (Gamma^T b)_k = delta_k (1 - 2 sum_i d_ik (m_ik / b_ik + d_ik))

    using the sparse derivatives (rule k depends only on m_ik, b_ik)::

        d delta_k / d m_ik = 2 delta_k d_ik / b_ik          (:func:`upsilon_entry`)
        d delta_k / d b_ik = 2 delta_k d_ik^2 / b_ik         (:func:`gamma_entry`)

    Returns (|m|^2, |b|^2, min b) for Omega0.
    """
    centre_norm2 = 0.0
    width_norm2 = 0.0
    width_min = math.inf
    for k in range(n_rules):
        exponent = 0.0
        correction = 0.0
        for i in range(p):
            entry = k * p + i
            centre = values[centres_at + entry]
            width = values[widths_at + entry]
            inverse_width = 1.0 / width
            offset = (values[s_at + i] - centre) * inverse_width
            exponent += offset * offset
            correction += offset * (centre * inverse_width + offset)
            values[offsets_at + entry] = offset
            values[inverse_widths_at + entry] = inverse_width
            centre_norm2 += centre * centre
            width_norm2 += width * width
            width_min = min(width_min, width)
        rule = math.exp(-exponent)
        values[rules_at + k] = rule
        values[regressors_at + k] = rule * (1.0 - 2.0 * correction)
    return centre_norm2, width_norm2, width_min


@njit(cache=True, error_model="numpy", fastmath=FAST)
def upsilon_entry(rule: float, offset: float, inverse_width: float) -> float:
    """d delta_k / d m_ik = 2 delta_k (s_i - m_ik) / b_ik^2 from d_ik and 1 / b_ik (Upsilon of (42))."""
    return 2.0 * rule * offset * inverse_width


@njit(cache=True, error_model="numpy", fastmath=FAST)
def gamma_entry(rule: float, offset: float, inverse_width: float) -> float:
    """d delta_k / d b_ik = 2 delta_k (s_i - m_ik)^2 / b_ik^3 (Gamma of (42))."""
    return 2.0 * rule * offset * offset * inverse_width


@njit(cache=True, error_model="numpy")
def fnn_layer(
    s: np.ndarray,
    centres: np.ndarray,
    widths: np.ndarray,
    out_rules: np.ndarray,
    out_d_centres: np.ndarray,
    out_d_widths: np.ndarray,
) -> None:
    """The step's FNN pass on separate arrays (for tests and inspection).

    ``s`` (p,), ``centres`` and ``widths`` (p, N); writes ``out_rules`` (N,) = delta and
    ``out_d_centres``, ``out_d_widths`` (p, N) = the non-zero entries of Upsilon and Gamma,
    through the same :func:`fnn_forward_at`, :func:`upsilon_entry` and :func:`gamma_entry`
    as the step.
    """
    p, n_rules = centres.shape
    size = p * n_rules
    values = np.empty(p + 4 * size + 2 * n_rules)
    values[:p] = s
    values[p : p + size] = centres.T.ravel()  # rule-major, as in the state
    values[p + size : p + 2 * size] = widths.T.ravel()
    offsets_at, inverse_at, rules_at = p + 2 * size, p + 3 * size, p + 4 * size
    fnn_forward_at(values, p, n_rules, 0, p, p + size, rules_at, offsets_at, inverse_at, rules_at + n_rules)
    for i in range(p):
        for k in range(n_rules):
            entry = k * p + i
            rule, offset, inverse = values[rules_at + k], values[offsets_at + entry], values[inverse_at + entry]
            out_d_centres[i, k] = upsilon_entry(rule, offset, inverse)
            out_d_widths[i, k] = gamma_entry(rule, offset, inverse)
    out_rules[:] = values[rules_at : rules_at + n_rules]


@njit(cache=True, error_model="numpy", fastmath=FAST)
def deadzone_compensation(tau_d: float, right: float, left: float) -> tuple[float, float]:
    """Eq. (34) for one joint: (u, eta) with u = tau_d + eta d_r + (1 - eta) d_l, eta = [tau_d >= 0]."""
    eta = 1.0 if tau_d >= 0.0 else 0.0
    return tau_d + eta * right + (1.0 - eta) * left, eta


@njit(inline="always", cache=True, error_model="numpy")
def bounded_centre(centre: float, bound: float) -> float:
    """robust: |m_ik| <= bound (bound 0 = off)."""
    return min(max(centre, -bound), bound) if bound > 0.0 else centre


@njit(inline="always", cache=True, error_model="numpy")
def floored_width(width: float, floor: float) -> float:
    """robust: b_ik >= floor (floor 0 = off)."""
    return max(width, floor) if floor > 0.0 else width


@njit(cache=True, error_model="numpy", fastmath=FAST)
def beta_shrink(sliding_gain: float, gain_max: float) -> float:
    """robust: the factor that projects beta onto {beta^T Omega0 <= gain_max} (1 when inside or off)."""
    return gain_max / sliding_gain if gain_max > 0.0 and sliding_gain > gain_max else 1.0


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def backstepping_errors(q, qd, q_ref, qd_ref, qdd_ref, gains, layout, sizes, state) -> float:  # pragma: no cover
    """(9)-(12): z1 = q_d - q, alpha1 = qd_d + lambda1 z1, z2 = alpha1 - qd, alpha1_dot; writes z1,
    z2 and the FNN inputs s into the state's scratch and returns |z2|^2."""
    n = sizes[0]
    g_lambda1 = layout[L_G_LAMBDA1]
    g_scale = layout[L_G_SCALE]
    x_s = layout[L_S_INPUT]  # scratch: s (p,)
    x_z1 = layout[L_S_ERRORS]  # scratch: z1, z2, alpha1, alpha1_dot (n each)
    x_z2 = x_z1 + n
    model_inputs = layout[L_MODE] == INPUTS_MODEL
    z2_norm2 = 0.0
    for j in range(n):
        lambda1 = gains[g_lambda1 + j]
        z1 = q_ref[j] - q[j]
        alpha1 = qd_ref[j] + lambda1 * z1
        z2 = alpha1 - qd[j]
        alpha1_dot = qdd_ref[j] + lambda1 * (qd_ref[j] - qd[j])
        state[x_z1 + j] = z1
        state[x_z2 + j] = z2
        z2_norm2 += z2 * z2
        if model_inputs:  # s = [q, qd, alpha1, alpha1_dot] / scale
            state[x_s + j] = q[j] / gains[g_scale + j]
            state[x_s + n + j] = qd[j] / gains[g_scale + n + j]
            state[x_s + 2 * n + j] = alpha1 / gains[g_scale + 2 * n + j]
            state[x_s + 3 * n + j] = alpha1_dot / gains[g_scale + 3 * n + j]
        else:  # s = [z1, z2] / scale
            state[x_s + j] = z1 / gains[g_scale + j]
            state[x_s + n + j] = z2 / gains[g_scale + n + j]
    return z2_norm2


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def weighted_errors(layout, sizes, state) -> float:  # pragma: no cover - compiled
    """(W z2)_k for every rule into the state's scratch; returns |W|^2 (Frobenius)."""
    n = sizes[0]
    x_weights = layout[L_S_WEIGHTS]  # W (N, n) row-major
    x_z2 = layout[L_S_ERRORS] + n
    x_wz2 = layout[L_S_WEIGHTED_Z2]
    weight_norm2 = 0.0
    for k in range(sizes[2]):
        acc = 0.0
        for j in range(n):
            w = state[x_weights + k * n + j]
            acc += w * state[x_z2 + j]
            weight_norm2 += w * w
        state[x_wz2 + k] = acc  # (W z2)_k
    return weight_norm2


ADAPTATION_BETA_AT = 9
"""Index in ``out_adaptation`` of beta_1 (beta_1..beta_4 follow): after the nine fixed values."""
ADAPTATION_DEADZONE_AT = ADAPTATION_BETA_AT + 4
"""Index in ``out_adaptation`` of the first dead-zone estimate (right per joint, then left)."""


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def torques_and_deadzone_steps(
    euler,
    scale,
    gains,
    layout,
    sizes,
    state,
    smc_factor,
    alpha_factor,
    z2_norm,
    out_rate,
    r,
    out_desired,
    out_commanded,
    out_adaptation,
) -> float:  # pragma: no cover - compiled
    """tau_d (37) with the capped switching gain (47)-(48), u (34), the dead-zone estimates used
    (logged) and their step of (51) into ``out_rate[r + i]``; returns |y_hat|^2."""  # fmt: skip
    n, _, n_rules = sizes
    g_lambda2 = layout[L_G_LAMBDA2]
    g_scalars = layout[L_G_SCALARS]
    x_weights = layout[L_S_WEIGHTS]
    x_right = layout[L_S_DEADZONE_RIGHT]
    x_left = layout[L_S_DEADZONE_LEFT]
    x_rules = layout[L_S_RULES]
    x_z1 = layout[L_S_ERRORS]
    x_z2 = x_z1 + n
    rate_d = gains[g_scalars + G_DEADZONE_RATE]
    leak_d = gains[g_scalars + G_DEADZONE_LEAKAGE] * z2_norm
    y_hat_norm2 = 0.0
    for j in range(n):
        z2 = state[x_z2 + j]
        y_hat = 0.0
        for k in range(n_rules):
            y_hat += state[x_weights + k * n + j] * state[x_rules + k]  # (27)
        y_hat_norm2 += y_hat * y_hat
        lambda2 = gains[g_lambda2 + j]
        switching = smc_factor + alpha_factor  # the gain (47)-(48) put on z2
        z2_gain_max = gains[g_scalars + G_Z2_GAIN_MAX + j]
        if z2_gain_max > 0.0:  # robust: K + switching gain <= the sampled loop's cap
            switching = min(switching, max(z2_gain_max - lambda2, 0.0))
        tau_d = y_hat + lambda2 * z2 + state[x_z1 + j] + z2 * switching  # (37)
        right = state[x_right + j]
        left = state[x_left + j]
        u, eta = deadzone_compensation(tau_d, right, left)  # (34)
        out_desired[j] = tau_d
        out_commanded[j] = u
        out_adaptation[ADAPTATION_DEADZONE_AT + j] = right  # the estimates used in this step
        out_adaptation[ADAPTATION_DEADZONE_AT + n + j] = left
        step_right = scale * rate_d * (eta * z2 - leak_d * right)  # (51), D_hat
        step_left = scale * rate_d * ((1.0 - eta) * z2 - leak_d * left)
        out_rate[r + x_right + j] = right + step_right if euler else step_right
        out_rate[r + x_left + j] = left + step_left if euler else step_left
    return y_hat_norm2


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def fnn_parameter_steps(euler, scale, gains, layout, sizes, state, out_rate, r):  # pragma: no cover - compiled
    """(51) for W (with the robust leakage), m and b into ``out_rate[r + i]``."""
    n, p, n_rules = sizes
    g_weight_rate = layout[L_G_WEIGHT_RATE]
    g_centre_rate = layout[L_G_CENTRE_RATE]
    g_width_rate = layout[L_G_WIDTH_RATE]
    x_weights = layout[L_S_WEIGHTS]
    x_centres = layout[L_S_CENTRES]
    x_widths = layout[L_S_WIDTHS]
    x_rules = layout[L_S_RULES]
    x_offsets = layout[L_S_OFFSETS]
    x_inverse_widths = layout[L_S_INVERSE_WIDTHS]
    x_regressors = layout[L_S_REGRESSORS]
    x_wz2 = layout[L_S_WEIGHTED_Z2]
    x_z2 = layout[L_S_ERRORS] + n
    sigma = gains[layout[L_G_SCALARS] + G_WEIGHT_LEAKAGE]
    for k in range(n_rules):
        regressor = state[x_regressors + k]  # delta_k - (Upsilon^T m)_k - (Gamma^T b)_k
        rate = scale * gains[g_weight_rate + k]
        for j in range(n):
            at = x_weights + k * n + j
            step_weight = rate * (regressor * state[x_z2 + j] - sigma * state[at])
            out_rate[r + at] = state[at] + step_weight if euler else step_weight
    for k in range(n_rules):
        rule = state[x_rules + k]
        weighted = state[x_wz2 + k]
        for i in range(p):
            entry = k * p + i
            offset, inverse = state[x_offsets + entry], state[x_inverse_widths + entry]
            centre_step = scale * gains[g_centre_rate + i] * upsilon_entry(rule, offset, inverse) * weighted
            width_step = scale * gains[g_width_rate + i] * gamma_entry(rule, offset, inverse) * weighted
            centre_at, width_at = x_centres + entry, x_widths + entry
            out_rate[r + centre_at] = state[centre_at] + centre_step if euler else centre_step
            out_rate[r + width_at] = state[width_at] + width_step if euler else width_step


# rafnn_law's parameters are nn_law's (controllers/_nn_kernels.py) with euler and t ahead: the
# calling convention of a law that both the sampled and the continuous form call. The two laws
# compute different things and a compiled function takes its arrays as parameters, so the list
# repeats, not the code.
@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def rafnn_law(
    euler,
    scale,
    t,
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
    """The law at the current state: tau_d (37), u (34), the logged values, and the rates of
    (51) for every integrated state entry i (W, m, b, beta, S, alpha, d_r, d_l: the state's
    first blocks), each evaluated at the current estimates.

    Continuous form (``euler`` False, ``scale`` 1): ``out_rate[rate_at + i]`` = d state_i / dt;
    the state is not changed. Sampled form (``euler`` True, ``scale`` dt, ``out_rate`` the state
    itself, ``rate_at`` 0): state_i + dt * rate_i, written in place after the last read of
    state_i, beta from its projected value; the step then applies the bounds. ``euler`` is a
    constant at both call sites (the law and its pieces are inlined), so the sampled step
    compiles to the same arithmetic, FMA contractions included, as when it held the law itself.
    ``sizes`` = (joints, FNN inputs, rules): :func:`layout_sizes`, or constants (the sampled
    step's compile-time copy for the default sizes, :data:`COMPILED_SIZES`).
    """
    # Offsets, not array views: a view per block costs more than the arithmetic of the step.
    g_beta_rate = layout[L_G_BETA_RATE]
    g_scalars = layout[L_G_SCALARS]
    x_beta = layout[L_S_BETA]
    x_scalars = layout[L_S_SCALARS]
    r = rate_at - layout[L_S_WEIGHTS]  # out_rate index of state entry i: r + i

    z2_norm2 = backstepping_errors(q, qd, q_ref, qd_ref, qdd_ref, gains, layout, sizes, state)  # (9)-(12)
    z2_norm = math.sqrt(z2_norm2)
    # (24)-(25), with the regressor of the W law that Upsilon, Gamma of (41)-(42) give
    centre_norm2, width_norm2, width_min = fnn_forward_at(
        state, sizes[1], sizes[2], layout[L_S_INPUT], layout[L_S_CENTRES], layout[L_S_WIDTHS],
        layout[L_S_RULES], layout[L_S_OFFSETS], layout[L_S_INVERSE_WIDTHS], layout[L_S_REGRESSORS],
    )  # fmt: skip
    weight_norm2 = weighted_errors(layout, sizes, state)

    # Omega0 = [1, |m|, |b|, |W|] (44), Frobenius norms; sliding gain beta^T Omega0
    centre_norm = math.sqrt(centre_norm2)
    width_norm = math.sqrt(width_norm2)
    weight_norm = math.sqrt(weight_norm2)
    beta0 = state[x_beta]
    beta1 = state[x_beta + 1]
    beta2 = state[x_beta + 2]
    beta3 = state[x_beta + 3]
    sliding_gain = beta0 + beta1 * centre_norm + beta2 * width_norm + beta3 * weight_norm
    gain_max = gains[g_scalars + G_SLIDING_GAIN_MAX]
    shrink = beta_shrink(sliding_gain, gain_max)
    if shrink != 1.0:
        # robust: projection of beta onto {beta^T Omega0 <= gain_max} (by scaling), before use
        beta0 *= shrink
        beta1 *= shrink
        beta2 *= shrink
        beta3 *= shrink
        sliding_gain = gain_max

    boundary_min = gains[g_scalars + G_BOUNDARY_MIN]
    sliding_s = max(state[x_scalars + STATE_S], boundary_min)
    zeta = max(gains[g_scalars + G_ZETA_INITIAL] * math.exp(-gains[g_scalars + G_ZETA_DECAY] * t), boundary_min)
    alpha = state[x_scalars + STATE_ALPHA]
    smc_factor = sliding_gain * sliding_gain / (z2_norm * sliding_gain + sliding_s)  # (47)
    alpha_factor = alpha / (z2_norm + zeta)  # (48)
    y_hat_norm2 = torques_and_deadzone_steps(
        euler, scale, gains, layout, sizes, state, smc_factor, alpha_factor, z2_norm, out_rate, r,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip

    fnn_parameter_steps(euler, scale, gains, layout, sizes, state, out_rate, r)  # (51) W, m, b
    beta_steps = (
        scale * gains[g_beta_rate] * z2_norm,
        scale * gains[g_beta_rate + 1] * z2_norm * centre_norm,
        scale * gains[g_beta_rate + 2] * z2_norm * width_norm,
        scale * gains[g_beta_rate + 3] * z2_norm * weight_norm,
    )
    beta_used = (beta0, beta1, beta2, beta3)
    for i in range(4):
        out_rate[r + x_beta + i] = beta_used[i] + beta_steps[i] if euler else beta_steps[i]
    sliding = state[x_scalars + STATE_S]
    sliding_step = scale * gains[g_scalars + G_SLIDING_DECAY] * sliding  # (46): S_dot = -k_S S
    alpha_step = scale * gains[g_scalars + G_ALPHA_RATE] * z2_norm2 / (z2_norm + zeta)  # (49)
    out_rate[r + x_scalars + STATE_S] = sliding - sliding_step if euler else -sliding_step
    out_rate[r + x_scalars + STATE_ALPHA] = alpha + alpha_step if euler else alpha_step

    out_adaptation[0] = weight_norm
    out_adaptation[1] = centre_norm
    out_adaptation[2] = width_norm
    out_adaptation[3] = width_min
    out_adaptation[4] = sliding_gain
    out_adaptation[5] = sliding_s
    out_adaptation[6] = alpha
    out_adaptation[7] = zeta
    out_adaptation[8] = math.sqrt(y_hat_norm2)
    for i in range(4):
        out_adaptation[ADAPTATION_BETA_AT + i] = beta_used[i]  # beta used in this step (after any projection)


@njit(inline="always", cache=True, error_model="numpy")
def bound_fnn_parameters(gains, layout, sizes, state) -> int:  # pragma: no cover - compiled
    """robust: the centre bound and the width floor on every m_ik, b_ik; 1 when a value changed."""
    g_scalars = layout[L_G_SCALARS]
    centre_bound = gains[g_scalars + G_CENTRE_BOUND]
    width_floor = gains[g_scalars + G_WIDTH_MIN]
    changed = 0
    # one path (no entries when both are off), not a branch around the loop: a branch would keep
    # a reference count of the arrays in every step
    size = sizes[1] * sizes[2] if centre_bound > 0.0 or width_floor > 0.0 else 0
    x_centres = layout[L_S_CENTRES]
    x_widths = layout[L_S_WIDTHS]
    for entry in range(size):
        centre = bounded_centre(state[x_centres + entry], centre_bound)
        width = floored_width(state[x_widths + entry], width_floor)
        if centre != state[x_centres + entry] or width != state[x_widths + entry]:
            changed = 1
        state[x_centres + entry] = centre
        state[x_widths + entry] = width
    return changed


COMPILED_SIZES = (3, 12, 5)
"""(joints, FNN inputs, rules) of the default gain set (3 joints, ``inputs = "model"``, 5 rules):
:func:`rafnn_step_compiled_sizes` is the sampled step with these as compile-time constants
(loops of known length, unrolled and vectorised)."""


@njit(inline="always", cache=True, error_model="numpy")
def layout_sizes(layout) -> tuple[int, int, int]:  # pragma: no cover - compiled
    """(joints, FNN inputs, rules) from the packed layout."""
    return layout[L_JOINTS], layout[L_INPUTS], layout[L_RULES]


@njit(inline="always", cache=True, error_model="numpy", fastmath=FAST)
def _sampled_step(
    t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, sizes, state, out_desired, out_commanded, out_adaptation
):  # fmt: skip  # pragma: no cover - compiled
    rafnn_law(
        True, dt, t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, sizes, state, state, 0,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    bound_fnn_parameters(gains, layout, sizes, state)


@njit_on_use(STEP_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def rafnn_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """Sampled form: the law with scale dt, one forward-Euler step of (51) from the projected
    beta, then the centre bound and width floor; any sizes (read from the layout)."""
    _sampled_step(
        t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, layout_sizes(layout), state,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    return 0


# Each entry point spells out the contract's parameters (STEP_SIGNATURE, RATE_SIGNATURE): numba
# compiles a kernel for a signature from its own parameter list, so the lists and the calls that
# pass them on repeat; what the entry points share is the law (_sampled_step, rafnn_law) they call.
@njit_on_use(STEP_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def rafnn_step_compiled_sizes(
    t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation
):  # pragma: no cover - compiled
    """:func:`rafnn_step` with the sizes :data:`COMPILED_SIZES` as constants, for a layout of
    these sizes only (:meth:`RafnnController.kernel` picks it only then; other sizes would index
    out of the arrays). No check here: a branch before the law keeps reference counts of the
    arrays in every step (29 atomic operations)."""
    _sampled_step(
        t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, COMPILED_SIZES, state,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    return 0


@njit_on_use(RATE_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def rafnn_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """Continuous form: the rates of (51) and the outputs at the current state."""
    rafnn_law(
        False, 1.0, t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, layout_sizes(layout), state, out_rate, 0,
        out_desired, out_commanded, out_adaptation,
    )  # fmt: skip
    return 0


@njit_on_use(PROJECT_SIGNATURE, cache=True, error_model="numpy", fastmath=FAST)
def rafnn_project(gains, layout, state):  # pragma: no cover - compiled
    """Continuous form's constraints after an accepted step: centre bound, width floor, then
    the projection of beta onto {beta^T Omega0 <= sliding_gain_max} from the new norms."""
    changed = bound_fnn_parameters(gains, layout, layout_sizes(layout), state)
    gain_max = gains[layout[L_G_SCALARS] + G_SLIDING_GAIN_MAX]
    if gain_max > 0.0:
        size = layout[L_INPUTS] * layout[L_RULES]
        centre_norm2 = 0.0
        width_norm2 = 0.0
        for entry in range(size):
            centre_norm2 += state[layout[L_S_CENTRES] + entry] ** 2
            width_norm2 += state[layout[L_S_WIDTHS] + entry] ** 2
        weight_norm2 = 0.0
        for i in range(layout[L_RULES] * layout[L_JOINTS]):
            weight_norm2 += state[layout[L_S_WEIGHTS] + i] ** 2
        x_beta = layout[L_S_BETA]
        sliding_gain = (
            state[x_beta]
            + state[x_beta + 1] * math.sqrt(centre_norm2)
            + state[x_beta + 2] * math.sqrt(width_norm2)
            + state[x_beta + 3] * math.sqrt(weight_norm2)
        )
        shrink = beta_shrink(sliding_gain, gain_max)
        if shrink != 1.0:
            for i in range(4):
                state[x_beta + i] *= shrink
            changed = 1
    return changed
