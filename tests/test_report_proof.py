"""The stability argument's quantities: V1 with the plant's M, where it rises, the D̂ bound."""

from __future__ import annotations

import math

import numpy as np

from rafnn_cli.config import load_case
from rafnn_cli.report import proof
from tests.reference_arm import paper_reference


def test_v1_is_half_z1_squared_plus_half_z2_m_z2_with_the_plants_inertia() -> None:
    arm = load_case("simulation").spec.arm
    rng = np.random.default_rng(3)
    position = rng.uniform(-1.0, 1.0, (5, 3))
    error = rng.uniform(-0.2, 0.2, (5, 3))
    error_velocity = rng.uniform(-1.0, 1.0, (5, 3))
    lambda1 = np.array([6.0, 5.0, 4.0])
    trace = proof.lyapunov_v1(np.arange(5) * 0.1, position, error, error_velocity, lambda1, arm)
    reference = paper_reference()  # M(q) from sympy's Lagrange equations, not the arm's own code
    for k in range(5):
        z2 = error_velocity[k] + lambda1 * error[k]  # z2 = α1 − q̇ = ė + λ1 z1
        expected = 0.5 * error[k] @ error[k] + 0.5 * z2 @ reference.mass(position[k]) @ z2
        assert math.isclose(trace.value[k], expected, rel_tol=1e-12)
    assert trace.rising[0] == False  # noqa: E712 (no derivative at the first sample)
    assert list(trace.rising[1:]) == list(np.diff(trace.value) > 0)


def test_the_share_of_time_v1_rises_per_bin() -> None:
    time = np.arange(8) * 0.25
    value = np.array([4.0, 3.0, 3.5, 2.0, 2.5, 3.0, 1.0, 0.5])
    trace = proof.LyapunovTrace(time, value, np.diff(value, prepend=value[:1]) > 0)
    centres, share = proof.rising_share(trace, 1.0)
    assert list(centres) == [0.5, 1.5]
    assert list(share) == [0.25, 0.5]  # rises at samples 2 | 4, 5
    assert trace.rising_fraction == 3 / 8


def test_the_deadzone_law_rests_at_one_over_its_leakage() -> None:
    assert proof.deadzone_bound(0.2) == 5.0
    assert proof.deadzone_bound(0.0) == math.inf


def test_every_panel_field_is_a_rafnn_adaptation_name() -> None:
    from rafnn_cli.config import load_gain_set
    from rafnn_cli.runner import build_controller

    kernel = build_controller(load_gain_set("rafnn", "default")).kernel(3, 1e-3, 0)
    names = {f"adaptation.{name}" for name in kernel.adaptation_names}
    fields = [field for panel_fields, _ in proof.ADAPTATION_PANELS for field in panel_fields]
    assert set(fields) <= names
    assert {f"adaptation.beta_{i}" for i in range(1, 5)} <= set(fields)


def test_the_beta_panel_draws_each_estimate_labelled_beside_the_sliding_gain() -> None:
    import matplotlib.pyplot as plt

    from rafnn_cli.report import figures

    time = np.linspace(0.0, 1.0, 11)
    signals = {
        field: np.full(11, float(k)) for k, (fields, _) in enumerate(proof.ADAPTATION_PANELS) for field in fields
    }
    for i in range(1, 5):
        signals[f"adaptation.beta_{i}"] = 10.0 * i + time  # distinct lines: a swapped one shows
    trace = figures.ProofTrace(time, signals, 1.0 + time, time, 0.5 * np.ones(11), 0.5)
    figure = figures._draw_proof(trace, proof.ADAPTATION_PANELS, "t", 50, "proof-test")
    try:
        titles = [ax.get_title() for ax in figure.axes]
        beta_at = next(k for k, title in enumerate(titles) if title.startswith("β̂ᵢ"))
        assert titles[beta_at + 1].startswith("β̂ᵀΩ0")  # beside the sliding-gain panel
        lines = figure.axes[beta_at].get_lines()
        assert [line.get_label() for line in lines] == ["β̂1", "β̂2", "β̂3", "β̂4"]
        for i, line in enumerate(lines, start=1):
            np.testing.assert_allclose(line.get_ydata(), 10.0 * i + time)
        assert figure.axes[beta_at].get_legend() is not None
    finally:
        plt.close(figure)


def test_the_ablation_has_each_leakage_and_the_plants_true_dead_zone() -> None:
    from rafnn_cli import runner
    from rafnn_cli.config import load_gain_set
    from rafnn_cli.report.ablation import ablation_variants

    case = load_case("simulation")
    variants = ablation_variants(load_gain_set("rafnn", "paper"), case, (0.1, 0.5))
    assert [v.key for v in variants] == ["kd0", "truth", "alpha0.1", "alpha0.5"]
    gains = {v.key: runner.build_controller(v.gain_set).gains.deadzone for v in variants}
    assert gains["kd0"].rate == 0.0 and list(gains["kd0"].right_initial) == [0.0] * 3
    assert gains["truth"].rate == 0.0
    assert list(gains["truth"].right_initial) == list(case.spec.arm.deadzone_right)
    assert list(gains["truth"].left_initial) == list(case.spec.arm.deadzone_left)
    assert [gains["alpha0.1"].leakage, gains["alpha0.5"].leakage] == [0.1, 0.5]
    assert gains["alpha0.5"].rate == runner.build_controller(load_gain_set("rafnn", "paper")).gains.deadzone.rate
