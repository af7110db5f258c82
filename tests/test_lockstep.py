"""Continuous runs in lanes (sim/lockstep.py) against their single runs.

- A lane of one member takes its single run's steps: every logged array, the status, the samples
  and the step counts equal :func:`run_closed_loop`'s bit for bit (a noiseless member skips the
  re-evaluation of f at the log instants and takes fewer evaluations, the same numbers).
- In a wider lane every member meets its own tolerance at every accepted step (the largest scaled
  error of its accepted steps is <= 1: the lane accepts a step only when every active member does),
  and its log agrees with its single run's to the bound :data:`POSITION_BOUND` states. The two
  step sequences differ, so the two runs are two approximations of one solution, each within its
  global error of it; for these contracting closed loops (the tracking error decays) the global
  error stays of the order of the local tolerance, rtol |q| + atol, so that is the bound on their
  difference (measured: 2.7e-6 to 1.2e-5 rad on 10-s RAFNN `paper` runs in lanes of 2 to 8,
  against rtol max|q| = 5e-4).
- A member that stops (its error bound exceeded) leaves the lane at its single run's failure
  time to within one step; the others complete and still agree with their single runs.
- The numbers do not depend on the number of threads, and with one member a lane not on the order
  of the configurations; the batch entry point's continuous runs equal their single runs' metrics.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.comparison import metrics_settings, perturbed_case
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.sim import lockstep
from rafnn_cli.sim.batch import BatchConfig, Windows
from rafnn_cli.sim.loop import run_closed_loop
from rafnn_cli.sim.specs import SensorModel
from tests.batch_checks import assert_batch_matches_single_runs, assert_order_does_not_matter, headline_batch

CONTROLLERS = {"rafnn": "paper", "nn": "default", "pid": "default"}  # the paper's world: RAFNN's set `paper`
DURATION = 1.0
FIELDS = ("position", "velocity", "desired", "commanded", "applied", "disturbance", "adaptation")


def _configs(controller: str, count: int, duration: float = DURATION, **changes: object) -> list[BatchConfig]:
    """``count`` perturbed plants of the continuous simulation case (sensor noise on), seeds 0.."""
    case = load_case("simulation", duration=duration, control_rate="continuous")
    built = runner.build_controller(load_gain_set(controller, CONTROLLERS[controller]))
    configs = []
    for i in range(count):
        plant = perturbed_case(case, case.perturbation, np.random.default_rng(i))
        spec = dataclasses.replace(plant.spec, **changes) if changes else plant.spec
        configs.append(BatchConfig(spec, built.kernel(3, spec.control_period, i), i))
    return configs


def _position_bound(config: BatchConfig, single: np.ndarray) -> float:
    """rtol max|q| + atol over the single run: the bound on a lane member's |q - q_single|."""
    tolerances = config.spec.tolerances
    return tolerances.rtol * float(np.max(np.abs(single))) + tolerances.atol


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_a_lane_of_one_is_the_single_run(controller: str) -> None:
    (config,) = _configs(controller, 1)
    run = run_closed_loop(config.spec, config.controller, config.seed)
    lane = lockstep.simulate_lane([config])
    assert run.completed and lane.status[0] == 0 and lane.recorded[0] == len(run.time)
    for name in FIELDS:
        assert np.array_equal(lane.outputs[name][0], getattr(run, name)), name
    counts = lane.counts[0]
    assert counts[lockstep.C_ACCEPTED] == run.integration["steps_accepted"]
    assert counts[lockstep.C_REJECTED] == run.integration["steps_rejected"]
    assert counts[lockstep.C_EVALUATIONS] == run.integration["rhs_evaluations"]
    assert counts[lockstep.C_MIN_STEP] == run.integration["smallest_step"]


