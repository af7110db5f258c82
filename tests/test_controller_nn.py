"""NN comparator (RBF-NN reconstruction): one step by hand, seeding, closed loop, validation."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.controllers import nn
from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.controllers.nn import NnController
from rafnn_cli.errors import InputError

GAINS = Path(__file__).resolve().parents[1] / "data" / "gains" / "nn"


def load_table() -> dict:
    with (GAINS / "default.toml").open("rb") as handle:
        return tomllib.load(handle)


def controller() -> NnController:
    return NnController.from_gains(load_table(), "default.toml")


def test_one_step_equals_the_law() -> None:
    table = load_table()
    table["network"].update(nodes=4, initial_weight=0.5)
    ctrl = NnController.from_gains(table, "tiny")
    g = ctrl.gains
    dt = 1e-3
    kernel = ctrl.kernel(3, dt, seed=7)
    session = ControllerSession(kernel, 3, dt)
    q, qd = np.array([0.1, -0.2, 0.05]), np.array([0.3, 0.1, -0.4])
    q_ref, qd_ref, qdd_ref = np.array([0.12, -0.1, 0.0]), np.array([0.5, 0.0, -0.2]), np.array([1.0, -2.0, 0.5])
    tau_d, u, logged = session.step(0.0, q, qd, q_ref, qd_ref, qdd_ref)

    lam1 = np.array(g.backstepping.lambda1)
    z1 = q_ref - q
    alpha1 = qd_ref + lam1 * z1
    z2 = alpha1 - qd
    alpha1_dot = qdd_ref + lam1 * (qd_ref - qd)
    z = np.concatenate([q, qd, alpha1, alpha1_dot]) / np.array(g.network.input_scale)
    centres = ctrl.centres(3, 7)
    activation = np.exp(-((z - centres) ** 2).sum(axis=1) / g.network.width**2)
    w = np.full((4, 3), 0.5)
    expected = w.T @ activation + np.array(g.backstepping.lambda2) * z2 + z1
    np.testing.assert_allclose(tau_d, expected, rtol=1e-12)
    np.testing.assert_array_equal(u, tau_d)  # no dead-zone compensation
    w_next = w + dt * g.adaptation.rate * (np.outer(activation, z2) - g.adaptation.leakage * w)
    at = kernel.layout[nn.L_S_WEIGHTS]
    np.testing.assert_allclose(session.state[at : at + 12].reshape(4, 3), w_next, rtol=1e-12)
    # what it logs: |W| (before the update), |W^T S|, sum S
    names = kernel.adaptation_names
    assert logged[names.index("weight_norm")] == pytest.approx(np.linalg.norm(w), rel=1e-12)
    assert logged[names.index("network_output_norm")] == pytest.approx(np.linalg.norm(w.T @ activation), rel=1e-12)
    assert logged[names.index("activation_sum")] == pytest.approx(activation.sum(), rel=1e-12)


def test_centres_come_from_the_seed() -> None:
    ctrl = controller()
    a, b, c = (ctrl.kernel(3, 1e-3, seed).initial_state for seed in (1, 1, 2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    centres = ctrl.centres(3, 1)
    assert centres.shape == (ctrl.gains.network.nodes, 12)
    assert np.abs(centres).max() <= ctrl.gains.network.centre_spread


# Tracking bounds and 60-s runs of every default controller: tests/test_closed_loop.py.


@pytest.mark.parametrize(
    ("section", "key", "value", "named"),
    [
        (None, "gamma", 1.0, "gamma"),
        ("adaptation", "leakage", float("nan"), "adaptation.leakage"),
        ("adaptation", "rate", -1.0, "adaptation.rate"),
        ("network", "width", 0.0, "network.width"),
        ("network", "nodes", 0, "network.nodes"),
    ],
)
def test_bad_gains_name_the_key(section: str | None, key: str, value: object, named: str) -> None:
    table = load_table()
    (table if section is None else table[section])[key] = value
    with pytest.raises(InputError) as error:
        NnController.from_gains(table, "bad.toml")
    assert f"bad.toml: {named}" in str(error.value)


def test_gains_table_round_trips() -> None:
    ctrl = controller()
    assert NnController.from_gains(ctrl.gains_table(), "again").gains == ctrl.gains


def test_initial_weight_left_out_starts_from_zero_weights() -> None:
    """``initial_weight`` is optional: left out, W(0) = 0 (no prior model), the same initial
    state as ``initial_weight = 0`` written out; a non-zero value shows in the state."""
    table = load_table()
    table["network"]["initial_weight"] = 0.0
    written = NnController.from_gains(table, "zero.toml").kernel(3, 1e-3, 0).initial_state
    table["network"]["initial_weight"] = 0.5
    nonzero = NnController.from_gains(table, "half.toml").kernel(3, 1e-3, 0).initial_state
    del table["network"]["initial_weight"]
    left_out = NnController.from_gains(table, "bare.toml")
    assert left_out.gains.network.initial_weight == 0.0
    np.testing.assert_array_equal(left_out.kernel(3, 1e-3, 0).initial_state, written)
    assert not np.array_equal(nonzero, written)
