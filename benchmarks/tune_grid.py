"""A full grid over a small search space: the best feasible point there is, for comparison with a study.

    .venv/bin/python benchmarks/tune_grid.py --space pid-factors --points 15          # the 3-factor PID space
    .venv/bin/python benchmarks/tune_grid.py --space pid-factors --points 15 \
        --range K_p=0.7:3 --range K_d=0.95:1.3                                           # a region of it

Every point of the grid (``--points`` per parameter, on the parameter's log or linear scale,
over its range in the space or ``--range NAME=LOW:HIGH``) is scored by the same objective as
``rafnn tune`` (:class:`rafnn_cli.tuning.Objective`: window RMS error, the torque constraint
against the controller's own defaults, or ``--torque-limit shared``). Prints how many points
diverged, were infeasible or feasible, and the best feasible points with their change from the
defaults. Meant for spaces of 2-3 parameters (points ** parameters runs).
"""

from __future__ import annotations

import argparse
import itertools
import os
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--space", default="pid-factors", help="search space name or file")
    parser.add_argument("--case", default="payload")
    parser.add_argument("--points", type=int, default=11, help="grid points per parameter")
    parser.add_argument("--range", dest="ranges", action="append", default=[], help="NAME=LOW:HIGH")
    parser.add_argument("--torque-limit", choices=("own", "shared"), default="own")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--show", type=int, default=10, help="best feasible points listed")
    args = parser.parse_args()

    from rafnn_cli import tuning
    from rafnn_cli.tuning.space import load_search_space

    space = load_search_space(args.space)
    overrides, cases = tuple(args.overrides), (args.case,)
    limits = tuning.shared_torque_limits(cases, overrides) if args.torque_limit == "shared" else ()
    request = tuning.TuneRequest(
        controller=space.controller, space=args.space, cases=cases, overrides=overrides, torque_limits=limits
    )
    objective = tuning.validate(request)
    given = dict(item.split("=", 1) for item in args.ranges)
    axes = {}
    for parameter in space.parameters:
        low, high = (
            (float(v) for v in given.pop(parameter.name).split(":"))
            if parameter.name in given
            else (
                parameter.low,
                parameter.high,
            )
        )
        make = np.geomspace if parameter.log else np.linspace
        axes[parameter.name] = make(low, high, args.points)
    if given:
        parser.error(f"--range names no parameter of the space: {', '.join(given)}")
    default = objective.default.objective
    print(
        f"# grid over {space.source}: {args.points} points x {len(axes)} parameters on {args.case}, torque limit "
        f"{args.torque_limit}; default {default:.5f}; load average at start {os.getloadavg()[0]:.1f}"
    )
    feasible, infeasible, diverged = [], 0, 0
    started = time.perf_counter()
    for point in itertools.product(*axes.values()):
        params = dict(zip(axes, (float(v) for v in point), strict=True))
        try:
            score = objective.score_gains(params, trial=None)
        except tuning.Diverged:
            diverged += 1
            continue
        if objective.constraint(score) > 0.0:
            infeasible += 1
        else:
            feasible.append((score.objective, params, objective.constraint(score)))
    seconds = time.perf_counter() - started
    total = args.points ** len(axes)
    print(
        f"{total} points in {seconds:.1f} s: {diverged} diverged, {infeasible} infeasible "
        f"(rougher than the limit), {len(feasible)} feasible"
    )
    print("| objective | change | constraint | " + " | ".join(axes) + " |")
    print("|---|---|---|" + "---|" * len(axes))
    for value, params, constraint in sorted(feasible, key=lambda row: row[0])[: args.show]:
        cells = " | ".join(f"{params[name]:.3g}" for name in axes)
        print(f"| {value:.5f} | {100 * (value / default - 1):+.1f} % | {constraint:+.3f} | {cells} |")


if __name__ == "__main__":
    main()
