"""The sampled loop's stability limit (analysis/sampled_limit.py) against a hand computation,
the RAFNN z2-gain cap it feeds, and the 1-kHz gain file that must carry its numbers."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, invoke

from rafnn_cli.analysis.sampled_limit import limit_share, scaled_limit, uniform_limit
from rafnn_cli.config import load_robot
from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.controllers.rafnn import RafnnController

GAINS = Path(__file__).resolve().parents[1] / "data" / "gains" / "rafnn"


def straight_arm_mass_matrix(masses, lengths) -> np.ndarray:
    """M at q = 0 by hand: point masses on one line, M = Σ_i m_i J_i J_iᵀ with J_i[k] the distance
    from joint k to tip i (k ≤ i) — the tip's speed perpendicular to the arm is Σ_k J_i[k] q̇_k."""
    tips = np.cumsum(lengths)
    joints = np.concatenate([[0.0], tips[:-1]])
    matrix = np.zeros((3, 3))
    for i in range(3):
        jacobian = np.array([tips[i] - joints[k] if k <= i else 0.0 for k in range(3)])
        matrix += masses[i] * np.outer(jacobian, jacobian)
    return matrix


def test_uniform_limit_is_two_over_period_times_the_largest_inverse_inertia_by_hand() -> None:
    arm, _, _ = load_robot("paper-3link")
    by_hand = straight_arm_mass_matrix(arm.masses, arm.lengths)
    inverse_inertia = 1.0 / np.linalg.eigvalsh(by_hand).min()  # λ_max(M⁻¹) = 1 / λ_min(M)
    limit = uniform_limit(arm, 1e-3)
    # the straight arm (q = 0) is the worst configuration of the workspace
    assert (limit.worst_q2, limit.worst_q3) == (0.0, 0.0)
    assert limit.eigenvalue_max == pytest.approx(inverse_inertia, rel=1e-12)
    assert limit.scale == pytest.approx(2.0 / (1e-3 * inverse_inertia), rel=1e-12)
    # the numbers: λ_max(M⁻¹) ≈ 18-19, limit ≈ 104 N m s/rad at 1 kHz
    assert 18.0 < inverse_inertia < 19.5
    assert limit.limit == pytest.approx((103.775,) * 3, rel=1e-4)
    # halving the period doubles the limit
    assert uniform_limit(arm, 5e-4).scale == pytest.approx(2 * limit.scale, rel=1e-12)


def test_scaled_limit_by_hand_and_the_share_of_the_papers_gain() -> None:
    arm, _, _ = load_robot("paper-3link")
    shape = np.array([100.0, 110.0, 100.0])
    by_hand = straight_arm_mass_matrix(arm.masses, arm.lengths)
    root = np.sqrt(shape)
    eigenvalue = np.linalg.eigvalsh(root[:, None] * np.linalg.inv(by_hand) * root[None, :]).max()
    limit = scaled_limit(arm, 1e-3, shape)
    assert limit.scale == pytest.approx(2.0 / (1e-3 * eigenvalue), rel=1e-12)
    assert limit.limit == pytest.approx(tuple(limit.scale * shape), rel=1e-12)
    assert limit_share(arm, 1e-3, shape) == pytest.approx(1e-3 * eigenvalue / 2.0, rel=1e-12)
    assert 0.97 < limit_share(arm, 1e-3, shape) < 0.98  # the paper's K uses 97.5 % of it


def test_the_bound_is_the_one_where_a_held_velocity_loop_loses_stability() -> None:
    """The discrete map z2 ← (I − T M⁻¹ G) z2 at the worst q: spectral radius 1 at the limit."""
    arm, _, _ = load_robot("paper-3link")
    inverse = np.linalg.inv(straight_arm_mass_matrix(arm.masses, arm.lengths))
    limit = scaled_limit(arm, 1e-3, (100.0, 110.0, 100.0))
    for factor, stable in ((0.99, True), (1.01, False)):
        gain = np.diag(np.asarray(limit.limit) * factor)
        radius = np.abs(np.linalg.eigvals(np.eye(3) - 1e-3 * inverse @ gain)).max()
        assert bool(radius < 1.0) is stable, (factor, radius)


def test_the_1khz_gain_file_carries_the_helpers_limit() -> None:
    """rig-1khz's z2_gain_max = 0.99 × the K-shaped 1-kHz limit (rounded to 0.1), as its comment says."""
    with (GAINS / "rig-1khz.toml").open("rb") as handle:
        table = tomllib.load(handle)
    arm, _, _ = load_robot("paper-3link")
    limit = scaled_limit(arm, 1e-3, table["backstepping"]["lambda2"])
    expected = [round(0.99 * value, 1) for value in limit.limit]
    assert table["robust"]["z2_gain_max"] == expected
    assert limit_share(arm, 1e-3, table["robust"]["z2_gain_max"]) < 1.0
    assert table["robust"]["sliding_gain_max"] == 0.0  # not frozen from t = 0 (β̂ᵀΩ0(0) ≈ 29.7)


def _tau_d(table: dict, z2: float) -> np.ndarray:
    session = ControllerSession(RafnnController.from_gains(table, "t").kernel(3, 1e-3, 0), 3, 1e-3)
    zero = np.zeros(3)
    desired, _, _ = session.step(0.0, zero, -np.full(3, z2), zero, zero, zero)
    return np.asarray(desired).copy()


def test_z2_gain_cap_limits_the_gain_of_the_switching_terms() -> None:
    with (GAINS / "rig-1khz.toml").open("rb") as handle:
        table = tomllib.load(handle)
    table["fnn"]["initial_weight"] = 0.0
    z2 = 1e-4  # near z2 = 0 the sliding term's gain (β̂ᵀΩ0)²/S ≈ 880 N m s/rad
    capped = _tau_d(table, z2)
    # q = 0, qd = -z2: z1 = 0, FNN output 0 (W(0) = 0) → τ_d = (K + switching) z2 = cap z2
    assert capped / z2 == pytest.approx(table["robust"]["z2_gain_max"], rel=1e-9)
    table["robust"]["z2_gain_max"] = 0.0
    uncapped = _tau_d(table, z2)
    assert np.all(uncapped / z2 > 500.0)
    assert math.isfinite(float(uncapped[0]))


def test_cli_prints_the_limit(tmp_path: Path) -> None:
    result = invoke("sampled-limit", "--rate", "1000", "--shape", "100,110,100", "--format", "json")
    assert result.exit_code == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["limit"] == pytest.approx([102.5289, 112.7818, 102.5289], rel=1e-5)
    assert_one_line_error(invoke("sampled-limit", "--shape", "1,2"), "--shape")
    assert_one_line_error(invoke("sampled-limit", "--rate", "0"), "--rate")
