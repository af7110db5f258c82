"""Time the verifying pass every read of a log starts with (``verify_log``), on 10-s 1-kHz logs.

    .venv/bin/python benchmarks/log_verify.py [--controllers rafnn,nn,pid] [--repeat 15]

Per controller: the log's size and message count, and the median and min wall time [ms] of
``repeat`` verifications of it (every CRC, every message index entry against its message, the
chunks' time ranges, the summary's chunk indexes and statistics). A/B against another checkout:
run it from outside the checkout with ``PYTHONPATH=/path/to/other/checkout``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.logs.integrity import verify_log
from rafnn_cli.logs.robot_model import arm_model
from rafnn_cli.logs.runlog import write_run_log

METADATA = {"case": "bench", "versions": {"rafnn": "x"}, "git_commit": "abc"}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--controllers", default="rafnn,nn,pid")
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    names = args.controllers.split(",")
    case = load_case("simulation", [], duration=10.0, control_rate=1000.0)
    gain_sets = runner.resolve_gain_sets(names, ())
    arm = arm_model(case.spec, "paper-3link")
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            run = runner.execute(runner.RunRequest(case, gain_sets[name], 0))
            path = write_run_log(Path(folder) / f"{name}.mcap", run, {**METADATA, "controller": name}, arm=arm)
            scan = verify_log(path)  # warm-up
            messages = scan.statistics.message_count if scan.statistics else 0
            walls = []
            for _ in range(args.repeat):
                started = time.perf_counter()
                verify_log(path)
                walls.append(time.perf_counter() - started)
            print(
                f"{name:6} verify median {1e3 * statistics.median(walls):6.1f} ms, min {1e3 * min(walls):6.1f} ms; "
                f"{path.stat().st_size} bytes, {messages} messages"
            )


if __name__ == "__main__":
    main()
