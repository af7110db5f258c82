"""Continuous simulations per second of a population, against the lane size.

    .venv/bin/python benchmarks/lockstep.py [--controllers rafnn=paper,nn,pid] [--samples 8]
        [--lanes 1,2,4,8] [--jobs 2] [--duration 10] [--noiseless]

``--samples`` perturbed plants of the paper's world (the simulation case in continuous time, the
case file's integrator, ``compare --samples`` draws; ``--noiseless`` without their sensor noise), per controller through
:func:`rafnn_cli.sim.lockstep.simulate_lockstep` with headline summaries, no logs. Per lane size:
wall seconds, sims/s, CPU seconds per sim (the process's, all threads), and per member the lane's
accepted steps and the evaluations, as means over the members and as a ratio to the members' own
(lane 1: each member's own steps). Last, the path populations took before the lanes, one run at a
time through the lean frame. The first call per controller is a warm-up (kernels from the cache).
Numbers depend on the machine's load: compare side by side.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rafnn_cli import runner
from rafnn_cli.analysis.comparison import metrics_settings, perturbed_case
from rafnn_cli.analysis.metrics import compute_available, headline_names, run_metrics_frame
from rafnn_cli.config import load_case, load_gain_set, with_spec
from rafnn_cli.sim import lockstep
from rafnn_cli.sim.batch import BatchConfig, Windows
from rafnn_cli.sim.loop import run_closed_loop
from rafnn_cli.sim.specs import SensorModel


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--controllers", default="rafnn=paper,nn,pid")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--lanes", default="1,2,4,8")
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--noiseless", action="store_true", help="the plants without their sensor noise")
    parser.add_argument("--one-at-a-time", type=int, default=2, help="runs of the frame path (0: skip)")
    args = parser.parse_args()
    case = load_case("simulation", duration=args.duration, control_rate="continuous")
    plants = [perturbed_case(case, case.perturbation, np.random.default_rng(i)) for i in range(args.samples)]
    if args.noiseless:
        plants = [with_spec(plant, sensor=SensorModel()) for plant in plants]
    settings = metrics_settings(case)
    windows = Windows(int(np.searchsorted(case.spec.sample_times(0, case.spec.n_samples), settings.window_start)))
    tolerances = case.spec.tolerances
    quiet = " without sensor noise" if args.noiseless else ""
    print(
        f"paper's world, simulation case, {args.duration:g} s continuous ({tolerances.method}, rtol "
        f"{tolerances.rtol:g}), {args.samples} perturbed plants{quiet}, jobs={args.jobs or 'cores'}"
    )
    print(f"{'controller':>12} {'lane':>4} {'seconds':>8} {'sims/s':>7} {'CPU s/sim':>9} "
          f"{'steps/member':>12} {'x own':>6} {'evals/member':>12} {'x own':>6}")  # fmt: skip
    for entry in args.controllers.split(","):
        name, _, gains = entry.partition("=")
        controller = runner.build_controller(load_gain_set(name, gains or "default"))
        configs = [BatchConfig(p.spec, controller.kernel(3, p.spec.control_period, i), i) for i, p in enumerate(plants)]
        lockstep.simulate_lockstep(configs[:1], windows, jobs=1)  # warm-up
        own = None
        for lane in (int(v) for v in args.lanes.split(",")):
            wall, cpu = time.perf_counter(), time.process_time()
            result = lockstep.simulate_lockstep(configs, windows, jobs=args.jobs, lane=lane)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            steps = result.counts[:, lockstep.C_ACCEPTED] + result.counts[:, lockstep.C_REJECTED]
            evaluations = result.counts[:, lockstep.C_EVALUATIONS]
            if own is None or lane == 1:
                own = (steps, evaluations)
            print(
                f"{entry:>12} {lane:4d} {wall:8.2f} {len(configs) / wall:7.2f} {cpu / len(configs):9.3f} "
                f"{steps.mean():12.0f} {np.mean(steps / own[0]):6.2f} {evaluations.mean():12.0f} "
                f"{np.mean(evaluations / own[1]):6.2f}"
            )
        if args.one_at_a_time:
            names = headline_names(settings)
            wall, cpu = time.perf_counter(), time.process_time()
            for config in configs[: args.one_at_a_time]:
                run = run_closed_loop(config.spec, config.controller, config.seed)
                compute_available(run_metrics_frame(run), settings, names)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            runs = args.one_at_a_time
            print(f"{entry:>12} one at a time, through the frame: {runs / wall:.2f} sims/s, {cpu / runs:.3f} CPU s/sim")


if __name__ == "__main__":
    main()
