"""Ten-second RAFNN simulations per second through the batch entry point, against B.

    .venv/bin/python benchmarks/batch.py [--controller rafnn] [--jobs 2] [--sizes 1,10,50,150,300]

B perturbed plants of the disturbance case (``compare --samples`` draws), headline metrics
included, no logs. Prints B, seconds, sims/s; the first line is a warm-up (kernels from the
cache). Also the one-run-at-a-time path (simulate + lean frame + metrics) for reference.
Numbers depend on the machine's load: compare side by side.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rafnn_cli import runner
from rafnn_cli.analysis.batch_metrics import batch_headline
from rafnn_cli.analysis.comparison import metrics_settings, perturbed_case
from rafnn_cli.analysis.metrics import compute_available, headline_names, run_metrics_frame
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.sim.batch import BatchConfig
from rafnn_cli.sim.loop import run_closed_loop


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--controller", default="rafnn")
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--sizes", default="1,10,50,150,300")
    args = parser.parse_args()
    case = load_case("disturbance")
    controller = runner.build_controller(load_gain_set(args.controller))
    settings = metrics_settings(case)

    def configs(count: int) -> list[BatchConfig]:
        plants = [perturbed_case(case, case.perturbation, np.random.default_rng(i)) for i in range(count)]
        return [BatchConfig(p.spec, controller.kernel(3, p.spec.control_period, i), i) for i, p in enumerate(plants)]

    batch_headline(configs(2), [settings] * 2, jobs=args.jobs)  # warm-up
    print(f"{args.controller}, {case.spec.duration:g} s at {case.spec.control_rate:g} Hz, jobs={args.jobs or 'cores'}")
    print(f"{'B':>5} {'seconds':>8} {'sims/s':>8}  (batch: simulate + headline metrics, no logs)")
    for size in (int(s) for s in args.sizes.split(",")):
        batch = configs(size)
        started = time.perf_counter()
        batch_headline(batch, [settings] * size, jobs=args.jobs)
        seconds = time.perf_counter() - started
        print(f"{size:>5} {seconds:8.3f} {size / seconds:8.1f}")
    batch = configs(20)
    started = time.perf_counter()
    for config in batch:
        run = run_closed_loop(config.spec, config.controller, config.seed)
        compute_available(run_metrics_frame(run), settings, headline_names(settings))
    seconds = time.perf_counter() - started
    print(f"one at a time (20 runs, one thread): {20 / seconds:.1f} sims/s")


if __name__ == "__main__":
    main()
