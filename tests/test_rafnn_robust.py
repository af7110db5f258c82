"""RAFNN as shipped: the default gain set's robust-adaptive terms, each shown to act.

For each term the default run is compared with the same run with only that term off (its gain 0):
the bound holds *and binds* with the term on, and is broken with it off, so the test fails if the
term is removed from the law, disconnected from its gain, or switched off in default.toml. The
numbers quoted were measured on the shipped gains; the asserted bounds come from the gains
themselves (10 N m, 1.0, 3.0, 0.05) or from the paper's initial state (β̂ᵀΩ0(0) ≈ 29.7, NOTES.md).
"""

from __future__ import annotations

import functools
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.config import load_case
from rafnn_cli.controllers import rafnn
from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.controllers.rafnn import RafnnController
from rafnn_cli.sim import loop

DEFAULT = Path(__file__).resolve().parents[1] / "data" / "gains" / "rafnn" / "default.toml"


def default_table() -> dict:
    with DEFAULT.open("rb") as handle:
        return tomllib.load(handle)


def kernel(**robust: float):
    table = default_table()
    table["robust"].update(robust)
    return RafnnController.from_gains(table, "default.toml").kernel(3, 1e-3, 0)


@functools.cache
def run(case: str, duration: float, robust: tuple[tuple[str, float], ...] = ()):
    """(run, final controller state, layout) of the default gains with ``robust`` changed."""
    ctrl = kernel(**dict(robust))
    spec = load_case(case, duration=duration).spec
    engine = loop._Engine(spec, ctrl, 0)  # the loop's own driver, for the controller's final state
    result = engine.advance(spec.n_samples)
    return result, engine.state.copy(), ctrl.layout


def logged(result, name: str) -> np.ndarray:
    return result.adaptation[:, result.adaptation_names.index(name)]


def test_default_gain_set_switches_the_robust_terms_on() -> None:
    assert default_table()["robust"] == {
        "sliding_gain_max": 10.0,
        "width_min": 1.0,
        "centre_bound": 3.0,
        "weight_leakage": 0.0,  # off: docs/controllers.md (measured worse tracking)
        "boundary_min": 0.05,
    }


def test_sliding_gain_projection_binds_from_the_first_step() -> None:
    """β̂(0) = [1 1 1 1] gives β̂ᵀΩ0 ≈ 29.7 at t = 0 (NOTES.md): the projection to 10 acts at once;
    without it the gain grows to ~5e3 N m within 10 s (measured) and tracking is lost to ~0.1 rad."""
    on, _, _ = run("simulation", 10.0)
    off, _, _ = run("simulation", 10.0, (("sliding_gain_max", 0.0),))
    assert logged(on, "sliding_gain")[0] == pytest.approx(10.0, rel=1e-12)
    assert logged(on, "sliding_gain").max() <= 10.0 * (1 + 1e-12)
    assert logged(off, "sliding_gain")[0] == pytest.approx(29.7, abs=0.05)
    assert logged(off, "sliding_gain").max() > 100.0


def test_sliding_gain_is_projected_before_it_is_used() -> None:
    """τ_d at the first step differs between projection on and off by exactly the sliding term (47)
    with gain 10 instead of 29.7 (W(0) = 0, so nothing else differs at t = 0)."""
    q, qd = np.array([0.05, -0.02, 0.01]), np.array([0.3, -0.1, 0.2])
    q_ref, qd_ref, qdd_ref = np.zeros(3), np.array([np.pi, np.pi, np.pi]), np.zeros(3)
    taus, gains = [], []
    for bound in (10.0, 0.0):
        session = ControllerSession(kernel(sliding_gain_max=bound), 3, 1e-3)
        tau_d, _, adaptation = session.step(0.0, q, qd, q_ref, qd_ref, qdd_ref)
        taus.append(tau_d)
        gains.append(adaptation[session.kernel.adaptation_names.index("sliding_gain")])
    z2 = qd_ref + 6.0 * (q_ref - q) - qd
    norm = np.linalg.norm(z2)

    def sliding(gain: float) -> np.ndarray:
        return z2 * gain**2 / (norm * gain + 1.0)  # (47) with S(0) = 1

    assert gains[0] == 10.0
    np.testing.assert_allclose(taus[0] - taus[1], sliding(10.0) - sliding(gains[1]), rtol=1e-9)


