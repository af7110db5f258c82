"""One source of defaults: a case's [metrics] and [claims] tables and the code agree by construction."""

from __future__ import annotations

import dataclasses
import tomllib

from rafnn_cli._resources import resource_dir
from rafnn_cli.analysis.claims import ClaimSettings
from rafnn_cli.analysis.comparison import metrics_settings
from rafnn_cli.analysis.metrics import MetricsSettings
from rafnn_cli.config import CLAIMS_DEFAULTS, METRICS_DEFAULTS, parse_case


def test_a_case_without_metrics_or_claims_tables_is_measured_with_the_code_defaults() -> None:
    document = tomllib.loads((resource_dir("pipelines") / "simulation.toml").read_text())
    del document["metrics"], document["claims"]
    case = parse_case(document, "bare.toml")
    assert metrics_settings(case) == MetricsSettings()
    assert dict(case.metrics) == dataclasses.asdict(METRICS_DEFAULTS)
    assert dict(case.claims) == dataclasses.asdict(CLAIMS_DEFAULTS)


def test_the_settings_defaults_are_the_table_defaults() -> None:
    code = MetricsSettings()
    assert {name: getattr(code, name) for name in dataclasses.asdict(METRICS_DEFAULTS)} == dataclasses.asdict(
        METRICS_DEFAULTS
    )
    claims = ClaimSettings()
    assert claims.slightly_affected_max_ratio == CLAIMS_DEFAULTS.slightly_affected_max_ratio
    assert claims.seriously_affected_min_ratio == CLAIMS_DEFAULTS.seriously_affected_min_ratio


def test_the_shipped_cases_state_the_default_convergence_band() -> None:
    for name in ("simulation", "payload", "disturbance"):
        table = tomllib.loads((resource_dir("pipelines") / f"{name}.toml").read_text())["metrics"]
        assert table["convergence_threshold"] == METRICS_DEFAULTS.convergence_threshold
