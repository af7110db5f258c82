"""The batch's summary kernel (sim/batch.py ``_summarise``) on constructed signals, and the
defaults of its entry point: cheap enough for the batch mutation group (no closed loop but a
10-sample run or two).

The kernel is called as the batch calls it: log arrays with more rows than were recorded (a run
that stopped) and ``end`` the samples recorded. The error e = q_d − q is put on one joint as
powers of two, so ‖e‖ is exact and a band edge can be hit exactly; each expectation is computed
by hand (plain numpy over the recorded samples) or by the metrics module, on a signal where one
sample more or less in a window, or the other side of ``>=``, changes the number.
"""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.metrics import MetricsSettings, metric_value, metrics_frame
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.sim import batch
from rafnn_cli.sim.batch import SUMMARY_NAMES, BatchConfig, Windows
from rafnn_cli.sim.loop import run_closed_loop

ROWS = 12  # the log arrays' length (the run's n_samples); `end` <= ROWS were recorded
TIME = 0.25 + 0.5 * np.arange(ROWS)  # exact sample times, 0.5 s apart, not starting at 0
STEADY = ("rms_error", "max_error", "rms_torque", "peak_torque", "torque_total_variation", "peak_desired_torque")


def _signals(norms: list[float]) -> tuple[np.ndarray, ...]:
    """ref, position, applied, desired over ROWS samples: ‖e‖ = ``norms`` (then zeros) on joint 1;
    torques that differ per sample (so every window edge moves the torque numbers too)."""
    ref = np.zeros((ROWS, 3))
    ref[: len(norms), 0] = norms
    position = np.zeros((ROWS, 3))
    k = np.arange(ROWS, dtype=float)
    applied = np.column_stack([1.0 + k * k, -2.0 * k, np.full(ROWS, 0.5)])
    desired = np.column_stack([3.0 - k, 0.25 * k, -0.5 * k * k])
    return ref, position, applied, desired


def _summarise(signals, end, first=0, before=(0, 0), after=(0, 0), threshold=0.25) -> dict[str, float]:  # type: ignore[no-untyped-def]
    ref, position, applied, desired = signals
    windows = np.array([first, *before, *after], dtype=np.int64)
    summary = np.full(len(SUMMARY_NAMES), 7.0)  # not NaN: the kernel must write every column
    batch._summarise(ref, position, applied, desired, end, windows, float(threshold), TIME, summary)
    return dict(zip(SUMMARY_NAMES, summary.tolist(), strict=True))


def _steady_by_hand(signals, first: int, end: int) -> dict[str, float]:  # type: ignore[no-untyped-def]
    ref, position, applied, desired = (a[first:end] for a in signals)
    error = np.linalg.norm(ref - position, axis=1)
    torque = np.linalg.norm(applied, axis=1)
    steps = np.linalg.norm(np.diff(applied, axis=0), axis=1)
    return {
        "rms_error": float(np.sqrt(np.mean(error**2))),
        "max_error": float(error.max()),
        "rms_torque": float(np.sqrt(np.mean(torque**2))),
        "peak_torque": float(torque.max()),
        "torque_total_variation": float(steps.sum() / (TIME[end - 1] - TIME[first])),
        "peak_desired_torque": float(np.abs(desired).max()),
    }


def _rms_by_hand(norms: list[float], first: int, last: int) -> float:
    return math.sqrt(sum(v * v for v in norms[first:last]) / (last - first))


NORMS = [1.0, 0.5, 0.25, 2.0, 0.125, 0.5, 1.0, 0.25, 0.5, 0.125, 4.0, 8.0]


@pytest.mark.parametrize("end", [0, 1])
def test_a_run_of_fewer_than_two_samples_has_no_summary(end: int) -> None:
    assert all(math.isnan(v) for v in _summarise(_signals(NORMS), end).values())


