"""Trials per second of one PostgreSQL study shared by 1, 2, 4 local `rafnn tune` workers.

    .venv/bin/python benchmarks/tune_postgres_workers.py --url postgresql://postgres@127.0.0.1:5499/tuning_bench

Each worker is a separate `rafnn tune` process with the same --storage and --study and its own
--seed, as on many machines. The trials are made cheap on purpose (PID, short runs: --duration)
so that the storage, not the simulation, sets the pace: what is measured is how many trials per
second the database lets one study record. Also printed: the CPU seconds the PostgreSQL server
processes used per trial (read from /proc), the database's share of the work. Wall times are
measured on whatever else the machine is doing: say how loaded it was.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def postgres_cpu_seconds() -> float:
    """utime + stime of every process named postgres (this machine's servers)."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        if name == "postgres":
            fields = stat[stat.rindex(")") + 2 :].split()
            total += int(fields[11]) + int(fields[12])
    return total / ticks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", required=True)
    parser.add_argument("--workers", default="1,2,4")
    parser.add_argument("--trials", type=int, default=200, help="complete trials of each study")
    parser.add_argument("--duration", type=float, default=0.2, help="simulated seconds per trial")
    args = parser.parse_args()
    rafnn = str(Path(sys.executable).with_name("rafnn"))
    print(
        f"# one PostgreSQL study, {args.trials} trials of {args.duration:g} s (PID, payload); "
        f"load average at start {os.getloadavg()[0]:.1f}"
    )
    print("| workers | wall [s] | trials/s | server CPU per trial [ms] |")
    print("|---|---|---|---|")
    stamp = int(time.time())
    for count in [int(w) for w in args.workers.split(",")]:
        study = f"bench-{stamp}-{count}"
        with tempfile.TemporaryDirectory(prefix="tune-pg-") as folder:
            command = [
                rafnn,
                "tune",
                "--controller",
                "pid",
                "--case",
                "payload",
                "--set",
                f"case.duration={args.duration}",
                "--set",
                "metrics.window_start=0.05",
                "--trials",
                str(args.trials),
                "--storage",
                args.url,
                "--study",
                study,
                "--out",
                folder,
                "--format",
                "json",
            ]
            # the study is created (and the defaults run) once before the clock starts
            subprocess.run(
                [*command[: command.index("--trials") + 1], "1", *command[command.index("--trials") + 2 :]],
                check=True,
                capture_output=True,
            )
            cpu_before, started = postgres_cpu_seconds(), time.perf_counter()
            workers = [
                subprocess.Popen([*command, "--seed", str(seed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                for seed in range(count)
            ]
            codes = [worker.wait() for worker in workers]
            seconds, cpu = time.perf_counter() - started, postgres_cpu_seconds() - cpu_before
        if any(codes):
            raise SystemExit(f"a worker failed: exit codes {codes}")
        trials = args.trials - 1
        print(f"| {count} | {seconds:.1f} | {trials / seconds:.1f} | {1000 * cpu / trials:.1f} |", flush=True)
    print(f"\nload average at the end {os.getloadavg()[0]:.1f}", file=sys.stderr)


if __name__ == "__main__":
    main()
