"""The generic sampled loop (``sim/sampled_plant.py``) against the paper's arm's fast path, in ms per run.

    .venv/bin/python benchmarks/generic_loop.py [--repeat 7] [--controllers pid,rafnn,nn]

Rows, each a 10-s 1-kHz run (10 000 control periods) of the case's nominal plant: the Panda
(``panda-nominal``, 7 joints, the chain plant) under each controller's ``panda`` gain set; the
paper's arm (``simulation``) through the generic loop (``paper_arm_acceleration`` through the plant
function pointer) and through its 3-scalar fast path. Per row: the compiled loop alone (its outputs
written once beforehand, ``loop.loop_seconds``) and a whole ``run_closed_loop`` (packing, outputs,
the Run), in the thread's CPU time (this machine is shared: wall time swings with its load),
medians of ``--repeat`` warm runs, interleaved so that every row sees the same load.
Goals: the Panda under PID ≤ 40 ms, the paper's arm through the generic loop ≤ 15 ms.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from rafnn_cli import runner
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.sim.loop import loop_seconds, run_closed_loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--controllers", default="pid", help="comma-separated controllers for the Panda rows")
    arguments = parser.parse_args()
    rows = []  # (label, spec, kernel, plant path)
    panda = load_case("panda-nominal", duration=10.0, control_rate=1000.0)
    for name in arguments.controllers.split(","):
        gains = runner.build_controller(load_gain_set(name, "panda"))
        kernel = gains.kernel(len(panda.spec.joint_names), panda.spec.control_period, 0)
        rows.append((f"panda {name} (generic loop, chain plant)", panda.spec, kernel, "auto"))
    paper = load_case("simulation", duration=10.0, control_rate=1000.0)
    pid = runner.build_controller(load_gain_set("pid")).kernel(3, paper.spec.control_period, 0)
    rows.append(("paper arm pid (generic loop)", paper.spec, pid, "generic"))
    rows.append(("paper arm pid (fast path)", paper.spec, pid, "auto"))
    loops: dict[str, list[float]] = {label: [] for label, *_ in rows}
    runs: dict[str, list[float]] = {label: [] for label, *_ in rows}
    for label, spec, kernel, plant in rows:  # warm: compile or load the cache
        run = run_closed_loop(spec, kernel, plant=plant)
        print(f"warm {label}: {run.status}, {len(run.time)} samples", flush=True)
    for _ in range(arguments.repeat):
        for label, spec, kernel, plant in rows:
            loops[label].append(loop_seconds(spec, kernel, plant=plant, thread_time=True))
            started = time.thread_time()
            run_closed_loop(spec, kernel, plant=plant)
            runs[label].append(time.thread_time() - started)
    print(f"load average {os.getloadavg()[0]:.1f}, {arguments.repeat} repeats, thread CPU ms: median [min-max]")
    print(f"{'row':44s} {'compiled loop':>24s} {'whole run':>24s}")
    for label, *_ in rows:
        cells = []
        for values in (loops[label], runs[label]):
            ms = [1e3 * value for value in values]
            cells.append(f"{statistics.median(ms):7.2f} [{min(ms):6.2f}-{max(ms):6.2f}]")
        print(f"{label:44s} {cells[0]:>24s} {cells[1]:>24s}")


if __name__ == "__main__":
    main()
