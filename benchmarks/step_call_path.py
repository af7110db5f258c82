"""Thread CPU time of a 10-s 1-kHz run (simulation case): a loop copy that calls the step by name
against the first-class loop (function pointer), interleaved, min and median of 20.

    PYTHONPATH=<a tree with direct copies> .venv/bin/python benchmarks/step_call_path.py [rafnn nn pid]

Since the cold-cache fix only PID has a direct copy (README, "Cold-cache determinism"); run it
on an archive of a commit before the fix to time RAFNN's and NN's direct copies.
"""

from __future__ import annotations

import sys
import time

from rafnn_cli import runner
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.sim.loop import run_closed_loop


def main() -> None:
    case = load_case("simulation")
    for name in sys.argv[1:] or ["rafnn", "nn", "pid"]:
        gain_set = load_gain_set(name)
        kernel = runner.controller_kernel(runner.RunRequest(case, gain_set), runner.build_controller(gain_set))
        times: dict[bool, list[float]] = {True: [], False: []}
        for direct in (True, False):  # warm-up: compiles or loads both loops
            run_closed_loop(case.spec, kernel, direct=direct)
        for _ in range(20):
            for direct in (True, False):
                started = time.thread_time()
                run_closed_loop(case.spec, kernel, direct=direct)
                times[direct].append(time.thread_time() - started)
        for direct in (True, False):
            ordered = sorted(times[direct])
            label = "by name " if direct else "pointer "
            print(f"{name:6s} {label} min {ordered[0] * 1e3:.2f} ms  median {ordered[10] * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
