"""Each claim verdict on constructed results where it must hold and where it must fail, ties included.

Claims 1 and 2 need the subject's number below each rival's on every case by more than the claim's
resolution (convergence: 0.05 s; smoothness: a relative 5 %); a difference within it is a tie, not a
win, and a claim with a tie and no loss ties. Claim 3's bounds are inclusive ("ratio ≤ slightly", "ratio ≥
seriously"): a ratio exactly at a bound meets it. NaN convergence means "never converges".
"""

from __future__ import annotations

import math

import pytest

from rafnn_cli.analysis.claims import ClaimSettings, convergence_claim, disturbance_claim, smoothness_claim

CASES = ("simulation", "payload", "disturbance")
SETTINGS = ClaimSettings()  # subject rafnn, rivals nn and pid, victim pid, slightly ≤ 1.5, seriously ≥ 3
RATIO_ONLY = ClaimSettings(amplitude_metric=None)  # claim 3's ratio rule alone (no paired amplitude part)


def results(metric: str, subject: float, nn: float, pid: float, case_of_change: str = "payload") -> dict:
    """rafnn 1.0 / nn 2.0 / pid 3.0 on every case except ``case_of_change``, which gets the given values."""
    table = {}
    for case in CASES:
        values = (subject, nn, pid) if case == case_of_change else (1.0, 2.0, 3.0)
        for controller, value in zip(("rafnn", "nn", "pid"), values, strict=True):
            table[(case, controller)] = {metric: value}
    return table


@pytest.mark.parametrize(
    ("claim", "metric"),
    [(convergence_claim, "convergence_time"), (smoothness_claim, "window.excess_torque_variation")],
)
@pytest.mark.parametrize(
    ("subject", "nn", "pid", "status"),
    [
        (1.0, 2.0, 3.0, "holds"),  # below both
        (2.0, 2.0, 3.0, "tie"),  # equal to nn: not faster / smoother
        (3.0, 4.0, 3.0, "tie"),  # equal to pid
        (2.0 - 1e-12, 2.0, 3.0, "tie"),  # below by a hair: within the resolution
        (1.97, 2.0, 3.0, "tie"),  # 0.03 s, 1.5 %: within both resolutions
        (1.9, 2.0, 3.0, "holds"),  # 0.1 s, 5.1 %: beyond both
        (2.5, 2.0, 3.0, "fails"),  # between the rivals
        (4.0, 2.0, 3.0, "fails"),  # above both
    ],
)
def test_beats_every_rival_on_every_case(
    claim, metric: str, subject: float, nn: float, pid: float, status: str
) -> None:
    result = claim(results(metric, subject, nn, pid), SETTINGS)
    assert result.status == status, result.detail
    assert result.holds is {"holds": True, "fails": False, "tie": None}[status]
    if status != "holds":
        assert "payload" in result.detail


@pytest.mark.parametrize(
    ("subject", "nn", "pid", "holds"),
    [
        (math.nan, 2.0, 3.0, False),  # the subject never converges
        (1.0, math.nan, 3.0, True),  # a rival that never converges is slower than any number
        (1.0, math.nan, math.nan, True),
        (math.nan, math.nan, 3.0, False),  # both never: not faster
    ],
)
def test_never_converging(subject: float, nn: float, pid: float, holds: bool) -> None:
    result = convergence_claim(results("convergence_time", subject, nn, pid), SETTINGS)
    assert result.holds is holds, result.detail


def test_a_failure_on_the_first_or_last_case_is_found() -> None:
    for case in (CASES[0], CASES[-1]):
        result = smoothness_claim(results("window.excess_torque_variation", 5.0, 2.0, 3.0, case), SETTINGS)
        assert result.holds is False
        assert case in result.detail


def ratios(rafnn: float, pid: float) -> dict:
    return {("disturbance", "rafnn"): {"ratio.rms_error": rafnn}, ("disturbance", "pid"): {"ratio.rms_error": pid}}