def test_a_noiseless_member_skips_the_evaluation_at_the_log_instants() -> None:
    (config,) = _configs("rafnn", 1, sensor=SensorModel())
    run = run_closed_loop(config.spec, config.controller, config.seed)
    lane = lockstep.simulate_lane([config])
    for name in FIELDS:
        assert np.array_equal(lane.outputs[name][0], getattr(run, name)), name
    assert lane.counts[0, lockstep.C_ACCEPTED] == run.integration["steps_accepted"]
    skipped = run.integration["rhs_evaluations"] - lane.counts[0, lockstep.C_EVALUATIONS]
    assert skipped == len(run.time) - 1  # every log instant but the first


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_lane_members_meet_their_tolerance_and_agree_with_their_single_runs(controller: str) -> None:
    configs = _configs(controller, 4)
    lane = lockstep.simulate_lane(configs)
    own_steps = []
    for m, config in enumerate(configs):
        run = run_closed_loop(config.spec, config.controller, config.seed)
        own_steps.append(run.integration["steps_accepted"])
        assert lane.status[m] == 0 and lane.recorded[m] == len(run.time)
        assert 0.0 < lane.counts[m, lockstep.C_LARGEST_ERROR] <= 1.0
        gap = np.max(np.abs(lane.outputs["position"][m] - run.position))
        assert gap <= _position_bound(config, run.position), (m, gap)
    # one step sequence for the lane: at least the steps of its most demanding member
    assert np.all(lane.counts[:, lockstep.C_ACCEPTED] == lane.counts[0, lockstep.C_ACCEPTED])
    assert lane.counts[0, lockstep.C_ACCEPTED] >= max(own_steps)


def test_a_stopped_member_leaves_the_lane_and_the_others_complete() -> None:
    configs = _configs("rafnn", 4)
    tight = dataclasses.replace(configs[1].spec, max_position_error=2.0e-3)
    configs[1] = BatchConfig(tight, configs[1].controller, configs[1].seed)
    lane = lockstep.simulate_lane(configs)
    for m, config in enumerate(configs):
        run = run_closed_loop(config.spec, config.controller, config.seed)
        if m == 1:
            assert not run.completed and run.failure_time is not None
            assert lane.status[m] == 2  # tracking error above its bound, as its single run
            assert abs(lane.counts[m, lockstep.C_FAILURE_TIME] - run.failure_time) <= config.spec.tolerances.max_step
            assert abs(int(lane.recorded[m]) - len(run.time)) <= 1
            continue
        assert run.completed and lane.status[m] == 0 and lane.recorded[m] == len(run.time)
        assert lane.counts[m, lockstep.C_LARGEST_ERROR] <= 1.0
        gap = np.max(np.abs(lane.outputs["position"][m] - run.position))
        assert gap <= _position_bound(config, run.position), (m, gap)
    assert lane.counts[1, lockstep.C_ACCEPTED] < lane.counts[0, lockstep.C_ACCEPTED]


def test_lanes_do_not_depend_on_threads_and_single_lanes_not_on_order() -> None:
    configs = _configs("pid", 4)
    windows = Windows(100)
    one = lockstep.simulate_lockstep(configs, windows, jobs=1, lane=2)
    two = lockstep.simulate_lockstep(configs, windows, jobs=2, lane=2)
    assert np.array_equal(one.summary, two.summary, equal_nan=True)
    assert np.array_equal(one.counts, two.counts)
    forward = lockstep.simulate_lockstep(configs, windows, jobs=2, lane=1)
    backward = lockstep.simulate_lockstep(configs[::-1], windows, jobs=2, lane=1)
    assert np.array_equal(forward.summary, backward.summary[::-1], equal_nan=True)


def test_the_batch_entry_point_runs_continuous_configurations_as_their_single_runs() -> None:
    configs, settings = [], []
    for controller in CONTROLLERS:
        configs += _configs(controller, 2, duration=1.5)
    bounded = with_spec(load_case("simulation", duration=1.5, control_rate="continuous"), max_position_error=2.0e-3)
    configs.append(BatchConfig(bounded.spec, configs[0].controller, 0))  # stops early
    case = load_case("simulation", duration=1.5, control_rate="continuous")
    settings = [metrics_settings(case)] * len(configs)
    batch = headline_batch(configs, settings)
    assert assert_batch_matches_single_runs(*batch) == {"completed", "diverged"}
    assert_order_does_not_matter(*batch)
