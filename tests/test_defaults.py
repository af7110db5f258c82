"""One source of defaults: a case's [metrics] and [claims] tables and the code agree by construction."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from msgspec.structs import asdict

from rafnn_cli._resources import resource_dir
from rafnn_cli.analysis.claims import ClaimSettings
from rafnn_cli.analysis.comparison import metrics_settings
from rafnn_cli.analysis.metrics import MetricsSettings
from rafnn_cli.case_tables import CLAIMS_DEFAULTS, METRICS_DEFAULTS
from rafnn_cli.config import parse_case
from tests.cli_helpers import assert_one_line_error, invoke


def test_a_case_without_metrics_or_claims_tables_is_measured_with_the_code_defaults() -> None:
    document = tomllib.loads((resource_dir("pipelines") / "simulation.toml").read_text())
    del document["metrics"], document["claims"]
    case = parse_case(document, "bare.toml")
    assert metrics_settings(case) == MetricsSettings()
    assert dict(case.metrics) == asdict(METRICS_DEFAULTS)
    assert dict(case.claims) == asdict(CLAIMS_DEFAULTS)


def test_the_settings_defaults_are_the_table_defaults() -> None:
    code = MetricsSettings()
    assert {name: getattr(code, name) for name in asdict(METRICS_DEFAULTS)} == asdict(METRICS_DEFAULTS)
    claims = ClaimSettings()
    assert claims.slightly_affected_max_ratio == CLAIMS_DEFAULTS.slightly_affected_max_ratio
    assert claims.seriously_affected_min_ratio == CLAIMS_DEFAULTS.seriously_affected_min_ratio


def test_the_shipped_cases_state_the_default_convergence_band() -> None:
    for name in ("simulation", "payload", "disturbance"):
        table = tomllib.loads((resource_dir("pipelines") / f"{name}.toml").read_text())["metrics"]
        assert table["convergence_threshold"] == METRICS_DEFAULTS.convergence_threshold


@pytest.mark.parametrize(
    ("override", "fragments"),
    [
        (
            "metrics.convergence_threshold=0",
            ("pipelines/simulation.toml: metrics.convergence_threshold", "must be > 0"),
        ),
        ("metrics.window_start=-1.5", ("metrics.window_start", "must be >= 0 (got -1.5)")),
        ("metrics.cutoff_frequency='fast'", ("metrics.cutoff_frequency", "must be a number (got 'fast')")),
        ("metrics.cutoff_frequency=inf", ("metrics.cutoff_frequency", "must be a finite number")),
        ("metrics.convergence_treshold=0.1", ("metrics.convergence_treshold", "unknown key")),
        ("claims.reference_case=3", ("claims.reference_case", "must be a string (got 3)")),
        ("claims.slightly_affected_max_ratio=true", ("claims.slightly_affected_max_ratio", "must be a number")),
    ],
)
def test_a_bad_metrics_or_claims_value_is_one_line_naming_file_and_key(
    tmp_path: Path, override: str, fragments: tuple[str, ...]
) -> None:
    result = invoke("simulate", "--controller", "pid", "--runs", tmp_path, "--set", override)
    assert_one_line_error(result, *fragments)
    assert list(tmp_path.iterdir()) == []


def test_the_tables_are_read_into_the_case() -> None:
    document = tomllib.loads((resource_dir("pipelines") / "disturbance.toml").read_text())
    document["metrics"]["window_start"] = 2  # an integer is a number
    document["claims"]["reference_case"] = "simulation"
    case = parse_case(document, "x.toml")
    assert case.metrics["window_start"] == 2.0 and isinstance(case.metrics["window_start"], float)
    assert case.claims["reference_case"] == "simulation"