@pytest.mark.parametrize(
    ("rafnn", "pid", "holds"),
    [
        (1.5, 3.0, True),  # both exactly at their bounds: met (≤, ≥)
        (1.5 + 1e-12, 3.0, False),  # the subject just above 'slightly'
        (1.5, 3.0 - 1e-12, False),  # the victim just below 'seriously'
        (0.5, 10.0, True),
        (2.0, 10.0, False),
        (1.0, 2.0, False),
        (math.inf, 10.0, False),
        (1.0, math.inf, True),
    ],
)
def test_disturbance_bounds_are_inclusive(rafnn: float, pid: float, holds: bool) -> None:
    result = disturbance_claim(ratios(rafnn, pid), RATIO_ONLY)
    assert result.holds is holds, result.detail


def test_disturbance_against_the_undisturbed_case_divides_the_right_way() -> None:
    """ratio = window.rms_error on the disturbance case / the same on the simulation case: rafnn
    0.012 / 0.01 = 1.2 (≤ 1.5), pid 0.05 / 0.01 = 5 (≥ 3): holds. Inverted (0.01 / 0.012 = 0.83 and
    0.2) it would fail on pid."""
    settings = ClaimSettings(disturbance_reference_case="simulation", amplitude_metric=None)
    table = {
        ("disturbance", "rafnn"): {"window.rms_error": 0.012},
        ("simulation", "rafnn"): {"window.rms_error": 0.01},
        ("disturbance", "pid"): {"window.rms_error": 0.05},
        ("simulation", "pid"): {"window.rms_error": 0.01},
    }
    result = disturbance_claim(table, settings)
    assert result.holds is True, result.detail
    assert result.evidence[0].values["rafnn"] == pytest.approx(1.2)
    assert result.evidence[0].values["pid"] == pytest.approx(5.0)
    table[("simulation", "rafnn")] = {"window.rms_error": 0.0}
    assert disturbance_claim(table, settings).holds is False  # 0.012 / 0 = inf: not slightly affected
    table[("disturbance", "rafnn")] = {"window.rms_error": 0.0}  # 0 / 0: unaffected, ratio 1
    both_zero = disturbance_claim(table, settings)
    assert both_zero.evidence[0].values["rafnn"] == 1.0 and both_zero.holds is True


def test_the_disturbance_claim_says_what_its_ratio_is() -> None:
    """The statement and the evidence name the ratio: the disturbance metric on the disturbance
    case, or, with a reference case, the reference metric on the two cases, disturbed over undisturbed."""
    alone = disturbance_claim(ratios(1.0, 5.0), RATIO_ONLY)
    assert alone.evidence[0].metric == "ratio.rms_error on disturbance"
    assert alone.statement.endswith("ratio = ratio.rms_error on disturbance.")
    settings = ClaimSettings(disturbance_reference_case="simulation", amplitude_metric=None)
    table = {
        (case, name): {"window.rms_error": 0.01} for case in ("disturbance", "simulation") for name in ("rafnn", "pid")
    }
    against = disturbance_claim(table, settings)
    assert against.evidence[0].metric == "window.rms_error on disturbance / window.rms_error on simulation"
    assert against.statement.endswith("ratio = window.rms_error on disturbance / window.rms_error on simulation.")


@pytest.mark.parametrize(
    ("rafnn", "pid", "status"),
    [(0.001, 0.01, "holds"), (0.01, 0.001, "fails"), (0.0100, 0.0104, "tie"), (0.001, math.nan, "not evaluated")],
)
def test_the_disturbance_claims_paired_amplitude_part(rafnn: float, pid: float, status: str) -> None:
    """Claim 3's ratio rule holds here (1.0 and 5.0); its paired part is RAFNN's
    disturbance.error_amplitude below PID's beyond a relative 5 % (NaN: not measured)."""
    table = ratios(1.0, 5.0)
    table[("disturbance", "rafnn")]["disturbance.error_amplitude"] = rafnn
    if not math.isnan(pid):
        table[("disturbance", "pid")]["disturbance.error_amplitude"] = pid
    result = disturbance_claim(table, SETTINGS)
    assert result.status == status, result.detail
    assert result.statement.endswith("and rafnn's disturbance.error_amplitude is below pid's.")
