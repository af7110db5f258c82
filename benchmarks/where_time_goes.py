"""Issue #14's table, re-measured: the commands users wait for, and how much of each is simulation.

    .venv/bin/python benchmarks/where_time_goes.py [--repeat 3] [--only tune|compare|report|samples]

Each command runs in a fresh process (warm numba caches; a first ``compare`` and a first
``--samples`` run warm them and are not counted) with the simulation's compiled calls timed on
their thread's CPU clock in every process the command uses (its forked workers inherit the
timing; the batch's threads time themselves): ``_Engine._call`` of ``sim/loop.py`` (every
sampled and continuous run) and ``_run_chunk`` of ``sim/batch.py`` (the batch entry point,
stacking and the compiled call), patched when the command imports them (a command that never
simulates loads no more than usual).
Prints, per command, the median wall time, the median CPU time of all its processes (user +
system) and the simulation's share of that CPU. Rows:

- ``tune``: ``rafnn tune --trials 200 --case payload`` (embedded journal, one process);
- ``compare``: ``rafnn compare --world none`` into an empty store (9 fresh runs);
- ``report``: ``rafnn report`` fresh (empty store) and reused (the same store again);
- ``samples``: ``rafnn compare --world none --samples 20`` (perturbed plants through the batch),
  with the simulations per second of its wall time (9 × 20 = 180 simulations).

Speed lives here, not in the tests. On a shared machine compare numbers only side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

_BOOTSTRAP = r"""
import importlib.abc, importlib.util, json, os, sys, time
LOG = os.environ["RAFNN_SIMULATION_LOG"]

def record(seconds):
    with open(LOG, "a", encoding="utf-8") as stream:
        stream.write(json.dumps({"pid": os.getpid(), "cpu": seconds}) + "\n")

def timed(function):
    def wrapper(*args, **kwargs):
        started = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            record(time.thread_time() - started)
    return wrapper

PATCHES = {
    "rafnn_cli.sim.loop": lambda module: setattr(module._Engine, "_call", timed(module._Engine._call)),
    "rafnn_cli.sim.batch": lambda module: setattr(module, "_run_chunk", timed(module._run_chunk)),
}

class Patcher(importlib.abc.MetaPathFinder):
    # times the simulation once its module is imported, so a command that never simulates
    # imports nothing more than it would (numba stays unloaded for a reused report)
    def find_spec(self, name, path, target=None):
        if name not in PATCHES:
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(0, self)
        execute = spec.loader.exec_module
        def exec_module(module):
            execute(module)
            PATCHES[name](module)
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, Patcher())
from rafnn_cli.cli import main
main()
"""

SAMPLES = 20
CASES = 3 * 3  # cases x controllers of `compare --world none`


def _command(name: str, scratch: Path) -> list[str]:
    store, out = str(scratch / "runs"), str(scratch / "out")
    return {
        "tune": ["tune", "--trials", "200", "--case", "payload", "--out", str(scratch / "tune"), "-q"],
        "compare": ["compare", "--world", "none", "--runs", store, "-q"],
        "report": ["report", "--runs", store, "--out", out, "-q"],
        "samples": ["compare", "--world", "none", "--samples", str(SAMPLES), "--seed", "1", "--runs", store, "-q"],
    }[name]


def _run(arguments: list[str], log: Path) -> tuple[float, float, float]:
    """(wall, CPU of the command's processes, CPU in simulation) of one fresh process."""
    log.unlink(missing_ok=True)
    environment = {**os.environ, "RAFNN_SIMULATION_LOG": str(log)}
    before = os.times()
    started = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-c", _BOOTSTRAP, *arguments], cwd=HERE, env=environment, stdout=subprocess.DEVNULL
    )
    wall = time.perf_counter() - started
    after = os.times()
    if result.returncode not in (0, 1):  # 1: a diverged run or a failed claim gate, still timed
        raise SystemExit(f"rafnn {' '.join(arguments)} exited {result.returncode}")
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    simulated = 0.0
    if log.exists():
        simulated = sum(json.loads(line)["cpu"] for line in log.read_text(encoding="utf-8").splitlines())
    return wall, cpu, simulated


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", choices=("tune", "compare", "report", "samples"), action="append")
    args = parser.parse_args()
    names = args.only or ["tune", "compare", "report", "samples"]
    rows: dict[str, list[tuple[float, float, float]]] = {}
    with tempfile.TemporaryDirectory(prefix="rafnn-time-") as folder:
        scratch, log = Path(folder), Path(folder) / "simulation.jsonl"
        _run(_command("compare", scratch), log)  # warm-up: the kernels into numba's cache
        _run(["compare", "--world", "none", "--samples", "2", "--runs", str(scratch / "warm"), "-q"], log)  # batch
        for repeat in range(args.repeat):
            for name in names:
                for part in ("tune", "runs", "out"):
                    shutil.rmtree(scratch / part, ignore_errors=True)
                modes = ("fresh", "reused") if name == "report" else ("fresh",)
                for mode in modes:
                    measured = _run(_command(name, scratch), log)
                    rows.setdefault(f"{name} {mode}", []).append(measured)
                    wall, cpu, simulated = measured
                    print(f"{name} {mode} #{repeat + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU, "
                          f"simulation {simulated:.2f} s CPU", flush=True)  # fmt: skip
    print("\nmedians (wall | CPU of all processes | simulation's share of that CPU):")
    for label, values in rows.items():
        wall = statistics.median(v[0] for v in values)
        cpu = statistics.median(v[1] for v in values)
        share = statistics.median(v[2] / v[1] if v[1] else 0.0 for v in values)
        extra = f"  {CASES * SAMPLES / wall:.0f} sims/s" if label.startswith("samples") else ""
        print(f"  {label:15s} {wall:6.2f} s  {cpu:6.2f} s  {100 * share:5.1f} %{extra}  (n={len(values)})")


if __name__ == "__main__":
    main()
