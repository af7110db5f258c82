"""The statistics of paired populations (analysis/paired.py) and the population claims
(analysis/claims.py) on constructed per-plant numbers: claims that must hold, fail and tie."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from rafnn_cli.analysis import paired
from rafnn_cli.analysis.claims import ClaimSettings, check_claims, check_population_claims
from rafnn_cli.analysis.paired import CONVERGENCE_RESOLUTION, RELATIVE_RESOLUTION, Resolution

CASES = ("simulation", "payload", "disturbance")


def test_summary_mean_interval_and_percentiles() -> None:
    values = [1.0, 2.0, 3.0, 4.0, 5.0, math.nan]
    summary = paired.summarize(values)
    assert summary.mean == 3.0
    assert summary.count == 5 and summary.stopped == 1
    half = stats.t.ppf(0.975, 4) * np.std([1, 2, 3, 4, 5], ddof=1) / math.sqrt(5)
    assert summary.mean_low == pytest.approx(3.0 - half) and summary.mean_high == pytest.approx(3.0 + half)
    assert (summary.low, summary.high) == pytest.approx((1.1, 4.9))


def test_resolution_makes_ties() -> None:
    assert paired.paired_sign(1.00, 1.05, CONVERGENCE_RESOLUTION) == 0
    assert paired.paired_sign(1.00, 1.06, CONVERGENCE_RESOLUTION) == 1
    assert paired.paired_sign(1.06, 1.00, CONVERGENCE_RESOLUTION) == -1
    assert paired.paired_sign(100.0, 104.9, RELATIVE_RESOLUTION) == 0
    assert paired.paired_sign(104.9, 100.0, RELATIVE_RESOLUTION) == 0  # |ln(s/r)| ≤ ln 1.05 either way
    assert paired.paired_sign(100.0, 105.1, RELATIVE_RESOLUTION) == 1
    # "never" (NaN) is slower than any time, and two of them tie
    assert paired.paired_sign(math.nan, 50.0, CONVERGENCE_RESOLUTION) == -1
    assert paired.paired_sign(50.0, math.nan, CONVERGENCE_RESOLUTION) == 1
    assert paired.paired_sign(math.nan, math.nan, CONVERGENCE_RESOLUTION) == 0
    with pytest.raises(ValueError):
        Resolution("percent", 5)


def test_stopped_runs_take_the_largest_rank() -> None:
    signs, diffs = paired.paired_differences([1.0, 2.0, math.inf], [2.0, 1.0, 3.0], CONVERGENCE_RESOLUTION)
    assert signs.tolist() == [1, -1, -1]
    assert diffs.tolist() == [1.0, -1.0, -3.0]  # −(2·1 + 1): larger than any finite |d|


def test_win_rate_counts_ties_as_half_and_bootstrap_is_seeded() -> None:
    signs = np.asarray([1, 1, 0, -1])
    assert paired.win_rate(signs) == pytest.approx(0.625)
    signs = np.random.default_rng(0).choice([1, 0, -1], 30)
    first = paired.bootstrap_interval(signs, None, seed=3)
    assert first == paired.bootstrap_interval(signs, None, seed=3)
    # the procedure: 2000 resamples of the 30 plants from SeedSequence(seed), percentiles 2.5 and 97.5
    rng = np.random.default_rng(np.random.SeedSequence(3))
    scores = (signs > 0) + 0.5 * (signs == 0)
    rates = scores[rng.integers(0, 30, size=(2000, 30))].mean(axis=1)
    assert first == pytest.approx(tuple(np.percentile(rates, [2.5, 97.5])))
    assert first[0] <= paired.win_rate(signs) <= first[1]


def test_stratified_bootstrap_keeps_each_stratum_size() -> None:
    # every plant of stratum "a" wins, every one of "b" loses: resampled within strata, every
    # resample holds 3 wins of 6, so the interval is the point 0.5; unstratified it spreads
    signs = np.asarray([1, 1, 1, -1, -1, -1])
    strata = ["a", "a", "a", "b", "b", "b"]
    assert paired.bootstrap_interval(signs, strata, seed=1) == (0.5, 0.5)
    low, high = paired.bootstrap_interval(signs, None, seed=1)
    assert low < 0.5 < high


def test_signed_rank_matches_scipy_and_all_ties_give_one() -> None:
    rng = np.random.default_rng(0)
    diffs = rng.normal(0.3, 1.0, 30)
    expected = stats.wilcoxon(diffs, zero_method="zsplit", alternative="two-sided").pvalue
    assert paired.signed_rank_p(diffs) == pytest.approx(expected)
    assert paired.signed_rank_p(np.zeros(10)) == 1.0


def test_holm_adjustment() -> None:
    assert paired.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert paired.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    assert paired.holm([0.2, 0.9]) == pytest.approx([0.4, 0.9])


def test_wilson_interval() -> None:
    low, high = paired.wilson_interval(27, 30)
    assert (low, high) == pytest.approx((0.7438, 0.9654), abs=1e-4)
    ci = stats.binomtest(27, 30).proportion_ci(method="wilson")
    assert (low, high) == pytest.approx((ci.low, ci.high))
    assert paired.proportion("x", [True] * 27 + [False] * 3).verdict == paired.HOLDS
    assert paired.proportion("x", [True] * 3 + [False] * 27).verdict == paired.FAILS
    assert paired.proportion("x", [True] * 15 + [False] * 15).verdict == paired.TIE


def test_comparison_verdicts_hold_fail_tie() -> None:
    rng = np.random.default_rng(5)
    rival = rng.uniform(1.0, 2.0, 30)
    better = paired.compare_paired("x", list(rival - 0.3), list(rival), CONVERGENCE_RESOLUTION, seed=1)
    assert better.verdict == paired.HOLDS and better.wins == 30 and better.p_value < 1e-5
    assert better.text().startswith("holds on 30 of 30 plants (win rate 1.00 [1.00, 1.00], p = ")
    assert better.text().endswith("; ties 0, losses 0)")
    worse = paired.compare_paired("x", list(rival + 0.3), list(rival), CONVERGENCE_RESOLUTION, seed=1)
    assert worse.verdict == paired.FAILS and worse.losses == 30
    within = paired.compare_paired("x", list(rival + 0.04), list(rival), CONVERGENCE_RESOLUTION, seed=1)
    assert within.verdict == paired.TIE and within.ties == 30 and within.p_value == 1.0
    mixed = rng.choice([-0.3, 0.3], 30)
    split = paired.compare_paired("x", list(rival + mixed), list(rival), CONVERGENCE_RESOLUTION, seed=1)
    assert split.verdict == paired.TIE


def _population(subject: dict[str, list[float]], rivals: dict[str, dict[str, list[float]]], metric: str) -> dict:
    """(case, controller) → per-plant metrics from per-case lists."""
    population: dict[tuple[str, str], list[dict[str, float]]] = {}
    for case, values in subject.items():
        population[(case, "rafnn")] = [{metric: v} for v in values]
        for rival, by_case in rivals.items():
            population[(case, rival)] = [{metric: v} for v in by_case[case]]
    return population


def _smoothness(offset: float, noise: float = 0.0, plants: int = 30) -> dict:
    rng = np.random.default_rng(11)
    base = {case: list(rng.uniform(500.0, 2000.0, plants)) for case in CASES}
    shift = {case: [v * (1 + offset + noise * rng.normal()) for v in base[case]] for case in CASES}
    return _population(base, {"nn": shift, "pid": shift}, "window.excess_torque_variation")


def test_population_claim_holds_fails_and_ties() -> None:
    settings = ClaimSettings()
    holds = check_population_claims(_smoothness(0.30), settings, seed=1)[1]
    assert holds.name == "smoother_torque" and holds.verdict == "holds"
    assert len(holds.comparisons) == 6 and all(c.p_adjusted is not None for c in holds.comparisons)
    assert [c.label for c in holds.pooled] == ["pooled: rafnn vs nn", "pooled: rafnn vs pid"]
    fails = check_population_claims(_smoothness(-0.30), settings, seed=1)[1]
    assert fails.verdict == "fails"
    ties = check_population_claims(_smoothness(0.03), settings, seed=1)[1]  # within the 5 % resolution
    assert ties.verdict == "tie"
    assert all(c.ties == 30 for c in ties.comparisons)


def test_population_claim_one_rival_lost_on_one_case_fails() -> None:
    population = _smoothness(0.30)
    population[("payload", "pid")] = [
        {"window.excess_torque_variation": r[next(iter(r))] * 0.5} for r in population[("payload", "rafnn")]
    ]
    claim = check_population_claims(population, ClaimSettings(), seed=1)[1]
    assert claim.verdict == "fails"
    assert [c.verdict for c in claim.comparisons].count("fails") == 1


def test_holm_turns_marginal_comparisons_into_ties() -> None:
    # 21 wins of 30 (p ≈ 0.013) holds alone, but not at the Holm level over six such comparisons
    rng = np.random.default_rng(2)
    subject = {case: list(rng.uniform(1.0, 2.0, 30)) for case in CASES}
    marginal = {case: [v + (0.2 if i < 21 else -0.2) for i, v in enumerate(subject[case])] for case in CASES}
    population = _population(subject, {"nn": marginal, "pid": marginal}, "convergence_time")
    alone = paired.compare_paired("x", subject["payload"], marginal["payload"], CONVERGENCE_RESOLUTION, seed=1)
    assert alone.verdict == "holds" and 0.01 < alone.p_value < 0.05
    claim = check_population_claims(population, ClaimSettings(), seed=1)[0]
    assert all(c.p_adjusted is not None and 0.05 <= c.p_adjusted > c.p_value for c in claim.comparisons)
    assert claim.verdict == "tie" and all(c.verdict == "tie" for c in claim.comparisons)


def test_stopped_run_loses_every_comparison() -> None:
    population = _smoothness(-0.30)  # the rivals are smoother ...
    for case in CASES:  # ... but every rival run stopped (NaN metrics)
        for rival in ("nn", "pid"):
            population[(case, rival)] = [{"window.excess_torque_variation": math.nan}] * 30
    claim = check_population_claims(population, ClaimSettings(), seed=1)[1]
    assert claim.verdict == "holds" and all(c.wins == 30 for c in claim.comparisons)


def _disturbance_population(subject_ratio: float, victim_ratio: float, amplitude_gain: float) -> dict:
    rng = np.random.default_rng(4)
    population: dict[tuple[str, str], list[dict[str, float]]] = {}
    for controller, ratio, amplitude in (("rafnn", subject_ratio, 1.0), ("pid", victim_ratio, amplitude_gain)):
        base = rng.uniform(0.01, 0.02, 30)
        population[("simulation", controller)] = [{"window.rms_error": float(b)} for b in base]
        population[("disturbance", controller)] = [
            {
                "window.rms_error": float(b * ratio * rng.uniform(0.95, 1.05)),
                "disturbance.error_amplitude": amplitude * 1e-3,
            }
            for b in base
        ]
    return population


def test_population_disturbance_claim_parts() -> None:
    settings = ClaimSettings(
        cases=("simulation", "disturbance"),
        disturbance_reference_case="simulation",
        amplitude_metric="disturbance.error_amplitude",
    )
    holds = check_population_claims(_disturbance_population(1.1, 5.0, 3.0), settings, seed=1)[2]
    assert holds.verdict == "holds", holds.detail
    assert [p.count for p in holds.proportions] == [30, 30]
    fails = check_population_claims(_disturbance_population(2.0, 5.0, 3.0), settings, seed=1)[2]
    assert fails.verdict == "fails" and fails.proportions[0].count == 0
    tie = check_population_claims(_disturbance_population(1.1, 5.0, 1.02), settings, seed=1)[2]
    assert tie.verdict == "tie" and tie.comparisons[0].ties == 30


def test_nominal_claim_ties_within_resolution() -> None:
    results = {}
    for case in CASES:
        results[(case, "rafnn")] = {"convergence_time": 1.00, "window.excess_torque_variation": 1000.0}
        results[(case, "nn")] = {"convergence_time": 1.04, "window.excess_torque_variation": 1040.0}
        results[(case, "pid")] = {"convergence_time": 2.00, "window.excess_torque_variation": 2000.0}
    faster, smoother = check_claims(results, ClaimSettings())[:2]
    assert faster.status == "tie" and faster.holds is None and "within ±0.05" in faster.detail
    assert smoother.status == "tie"
    results[("payload", "nn")] = {"convergence_time": 0.90, "window.excess_torque_variation": 900.0}
    faster, smoother = check_claims(results, ClaimSettings())[:2]
    assert faster.status == "fails" and smoother.status == "fails"
    for case in CASES:
        results[(case, "nn")] = {"convergence_time": 1.10, "window.excess_torque_variation": 1100.0}
    assert [c.status for c in check_claims(results, ClaimSettings())[:2]] == ["holds", "holds"]