def test_two_recorded_samples_are_summarised() -> None:
    """The least run that is summarised: end = 2 (the window [0, 2), the convergence over both)."""
    signals = _signals(NORMS)
    got = _summarise(signals, 2, threshold=0.75)
    expected = _steady_by_hand(signals, 0, 2)
    for name in STEADY:
        assert got[name] == pytest.approx(expected[name], rel=1e-12, abs=0), name
    assert got["convergence_time"] == pytest.approx(0.5 * (1.0 - 0.75) / (1.0 - 0.5), rel=1e-12)  # crossed in [t0, t1]
    assert math.isnan(got["rms_error_before"]) and math.isnan(got["rms_error_after"])


@pytest.mark.parametrize(
    ("first", "end", "used"),
    [
        (8, 10, 8),  # exactly 2 samples left: the window itself
        (9, 10, 0),  # one sample left: the whole run
        (10, 10, 0),  # none left (the run stopped at the window's start): the whole run
        (11, 6, 0),  # a run that stopped well before its window: the whole run
        (3, 6, 3),
    ],
)
def test_the_steady_window_of_a_stopped_run_or_the_whole_run(first: int, end: int, used: int) -> None:
    """[first, end) when it holds >= 2 of the recorded samples, else [0, end) (not [1, end), not the one sample)."""
    signals = _signals(NORMS)
    got = _summarise(signals, end, first=first)
    expected = _steady_by_hand(signals, used, end)
    for name in STEADY:
        assert got[name] == pytest.approx(expected[name], rel=1e-12, abs=0), (name, first, end)


# (before, after, end): each window's RMS of ‖e‖ when it holds >= 2 samples, all recorded; else NaN
WINDOW_CASES = [
    ((3, 5), (4, 9), 10),  # 2 samples (3/5 < 2: a ratio is not a length); overlapping windows
    ((5, 6), (8, 10), 10),  # 1 sample: left out, beside one that ends at the last recorded sample
    ((6, 6), (2, 9), 10),  # empty
    ((7, 5), (0, 3), 10),  # reversed
    ((2, 5), (11, 14), 10),  # one recorded, one after the run stopped
    ((8, 12), (1, 4), 10),  # one straddling the last recorded sample
]


@pytest.mark.parametrize("swap", [False, True], ids=["as-listed", "swapped"])
@pytest.mark.parametrize(("one", "other", "end"), WINDOW_CASES)
def test_the_disturbance_windows(one, other, end: int, swap: bool) -> None:  # type: ignore[no-untyped-def]
    before, after = (other, one) if swap else (one, other)
    got = _summarise(_signals(NORMS), end, first=4, before=before, after=after)
    for name, (a, b) in (("rms_error_before", before), ("rms_error_after", after)):
        if b - a >= 2 and b <= end:
            assert got[name] == pytest.approx(_rms_by_hand(NORMS, a, b), rel=1e-12, abs=0), (name, before, after)
        else:
            assert math.isnan(got[name]), (name, before, after)


CONVERGENCE_CASES = [
    # norms, threshold, expected time after TIME[0] (by hand)
    ([1.0, 0.125, 0.25, 0.125, 0.0625], 0.25, 1.0),  # exactly at the band at sample 2: it counts as above
    ([1.0, 0.125, 0.125, 0.0625], 0.25, 0.5 * 0.75 / 0.875),  # only sample 0 above: crossed in [t0, t1]
    ([0.125, 0.0625], 0.25, 0.0),  # never above
    ([0.25, 0.125], 0.25, 0.0),  # sample 0 at the band: crossed at t0 itself
    ([0.125, 0.5, 0.25, 0.0625], 0.25, 1.0),  # the last above is the one at the band
    ([0.125, 0.125, 0.25], 0.25, math.nan),  # at the band at the last sample: never converges
]


