"""Seed spread of `rafnn tune`: one study per controller and seed, the improvement each finds.

    .venv/bin/python benchmarks/tune_seeds.py                       # rafnn, nn, pid x seeds 0-9, payload
    .venv/bin/python benchmarks/tune_seeds.py --torque-limit shared --seeds 0-4 --controllers pid
    .venv/bin/python benchmarks/tune_seeds.py --controllers rafnn --seeds 0 --timeout 900 \
        --set 'case.control_rate="continuous"'                     # a study stopped after 900 s

Each study is a fresh `rafnn tune --controller C --case CASE --trials N --seed S` (the same code,
in this process, into a temporary folder). Prints one Markdown row per study, then the spread per
controller: the worst, median and best change of the objective (window.rms_error) from the
default gains to the best feasible trial, and how many seeds reached the goal (>= 30 % lower).
Wall times are measured, on whatever else the machine is doing: say how loaded it was.
``--timeout S`` stops each study after S seconds (``rafnn tune --timeout``): its row then holds
fewer than ``--trials`` complete trials (the "complete" column) and is not a full study.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

GOAL = -0.30  # the goal: >= 30 % lower window RMS error than the defaults


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        low, high = text.split("-")
        return list(range(int(low), int(high) + 1))
    return [int(part) for part in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="rafnn,nn,pid")
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--case", default="payload")
    parser.add_argument("--torque-limit", choices=("own", "shared"), default="own")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--timeout", type=float, default=None, help="stop each study after this [s]")
    args = parser.parse_args()

    from rafnn_cli import tuning

    overrides = tuple(args.overrides)
    cases = (args.case,)
    limits = tuning.shared_torque_limits(cases, overrides) if args.torque_limit == "shared" else ()
    print(
        f"# tune seed spread: case {args.case}, {args.trials} trials, torque limit {args.torque_limit}, "
        f"overrides {list(overrides) or 'none'}, load average at start {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    print("| controller | seed | default | best | change | best trial | complete | trials run | study [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    changes: dict[str, list[float]] = {}
    times: dict[str, list[float]] = {}
    for controller in args.controllers.split(","):
        for seed in seeds_of(args.seeds):
            with tempfile.TemporaryDirectory(prefix="tune-seeds-") as folder:
                request = tuning.TuneRequest(
                    controller=controller,
                    space=controller,
                    cases=cases,
                    overrides=overrides,
                    torque_limits=limits,
                    trials=args.trials,
                    seed=seed,
                    timeout=args.timeout,
                    out=Path(folder),
                )
                objective = tuning.validate(request)
                started = time.perf_counter()
                summary = tuning.tune(request, objective).summary
                seconds = time.perf_counter() - started
            best, default = summary["best"], summary["default"]
            change = best["improvement"] or 0.0
            changes.setdefault(controller, []).append(change)
            times.setdefault(controller, []).append(seconds)
            print(
                f"| {controller} | {seed} | {default['objective']:.5f} | {best['objective']:.5f} | "
                f"{100 * change:+.1f} % | {best['trial']} | {summary['counts']['complete']} | "
                f"{summary['counts']['run_now']} | {seconds:.1f} |",
                flush=True,
            )
    print()
    print("| controller | worst | median | best | seeds with >= 30 % | median study [s] |")
    print("|---|---|---|---|---|---|")
    for controller, values in changes.items():
        reached = sum(1 for value in values if value <= GOAL)
        print(
            f"| {controller} | {100 * max(values):+.1f} % | {100 * statistics.median(values):+.1f} % | "
            f"{100 * min(values):+.1f} % | {reached}/{len(values)} | {statistics.median(times[controller]):.1f} |"
        )
    print(f"\nload average at the end {os.getloadavg()[0]:.1f}", file=sys.stderr)


if __name__ == "__main__":
    main()
