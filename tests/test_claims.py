"""The paper's claims decided on hand-made headline numbers."""

from __future__ import annotations

import math

import pytest

from rafnn_cli.analysis.claims import ClaimSettings, check_claims, claims_hold, disturbance_claim
from rafnn_cli.errors import InputError

CASES = ("simulation", "payload", "disturbance")


def headline_numbers(convergence: float, variation: float, ratio: float = 1.0, rms: float = 0.01) -> dict[str, float]:
    return {
        "convergence_time": convergence,
        "window.excess_torque_variation": variation,
        "disturbance.error_amplitude": variation * 1e-5,
        "ratio.rms_error": ratio,
        "window.rms_error": rms,
    }


def paper_like_results() -> dict[tuple[str, str], dict[str, float]]:
    """Numbers for which every claim holds."""
    results = {}
    for case in CASES:
        results[(case, "rafnn")] = headline_numbers(0.2, 100.0, ratio=1.1)
        results[(case, "nn")] = headline_numbers(0.5, 300.0, ratio=2.0)
        results[(case, "pid")] = headline_numbers(0.9, 500.0, ratio=4.0)
    return results


def test_all_claims_hold_on_paper_like_numbers() -> None:
    claims = check_claims(paper_like_results())
    assert [claim.name for claim in claims] == ["faster_convergence", "smoother_torque", "disturbance_rejection"]
    assert [claim.status for claim in claims] == ["holds"] * 3
    assert claims_hold(claims)
    convergence = claims[0]
    assert [item.case for item in convergence.evidence] == list(CASES)
    assert convergence.evidence[0].values == {"rafnn": 0.2, "nn": 0.5, "pid": 0.9}


def test_slower_convergence_on_one_case_is_a_finding() -> None:
    results = paper_like_results()
    results[("payload", "rafnn")]["convergence_time"] = 0.6  # slower than nn's 0.5
    claim = check_claims(results)[0]
    assert claim.holds is False
    assert "payload" in claim.detail and "nn" in claim.detail
    assert "pid" not in claim.detail  # 0.6 is still below pid's 0.9


def test_never_converging_is_slower_than_converging() -> None:
    results = paper_like_results()
    for case in CASES:
        results[(case, "pid")]["convergence_time"] = math.nan
    assert check_claims(results)[0].holds is True
    results[("simulation", "rafnn")]["convergence_time"] = math.nan
    assert check_claims(results)[0].holds is False


def test_rougher_torque_fails_the_smoothness_claim() -> None:
    results = paper_like_results()
    results[("disturbance", "rafnn")]["window.excess_torque_variation"] = 600.0
    claim = check_claims(results)[1]
    assert claim.holds is False
    assert "disturbance" in claim.detail


@pytest.mark.parametrize(
    ("rafnn_ratio", "pid_ratio", "expected"),
    [(1.5, 3.0, True), (1.51, 4.0, False), (1.2, 2.99, False), (1.0, 10.0, True)],
)
def test_disturbance_claim_thresholds(rafnn_ratio: float, pid_ratio: float, expected: bool) -> None:
    results = paper_like_results()
    results[("disturbance", "rafnn")]["ratio.rms_error"] = rafnn_ratio
    results[("disturbance", "pid")]["ratio.rms_error"] = pid_ratio
    claim = disturbance_claim(results, ClaimSettings())
    assert claim.holds is expected
    values = claim.evidence[0].values
    assert values["rafnn"] == rafnn_ratio and values["pid"] == pid_ratio
    assert values["slightly_affected_max_ratio"] == 1.5 and values["seriously_affected_min_ratio"] == 3.0


def test_disturbance_claim_against_the_undisturbed_case() -> None:
    results = paper_like_results()
    results[("disturbance", "rafnn")]["window.rms_error"] = 0.012  # 1.2 x simulation
    results[("disturbance", "pid")]["window.rms_error"] = 0.05  # 5 x simulation
    settings = ClaimSettings(disturbance_reference_case="simulation")
    claim = disturbance_claim(results, settings)
    assert claim.holds is True
    assert claim.evidence[0].values["rafnn"] == pytest.approx(1.2)
    assert claim.evidence[0].values["pid"] == pytest.approx(5.0)


def test_missing_controller_means_not_evaluated() -> None:
    results = {key: value for key, value in paper_like_results().items() if key[1] != "nn"}
    claims = check_claims(results)
    assert claims[0].holds is None and claims[1].holds is None
    assert "no run of nn on simulation" in claims[0].detail
    assert claims[2].holds is True  # claim 3 does not involve nn
    assert not claims_hold(claims)


def test_a_failure_elsewhere_beats_missing_data() -> None:
    results = paper_like_results()
    del results[("payload", "nn")]
    results[("simulation", "rafnn")]["convergence_time"] = 5.0
    claim = check_claims(results)[0]
    assert claim.holds is False
    assert "not evaluated: no run of nn on payload" in claim.detail


def test_missing_metric_and_nan_ratio_are_not_evaluated() -> None:
    results = paper_like_results()
    del results[("disturbance", "pid")]["ratio.rms_error"]
    assert "pid on disturbance has no ratio.rms_error" in check_claims(results)[2].detail
    results[("disturbance", "pid")]["ratio.rms_error"] = math.nan
    assert check_claims(results)[2].holds is None


@pytest.mark.parametrize(
    "fields",
    [
        {"slightly_affected_max_ratio": 3.0, "seriously_affected_min_ratio": 2.0},
        {"slightly_affected_max_ratio": 0.5},
        {"smoothness_metric": "window.torque_total_variation_joints"},
        {"convergence_metric": "settling"},
        {"rivals": ()},
    ],
)
def test_settings_are_validated(fields: dict[str, object]) -> None:
    with pytest.raises(InputError):
        ClaimSettings(**fields)  # type: ignore[arg-type]