@pytest.mark.parametrize(("norms", "threshold", "expected"), CONVERGENCE_CASES)
def test_the_convergence_time_at_the_band_edge(norms: list[float], threshold: float, expected: float) -> None:
    """‖e‖ >= threshold counts as above (the metrics' rule): by hand and by the metrics module."""
    signals = _signals(norms)
    end = len(norms)
    got = _summarise(signals, end, threshold=threshold)["convergence_time"]
    ref, position, applied, _ = signals
    frame = metrics_frame(TIME[:end], (ref - position)[:end], applied[:end])
    settings = MetricsSettings(window_start=0.0, convergence_threshold=threshold)
    by_metrics = metric_value(frame, "convergence_time", settings)
    if math.isnan(expected):
        assert math.isnan(got) and math.isnan(by_metrics)  # type: ignore[arg-type]
    else:
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert by_metrics == pytest.approx(expected, rel=1e-12, abs=1e-15)


def _noisy_short_case():  # type: ignore[no-untyped-def]
    case = load_case("simulation", duration=0.01)
    return with_spec(case, sensor=dataclasses.replace(case.spec.sensor, position_noise=1e-3))


def test_a_batch_config_without_a_seed_is_the_default_seed_run() -> None:
    """BatchConfig's default seed is run_closed_loop's (every rafnn caller passes one; a user's
    script need not): the same noise, so the same torques bit for bit; another seed differs."""
    spec = _noisy_short_case().spec
    kernel = runner.build_controller(load_gain_set("pid")).kernel(3, spec.control_period, 0)
    result = batch.simulate_batch([BatchConfig(spec, kernel), BatchConfig(spec, kernel, 1)], Windows(0), jobs=1)
    single = run_closed_loop(spec, kernel)
    assert single.completed and list(result.status) == [0, 0]
    np.testing.assert_array_equal(result.steady_torque[0], single.applied)
    assert not np.array_equal(result.steady_torque[1], single.applied)


