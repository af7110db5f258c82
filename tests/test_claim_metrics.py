"""The claims' metrics on signals whose answer is known by hand, in the frame path.

- ``excess_torque_variation``: the total variation per second of τ − τ* (columns
  ``ideal_effort_j``); 0 for a torque that is τ* however much τ* varies; unavailable, with the
  reason, for a frame without τ* (a log of unknown plant), and NaN in the headline.
- ``disturbance.error_amplitude[_joints]``: the amplitude at the disturbance's ω of the
  least-squares fit over t ≥ onset + 0.5 s; a constant and an off-frequency component do not leak
  in, nor does what comes before onset + 0.5 s; absent without an injected disturbance.
- A case's settings carry its injected disturbance's ω; a run's frame gets τ* of its own spec;
  ``rafnn metrics`` on a log (no plant) leaves the excess variation out unless asked for it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rafnn_cli.analysis.comparison import metrics_settings
from rafnn_cli.analysis.metrics import (
    HEADLINE_METRICS,
    MetricsSettings,
    compute_available,
    compute_metrics,
    headline,
    with_ideal_torque,
)
from rafnn_cli.config import load_case
from rafnn_cli.errors import InputError
from rafnn_cli.sim.ideal_torque import ideal_torque
from tests.cli_helpers import assert_one_line_error, invoke

RATE = 1000.0


def _frame(time: np.ndarray, error: np.ndarray, effort: np.ndarray, ideal: np.ndarray | None) -> pl.DataFrame:
    columns: dict[str, np.ndarray] = {"time": time}
    for j in range(error.shape[1]):
        columns[f"error_position_{j + 1}"] = error[:, j]
        columns[f"effort_{j + 1}"] = effort[:, j]
        if ideal is not None:
            columns[f"ideal_effort_{j + 1}"] = ideal[:, j]
    return pl.DataFrame(columns)


def _times(duration: float) -> np.ndarray:
    return np.arange(round(duration * RATE)) / RATE


# --- excess torque variation --------------------------------------------------------------------


def test_a_torque_equal_to_the_ideal_one_has_no_excess_variation() -> None:
    time = _times(3.0)
    ideal = np.column_stack([100 * np.sin(100 * time), 50 * np.cos(30 * time)])  # varies a lot
    result = compute_metrics(_frame(time, np.zeros_like(ideal), ideal, ideal), MetricsSettings())
    assert result.get("window.excess_torque_variation") == 0.0
    assert result.get("window.torque_total_variation") > 5000  # type: ignore[operator]


def test_excess_variation_is_the_variation_of_what_the_torque_adds() -> None:
    time = _times(3.0)
    ideal = np.column_stack([100 * np.sin(100 * time), 50 * np.cos(30 * time)])
    chatter = np.column_stack([np.where(np.arange(len(time)) % 2, 0.5, -0.5), np.zeros(len(time))])
    ramp = np.column_stack([np.zeros(len(time)), 2.0 * time])  # 2 N m/s, monotone
    frame = _frame(time, np.zeros_like(ideal), ideal + chatter + ramp, ideal)
    result = compute_metrics(frame, MetricsSettings(window_start=1.0))
    steps = len(time[time >= 1.0 - 1e-9]) - 1
    duration = steps / RATE
    joints = result.get("window.excess_torque_variation_joints")
    assert joints == pytest.approx([steps * 1.0 / duration, 2.0], rel=1e-9)
    # the vector form: Σ ‖Δ‖ with Δ = (±1, 0.002) per step
    assert result.get("window.excess_torque_variation") == pytest.approx(math.hypot(1.0, 2.0 / RATE) * RATE, rel=1e-9)


def test_without_the_ideal_torque_the_excess_variation_is_unavailable() -> None:
    time = _times(2.0)
    torque = np.column_stack([np.sin(time)])
    frame = _frame(time, np.zeros_like(torque), torque, None)
    result = compute_metrics(frame, MetricsSettings())
    assert result.get("window.excess_torque_variation") is None
    assert "ideal_effort_j" in result.unavailable["window.excess_torque_variation"]
    assert result.get("window.torque_total_variation") is not None
    assert "window.excess_torque_variation" not in compute_available(frame, MetricsSettings())
    values = headline(frame)
    assert tuple(values) == HEADLINE_METRICS and math.isnan(values["window.excess_torque_variation"])


# --- the disturbance's error amplitude ----------------------------------------------------------

OMEGA = 100.0
ONSET = 0.5


def _disturbed_error(time: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Per joint: an offset, the line at ω of a known amplitude, and an off-frequency component
    (the reference's 2π rad/s and a 3ω harmonic) larger than it; before onset + 0.5 s, a transient."""
    amplitudes = [0.004, 0.0007, 0.002]
    columns = []
    for j, amplitude in enumerate(amplitudes):
        line = amplitude * np.sin(OMEGA * time + 0.3 + j)
        off = 0.01 * np.sin(2 * np.pi * time + j) + 0.003 * np.cos(3 * OMEGA * time)
        transient = np.where(time < ONSET + 0.5, 0.5 * np.exp(-time), 0.0)
        columns.append(0.02 * (j - 1) + line + off + transient)
    return np.column_stack(columns), amplitudes


