"""Every metric of the registry against a plain-Python reference written from docs/metrics.md.

The signals are short (21 samples at 0.1 s) and every sample differs from its neighbours, so a
window that starts or ends one sample off, a total variation divided by the wrong duration, or a
convergence band crossed on the wrong side changes the value by far more than the tolerance. The
reference shares no code with analysis/metrics.py (loops over Python floats, no polars). A few
values are also worked out by hand below, for the window edges and the total variation.
"""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from rafnn_cli.analysis.metrics import METRICS, MetricsSettings, compute_metrics

DT = 0.1
TIMES = [round(k * DT, 10) for k in range(21)]  # 0.0 .. 2.0 s
SETTINGS = MetricsSettings(
    window_start=1.0,
    convergence_threshold=0.1,
    disturbance_onset=1.2,
    comparison_window=0.5,
    cutoff_frequency=2.0,
    disturbance_frequency=20.0,
)
SPECTRAL = "torque_high_frequency_fraction"  # Welch: tested against tones in test_metrics.py


def ideal_efforts() -> list[list[float]]:
    """τ*[k][j]: seeded random torques of their own (so τ − τ* differs from τ at every step)."""
    return np.random.default_rng(11).normal(0.0, 15.0, (len(TIMES), 3)).tolist()


def signals() -> tuple[list[list[float]], list[list[float]]]:
    """errors[k][j]: 0.1 (1 + 0.5 cos θ) on joint 1 (0.4 and 0.3 of it on joints 2, 3), θ with a
    0.5-s period phased so that every window's last sample (t = 1.1, 1.6, 2.0) is inside the 0.1-rad
    band and an earlier one is outside it: a finite convergence time in every scope; efforts[k][j]:
    seeded random torques (every step differs)."""
    rng = np.random.default_rng(7)
    errors = [
        [
            scale * 0.1 * (1.0 + 0.5 * math.cos(2.0 * math.pi * (t - 1.1) / 0.5 + phase))
            for scale, phase in ((1.0, 1.2 * math.pi), (0.4, 1.05 * math.pi), (0.3, 1.4 * math.pi))
        ]
        for t in TIMES
    ]
    efforts = rng.normal(0.0, 20.0, (len(TIMES), 3)).tolist()
    return errors, efforts


def frame_of(errors: list[list[float]], efforts: list[list[float]]) -> pl.DataFrame:
    columns: dict[str, list[float]] = {"time": TIMES}
    for j in range(3):
        columns[f"error_position_{j + 1}"] = [row[j] for row in errors]
        columns[f"effort_{j + 1}"] = [row[j] for row in efforts]
        columns[f"ideal_effort_{j + 1}"] = [row[j] for row in ideal_efforts()]
    return pl.DataFrame(columns)


# --- the reference -----------------------------------------------------------------------------


def indices(scope: str) -> list[int]:
    onset, length = SETTINGS.disturbance_onset, SETTINGS.comparison_window
    keep = {
        "": lambda t: True,
        "window": lambda t: t >= SETTINGS.window_start - 1e-9,
        "before": lambda t: onset - length - 1e-9 <= t < onset - 1e-9,
        "after": lambda t: onset - 1e-9 <= t < onset + length - 1e-9,
        "disturbance": lambda t: t >= onset + 0.5 - 1e-9,
    }[scope]
    return [k for k, t in enumerate(TIMES) if keep(t)]


def tracking(base: str, times: list[float], magnitude: list[float]) -> float:
    if base == "rms_error":
        return math.sqrt(sum(m * m for m in magnitude) / len(magnitude))
    if base == "max_error":
        return max(magnitude)
    if base == "iae":
        return sum(0.5 * (magnitude[k] + magnitude[k - 1]) * (times[k] - times[k - 1]) for k in range(1, len(times)))
    if base == "itae":
        weighted = [(t - times[0]) * m for t, m in zip(times, magnitude, strict=True)]
        return sum(0.5 * (weighted[k] + weighted[k - 1]) * (times[k] - times[k - 1]) for k in range(1, len(times)))
    if base == "convergence_time":
        above = [k for k, m in enumerate(magnitude) if m >= SETTINGS.convergence_threshold]
        if not above:
            return 0.0
        last = above[-1]
        if last == len(times) - 1:
            return math.nan
        fraction = (magnitude[last] - SETTINGS.convergence_threshold) / (magnitude[last] - magnitude[last + 1])
        return times[last] + fraction * (times[last + 1] - times[last]) - times[0]
    raise AssertionError(base)


