"""The regression gate: save, parse, compare."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from rafnn_cli.analysis.baseline import (
    SCHEMA,
    BaselineRecord,
    compare_to_baseline,
    parse_baseline,
    relative_change,
    save_baseline,
    write_baseline,
)
from rafnn_cli.errors import InputError


def records() -> list[BaselineRecord]:
    return [
        BaselineRecord(
            "simulation",
            "rafnn",
            "runs/simulation-rafnn.mcap",
            {"window.rms_error": 0.002, "convergence_time": 0.3, "rms_error_joints": [0.01, 0.02, 0.03]},
        ),
        BaselineRecord("simulation", "pid", None, {"window.rms_error": 0.02, "convergence_time": math.nan}),
    ]


def with_metric(record: BaselineRecord, name: str, value: float | list[float]) -> BaselineRecord:
    return BaselineRecord(record.case, record.controller, record.log, {**record.metrics, name: value})


def test_baseline_compared_with_itself_passes() -> None:
    result = compare_to_baseline(records(), records(), tolerance=0.05)
    assert result.passed
    assert result.compared == 7
    assert not result.regressions and not result.missing and not result.new_records


def test_degradation_beyond_tolerance_fails_naming_the_metric() -> None:
    current = records()
    current[0] = with_metric(current[0], "window.rms_error", 0.002 * 1.10)
    result = compare_to_baseline(current, records(), tolerance=0.05)
    assert not result.passed
    [regression] = result.regressions
    assert (regression.case, regression.controller, regression.metric) == ("simulation", "rafnn", "window.rms_error")
    assert regression.baseline == 0.002 and regression.current == pytest.approx(0.0022)
    assert regression.relative_change == pytest.approx(0.10)


def test_degradation_within_tolerance_and_improvement_pass() -> None:
    current = records()
    current[0] = with_metric(current[0], "window.rms_error", 0.002 * 1.04)
    current[1] = with_metric(current[1], "window.rms_error", 0.001)  # much better
    assert compare_to_baseline(current, records(), tolerance=0.05).passed


def test_per_joint_regression_names_the_joint() -> None:
    current = records()
    current[0] = with_metric(current[0], "rms_error_joints", [0.01, 0.03, 0.03])
    [regression] = compare_to_baseline(current, records()).regressions
    assert regression.metric == "rms_error_joints[2]"


def test_requested_metrics_only() -> None:
    current = records()
    current[0] = with_metric(current[0], "window.rms_error", 1.0)
    assert compare_to_baseline(current, records(), metrics=["convergence_time"]).passed
    with pytest.raises(InputError, match="unknown metric"):
        compare_to_baseline(current, records(), metrics=["speed"])


def test_missing_records_and_metrics_fail() -> None:
    baseline = records()
    current = [BaselineRecord("simulation", "rafnn", None, {"window.rms_error": 0.002}), baseline[1]]
    result = compare_to_baseline(current, baseline)
    assert not result.passed and not result.regressions
    assert {(item.metric, item.reason) for item in result.missing} == {
        ("convergence_time", "not in the current metrics"),
        ("rms_error_joints", "not in the current metrics"),
    }
    result = compare_to_baseline([baseline[0], BaselineRecord("payload", "nn", None, {})], baseline)
    assert [(item.case, item.controller, item.metric, item.reason) for item in result.missing] == [
        ("simulation", "pid", None, "no current run for this baseline record"),
        ("payload", "nn", None, "not in the baseline"),
    ]
    assert result.new_records == [("payload", "nn")]


def test_special_values() -> None:
    assert relative_change(0.0, 0.0) == 0.0
    assert relative_change(0.0, 1e-15) == 0.0  # below the absolute floor
    assert relative_change(0.0, 0.1) == math.inf
    assert relative_change(math.nan, math.nan) == 0.0
    assert relative_change(0.3, math.nan) == math.inf  # no longer converges: a regression
    assert relative_change(math.nan, 0.3) == -math.inf  # converges now: an improvement
    current = records()
    current[0] = with_metric(current[0], "convergence_time", math.nan)
    [regression] = compare_to_baseline(current, records()).regressions
    assert regression.metric == "convergence_time"


def test_save_write_parse_round_trip(tmp_path: Path) -> None:
    document = save_baseline(records())
    assert document["schema"] == SCHEMA
    assert document["records"][1]["metrics"]["convergence_time"] == "nan"
    path = tmp_path / "baseline.json"
    write_baseline(path, records())
    json.loads(path.read_text())  # strict JSON: no NaN literals
    parsed = parse_baseline(path)
    assert [record.key for record in parsed] == [("simulation", "rafnn"), ("simulation", "pid")]
    assert parsed[0] == records()[0]
    assert math.isnan(parsed[1].metrics["convergence_time"])  # type: ignore[arg-type]
    assert compare_to_baseline(parsed, records()).passed
    assert list(tmp_path.iterdir()) == [path]  # no temporary left behind


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "malformed JSON"),
        ("[]", "must be a JSON object"),
        (json.dumps({"schema": "rafnn.metrics/0", "records": []}), "schema must be"),
        (json.dumps({"schema": SCHEMA}), "records: missing"),
        (json.dumps({"schema": SCHEMA, "records": [{"case": "simulation", "metrics": {}}]}), "missing key.*controller"),
        (
            json.dumps({"schema": SCHEMA, "records": [{"case": "s", "controller": "c", "metrics": {"speed": 1}}]}),
            r"records\[0\].*unknown metric 'speed'",
        ),
        (
            json.dumps({"schema": SCHEMA, "records": [{"case": "s", "controller": "c", "metrics": {"iae": [1.0]}}]}),
            r"records\[0\]\.iae: expected a number",
        ),
        (
            json.dumps({"schema": SCHEMA, "records": [{"case": "s", "controller": "c", "metrics": {"iae_joints": 1}}]}),
            "expected a non-empty list",
        ),
        (
            json.dumps({"schema": SCHEMA, "records": [{"case": "s", "controller": "c", "metrics": {}}] * 2}),
            "duplicate record",
        ),
    ],
)
def test_malformed_baseline_is_an_input_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "baseline.json"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as caught:
        parse_baseline(path)
    assert str(caught.value).startswith(str(path))
    assert "\n" not in str(caught.value)


def test_missing_baseline_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        parse_baseline(tmp_path / "nope.json")


def test_tolerance_is_validated() -> None:
    with pytest.raises(InputError, match="tolerance"):
        compare_to_baseline(records(), records(), tolerance=-0.1)


def test_a_baseline_that_does_not_cover_the_comparison_fails_unless_allowed() -> None:
    current = records()
    empty = compare_to_baseline(current, [])
    assert not empty.passed and empty.compared == 0
    assert [(m.case, m.controller) for m in empty.missing] == [("simulation", "rafnn"), ("simulation", "pid")]
    assert not compare_to_baseline(current, [], allow_missing=True).passed  # nothing compared never passes
    partial = compare_to_baseline(current, records()[:1])  # one record of two
    assert not partial.passed and [(m.controller, m.reason) for m in partial.missing] == [
        ("pid", "not in the baseline")
    ]
    assert compare_to_baseline(current, records()[:1], allow_missing=True).passed
    fewer_metrics = [
        BaselineRecord(r.case, r.controller, r.log, {"window.rms_error": r.metrics["window.rms_error"]})
        for r in records()
    ]
    uncovered = compare_to_baseline(current, fewer_metrics)
    assert not uncovered.passed
    assert {(m.controller, m.metric, m.reason) for m in uncovered.missing} == {
        ("rafnn", "convergence_time", "not in the baseline"),
        ("rafnn", "rms_error_joints", "not in the baseline"),
        ("pid", "convergence_time", "not in the baseline"),
    }
    assert compare_to_baseline(current, fewer_metrics, allow_missing=True).passed


@pytest.mark.parametrize(
    ("baseline", "tolerance", "at", "over"),
    [
        (1.0, 0.05, 1.05, 1.0500001),
        (0.1, 0.05, 0.105, 0.10500001),
        (0.002, 0.1, 0.0022, 0.0022001),
        (3.0, 0.0, 3.0, 3.0000001),
    ],
)
def test_a_value_exactly_at_the_tolerance_passes_and_just_over_fails(
    baseline: float, tolerance: float, at: float, over: float
) -> None:
    def gate(value: float):
        return compare_to_baseline(
            [BaselineRecord("simulation", "pid", None, {"window.rms_error": value})],
            [BaselineRecord("simulation", "pid", None, {"window.rms_error": baseline})],
            tolerance=tolerance,
        )

    assert gate(at).passed, relative_change(baseline, at)
    assert not gate(over).passed


def test_save_baseline_never_replaces_a_file_without_replace(tmp_path: Path) -> None:
    path = tmp_path / "paper.json"
    path.write_text("committed\n")
    with pytest.raises(InputError, match="exists; pass --force"):
        write_baseline(path, records())
    assert path.read_text() == "committed\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper.json"]
    write_baseline(path, records(), replace=True)
    assert [record.key for record in parse_baseline(path)] == [record.key for record in records()]