def test_error_amplitude_finds_the_line_at_the_disturbances_frequency() -> None:
    time = _times(10.0)
    error, amplitudes = _disturbed_error(time)
    settings = MetricsSettings(disturbance_onset=ONSET, disturbance_frequency=OMEGA)
    result = compute_metrics(_frame(time, error, np.zeros_like(error), None), settings)
    joints = result.get("disturbance.error_amplitude_joints")
    # the off-frequency parts (0.013 rad, up to 14 times the line) leak in by < 0.5 % of their size:
    # the fit's window is finite (their leakage is of order B / (Δω T), T = 9 s)
    assert joints == pytest.approx(amplitudes, abs=5e-5)
    assert result.get("disturbance.error_amplitude") == pytest.approx(math.hypot(*joints), rel=1e-12)  # type: ignore[misc]


def test_error_amplitude_of_a_pure_line_is_exact() -> None:
    time = _times(4.0)
    error = np.column_stack([0.1 + 0.003 * np.cos(OMEGA * time - 1.0)])
    settings = MetricsSettings(disturbance_onset=ONSET, disturbance_frequency=OMEGA)
    value = compute_metrics(_frame(time, error, np.zeros_like(error), None), settings).get(
        "disturbance.error_amplitude"
    )
    assert value == pytest.approx(0.003, rel=1e-9)


def test_error_amplitude_is_absent_without_an_injected_disturbance() -> None:
    time = _times(3.0)
    error, _ = _disturbed_error(time)
    frame = _frame(time, error, np.zeros_like(error), None)
    for settings in (MetricsSettings(), MetricsSettings(disturbance_onset=ONSET)):
        flat = compute_metrics(frame, settings).as_dict()
        assert not any(name.startswith("disturbance.") for name in flat)
        assert "disturbance.error_amplitude" not in headline(frame, settings)
        assert "disturbance.error_amplitude" not in compute_available(frame, settings, ["disturbance.error_amplitude"])
    with pytest.raises(InputError, match="angular frequency"):
        compute_metrics(frame, MetricsSettings(disturbance_onset=ONSET), ["disturbance.error_amplitude"])


def test_a_run_ending_before_the_fit_window_has_no_amplitude() -> None:
    time = _times(0.9)
    error = np.zeros((len(time), 1))
    settings = MetricsSettings(window_start=0.0, disturbance_onset=ONSET, disturbance_frequency=OMEGA)
    result = compute_metrics(_frame(time, error, error, None), settings)
    assert result.get("disturbance.error_amplitude") is None
    assert "disturbance" in result.unavailable


# --- where the settings and τ* come from --------------------------------------------------------


def test_a_cases_settings_carry_its_injected_disturbance() -> None:
    disturbed = metrics_settings(load_case("disturbance"))
    assert (disturbed.disturbance_onset, disturbed.disturbance_frequency) == (0.5, 100.0)  # d_e, not τ0
    plain = metrics_settings(load_case("simulation"))
    assert (plain.disturbance_onset, plain.disturbance_frequency) == (None, None)


def test_a_frame_gets_the_ideal_torque_of_its_own_spec() -> None:
    spec = load_case("payload", duration=0.5).spec
    time = spec.sample_times(0, spec.n_samples)
    zeros = np.zeros((len(time), 3))
    frame = with_ideal_torque(_frame(time, zeros, zeros, None), spec)
    got = frame.select(f"ideal_effort_{j}" for j in (1, 2, 3)).to_numpy()
    assert np.array_equal(got, ideal_torque(spec))
    short = with_ideal_torque(_frame(time[:100], zeros[:100], zeros[:100], None), spec)  # a stopped run
    assert np.array_equal(short.select(f"ideal_effort_{j}" for j in (1, 2, 3)).to_numpy(), got[:100])
    with pytest.raises(InputError, match="sample times"):
        with_ideal_torque(_frame(time + 0.01, zeros, zeros, None), spec)


def test_rafnn_metrics_leaves_out_what_a_log_cannot_give(tmp_path: Path) -> None:
    """A log holds no plant: ``rafnn metrics`` lists every other metric and exits 0; asked for the
    excess torque variation by name, it says why in one line (exit 2)."""
    runs = tmp_path / "runs"
    assert invoke("simulate", "--controller", "pid", "--duration", "1.5", "--runs", runs).exit_code == 0
    folder = runs / "simulation" / "pid"
    listed = invoke("metrics", folder, "--format", "json")
    assert listed.exit_code == 0, listed.stderr
    names = json.loads(listed.stdout)[0]["metrics"]
    assert "window.rms_error" in names and not any("excess" in name for name in names)
    assert_one_line_error(
        invoke("metrics", folder, "--metric", "window.excess_torque_variation"), "ideal_effort_j", "τ*"
    )