def torque(base: str, times: list[float], rows: list[list[float]], joint: int | None) -> float:
    """joint None: the joint vector (‖τ‖, ‖Δτ‖, sum of the joints' mean square rates)."""
    duration = times[-1] - times[0]
    if base in ("rms_torque", "peak_torque"):
        values = [abs(r[joint]) if joint is not None else math.sqrt(sum(x * x for x in r)) for r in rows]
        return max(values) if base == "peak_torque" else math.sqrt(sum(v * v for v in values) / len(values))
    steps = [[rows[k][j] - rows[k - 1][j] for j in range(3)] for k in range(1, len(rows))]
    if base == "torque_total_variation":
        if joint is not None:
            return sum(abs(s[joint]) for s in steps) / duration
        return sum(math.sqrt(sum(x * x for x in s)) for s in steps) / duration
    if base == "rms_torque_rate":
        rates = [[s[j] / (times[k + 1] - times[k]) for j in range(3)] for k, s in enumerate(steps)]
        mean_square = [sum(r[j] ** 2 for r in rates) / len(rates) for j in range(3)]
        return math.sqrt(mean_square[joint]) if joint is not None else math.sqrt(sum(mean_square))
    raise AssertionError(base)


def amplitude(times: list[float], errors: list[float]) -> float:
    """sqrt(a² + b²) of the least-squares e ≈ c + a sin ωt + b cos ωt: the normal equations by Cramer's rule."""
    omega = SETTINGS.disturbance_frequency
    assert omega is not None
    rows = [[1.0, math.sin(omega * t), math.cos(omega * t)] for t in times]
    gram = [[sum(r[i] * r[k] for r in rows) for k in range(3)] for i in range(3)]
    right = [sum(r[i] * e for r, e in zip(rows, errors, strict=True)) for i in range(3)]

    def det(m: list[list[float]]) -> float:
        return (
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        )

    def replaced(column: int) -> list[list[float]]:
        return [[right[i] if k == column else gram[i][k] for k in range(3)] for i in range(3)]

    a, b = det(replaced(1)) / det(gram), det(replaced(2)) / det(gram)
    return math.sqrt(a * a + b * b)


def ratio(after: float, before: float) -> float:
    """after / before; 1 when both are 0 (docs/metrics.md)."""
    if before == 0:
        return 1.0 if after == 0 else math.inf
    return after / before


def reference_value(name: str, errors: list[list[float]], efforts: list[list[float]]) -> float | list[float]:
    spec = METRICS[name]
    if spec.scope == "ratio":
        after = reference_value(name.replace("ratio.", "after.", 1), errors, efforts)
        before = reference_value(name.replace("ratio.", "before.", 1), errors, efforts)
        if spec.per_joint:
            return [ratio(a, b) for a, b in zip(after, before, strict=True)]
        return ratio(after, before)
    keep = indices(spec.scope)
    times = [TIMES[k] for k in keep]
    if spec.base == "error_amplitude":
        joints = [amplitude(times, [errors[k][j] for k in keep]) for j in range(3)]
        return joints if spec.per_joint else math.sqrt(sum(a * a for a in joints))
    if spec.base == "excess_torque_variation":
        ideal = ideal_efforts()
        rows = [[efforts[k][j] - ideal[k][j] for j in range(3)] for k in keep]
        if spec.per_joint:
            return [torque("torque_total_variation", times, rows, j) for j in range(3)]
        return torque("torque_total_variation", times, rows, None)
    if spec.base in ("rms_torque", "peak_torque", "torque_total_variation", "rms_torque_rate"):
        rows = [efforts[k] for k in keep]
        if spec.per_joint:
            return [torque(spec.base, times, rows, j) for j in range(3)]
        return torque(spec.base, times, rows, None)
    if spec.per_joint:
        return [tracking(spec.base, times, [abs(errors[k][j]) for k in keep]) for j in range(3)]
    return tracking(spec.base, times, [math.sqrt(sum(x * x for x in errors[k])) for k in keep])


