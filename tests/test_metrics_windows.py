"""The metrics' windows at the edges of a run: what a short run reports, and why.

A window the run does not reach is not an error but a result that says where and why (the count
of samples it holds, the onset before the run's start); a run that ends before ``window_start``
has its window metrics over the whole run (``compute_available``), worked out here by hand.
"""

from __future__ import annotations

import math

import polars as pl
import pytest

from rafnn_cli.analysis.metrics import (
    EDGE_TOLERANCE,
    METRICS,
    MetricsSettings,
    compute_available,
    compute_metrics,
    settings_for_log,
)
from rafnn_cli.errors import InputError

ERRORS = [0.1, -0.3, 0.2, 0.4, -0.1, 0.05, 0.3]  # joint 1; joints 2, 3 are half and a third of it


def frame(start: float = 0.0, dt: float = 0.1) -> pl.DataFrame:
    times = [round(start + k * dt, 10) for k in range(len(ERRORS))]
    columns: dict[str, list[float]] = {"time": times}
    for j, scale in enumerate((1.0, 0.5, 1.0 / 3.0)):
        columns[f"error_position_{j + 1}"] = [scale * e for e in ERRORS]
        columns[f"effort_{j + 1}"] = [10.0 * (j + 1) * e for e in ERRORS]
    return pl.DataFrame(columns)


def test_a_run_ending_before_the_window_has_its_window_metrics_over_the_whole_run() -> None:
    """0.6-s run, window_start 1 s: window.rms_error is the RMS of all samples (the vector norm per sample)."""
    values = compute_available(frame(), MetricsSettings(window_start=1.0), ["window.rms_error", "rms_error"])
    norm2 = [e * e * (1.0 + 0.25 + 1.0 / 9.0) for e in ERRORS]
    expected = math.sqrt(sum(norm2) / len(norm2))
    assert math.isclose(values["window.rms_error"], expected, rel_tol=1e-12)
    assert math.isclose(values["rms_error"], expected, rel_tol=1e-12)


def test_a_window_with_one_sample_says_how_many_it_holds() -> None:
    """window_start 0.6 s on a run ending at 0.6 s: one sample, unavailable, and the reason counts it."""
    metrics = compute_metrics(frame(), MetricsSettings(window_start=0.6), ["window.rms_error"])
    assert metrics.get("window.rms_error") is None
    why = metrics.unavailable["window"]
    assert "window_start" in why and "holds 1 sample(s)" in why and "[0, 0.6] s" in why
    none = compute_metrics(frame(), MetricsSettings(window_start=5.0), ["window.rms_error"])
    assert "holds 0 sample(s)" in none.unavailable["window"]


def test_an_onset_before_the_run_start_is_unavailable_with_the_reason() -> None:
    """A run from t = 1 s with the onset at 0.5 s (before its first sample): no before/after windows."""
    settings = MetricsSettings(window_start=0.0, disturbance_onset=0.5)
    metrics = compute_metrics(frame(start=1.0), settings, ["before.rms_error", "after.rms_error"])
    assert metrics.get("before.rms_error") is None and metrics.get("after.rms_error") is None
    assert "disturbance_onset" in metrics.unavailable["before"]
    assert "is not after the run's start 1 s" in metrics.unavailable["after"]


def test_the_ratio_metrics_are_unitless() -> None:
    """The registry: every ratio metric has unit 1 and a ratio formula; no other scope does."""
    for name, spec in METRICS.items():
        if name.startswith("ratio."):
            assert spec.unit == "1" and "after." in spec.formula, name
        else:
            assert not spec.formula.startswith("after."), name


def test_a_run_ending_before_the_window_has_no_disturbance_metrics_even_when_asked_for_alone() -> None:
    """A 6-ms run, window_start 1 s, the onset at 3 ms inside the run: the rule (docs/metrics.md,
    ``compute_available``) gives no before/after/ratio metrics, whichever names are asked for,
    and the run-scope RMS over all samples."""
    settings = MetricsSettings(window_start=1.0, disturbance_onset=0.003)
    norm2 = [e * e * (1.0 + 0.25 + 1.0 / 9.0) for e in ERRORS]
    for names in (["after.rms_error", "rms_error"], ["ratio.rms_error"], ["before.rms_error", "rms_error"]):
        values = compute_available(frame(dt=0.001), settings, names)
        assert not [name for name in values if name.split(".")[0] in ("before", "after", "ratio")], names
        if "rms_error" in names:
            assert math.isclose(values["rms_error"], math.sqrt(sum(norm2) / len(norm2)), rel_tol=1e-12)


