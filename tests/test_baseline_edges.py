"""The regression gate on its edges: the tolerance exactly at the limit, a requested metric the
baseline lacks, the direction of "worse" for lower- and higher-is-better metrics, the absolute floor.

Values are chosen exactly representable in binary so that "at the limit" is exact: baseline 1.0,
current 1.25 is a change of exactly +0.25.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from rafnn_cli.analysis import baseline as gate
from rafnn_cli.analysis.baseline import BaselineRecord, compare_to_baseline, relative_change
from rafnn_cli.analysis.metrics import metric_spec


def record(metrics: dict, case: str = "simulation", controller: str = "rafnn") -> BaselineRecord:
    return BaselineRecord(case, controller, None, metrics)


@pytest.mark.parametrize(
    ("current", "passed"),
    [
        (1.25, True),  # +25 % with a 25 % tolerance: at the limit, not beyond it
        (1.25 + 2**-40, False),  # just beyond
        (0.5, True),  # −50 %: better, whatever the tolerance
        (1.0, True),
    ],
)
def test_tolerance_at_the_limit_lower_is_better(current: float, passed: bool) -> None:
    result = compare_to_baseline([record({"window.rms_error": current})], [record({"window.rms_error": 1.0})], 0.25)
    assert result.passed is passed
    assert result.compared == 1
    if not passed:
        [regression] = result.regressions
        assert regression.relative_change > 0.25


EPSILON = 2.0**-52  # sys.float_info.epsilon: the ulp of 1.0 (and of 1.25, 1.5)


@pytest.mark.parametrize(("ulps", "passed"), [(16, True), (17, False)])
def test_the_tolerance_rounding_slack_is_sixteen_ulps(ulps: int, passed: bool) -> None:
    """A change of 25 % + k ε (exact: 1.25 + k ε − 1.0) against a 25 % tolerance: up to 16 ε is the
    rounding of the tolerance and passes (16 ε × max(1, tolerance)), 17 ε fails; in both directions."""
    current = 1.25 + ulps * EPSILON
    assert relative_change(1.0, current) == 0.25 + ulps * EPSILON
    result = compare_to_baseline([record({"window.rms_error": current})], [record({"window.rms_error": 1.0})], 0.25)
    assert result.passed is passed


@pytest.mark.parametrize(("ulps", "passed"), [(16, True), (17, False)])
def test_the_tolerance_rounding_slack_when_higher_is_better(
    monkeypatch: pytest.MonkeyPatch, ulps: int, passed: bool
) -> None:
    """−50 % − k ε (0.5 − k ε against 1.0, exact) at a 50 % tolerance: 16 ε passes, 17 ε fails."""
    higher_is_better(monkeypatch, "window.rms_error")
    current = 0.5 - ulps * EPSILON
    assert relative_change(1.0, current, lower_is_better=False) == -0.5 - ulps * EPSILON
    result = compare_to_baseline([record({"window.rms_error": current})], [record({"window.rms_error": 1.0})], 0.5)
    assert result.passed is passed


def test_tolerance_zero_flags_any_worsening_beyond_the_floor() -> None:
    base = [record({"window.rms_error": 1.0})]
    assert compare_to_baseline([record({"window.rms_error": 1.0})], base, 0.0).passed
    assert not compare_to_baseline([record({"window.rms_error": 1.0 + 2**-30})], base, 0.0).passed


def test_a_requested_metric_the_baseline_lacks_fails_the_gate() -> None:
    current = [record({"window.rms_error": 1.0, "window.max_error": 2.0})]
    base = [record({"window.rms_error": 1.0})]
    result = compare_to_baseline(current, base, 0.05, metrics=["window.rms_error", "window.max_error"])
    assert not result.passed
    [missing] = result.missing
    assert (missing.metric, missing.reason) == ("window.max_error", "not in the baseline")
    assert result.compared == 1


def test_a_baseline_metric_not_requested_is_not_compared() -> None:
    current = [record({"window.rms_error": 1.0, "window.max_error": 9.0})]
    base = [record({"window.rms_error": 1.0, "window.max_error": 2.0})]
    assert compare_to_baseline(current, base, 0.05, metrics=["window.rms_error"]).passed


def higher_is_better(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """Make ``name`` a higher-is-better metric for the gate (the registry has none yet)."""
    spec = dataclasses.replace(metric_spec(name), lower_is_better=False)
    original = gate.metric_spec
    monkeypatch.setattr(gate, "metric_spec", lambda n: spec if n == name else original(n))


@pytest.mark.parametrize(
    ("current", "passed"),
    [
        (0.75, True),  # −25 % with 25 % tolerance: at the limit
        (0.75 - 2**-40, False),  # a drop beyond it is worse when higher is better
        (2.0, True),  # a rise is better
    ],
)
def test_direction_of_worse_when_higher_is_better(
    monkeypatch: pytest.MonkeyPatch, current: float, passed: bool
) -> None:
    higher_is_better(monkeypatch, "window.rms_error")
    result = compare_to_baseline([record({"window.rms_error": current})], [record({"window.rms_error": 1.0})], 0.25)
    assert result.passed is passed


def test_nan_is_the_worst_value_in_either_direction(monkeypatch: pytest.MonkeyPatch) -> None:
    assert relative_change(1.0, math.nan, lower_is_better=True) == math.inf
    assert relative_change(1.0, math.nan, lower_is_better=False) == -math.inf
    higher_is_better(monkeypatch, "window.rms_error")
    result = compare_to_baseline([record({"window.rms_error": math.nan})], [record({"window.rms_error": 1.0})], 0.25)
    assert not result.passed


def test_relative_change_is_signed_and_relative_to_the_baseline_magnitude() -> None:
    assert relative_change(2.0, 3.0) == 0.5
    assert relative_change(2.0, 1.0) == -0.5
    assert relative_change(-2.0, -1.0) == 0.5  # a negative baseline: divided by |baseline|
    assert relative_change(0.0, -0.5) == -math.inf
    assert relative_change(math.inf, 1.0) == -math.inf


def test_absolute_floor() -> None:
    """Changes of at most 1e-12 in absolute value are no change, even from a baseline of 0."""
    assert relative_change(1e-13, 9e-13) == 0.0
    assert relative_change(0.0, 1e-12) == 0.0
    assert relative_change(0.0, 2e-12) == math.inf
    base = [record({"window.rms_error": 0.0})]
    assert compare_to_baseline([record({"window.rms_error": 5e-13})], base, 0.0).passed
    assert not compare_to_baseline([record({"window.rms_error": 5e-12})], base, 0.0).passed


def test_every_joint_of_a_list_is_compared() -> None:
    base = [record({"rms_error_joints": [1.0, 1.0, 1.0]})]
    result = compare_to_baseline([record({"rms_error_joints": [1.0, 1.0, 1.5]})], base, 0.25)
    assert result.compared == 3
    assert [r.metric for r in result.regressions] == ["rms_error_joints[3]"]
    result = compare_to_baseline([record({"rms_error_joints": [1.0, 1.0]})], base, 0.25)
    assert [m.reason for m in result.missing] == ["3 joints in the baseline, 2 now"]
    result = compare_to_baseline([record({"rms_error_joints": [1.0, 1.0, 1.0, 1.0]})], base, 0.25)
    assert [m.reason for m in result.missing] == ["3 joints in the baseline, 4 now"]
    assert result.compared == 0


def test_non_finite_values_are_saved_with_their_sign() -> None:
    from rafnn_cli.analysis.baseline import records_from_document, save_baseline

    document = save_baseline([record({"window.rms_error": math.inf, "convergence_time": -math.inf})])
    assert document["records"][0]["metrics"] == {"window.rms_error": "inf", "convergence_time": "-inf"}
    [back] = records_from_document(document, "test")
    assert back.metrics == {"window.rms_error": math.inf, "convergence_time": -math.inf}
