"""The lean metric path (only the named metrics, on the lean frame) equals the full one.

Full: every metric on the whole frame of the run (:func:`run_frame`, every column). Lean: the
named metrics on :func:`run_metrics_frame` (time, errors, efforts). Tolerance 0: each metric is
its own polars expression (or Welch call) on the same values, so the numbers must be identical.
"""

from __future__ import annotations

import math

import pytest

from rafnn_cli.analysis.comparison import metrics_settings
from rafnn_cli.analysis.metrics import METRICS, compute_available, headline_names, run_metrics_frame
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs.channels import run_frame
from rafnn_cli.runner import RunRequest, execute


def _same(a: float | list[float], b: float | list[float]) -> bool:
    if isinstance(a, list) or isinstance(b, list):
        return isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.fixture(scope="module", params=["disturbance-rafnn", "payload-pid", "short-nn"])
def run_and_settings(request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    name = request.param
    if name == "short-nn":  # stops before the window: the fallback (whole run as the window)
        case, controller = load_case("simulation", duration=0.6), "nn"
    else:
        case_name, controller = name.split("-")
        case = load_case(case_name, duration=4.0)
    run = execute(RunRequest(case, load_gain_set(controller), 0))
    return run, metrics_settings(case)


def test_lean_frame_holds_the_full_frames_metric_columns(run_and_settings) -> None:  # type: ignore[no-untyped-def]
    run, _ = run_and_settings
    full, lean = run_frame(run), run_metrics_frame(run)
    assert set(lean.columns) < set(full.columns)
    assert full.select(lean.columns).equals(lean)


def test_each_metric_alone_on_the_lean_frame_equals_the_full_path(run_and_settings) -> None:  # type: ignore[no-untyped-def]
    run, settings = run_and_settings
    full = compute_available(run_frame(run), settings)
    lean_frame = run_metrics_frame(run)
    assert full, "the full path computed nothing"
    for name in METRICS:
        lean = compute_available(lean_frame, settings, [name])
        assert (name in lean) == (name in full), name
        for computed, value in lean.items():  # the name, its twin, and what a ratio is made of
            assert _same(value, full[computed]), (name, computed, value, full[computed])


def test_headline_set_at_once_equals_the_full_path(run_and_settings) -> None:  # type: ignore[no-untyped-def]
    run, settings = run_and_settings
    full = compute_available(run_frame(run), settings)
    names = headline_names(settings)
    lean = compute_available(run_metrics_frame(run), settings, names)
    assert set(names) - set(lean) == set(names) - set(full)
    for name, value in lean.items():
        assert _same(value, full[name]), name


@pytest.mark.parametrize(("samples", "segment"), [(9000, 500), (9001, 501), (100, 8), (37, 37)])
def test_welch_density_equals_scipys_welch(samples: int, segment: int) -> None:
    import numpy as np
    from scipy.signal import welch

    from rafnn_cli.analysis.metrics import welch_density

    signals = np.random.default_rng(samples).normal(size=(samples, 3))
    signals -= signals.mean(axis=0)
    expected_frequencies, expected = welch(signals, fs=1000.0, window="hann", nperseg=segment, detrend=False, axis=0)
    frequencies, density = welch_density(signals, 1000.0, segment)
    np.testing.assert_array_equal(frequencies, expected_frequencies)
    np.testing.assert_allclose(density, expected, rtol=1e-12, atol=0)
