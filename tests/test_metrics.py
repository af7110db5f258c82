"""Metrics on signals whose answer is known by hand."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from rafnn_cli.analysis.metrics import (
    HEADLINE_METRICS,
    METRICS,
    MetricsSettings,
    compute_metrics,
    headline,
    metric_spec,
    metric_value,
    metric_value_or_none,
)
from rafnn_cli.errors import InputError


def make_frame(time: np.ndarray, errors: np.ndarray, efforts: np.ndarray | None = None) -> pl.DataFrame:
    """A run frame from arrays: ``errors`` and ``efforts`` are (samples,) or (samples, joints)."""
    errors = errors.reshape(len(time), -1)
    efforts = np.zeros_like(errors) if efforts is None else efforts.reshape(len(time), -1)
    columns: dict[str, np.ndarray] = {"time": time}
    for j in range(errors.shape[1]):
        columns[f"position_{j + 1}"] = -errors[:, j]
        columns[f"velocity_{j + 1}"] = np.zeros(len(time))
        columns[f"effort_{j + 1}"] = efforts[:, j]
        columns[f"ref_position_{j + 1}"] = np.zeros(len(time))
        columns[f"error_position_{j + 1}"] = errors[:, j]
    return pl.DataFrame(columns)


def sample_times(duration: float, rate: float = 1000.0, endpoint: bool = False) -> np.ndarray:
    count = round(duration * rate) + (1 if endpoint else 0)
    return np.arange(count) / rate


RUN_ONLY = MetricsSettings(window_start=0.0)


# --- tracking -----------------------------------------------------------------------------------


def test_sine_rms_is_amplitude_over_root_two() -> None:
    time = sample_times(2.0)
    amplitude = 0.3
    sine = amplitude * np.sin(2 * np.pi * 5 * time)
    result = compute_metrics(make_frame(time, np.column_stack([sine, sine]), np.column_stack([sine, sine])), RUN_ONLY)
    assert result.get("rms_error_joints") == pytest.approx([amplitude / math.sqrt(2)] * 2, rel=1e-9)
    # the vector ‖e‖ = √2 A |sin|: its RMS is A
    assert result.get("rms_error") == pytest.approx(amplitude, rel=1e-9)
    assert result.get("rms_torque_joints") == pytest.approx([amplitude / math.sqrt(2)] * 2, rel=1e-9)
    assert result.get("max_error_joints") == pytest.approx([amplitude] * 2, rel=1e-6)
    assert result.get("peak_torque") == pytest.approx(amplitude * math.sqrt(2), rel=1e-6)


def test_rms_matches_plain_numpy() -> None:
    rng = np.random.default_rng(7)
    time = sample_times(3.0)
    errors = rng.standard_normal((len(time), 3))
    efforts = 10 * rng.standard_normal((len(time), 3))
    result = compute_metrics(make_frame(time, errors, efforts), MetricsSettings(window_start=1.0))
    steady = time >= 1.0
    assert result.get("window.rms_error_joints") == pytest.approx(np.sqrt(np.mean(errors[steady] ** 2, axis=0)))
    assert result.get("window.rms_error") == pytest.approx(np.sqrt(np.mean(np.sum(errors[steady] ** 2, axis=1))))
    assert result.get("rms_torque_joints") == pytest.approx(np.sqrt(np.mean(efforts**2, axis=0)))
    assert result.get("window.max_error_joints") == pytest.approx(np.abs(errors[steady]).max(axis=0))


def test_iae_and_itae_of_a_constant() -> None:
    time = sample_times(3.0, endpoint=True)
    level = 0.2
    frame = make_frame(time, np.full(len(time), level))
    result = compute_metrics(frame, MetricsSettings(window_start=1.0))
    assert result.get("iae") == pytest.approx(level * 3.0)
    assert result.get("itae") == pytest.approx(level * 3.0**2 / 2)
    # over the window t ≥ 1: duration 2 s, time counted from the window's start
    assert result.get("window.iae") == pytest.approx(level * 2.0)
    assert result.get("window.itae") == pytest.approx(level * 2.0**2 / 2)


def test_convergence_time_of_an_exponential_decay() -> None:
    tau, threshold = 0.1, 0.01
    time = sample_times(2.0)
    frame = make_frame(time, np.exp(-time / tau))
    settings = MetricsSettings(convergence_threshold=threshold)
    expected = tau * math.log(1 / threshold)
    assert metric_value(frame, "convergence_time", settings) == pytest.approx(expected, abs=1e-5)
    assert compute_metrics(frame, settings).get("convergence_time_joints") == pytest.approx([expected], abs=1e-5)


def test_convergence_time_of_the_vector_uses_the_norm() -> None:
    tau, threshold = 0.1, 0.01
    time = sample_times(2.0)
    decay = np.exp(-time / tau)
    frame = make_frame(time, np.column_stack([decay, decay]))
    # ‖e‖ = √2 e^{−t/τ} < threshold from t = τ ln(√2 / threshold)
    expected = tau * math.log(math.sqrt(2) / threshold)
    assert metric_value(frame, "convergence_time", MetricsSettings(convergence_threshold=threshold)) == pytest.approx(
        expected, abs=1e-5
    )


def test_convergence_time_never_and_always() -> None:
    time = sample_times(1.0)
    never = make_frame(time, np.full(len(time), 0.5))
    assert math.isnan(metric_value(never, "convergence_time"))
    always = make_frame(time, np.full(len(time), 1e-4))
    assert metric_value(always, "convergence_time") == 0.0


def test_before_after_ratio_of_an_error_that_doubles_at_the_onset() -> None:
    time = sample_times(2.0)
    level, onset = 0.05, 0.5
    errors = np.where(time < onset, level, 2 * level)
    settings = MetricsSettings(disturbance_onset=onset, comparison_window=0.3)
    result = compute_metrics(make_frame(time, errors), settings)
    assert result.get("before.rms_error") == pytest.approx(level)
    assert result.get("after.rms_error") == pytest.approx(2 * level)
    for base in ("rms_error", "max_error", "iae", "itae"):
        assert result.get(f"ratio.{base}") == pytest.approx(2.0), base
    assert result.get("ratio.rms_error_joints") == pytest.approx([2.0])
    assert headline(make_frame(time, errors), settings)["ratio.rms_error"] == pytest.approx(2.0)


def test_default_comparison_window_is_everything_before_the_onset() -> None:
    time = sample_times(2.0)
    errors = np.where(time < 0.4, 0.1, 0.3)
    # before = [0, 0.4) at 0.1; after = [0.4, 0.8) at 0.3 — the later error is not seen
    errors[time >= 0.8] = 5.0
    result = compute_metrics(make_frame(time, errors), MetricsSettings(disturbance_onset=0.4))
    assert result.get("ratio.rms_error") == pytest.approx(3.0)


def test_ratio_when_before_is_zero() -> None:
    time = sample_times(1.0)
    frame = make_frame(time, np.where(time < 0.5, 0.0, 0.1))
    assert metric_value(frame, "ratio.rms_error", MetricsSettings(disturbance_onset=0.5)) == math.inf


# --- effort and smoothness ----------------------------------------------------------------------


def test_total_variation_of_a_step() -> None:
    time = sample_times(2.0, endpoint=True)  # duration exactly 2 s
    first = np.where(time < 1.0, 0.0, 6.0)
    second = np.where(time < 1.0, 0.0, -8.0)
    result = compute_metrics(make_frame(time, np.zeros((len(time), 2)), np.column_stack([first, second])), RUN_ONLY)
    assert result.get("torque_total_variation_joints") == pytest.approx([3.0, 4.0])
    assert result.get("torque_total_variation") == pytest.approx(5.0)  # ‖(6, −8)‖ / 2 s


def test_rms_torque_rate_of_a_ramp() -> None:
    time = sample_times(1.0)
    frame = make_frame(time, np.zeros((len(time), 2)), np.column_stack([3 * time, 4 * time]))
    result = compute_metrics(frame, RUN_ONLY)
    assert result.get("rms_torque_rate_joints") == pytest.approx([3.0, 4.0])
    assert result.get("rms_torque_rate") == pytest.approx(5.0)


@pytest.mark.parametrize(("tone", "expected"), [(100.0, 1.0), (5.0, 0.0)])
def test_high_frequency_fraction_of_a_pure_tone(tone: float, expected: float) -> None:
    time = sample_times(4.0)
    torque = 7.0 + 20 * np.sin(2 * np.pi * tone * time)  # the offset is removed before the spectrum
    frame = make_frame(time, np.zeros(len(time)), torque)
    value = metric_value(frame, "torque_high_frequency_fraction", MetricsSettings(cutoff_frequency=20.0))
    assert value == pytest.approx(expected, abs=1e-3)


def test_high_frequency_fraction_of_the_vector_weights_by_power() -> None:
    time = sample_times(4.0)
    high = 10 * np.sin(2 * np.pi * 100 * time)
    low = 10 * np.sin(2 * np.pi * 3 * time)
    frame = make_frame(time, np.zeros((len(time), 2)), np.column_stack([high, low]))
    result = compute_metrics(frame, RUN_ONLY)
    assert result.get("torque_high_frequency_fraction_joints") == pytest.approx([1.0, 0.0], abs=1e-3)
    assert result.get("torque_high_frequency_fraction") == pytest.approx(0.5, abs=1e-3)


def test_constant_torque_has_no_high_frequency_power() -> None:
    time = sample_times(2.0)
    frame = make_frame(time, np.zeros(len(time)), np.full(len(time), 4.0))
    assert metric_value(frame, "torque_high_frequency_fraction") == 0.0
    assert metric_value(frame, "torque_total_variation") == 0.0


# --- API: names, registry, errors, speed --------------------------------------------------------


def test_every_computed_name_is_registered_and_documented() -> None:
    time = sample_times(2.0)
    frame = make_frame(time, 0.1 * np.sin(time), np.sin(time)).with_columns(ideal_effort_1=pl.col("time").cos())
    flat = compute_metrics(frame, MetricsSettings(disturbance_onset=0.5, disturbance_frequency=3.0)).as_dict()
    assert set(flat) == set(METRICS)
    for name, spec in METRICS.items():
        assert spec.name == name and spec.unit and spec.window and spec.formula
        assert isinstance(flat[name], list) == spec.per_joint
    without_onset = compute_metrics(frame).as_dict()
    assert not any(name.startswith(("before.", "after.", "ratio.", "disturbance.")) for name in without_onset)


def test_headline_names() -> None:
    time = sample_times(2.0)
    frame = make_frame(time, 0.1 * np.sin(time), np.sin(time))
    assert tuple(headline(frame)) == HEADLINE_METRICS
    assert tuple(headline(frame, MetricsSettings(disturbance_onset=0.5))) == (*HEADLINE_METRICS, "ratio.rms_error")
    assert tuple(headline(frame, MetricsSettings(disturbance_onset=0.5, disturbance_frequency=3.0))) == (
        *HEADLINE_METRICS,
        "ratio.rms_error",
        "disturbance.error_amplitude",
    )


@pytest.mark.parametrize("name", ["rms", "window.rms_torque_rate_joint", "ratio.rms_torque", "steady.rms_error"])
def test_unknown_metric_names_are_input_errors(name: str) -> None:
    with pytest.raises(InputError, match="unknown metric"):
        metric_spec(name)


def test_input_errors() -> None:
    time = sample_times(2.0)
    frame = make_frame(time, np.zeros(len(time)))
    with pytest.raises(InputError, match="disturbance onset"):
        metric_value(frame, "ratio.rms_error")
    with pytest.raises(InputError, match="per-joint"):
        metric_value(frame, "rms_error_joints")
    with pytest.raises(InputError, match="effort_1"):
        metric_value(frame.drop("effort_1"), "rms_torque")
    assert metric_value(frame.drop("effort_1"), "rms_error") == 0.0  # tracking needs no torque
    with pytest.raises(InputError, match="increasing"):
        metric_value(frame.reverse(), "rms_error")
    with pytest.raises(InputError, match=r"600 Hz is not below the Nyquist frequency 500 Hz of the log"):
        metric_value(frame, "torque_high_frequency_fraction", MetricsSettings(cutoff_frequency=600.0))
    with pytest.raises(InputError, match="error_position_j"):
        metric_value(frame.drop("error_position_1"), "rms_error")


def test_a_window_the_run_does_not_reach_is_unavailable_not_an_error() -> None:
    time = sample_times(2.0)
    frame = make_frame(time, np.zeros(len(time)))
    assert metric_value(frame, "window.rms_error", MetricsSettings(window_start=5.0)) is None
    assert metric_value(frame, "ratio.rms_error", MetricsSettings(disturbance_onset=1.5)) is None
    computed = compute_metrics(frame, MetricsSettings(window_start=5.0, disturbance_onset=1.5))
    assert "window_start" in computed.unavailable["window"] and "after window" in computed.unavailable["ratio"]
    assert computed.get("window.rms_error_joints") is None and computed.get("rms_error") == 0.0
    assert "window.rms_error" not in computed.as_dict() and "rms_error" in computed.as_dict()
    assert metric_value_or_none(frame, "window.rms_error_joints", MetricsSettings(window_start=5.0)) == [None]


@pytest.mark.parametrize(
    "fields",
    [{"convergence_threshold": 0.0}, {"cutoff_frequency": -1.0}, {"window_start": math.nan}, {"comparison_window": 0}],
)
def test_settings_are_validated(fields: dict[str, float]) -> None:
    with pytest.raises(InputError, match="MetricsSettings"):
        MetricsSettings(**fields)


def test_metric_value_or_none_when_the_window_is_not_reached() -> None:
    from rafnn_cli.analysis.metrics import metric_value_or_none

    time = sample_times(0.5)
    frame = make_frame(time, np.column_stack([0.1 * np.ones_like(time), 0.2 * np.ones_like(time)]))
    late = MetricsSettings(window_start=1.0)
    assert metric_value_or_none(frame, "window.rms_error_joints", late) == [None, None]
    assert metric_value_or_none(frame, "window.rms_error", late) is None
    early = MetricsSettings(window_start=0.0)
    assert metric_value_or_none(frame, "window.rms_error_joints", early) == pytest.approx([0.1, 0.2])


def test_high_frequency_fraction_of_a_constant_torque_is_zero() -> None:
    """A constant torque has no power once its mean is removed: the fraction above the cutoff is 0
    (not 0 / 0), for each joint and the vector."""
    time = sample_times(4.0)
    frame = make_frame(time, np.zeros((len(time), 2)), np.column_stack([np.full(len(time), 7.0), np.zeros(len(time))]))
    result = compute_metrics(frame, RUN_ONLY)
    assert result.get("torque_high_frequency_fraction_joints") == [0.0, 0.0]
    assert result.get("torque_high_frequency_fraction") == 0.0
