"""The batch entry point gives the same runs and metrics as one run per configuration.

Runs: the status and the number of samples equal those of
:func:`rafnn_cli.sim.loop.run_closed_loop` (the kernel call is the same, so the arrays are
too). Metrics: each headline metric equals :func:`compute_available` on the run's lean frame to
relative 1e-12 (the kernel sums in another order than polars); the spectrum, the same function
on the same samples, exactly. The claims' metrics (the excess torque variation over τ* of each
configuration's own perturbed plant, the disturbance's error amplitude) are among them, and are
numbers for every completed run that has them.
"""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.comparison import metrics_settings, perturbed_case
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.sim.batch import BatchConfig
from tests.batch_checks import (
    CLAIM_METRICS,
    assert_batch_matches_single_runs,
    assert_order_does_not_matter,
    headline_batch,
)


def _configs() -> tuple[list[BatchConfig], list]:  # type: ignore[type-arg]
    """Perturbed plants (with sensor noise), seeds and two gain sets of one controller, a short
    case (the window fallback), one too short for the torque spectrum and a run that diverges,
    over three controllers and two cases."""
    configs, settings = [], []
    disturbance = load_case("disturbance", duration=3.0)
    short = load_case("simulation", duration=0.7)
    tiny = load_case("simulation", duration=0.006)  # too few samples for the torque spectrum
    for controller in ("rafnn", "nn", "pid"):
        built = runner.build_controller(load_gain_set(controller))
        for sample in range(3):
            case = perturbed_case(disturbance, disturbance.perturbation, np.random.default_rng(sample))
            spec = case.spec
            configs.append(BatchConfig(spec, built.kernel(3, spec.control_period, sample), sample))
            settings.append(metrics_settings(case))
        configs.append(BatchConfig(short.spec, built.kernel(3, short.spec.control_period, 7), 7))
        settings.append(metrics_settings(short))
    configs.append(BatchConfig(tiny.spec, built.kernel(3, tiny.spec.control_period, 0), 0))
    settings.append(metrics_settings(tiny))
    literal = runner.build_controller(load_gain_set("rafnn", "paper-literal"))
    for bound in (0.05, 10.0):  # a tight error bound makes the run diverge early
        case = with_spec(disturbance, max_position_error=bound)
        configs.append(BatchConfig(case.spec, literal.kernel(3, case.spec.control_period, 0), 0))
        settings.append(metrics_settings(case))
    return configs, settings


@pytest.fixture(scope="module")
def batch():  # type: ignore[no-untyped-def]
    return headline_batch(*_configs())


def test_batch_runs_match_single_runs(batch) -> None:  # type: ignore[no-untyped-def]
    assert assert_batch_matches_single_runs(*batch) == {"completed", "diverged"}


def test_batch_does_not_depend_on_threads_or_order(batch) -> None:  # type: ignore[no-untyped-def]
    assert_order_does_not_matter(*batch)


def test_batch_gives_the_claim_metrics_of_each_plant(batch) -> None:  # type: ignore[no-untyped-def]
    configs, settings, runs = batch
    excess, amplitude = CLAIM_METRICS
    disturbed = 0
    for setting, run in zip(settings, runs, strict=True):
        if run.status != "completed":
            continue
        assert np.isfinite(run.metrics[excess]) and run.metrics[excess] > 0
        if setting.disturbance_onset is not None:
            assert np.isfinite(run.metrics[amplitude]) and run.metrics[amplitude] > 0
            disturbed += 1
    assert disturbed >= 9  # the perturbed disturbance plants of the three controllers
    plants = {tuple(config.spec.arm.masses) for config in configs}
    assert len(plants) >= 4  # τ* is each configuration's own plant's, not the nominal one's