# --- the tests ---------------------------------------------------------------------------------


def test_the_windows_hold_the_samples_docs_metrics_md_says() -> None:
    """Worked by hand: window t ≥ 1.0 is samples 10..20; before [0.7, 1.2) is 7..11, after [1.2, 1.7) 12..16;
    the disturbance's fit t ≥ 1.7 is 17..20."""
    assert indices("window") == list(range(10, 21))
    assert indices("before") == list(range(7, 12))
    assert indices("after") == list(range(12, 17))
    assert indices("disturbance") == list(range(17, 21))  # t ≥ onset + 0.5 s = 1.7 s


NAMES = sorted(name for name, spec in METRICS.items() if spec.base != SPECTRAL)


@pytest.mark.parametrize("name", NAMES)
def test_metric_equals_the_reference(name: str) -> None:
    errors, efforts = signals()
    computed = compute_metrics(frame_of(errors, efforts), SETTINGS).get(name)
    expected = reference_value(name, errors, efforts)
    assert np.all(np.isfinite(expected)), "the signals are chosen so that every metric is a finite number"
    if METRICS[name].base == "convergence_time" and not METRICS[name].per_joint and METRICS[name].scope != "ratio":
        assert expected > 0.0, "the joint vector leaves the band in every window"
    np.testing.assert_allclose(computed, expected, rtol=1e-9, atol=1e-12)


def test_every_scope_and_base_is_covered() -> None:
    covered = {(METRICS[n].scope, METRICS[n].base) for n in NAMES}
    assert {scope for scope, _ in covered} == {"", "window", "before", "after", "ratio", "disturbance"}
    assert len(NAMES) == len(METRICS) - 2 * 2  # only the spectral fraction (run, window; vector, joints) left out


def test_total_variation_by_hand() -> None:
    """τ1 = 0, 10, 0, 10, ... over t = 0 .. 2 s (20 steps of 10 N m): TV = 200 / 2 s = 100 N m/s over
    the run; the window t ≥ 1 s holds samples 10..20: 10 steps over 1 s = 100 N m/s again, while a
    window one sample too long (9..20: 11 steps / 1.1 s) or too short (11..20: 9 steps / 0.9 s) would
    also give 100 — so τ is made to stop toggling at t = 1.5 s: run 15 steps / 2 s = 75, window
    5 steps / 1 s = 50 (one too long: 6 / 1.1 = 54.5; dividing by the sample count 11: 45.5)."""
    toggling = [[10.0 * (k % 2) if TIMES[k] <= 1.5 + 1e-9 else 10.0 * (15 % 2), 0.0, 0.0] for k in range(21)]
    errors = [[0.0, 0.0, 0.0] for _ in TIMES]
    result = compute_metrics(
        frame_of(errors, toggling), SETTINGS, ["torque_total_variation_joints", "window.torque_total_variation"]
    )
    assert result.get("torque_total_variation_joints") == pytest.approx([75.0, 0.0, 0.0], rel=1e-12)
    assert result.get("window.torque_total_variation") == pytest.approx(50.0, rel=1e-12)


def test_convergence_band_and_window_start_by_hand() -> None:
    """|e1| = 0.5, 0.3, 0.2, 0.12, 0.1, 0.1, 0.08, 0.05, then 0.01: the band is |e| < 0.1, so both
    samples at exactly 0.1 are outside it; the last one is at t = 0.5 and the crossing, interpolated
    toward the next sample (0.08), is 0.5 + (0.1 − 0.1)/(0.1 − 0.08) · 0.1 = 0.5 s (a band that let
    0.1 in would give 0.4 s). In the window t ≥ 1 s the error is in the band from its first sample: 0."""
    e1 = [0.5, 0.3, 0.2, 0.12, 0.1, 0.1, 0.08, 0.05] + [0.01] * 13
    errors = [[value, 0.0, 0.0] for value in e1]
    efforts = [[0.0, 0.0, 0.0] for _ in TIMES]
    names = ["convergence_time_joints", "window.convergence_time"]
    result = compute_metrics(frame_of(errors, efforts), SETTINGS, names)
    assert result.get("convergence_time_joints") == pytest.approx([0.5, 0.0, 0.0], abs=1e-12)
    assert result.get("window.convergence_time") == 0.0
