"""The checks both batch test files make: every batch run equals its single run, metric by
metric, and a batch's runs do not depend on their order or the number of threads.

Runs: the status, failure and failure time equal those of
:func:`rafnn_cli.sim.loop.run_closed_loop` (the kernel call is the same); a completed run's peak
finite |τ_d| over the steady window equals the single run's exactly (a maximum: no rounding; RAFNN's
u differs from its τ_d, so a peak taken over u shows). Metrics: each headline
metric equals :func:`compute_available` on the single run's lean frame (with τ* of the
configuration's plant) to relative :data:`RELATIVE` (the kernel and numpy sum in another order
than polars: the excess torque variation too); the spectrum, the same function on the same
samples, exactly; the disturbance's error amplitude, the same fit of the same errors, to
:data:`RELATIVE`; a diverged run has every metric NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from rafnn_cli.analysis.batch_metrics import SPECTRUM_METRIC, batch_headline, windows_for
from rafnn_cli.analysis.metrics import compute_available, headline_names, run_metrics_frame
from rafnn_cli.sim.batch import BatchConfig
from rafnn_cli.sim.loop import run_closed_loop

RELATIVE = 1e-12
EXACT = (SPECTRUM_METRIC,)
CLAIM_METRICS = ("window.excess_torque_variation", "disturbance.error_amplitude")


def assert_batch_matches_single_runs(
    configs: Sequence[BatchConfig], settings: Sequence[Any], runs: Sequence[Any]
) -> set[str]:
    """Assert the check above for every configuration; returns the statuses the single runs ended with."""
    statuses = set()
    for config, setting, got in zip(configs, settings, runs, strict=True):
        run = run_closed_loop(config.spec, config.controller, config.seed)
        statuses.add(run.status)
        assert (got.status, got.failure, got.failure_time) == (run.status, run.failure, run.failure_time)
        names = headline_names(setting)
        assert list(got.metrics) == list(names)
        if not run.completed:
            assert all(math.isnan(value) for value in got.metrics.values())
            continue
        first = windows_for(setting, run.time)[0].window_first
        desired = np.abs(run.desired[first:])
        assert got.peak_desired_torque == np.max(desired[np.isfinite(desired)])
        expected = compute_available(run_metrics_frame(run, config.spec), setting, names)  # with τ* of its plant
        for name in names:
            want = float(expected.get(name, math.nan))  # type: ignore[arg-type]
            value = got.metrics[name]
            if math.isnan(want):
                assert math.isnan(value), name
            elif name in EXACT:
                assert value == want, name
            else:
                assert value == pytest.approx(want, rel=RELATIVE, abs=0), name
    return statuses


def headline_batch(configs: Sequence[BatchConfig], settings: Sequence[Any]) -> tuple[Any, Any, list[Any]]:
    """``configs``, ``settings`` and their batch runs in two threads (a test module's fixture)."""
    return configs, settings, batch_headline(configs, settings, jobs=2)


def assert_order_does_not_matter(configs: Sequence[BatchConfig], settings: Sequence[Any], runs: Sequence[Any]) -> None:
    """The same batch in reverse order in one thread gives every run's status, failure, metrics and
    peak torque bit for bit."""
    order = list(range(len(configs)))[::-1]
    again = batch_headline([configs[i] for i in order], [settings[i] for i in order], jobs=1)
    for position, index in enumerate(order):
        a, b = again[position], runs[index]
        assert (a.status, a.failure, a.failure_time) == (b.status, b.failure, b.failure_time)
        values = [[*run.metrics.values(), run.peak_desired_torque] for run in (a, b)]
        assert np.array_equal(values[0], values[1], equal_nan=True)
