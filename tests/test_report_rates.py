"""The sample-rate section: the rate from which each gain set's torque is as smooth as in
continuous time, and the flag that every row ran for the same time."""

from __future__ import annotations

import math

from rafnn_cli.report.build import SMOOTH_FACTOR, _smooth_rates
from rafnn_cli.report.rate_study import RateResult


def _result(gain_set: str, rate: float, tv: float, status: str = "completed") -> RateResult:
    return RateResult(gain_set, rate, 60.0, status, None, None, 0.01, 100.0, 100.0, tv, 1.5, "0" * 64)


def test_the_lowest_rate_within_the_factor_of_the_continuous_variation() -> None:
    results = [
        _result("literal", 1000.0, 9e5),
        _result("literal", 2000.0, 500.0, status="diverged"),  # smooth while it lasted: not counted
        _result("literal", 5000.0, 100.0 * SMOOTH_FACTOR),  # at the limit: counted
        _result("literal", 10000.0, 120.0),
        _result("literal", math.inf, 100.0),
        _result("robust", 1000.0, 100.0 * SMOOTH_FACTOR * 1.01),
        _result("robust", math.inf, 100.0),
        _result("sampled-only", 1000.0, 1.0),  # no continuous row: no verdict
    ]
    rows = {row["gain_set"]: row for row in _smooth_rates(results)}
    assert rows["literal"]["smooth_at"] == "5 kHz"
    assert rows["robust"]["smooth_at"] == "none up to 1 kHz"
    assert rows["literal"]["continuous_tv"] == "100"
    assert "sampled-only" not in rows
