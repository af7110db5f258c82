"""Time ``write_run_log`` of 10-s 1-kHz runs, and print digests of logs to check byte identity.

    .venv/bin/python benchmarks/log_write.py [--controllers rafnn,nn,pid] [--repeat 15] [--digest]

Per controller: the median and min wall time [ms] of ``repeat`` warm writes (with ``/tf`` and the
URDF, as ``rafnn bench`` writes them), and the median CPU time of the calling thread (building the
messages) and of all threads (with the compression, which runs on a worker thread). ``--digest``
instead writes a set of logs (every controller; no arm; a start epoch of 0; a diverged run with NaN
and infinity; a run streamed in pieces of 1000 samples; one sample; a 50-Hz log, /tf on every
sample) and prints each file's SHA-256, so two checkouts can be compared byte for byte (run it
from outside the checkout, so ``PYTHONPATH`` chooses the package):

    PYTHONPATH=/path/to/other/checkout .venv/bin/python benchmarks/log_write.py --digest

A/B on a shared machine: alternate the two checkouts in the same minutes (``--rounds``).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.logs.robot_model import arm_model
from rafnn_cli.logs.runlog import run_pieces, write_run_log, write_run_log_stream

METADATA = {"case": "bench", "versions": {"rafnn": "x"}, "git_commit": "abc"}  # no checkout-specific values


def _runs(names: list[str], duration: float, log_rate: float | None = None) -> tuple[dict, object]:
    overrides = [f"case.log_rate={log_rate}"] if log_rate else []
    case = load_case("simulation", overrides, duration=duration, control_rate=1000.0)
    gain_sets = runner.resolve_gain_sets(names, ())
    return {name: runner.execute(runner.RunRequest(case, gain_sets[name], 0)) for name in names}, case.spec


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def digests(names: list[str], folder: Path) -> None:
    runs, spec = _runs(names, 10.0)
    arm = arm_model(spec, "paper-3link")
    for name, run in runs.items():
        meta = {**METADATA, "controller": name}
        print(name, _digest(write_run_log(folder / "a.mcap", run, meta, arm=arm)))
        print(name, "no arm", _digest(write_run_log(folder / "a.mcap", run, meta)))
        print(name, "epoch 0", _digest(write_run_log(folder / "a.mcap", run, meta, arm=arm, start_epoch_ns=0)))
        streamed = write_run_log_stream(folder / "a.mcap", run_pieces(run, 1000), meta, arm=arm)
        print(name, "pieces of 1000", _digest(streamed))
    run = runs[names[0]]
    commanded, adaptation = run.commanded.copy(), run.adaptation.copy()
    commanded[-1, 0], commanded[-1, 1] = np.nan, np.inf
    if adaptation.size:
        adaptation[-1, 0] = -np.inf
    diverged = dataclasses.replace(run, commanded=commanded, adaptation=adaptation, status="diverged")
    print(names[0], "diverged", _digest(write_run_log(folder / "a.mcap", diverged, METADATA, arm=arm)))
    short = run_pieces(run, 1)
    print(names[0], "one sample", _digest(write_run_log(folder / "a.mcap", next(short), METADATA, arm=arm)))
    slow_runs, slow_spec = _runs(names[:1], 4.0, log_rate=50.0)
    slow = write_run_log(folder / "a.mcap", slow_runs[names[0]], METADATA, arm=arm_model(slow_spec))
    print(names[0], "50-Hz log", _digest(slow))


def timings(names: list[str], repeat: int, rounds: int, folder: Path) -> None:
    runs, spec = _runs(names, 10.0)
    arm = arm_model(spec, "paper-3link")
    for name, run in runs.items():
        path = folder / f"{name}.mcap"
        meta = {**METADATA, "controller": name}
        write_run_log(path, run, meta, arm=arm)  # warm-up
        for _ in range(rounds):
            walls, cpus, totals = [], [], []
            for _ in range(repeat):
                started, started_cpu, started_total = time.perf_counter(), time.thread_time(), time.process_time()
                write_run_log(path, run, meta, arm=arm)
                cpus.append(time.thread_time() - started_cpu)
                totals.append(time.process_time() - started_total)
                walls.append(time.perf_counter() - started)
            print(
                f"{name:6} write median {1e3 * statistics.median(walls):6.1f} ms, min {1e3 * min(walls):6.1f} ms; "
                f"CPU median: caller's thread {1e3 * statistics.median(cpus):5.1f} ms, "
                f"all threads {1e3 * statistics.median(totals):5.1f} ms; {path.stat().st_size} bytes"
            )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--controllers", default="rafnn,nn,pid")
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--digest", action="store_true")
    args = parser.parse_args()
    names = args.controllers.split(",")
    with tempfile.TemporaryDirectory() as folder:
        if args.digest:
            digests(names, Path(folder))
        else:
            timings(names, args.repeat, args.rounds, Path(folder))


if __name__ == "__main__":
    main()