def test_pid_runs_in_its_direct_kernel_by_default(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """DIRECT: PID's chunks run in the copy of the kernel that calls pid_step directly (the
    IEEE-strict step inlined); another controller's through the function pointer."""
    calls: list[int] = []
    direct = batch._DIRECT[id(batch.pid_step)]

    def spy(*arguments):  # type: ignore[no-untyped-def]
        calls.append(len(arguments))
        return direct(*arguments)

    monkeypatch.setitem(batch._DIRECT, id(batch.pid_step), spy)
    spec = load_case("simulation", duration=0.01).spec
    configs = [
        BatchConfig(spec, runner.build_controller(load_gain_set(name)).kernel(3, spec.control_period, 0), 0)
        for name in ("pid", "rafnn")
    ]
    result = batch.simulate_batch(configs, Windows(0), jobs=1)
    assert list(result.status) == [0, 0]
    assert len(calls) == 1  # PID's chunk; RAFNN's went through _chunk_kernel


def _single_and_batch(cases, controller: str = "pid", seed: int = 0):  # type: ignore[no-untyped-def]
    """Each case's spec run alone and all of them in one batch (one group: one chunk of up to CHUNK)."""
    built = runner.build_controller(load_gain_set(controller))
    configs = [BatchConfig(c.spec, built.kernel(3, c.spec.control_period, seed), seed) for c in cases]
    singles = [run_closed_loop(c.spec, c.controller, c.seed) for c in configs]
    return configs, singles, batch.simulate_batch(configs, Windows(0), jobs=1)


def test_the_peak_desired_torque_is_the_controllers_not_the_command() -> None:
    """peak_desired_torque is max |τ_d| of the run's desired torques (RAFNN: the command u is
    τ_d through the dead-zone compensation, so the two peaks differ), not of another output."""
    _, (single,), result = _single_and_batch([load_case("simulation", duration=0.01)], "rafnn")
    peak = float(np.max(np.abs(single.desired)))
    assert peak != float(np.max(np.abs(single.commanded)))
    assert result.summary[0][SUMMARY_NAMES.index("peak_desired_torque")] == peak


def test_disturbance_tables_of_no_term_and_of_many_in_one_chunk() -> None:
    """A run without a disturbance beside one of 7 terms (more rows than the table's n + 3
    columns) in the same chunk: each equals its single run bit for bit."""
    case = load_case("simulation", duration=0.01)
    (term,) = case.spec.disturbances
    many = tuple(dataclasses.replace(term, phase=0.25 * i, onset=0.001 * i) for i in range(7))
    cases = [with_spec(case, disturbances=()), with_spec(case, disturbances=many)]
    configs, singles, result = _single_and_batch(cases)
    assert batch._group_key(configs[0], None) == batch._group_key(configs[1], None)  # so one chunk holds both
    for row, single in enumerate(singles):
        assert single.completed and result.status[row] == 0
        np.testing.assert_array_equal(result.steady_torque[row], single.applied)
    assert not np.array_equal(singles[0].applied, singles[1].applied)


def test_sensor_noise_with_several_control_periods_per_log_sample() -> None:
    """Noise is drawn per control period (50 of them for 5 log samples at 100 Hz), as the single run draws it."""
    case = with_spec(_noisy_short_case(), log_rate=100.0, duration=0.05)
    assert case.spec.log_decimation == 10 and case.spec.n_samples == 5
    _, (single,), result = _single_and_batch([case], seed=4)
    assert single.completed and result.status[0] == 0
    np.testing.assert_array_equal(result.steady_torque[0], single.applied)


def _tiny_pid_configs(count: int) -> list[BatchConfig]:
    spec = load_case("simulation", duration=0.002).spec  # 2 samples: the least a case may have
    kernel = runner.build_controller(load_gain_set("pid")).kernel(3, spec.control_period, 0)
    return [BatchConfig(spec, kernel, 0)] * count


@pytest.mark.parametrize("given", [2, 4])
def test_one_windows_per_configuration_or_one_for_all(given: int) -> None:
    configs = _tiny_pid_configs(3)
    with pytest.raises(ValueError, match="one Windows per configuration"):
        batch.simulate_batch(configs, [Windows(0)] * given, jobs=1)


def test_a_batch_of_more_runs_than_small_integers() -> None:
    """257 configurations with 257 windows: the count is compared by value (257 is past
    CPython's cache of small ints, so two equal counts are different objects)."""
    result = batch.simulate_batch(_tiny_pid_configs(257), [Windows(0)] * 257, jobs=1)
    assert list(result.recorded) == [2] * 257


def test_the_kernel_measures_on_the_runs_own_sample_times(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The times the summary is computed on are the single run's (spec.sample_times(0, n)), bit
    for bit: shifted by a sample they would change the total variation and the convergence
    time only by rounding, which the comparisons to the frame path (rel 1e-12) cannot see."""
    direct = batch._DIRECT[id(batch.pid_step)]
    parameters = inspect.signature(getattr(direct, "py_func", direct))
    seen = []

    def spy(*arguments):  # type: ignore[no-untyped-def]
        seen.append(parameters.bind(*arguments).arguments["time"].copy())
        return direct(*arguments)

    monkeypatch.setitem(batch._DIRECT, id(batch.pid_step), spy)
    config = _tiny_pid_configs(1)[0]
    config = dataclasses.replace(config, spec=with_spec(load_case("simulation", duration=0.02), log_rate=500.0).spec)
    batch.simulate_batch([config], Windows(0), jobs=1)
    (times,) = seen
    single = run_closed_loop(config.spec, config.controller, config.seed)
    assert len(times) == 10 and times[0] == 0.0
    np.testing.assert_array_equal(times, single.time)


def test_an_empty_batch() -> None:
    """No configuration (batch_headline's call when every one is in the continuous time model)."""
    for jobs in (None, 1, 2):
        result = batch.simulate_batch([], [], jobs=jobs)
        assert result.summary.shape == (0, len(SUMMARY_NAMES)) and result.steady_torque == []


def test_the_steady_torques_of_completed_runs_only() -> None:
    """A run that stopped (the tracking bound crossed) returns no steady torques; one that completed, its own."""
    case = load_case("simulation", duration=0.02)
    cases = [case, with_spec(case, max_position_error=1e-6)]
    _, singles, result = _single_and_batch(cases)
    assert [s.status for s in singles] == ["completed", "diverged"] and list(result.status) == [0, 2]
    np.testing.assert_array_equal(result.steady_torque[0], singles[0].applied)
    assert result.steady_torque[1] is None