def test_width_floor_binds() -> None:
    """Widths start at 3 and the law narrows some: to 1.0 (the floor) with it, to ~0.46 without (10 s)."""
    on, _, _ = run("simulation", 10.0)
    off, _, _ = run("simulation", 10.0, (("width_min", 0.0),))
    assert logged(on, "width_min").min() == pytest.approx(1.0, abs=1e-12)
    assert logged(on, "width_min").min() >= 1.0
    assert logged(off, "width_min").min() < 0.9


def centres(state: np.ndarray, layout: np.ndarray) -> np.ndarray:
    at = layout[rafnn.L_S_CENTRES]
    return state[at : at + layout[rafnn.L_RULES] * layout[rafnn.L_INPUTS]]


def test_centre_bound_binds_under_the_disturbance() -> None:
    """On the disturbance case (60 s) the centres reach |m| = 3 with the bound and ~4.8 without."""
    on, state_on, layout = run("disturbance", 60.0)
    off, state_off, _ = run("disturbance", 60.0, (("centre_bound", 0.0),))
    assert on.completed and off.completed
    assert np.abs(centres(state_on, layout)).max() == pytest.approx(3.0, abs=1e-12)
    assert np.abs(centres(state_off, layout)).max() > 3.5


def test_boundary_floor_binds_on_zeta_and_s() -> None:
    """ζ(t) = e^{−t} and S decays at k_S = 0.12/s: with the 0.05 floor both end at 0.05 on a 60-s
    run (ζ from t = ln 20 ≈ 3 s, S from ≈ 25 s); without it ζ(60 s) ≈ e^{−60} and S ≈ e^{−7.2}."""
    on, _, _ = run("disturbance", 60.0)
    off, _, _ = run("disturbance", 60.0, (("boundary_min", 0.0),))
    after_3_s = on.time > math.log(20.0) + 1e-3
    np.testing.assert_array_equal(logged(on, "zeta")[after_3_s], 0.05)
    assert logged(on, "S")[-1] == 0.05
    assert logged(off, "zeta")[-1] < 1e-20
    assert logged(off, "S")[-1] < 1e-3


def test_weight_leakage_acts_when_switched_on() -> None:
    """σ-leakage (off in default.toml): one step from W(0) = 2 changes W by exactly −dt k_W σ W."""
    steps = []
    for sigma in (0.5, 0.0):
        table = default_table()
        table["robust"]["weight_leakage"] = sigma
        table["fnn"]["initial_weight"] = 2.0
        ctrl = RafnnController.from_gains(table, "default.toml").kernel(3, 1e-3, 0)
        session = ControllerSession(ctrl, 3, 1e-3)
        session.step(
            0.0, np.array([0.05, -0.02, 0.01]), np.array([0.3, -0.1, 0.2]), np.zeros(3), np.ones(3), np.zeros(3)
        )
        at = ctrl.layout[rafnn.L_S_WEIGHTS]
        steps.append(session.state[at : at + 15].copy())
    np.testing.assert_allclose(steps[0] - steps[1], -1e-3 * 60.0 * 0.5 * 2.0, rtol=1e-12)


# ---------------------------------------------------------------- the paper gain set (continuous time)

PAPER = DEFAULT.with_name("paper.toml")


@functools.cache
def paper_run(width_min: float):
    with PAPER.open("rb") as handle:
        table = tomllib.load(handle)
    table["robust"]["width_min"] = width_min
    ctrl = RafnnController.from_gains(table, "paper.toml").kernel(3, 0.0, 0)
    return loop.run_closed_loop(load_case("simulation", duration=3.0, control_rate="continuous").spec, ctrl)


def test_paper_gain_set_is_the_literal_law_with_only_the_width_floor() -> None:
    with PAPER.open("rb") as handle:
        robust = tomllib.load(handle)["robust"]
    assert robust == {
        "sliding_gain_max": 0.0,
        "width_min": 1.0,
        "centre_bound": 0.0,
        "weight_leakage": 0.0,
        "boundary_min": 0.0,
    }
    run = paper_run(1.0)
    assert run.completed, run.failure
    assert logged(run, "sliding_gain")[0] == pytest.approx(29.7, abs=0.05)  # no projection
    assert logged(run, "sliding_gain").max() > 50.0  # and it adapts unbounded (measured ~107 in 3 s)


def test_paper_width_floor_binds_in_continuous_time() -> None:
    """In continuous time the literal law narrows widths to ~0.39 within 3 s (measured); the floor holds them at 1."""
    assert logged(paper_run(1.0), "width_min").min() == pytest.approx(1.0, abs=1e-12)
    assert logged(paper_run(1.0), "width_min").min() >= 1.0
    assert logged(paper_run(0.0), "width_min").min() < 0.9