def test_a_run_too_short_for_the_torque_spectrum_leaves_that_metric_out_and_says_why() -> None:
    """Seven samples (a run that diverged at once): Welch's segments need at least 8, so the
    high-frequency fraction is unavailable (in every scope, with the count of samples held) and
    every other metric is still there, over the whole run as compute_available's rule says."""
    spectral = {name for name in METRICS if "torque_high_frequency_fraction" in name}
    values = compute_available(frame(), MetricsSettings(window_start=1.0, cutoff_frequency=1.0))
    assert not spectral & set(values)
    assert {"rms_error", "window.rms_error", "torque_total_variation"} <= set(values)
    metrics = compute_metrics(frame(), MetricsSettings(window_start=0.0, cutoff_frequency=1.0))
    assert metrics.get("torque_high_frequency_fraction") is None
    assert metrics.get("window.torque_high_frequency_fraction_joints") is None
    why = metrics.unavailable["window.torque_high_frequency_fraction"]
    assert "welch_segment" in why and "holds 7 sample(s)" in why and "at least 8" in why
    assert metrics.get("window.rms_error") == values["window.rms_error"]
    eight = pl.concat([frame(), frame(start=0.7)])  # 14 samples: the spectrum is computed
    longer = compute_available(eight, MetricsSettings(window_start=0.0, cutoff_frequency=1.0))
    assert 0.0 <= longer["torque_high_frequency_fraction"] <= 1.0


def test_a_comparison_window_longer_than_the_time_before_the_onset_names_both_windows_edges() -> None:
    """Onset 0.3 s, L = 0.5 s on a run 0..0.6 s: the before window [-0.2, 0.3) starts before the run;
    L = 0.2 s: both fit; onset 0.4 s, L = 0.35 s: the after window [0.4, 0.75) ends after it."""
    names = ["before.rms_error", "after.rms_error"]
    long = compute_metrics(frame(), MetricsSettings(disturbance_onset=0.3, comparison_window=0.5), names)
    assert long.get("before.rms_error") is None
    assert long.unavailable["before"].endswith(
        "comparison_window: before window [-0.2, 0.3) starts before the run (0 s)"
    )
    fits = compute_metrics(frame(), MetricsSettings(disturbance_onset=0.3, comparison_window=0.2), names)
    assert fits.get("before.rms_error") is not None and fits.get("after.rms_error") is not None
    late = compute_metrics(frame(), MetricsSettings(disturbance_onset=0.4, comparison_window=0.35), names)
    assert late.unavailable["after"].endswith("comparison_window: after window [0.4, 0.75) ends after the run (0.6 s)")


def test_only_the_vector_metrics_say_how_the_joints_are_combined() -> None:
    """The registry's formula text: a vector metric (no ``_joints`` suffix) says which norm over
    the joints it uses; a per-joint metric has no such clause."""
    for name, spec in METRICS.items():
        assert ("the vector value uses" in spec.formula) == (not spec.per_joint), name
        assert spec.per_joint == name.endswith("_joints"), name


def test_an_after_window_ending_at_the_edge_tolerance_past_the_last_sample_fits() -> None:
    """Samples every 0.125 s (exact) to 1.625 s, onset 1 s: the after window's last sample is at
    onset + L − period. At exactly the last sample + EDGE_TOLERANCE it fits (the edge is inclusive,
    as the before window's is); one ulp of the end (ε) later it ends after the run."""
    run = pl.concat([frame(dt=0.125), frame(start=0.875, dt=0.125)])  # 14 samples, 0 to 1.625 s
    edge = 1.625 + EDGE_TOLERANCE
    length = edge + 0.125 - 1.0  # exact: onset + length − period == edge in floating point
    assert 1.0 + length - 0.125 == edge
    names = ["after.rms_error"]
    fits = compute_metrics(run, MetricsSettings(disturbance_onset=1.0, comparison_window=length), names)
    assert fits.get("after.rms_error") is not None, fits.unavailable
    beyond = MetricsSettings(disturbance_onset=1.0, comparison_window=length + 2.0**-52)
    assert "ends after the run (1.625 s)" in compute_metrics(run, beyond, names).unavailable["after"]


def test_the_stored_metrics_settings_of_a_log_are_used_and_a_null_one_is_skipped() -> None:
    """A log's ``metrics`` metadata (the settings its case was measured with): its numbers are
    used, a null one is as if absent, keys that are not settings are ignored; given values win."""
    stored = {"metrics": {"window_start": 2.5, "convergence_threshold": 0.02, "disturbance_onset": None, "x": "y"}}
    settings = settings_for_log(stored)
    assert (settings.window_start, settings.convergence_threshold) == (2.5, 0.02)
    assert settings.disturbance_onset is None and settings.cutoff_frequency == MetricsSettings().cutoff_frequency
    assert settings_for_log(stored, window_start=1.0, disturbance_onset=None).window_start == 1.0
    assert settings_for_log({"metrics": "not a table"}) == MetricsSettings()
    with pytest.raises(InputError, match=r"metadata metrics.window_start: expected a number, got 'soon'"):
        settings_for_log({"metrics": {"window_start": "soon"}})


def test_tracking_metrics_of_a_log_without_torques_need_no_effort_columns() -> None:
    """A log with no effort columns (a recorder that logs no torques): the run-scope tracking
    metrics are computed (the window is checked without asking for torques); a torque metric
    is an error naming the missing column."""
    bare = frame().drop([f"effort_{j}" for j in (1, 2, 3)])
    values = compute_available(bare, MetricsSettings(window_start=0.2), ["rms_error", "max_error"])
    assert values == compute_available(frame(), MetricsSettings(window_start=0.2), ["rms_error", "max_error"])
    with pytest.raises(InputError, match="effort_1"):
        compute_available(bare, MetricsSettings(window_start=0.2), ["rms_torque"])
