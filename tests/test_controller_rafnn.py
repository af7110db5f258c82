"""RAFNN controller: FNN derivatives, one update step by hand, dead-zone compensator, closed loop."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.config import load_case
from rafnn_cli.controllers import _rafnn_kernels as rafnn_kernels
from rafnn_cli.controllers import rafnn
from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.controllers.rafnn import RafnnController
from rafnn_cli.errors import InputError
from rafnn_cli.sim.loop import run_closed_loop

GAINS = Path(__file__).resolve().parents[1] / "data" / "gains" / "rafnn"


def load_table(name: str) -> dict:
    with (GAINS / f"{name}.toml").open("rb") as handle:
        return tomllib.load(handle)


def controller(name: str = "default") -> RafnnController:
    return RafnnController.from_gains(load_table(name), f"{name}.toml")


# ---------------------------------------------------------------- FNN layer


def test_upsilon_and_gamma_match_finite_differences() -> None:
    rng = np.random.default_rng(3)
    p, n_rules = 4, 3
    s = rng.uniform(-1, 1, p)
    centres = rng.uniform(-1, 1, (p, n_rules))
    widths = rng.uniform(0.5, 1.5, (p, n_rules))
    rules, d_centres, d_widths = np.empty(n_rules), np.empty((p, n_rules)), np.empty((p, n_rules))
    rafnn_kernels.fnn_layer(s, centres, widths, rules, d_centres, d_widths)
    expected_rules = np.exp(-(((s[:, None] - centres) / widths) ** 2).sum(axis=0))
    np.testing.assert_allclose(rules, expected_rules, rtol=1e-14)

    h = 1e-6
    scratch = (np.empty(n_rules), np.empty((p, n_rules)), np.empty((p, n_rules)))
    for i in range(p):
        for k in range(n_rules):
            for which, analytic in ((centres, d_centres), (widths, d_widths)):
                plus, minus = which.copy(), which.copy()
                plus[i, k] += h
                minus[i, k] -= h
                args = (plus, widths) if which is centres else (centres, plus)
                rafnn_kernels.fnn_layer(s, *args, *scratch)
                up = scratch[0].copy()
                args = (minus, widths) if which is centres else (centres, minus)
                rafnn_kernels.fnn_layer(s, *args, *scratch)
                numeric = (up - scratch[0]) / (2 * h)
                # only rule k depends on the (i, k) parameter: Upsilon, Gamma are block-sparse
                expected = np.zeros(n_rules)
                expected[k] = analytic[i, k]
                np.testing.assert_allclose(numeric, expected, atol=1e-8)


# ---------------------------------------------------------------- dead zone (34)


@pytest.mark.parametrize(
    ("tau_d", "expected_u", "expected_eta"),
    [(5.0, 5.0 + 2.5, 1.0), (0.0, 2.5, 1.0), (-5.0, -5.0 - 4.0, 0.0), (-1e-12, -1e-12 - 4.0, 0.0)],
)
def test_deadzone_compensator(tau_d: float, expected_u: float, expected_eta: float) -> None:
    u, eta = rafnn_kernels.deadzone_compensation(tau_d, 2.5, -4.0)
    assert eta == expected_eta
    assert u == pytest.approx(expected_u, abs=1e-15)


# ---------------------------------------------------------------- one update step by hand


# the FNN's input scales per input mode: a different scale per group of n inputs, so that an
# input in the wrong slot or scaled by another group's scale shows
TINY_SCALES = {"errors": [0.1] * 3 + [1.0] * 3, "model": [0.5] * 3 + [1.0] * 3 + [1.5] * 3 + [4.0] * 3}


def tiny_table(inputs: str = "errors") -> dict:
    table = copy.deepcopy(load_table("default"))
    table["fnn"].update(
        inputs=inputs,
        rules=2,
        input_scale=TINY_SCALES[inputs],
        centres=[-0.5, 0.5],
        widths=[1.0, 1.5],
        initial_weight=0.3,
    )
    table["adaptation"].update(weight_rate=[60.0, 30.0], alpha_initial=0.2, sliding_initial=1.7)  # S(0) != 1
    table["deadzone"].update(right_initial=[1.0, 2.0, 3.0], left_initial=[-1.0, -2.0, -3.0])
    for key in table["robust"]:
        table["robust"][key] = 0.0
    return table


@pytest.mark.parametrize("inputs", ["errors", "model"])
def test_one_step_equals_the_euler_formulas(inputs: str) -> None:
    table = tiny_table(inputs)
    # distinct per-term rates and initial values: a term's update with another term's constant shows
    table["adaptation"].update(beta_rate=[0.001, 0.002, 0.004, 0.008], beta_initial=[1.0, 0.5, 0.25, 0.125])
    ctrl = RafnnController.from_gains(table, "tiny")
    g = ctrl.gains
    dt, t = 1e-3, 0.25
    kernel = ctrl.kernel(3, dt, 0)
    session = ControllerSession(kernel, 3, dt)
    q, qd = np.array([0.1, -0.2, 0.05]), np.array([0.3, 0.1, -0.4])
    q_ref, qd_ref, qdd_ref = np.array([0.12, -0.1, 0.0]), np.array([0.5, 0.0, -0.2]), np.array([1.0, -2.0, 0.5])
    tau_d, u, adaptation = session.step(t, q, qd, q_ref, qd_ref, qdd_ref)

    # independent numpy evaluation of (9)-(12), (24)-(27), (34), (37), (47)-(49), (51)
    lam1, lam2 = np.array(g.backstepping.lambda1), np.array(g.backstepping.lambda2)
    z1 = q_ref - q
    z2 = qd_ref + lam1 * z1 - qd
    alpha1 = qd_ref + lam1 * z1
    alpha1_dot = qdd_ref + lam1 * (qd_ref - qd)
    raw = [z1, z2] if inputs == "errors" else [q, qd, alpha1, alpha1_dot]  # (24): s, 2 n or 4 n inputs
    s = np.concatenate(raw) / np.array(g.fnn.input_scale)
    p, n_rules = len(s), 2
    m = np.tile(g.fnn.centres, (p, 1))
    b = np.tile(g.fnn.widths, (p, 1))
    w = np.full((n_rules, 3), 0.3)
    delta = np.exp(-(((s[:, None] - m) / b) ** 2).sum(axis=0))
    upsilon = delta * 2 * (s[:, None] - m) / b**2
    gamma = delta * 2 * (s[:, None] - m) ** 2 / b**3
    omega0 = np.array([1.0, np.linalg.norm(m), np.linalg.norm(b), np.linalg.norm(w)])
    beta = np.array(g.adaptation.beta_initial)
    gain = beta @ omega0
    nz2 = np.linalg.norm(z2)
    zeta = g.adaptation.zeta_initial * math.exp(-g.adaptation.zeta_decay * t)
    tau_expected = (
        w.T @ delta
        + lam2 * z2
        + z1
        + z2 * gain**2 / (nz2 * gain + g.adaptation.sliding_initial)
        + z2 * 0.2 / (nz2 + zeta)
    )
    np.testing.assert_allclose(tau_d, tau_expected, rtol=1e-12)
    d_r, d_l = np.array(g.deadzone.right_initial), np.array(g.deadzone.left_initial)
    eta = (tau_expected >= 0).astype(float)
    np.testing.assert_allclose(u, tau_expected + eta * d_r + (1 - eta) * d_l, rtol=1e-12)

    joint_of_input = np.arange(p) % 3
    k_m = np.array(g.adaptation.centre_rate)[joint_of_input][:, None]
    k_b = np.array(g.adaptation.width_rate)[joint_of_input][:, None]
    regressor = delta - (upsilon * m).sum(axis=0) - (gamma * b).sum(axis=0)
    w_next = w + dt * np.array(g.adaptation.weight_rate)[:, None] * np.outer(regressor, z2)
    m_next = m + dt * k_m * upsilon * (w @ z2)
    b_next = b + dt * k_b * gamma * (w @ z2)
    beta_next = beta + dt * np.array(g.adaptation.beta_rate) * nz2 * omega0
    d_r_next = d_r + dt * g.deadzone.rate * (eta * z2 - g.deadzone.leakage * d_r * nz2)
    d_l_next = d_l + dt * g.deadzone.rate * ((1 - eta) * z2 - g.deadzone.leakage * d_l * nz2)

    lay, st = kernel.layout, session.state

    def block(at: int, size: int) -> np.ndarray:
        return st[lay[at] : lay[at] + size]

    np.testing.assert_allclose(block(rafnn.L_S_WEIGHTS, 6).reshape(2, 3), w_next, rtol=1e-12)
    # m and b are stored rule-major (rule k's p entries together): (N, p) → (p, N)
    np.testing.assert_allclose(block(rafnn.L_S_CENTRES, 2 * p).reshape(2, p).T, m_next, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(block(rafnn.L_S_WIDTHS, 2 * p).reshape(2, p).T, b_next, rtol=1e-12)
    np.testing.assert_allclose(block(rafnn.L_S_BETA, 4), beta_next, rtol=1e-12)
    s_next, alpha_next = block(rafnn.L_S_SCALARS, 2)
    assert s_next == pytest.approx(g.adaptation.sliding_initial * (1 - dt * g.adaptation.sliding_decay), rel=1e-14)
    assert alpha_next == pytest.approx(0.2 + dt * g.adaptation.alpha_rate * nz2**2 / (nz2 + zeta), rel=1e-14)
    np.testing.assert_allclose(block(rafnn.L_S_DEADZONE_RIGHT, 3), d_r_next, rtol=1e-12)
    np.testing.assert_allclose(block(rafnn.L_S_DEADZONE_LEFT, 3), d_l_next, rtol=1e-12)
    names = kernel.adaptation_names
    assert adaptation[names.index("sliding_gain")] == pytest.approx(gain, rel=1e-14)
    assert adaptation[names.index("deadzone_right_3")] == 3.0  # the estimate used in this step
    # the logged values are those of this step's state (before the update)
    logged = dict(zip(names, adaptation, strict=True))
    assert logged["weight_norm"] == pytest.approx(np.linalg.norm(w), rel=1e-14)
    assert logged["centre_norm"] == pytest.approx(np.linalg.norm(m), rel=1e-14)
    assert logged["width_norm"] == pytest.approx(np.linalg.norm(b), rel=1e-14)
    assert logged["width_min"] == pytest.approx(b.min(), rel=1e-14)
    assert logged["S"] == pytest.approx(g.adaptation.sliding_initial, rel=1e-14)
    assert logged["alpha"] == pytest.approx(0.2, rel=1e-14) and logged["zeta"] == pytest.approx(zeta, rel=1e-14)
    assert logged["fnn_output_norm"] == pytest.approx(np.linalg.norm(w.T @ delta), rel=1e-12)
    # each beta_i of this step (distinct initial values: an estimate in another's slot shows), and
    # the dead-zone estimates at their names after them
    np.testing.assert_array_equal([logged[f"beta_{i + 1}"] for i in range(4)], beta)
    np.testing.assert_array_equal([logged[f"deadzone_right_{j + 1}"] for j in range(3)], d_r)
    np.testing.assert_array_equal([logged[f"deadzone_left_{j + 1}"] for j in range(3)], d_l)


def test_zero_adaptation_rates_switch_adaptation_off() -> None:
    """Every adaptation rate may be 0 (that part of the law does not learn): the gain set loads and
    a step leaves W, m, b and beta where they were."""
    table = tiny_table()
    for key in ("weight_rate", "centre_rate", "width_rate", "beta_rate"):
        table["adaptation"][key] = [0.0] * len(table["adaptation"][key])
    kernel = RafnnController.from_gains(table, "frozen").kernel(3, 1e-3, 0)
    session = ControllerSession(kernel, 3, 1e-3)
    before = session.state.copy()
    session.step(0.1, np.array([0.1, -0.2, 0.05]), np.zeros(3), np.zeros(3), np.ones(3), np.zeros(3))
    lay = kernel.layout
    for block in (rafnn.L_S_WEIGHTS, rafnn.L_S_CENTRES, rafnn.L_S_WIDTHS):
        size = lay[block + 1] - lay[block]
        np.testing.assert_array_equal(
            session.state[lay[block] : lay[block] + size], before[lay[block] : lay[block] + size]
        )
    np.testing.assert_array_equal(session.state[lay[rafnn.L_S_BETA] :][:4], before[lay[rafnn.L_S_BETA] :][:4])


def test_robust_projection_bounds_sliding_gain_and_widths() -> None:
    table = tiny_table()
    table["robust"].update(sliding_gain_max=2.0, width_min=0.9)
    kernel = RafnnController.from_gains(table, "tiny").kernel(3, 1e-3, 0)
    session = ControllerSession(kernel, 3, 1e-3)
    for k in range(200):
        session.step(k * 1e-3, np.full(3, 0.3), np.full(3, -1.0), np.zeros(3), np.zeros(3), np.zeros(3))
    names = kernel.adaptation_names
    _, _, adaptation = session.step(0.2, np.full(3, 0.3), np.full(3, -1.0), np.zeros(3), np.zeros(3), np.zeros(3))
    assert adaptation[names.index("sliding_gain")] <= 2.0 + 1e-12
    assert adaptation[names.index("width_min")] >= 0.9


def _logged_beta(names: tuple[str, ...], adaptation: np.ndarray) -> np.ndarray:
    return np.array([adaptation[names.index(f"beta_{i + 1}")] for i in range(4)])


def _omega0(names: tuple[str, ...], adaptation: np.ndarray) -> np.ndarray:
    """Omega0 = [1, |m|, |b|, |W|] (44) from the logged norms."""
    return np.array([1.0, *(adaptation[names.index(key)] for key in ("centre_norm", "width_norm", "weight_norm"))])


def test_logged_beta_follows_an_independent_integration_of_its_law() -> None:
    """beta_{k+1} = beta_k + dt k_beta |z2_k| Omega0_k (51), integrated here from the logged norms
    and the z2 the kernel computed, agrees with each step's logged beta_1..beta_4; each step's
    beta^T Omega0 is the logged sliding gain."""
    table = tiny_table()
    table["adaptation"].update(beta_rate=[0.5, 1.0, 2.0, 4.0], beta_initial=[1.0, 0.5, 0.25, 0.125])
    kernel = RafnnController.from_gains(table, "beta").kernel(3, 1e-3, 0)
    session = ControllerSession(kernel, 3, 1e-3)
    names, dt, rates = kernel.adaptation_names, 1e-3, np.array(table["adaptation"]["beta_rate"])
    x_z2 = kernel.layout[rafnn.L_S_ERRORS] + 3
    expected = np.array(table["adaptation"]["beta_initial"])
    for k in range(20):
        q = np.array([0.3, -0.2, 0.1]) * math.cos(0.05 * k)
        _, _, adaptation = session.step(k * dt, q, np.full(3, -0.5), np.zeros(3), np.zeros(3), np.zeros(3))
        logged = _logged_beta(names, adaptation)
        np.testing.assert_allclose(logged, expected, rtol=1e-12)
        omega0 = _omega0(names, adaptation)
        assert logged @ omega0 == pytest.approx(adaptation[names.index("sliding_gain")], rel=1e-12)
        z2_norm = np.linalg.norm(session.state[x_z2 : x_z2 + 3])
        expected = logged + dt * rates * z2_norm * omega0
    assert not np.allclose(expected, table["adaptation"]["beta_initial"])  # beta moved


def test_logged_beta_is_the_projected_value_in_both_forms() -> None:
    """With the sliding-gain bound active, the logged beta is the projected one (its beta^T Omega0
    is the bound, not the state's larger value), in the sampled step and the continuous form."""
    table = tiny_table()
    table["adaptation"].update(beta_initial=[3.0, 0.5, 0.25, 0.125])  # beta^T Omega0 > 2 at once
    table["robust"].update(sliding_gain_max=2.0)
    kernel = RafnnController.from_gains(table, "projected").kernel(3, 1e-3, 0)
    names = kernel.adaptation_names
    x_beta = kernel.layout[rafnn.L_S_BETA]
    inputs = (np.full(3, 0.3), np.full(3, -1.0), np.zeros(3), np.zeros(3), np.zeros(3))
    state = kernel.initial_state.copy()
    rate_out = [np.empty(3), np.empty(3), np.empty(len(names))]
    rates = np.zeros(kernel.n_integrated)
    assert kernel.rate(0.0, *inputs, kernel.gains, kernel.layout, state, rates, *rate_out) == 0
    step_out = [np.empty(3), np.empty(3), np.empty(len(names))]
    kernel.step(0.0, 1e-3, *inputs, kernel.gains, kernel.layout, state, *step_out)
    raw = kernel.initial_state[x_beta : x_beta + 4]
    for adaptation in (rate_out[2], step_out[2]):
        logged = _logged_beta(names, adaptation)
        omega0 = _omega0(names, adaptation)
        assert raw @ omega0 > 2.0 + 1e-6  # the unprojected beta is over the bound
        assert logged @ omega0 == pytest.approx(2.0, rel=1e-12)
        np.testing.assert_allclose(logged, raw * (logged[0] / raw[0]), rtol=1e-12)  # projection by scaling


# ---------------------------------------------------------------- closed loop


# Tracking bounds and 60-s runs of every default controller: tests/test_closed_loop.py.


@pytest.mark.parametrize("case", ["payload", "disturbance"])
def test_sliding_gain_stays_projected_over_60_s(case: str) -> None:
    run = run_closed_loop(load_case(case, duration=60.0).spec, controller().kernel(3, 1e-3, 0))
    assert run.completed, run.failure
    assert np.all(np.isfinite(run.commanded))
    assert np.abs(run.desired).max() < 1000.0  # bounded torque (transient peak is ~420 N m)
    names = run.adaptation_names
    assert run.adaptation[:, names.index("sliding_gain")].max() <= 10.0 + 1e-9


def test_paper_literal_runs_and_its_divergence_is_detected() -> None:
    # Measured: at 1 kHz the literal law drives the widths negative and beta^T Omega0 to ~1e4
    # (9.0e3 in 60 s since the step compiled for its sizes, 9.3e3 before); whether it crosses
    # the case's bound of 1e4, and when, moves with the last bits of the arithmetic (46.6 s
    # before, not in 60 s since), so the loop's stop is checked with a bound of 5e3.
    spec = dataclasses.replace(load_case("simulation", duration=60.0).spec, max_desired_torque=5e3)
    run = run_closed_loop(spec, controller("paper-literal").kernel(3, 1e-3, 0))
    assert run.status == "diverged"
    assert run.failure_time is not None and run.failure_time > 5.0
    names = run.adaptation_names
    assert run.adaptation[-1, names.index("sliding_gain")] > 1000.0


def test_gains_table_round_trips() -> None:
    ctrl = controller()
    again = RafnnController.from_gains(ctrl.gains_table(), "round-trip")
    assert again.gains == ctrl.gains


# ---------------------------------------------------------------- gain validation


@pytest.mark.parametrize(
    ("section", "key", "value", "named"),
    [
        (None, "typo_key", 1.0, "typo_key"),
        ("robust", "beta_projection", 1.0, "robust.beta_projection"),
        ("adaptation", "sliding_decay", float("nan"), "adaptation.sliding_decay"),
        ("adaptation", "alpha_rate", -0.1, "adaptation.alpha_rate"),
        ("adaptation", "centre_rate", [50.0, -1.0, 50.0], "adaptation.centre_rate[1]"),
        ("fnn", "input_scale", [1.0] * 6, "fnn.input_scale"),
        ("fnn", "inputs", "both", "fnn.inputs"),
        ("deadzone", "leakage", -0.2, "deadzone.leakage"),
        ("deadzone", "rate", -1.0, "deadzone.rate"),
        ("robust", "width_min", -1.0, "robust.width_min"),
        ("robust", "sliding_gain_max", -1.0, "robust.sliding_gain_max"),
    ],
)
def test_bad_gains_name_the_key(section: str | None, key: str, value: object, named: str) -> None:
    table = load_table("default")
    (table if section is None else table[section])[key] = value
    with pytest.raises(InputError) as error:
        RafnnController.from_gains(table, "bad.toml")
    assert f"bad.toml: {named}" in str(error.value)


def test_optional_initial_values_left_out_start_from_zero() -> None:
    """``fnn.initial_weight`` and ``adaptation.alpha_initial`` are optional: left out, W(0) = 0 and
    alpha(0) = 0, the same initial state as zeros written out; a non-zero value shows in the state."""
    table = load_table("default")
    table["fnn"]["initial_weight"] = 0.0
    table["adaptation"]["alpha_initial"] = 0.0
    written = RafnnController.from_gains(table, "zero.toml").kernel(3, 1e-3, 0).initial_state
    for section, key in (("fnn", "initial_weight"), ("adaptation", "alpha_initial")):
        changed = copy.deepcopy(table)
        changed[section][key] = 0.5
        assert not np.array_equal(
            RafnnController.from_gains(changed, "half.toml").kernel(3, 1e-3, 0).initial_state, written
        )
    del table["fnn"]["initial_weight"], table["adaptation"]["alpha_initial"]
    left_out = RafnnController.from_gains(table, "bare.toml")
    assert (left_out.gains.fnn.initial_weight, left_out.gains.adaptation.alpha_initial) == (0.0, 0.0)
    np.testing.assert_array_equal(left_out.kernel(3, 1e-3, 0).initial_state, written)


@pytest.mark.parametrize("scale", [0.0, -1.0])
def test_an_input_scale_that_is_not_positive_is_refused(scale: float) -> None:
    table = load_table("default")
    table["fnn"]["input_scale"] = [*table["fnn"]["input_scale"][:-1], scale]
    with pytest.raises(InputError, match=rf"bad.toml: fnn.input_scale\[{len(table['fnn']['input_scale']) - 1}\]"):
        RafnnController.from_gains(table, "bad.toml")


@pytest.mark.parametrize("section", ["deadzone", "fnn", "adaptation", "backstepping"])
def test_a_gain_table_left_out_is_refused(section: str) -> None:
    table = load_table("default")
    del table[section]
    with pytest.raises(InputError, match=rf"bad.toml: .*{section}"):
        RafnnController.from_gains(table, "bad.toml")
