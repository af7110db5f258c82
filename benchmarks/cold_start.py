"""What a cold numba cache costs a first command: every specialisation compiled, by whom, how long.

    .venv/bin/python benchmarks/cold_start.py [--only simulate|compare|report ...] [--warm]

Runs each command in a fresh process on an empty numba cache (``NUMBA_CACHE_DIR`` pointed at a
new temporary directory; ``--warm`` first fills it with ``python -m rafnn_cli.warm_kernels``,
as ``make setup`` does, and times that too) with a listener on numba's ``numba:compile``
events in every process the command uses (forked workers inherit it). Prints, per command: the
wall and CPU time of all its processes, the specialisations compiled (and in how many
processes: a kernel compiled by two workers is compiled twice), the compile time of each
kernel (its own, without the kernels it compiled in turn; the top 12), and the share of the
command's CPU that compiling took. Rows:

- ``simulate``: ``rafnn simulate`` (the `simulation` case, three controllers, sampled);
- ``compare``: ``rafnn compare --world none`` (9 sampled runs, two workers);
- ``report``: ``rafnn report`` (both worlds, the rate study, the figures).

Timings from a shared machine compare only side by side.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

_BOOTSTRAP = r"""
import json, os, time
from numba.core import event
LOG = os.environ["RAFNN_COMPILE_LOG"]
_open = {}

class Compiles(event.Listener):
    def on_start(self, ev):
        _open.setdefault(os.getpid(), []).append(time.thread_time())
    def on_end(self, ev):
        stack = _open[os.getpid()]
        started = stack.pop()
        dispatcher = ev.data["dispatcher"]
        with open(LOG, "a", encoding="utf-8") as stream:
            stream.write(json.dumps({
                "pid": os.getpid(), "depth": len(stack), "cpu": time.thread_time() - started,
                "kernel": f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}",
                "args": str(ev.data["args"]),
            }) + "\n")

event.register("numba:compile", Compiles())
from rafnn_cli.cli import main
main()
"""


def _command(name: str, scratch: Path) -> list[str]:
    store, out = str(scratch / "runs"), str(scratch / "out")
    return {
        "simulate": ["simulate", "--runs", store, "-q"],
        "compare": ["compare", "--world", "none", "--runs", store, "-q"],
        "report": ["report", "--runs", store, "--out", out, "-q"],
    }[name]


def _timed(arguments: list[str], environment: dict[str, str], tree: Path) -> tuple[float, float, int]:
    before = os.times()
    started = time.perf_counter()
    result = subprocess.run(arguments, cwd=tree, env=environment, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    after = os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return wall, cpu, result.returncode


def _own_times(events: list[dict]) -> list[dict]:
    """Each compile's own CPU: its time less that of the compiles nested in it (same process)."""
    nested: dict[tuple[int, int], float] = collections.defaultdict(float)
    for record in events:  # a compile ends after those nested in it: children come first
        key = (record["pid"], record["depth"])
        own = record["cpu"] - nested.pop((record["pid"], record["depth"] + 1), 0.0)
        record["own"] = own
        nested[key] += record["cpu"]
    return events


def _report(name: str, wall: float, cpu: float, events: list[dict]) -> None:
    events = _own_times(events)
    compiled = sum(e["own"] for e in events)
    processes = collections.defaultdict(set)
    signatures = collections.defaultdict(set)
    own = collections.defaultdict(float)
    for e in events:
        processes[e["kernel"]].add(e["pid"])
        signatures[e["kernel"]].add(e["args"])
        own[e["kernel"]] += e["own"]
    twice = sorted(k for k, pids in processes.items() if len(pids) > 1)
    several = sorted(k for k, sigs in signatures.items() if len(sigs) > 1)
    share = 100 * compiled / cpu if cpu else 0.0
    print(f"\n{name}: {wall:.1f} s wall, {cpu:.1f} s CPU; compiling {compiled:.1f} s CPU ({share:.0f} %)")
    print(f"  specialisations compiled: {len(events)} ({len(processes)} kernels, "
          f"{len({e['pid'] for e in events})} processes)")  # fmt: skip
    print(f"  compiled in more than one process: {len(twice)}" + (f" ({', '.join(twice[:6])} ...)" if twice else ""))
    print(f"  compiled for more than one signature: {', '.join(several) or 'none'}")
    print("  compile CPU by kernel (own time, top 12):")
    for kernel, seconds in sorted(own.items(), key=lambda item: -item[1])[:12]:
        print(f"    {seconds:7.2f} s  {kernel}  (x{sum(1 for e in events if e['kernel'] == kernel)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", choices=("simulate", "compare", "report"), action="append")
    parser.add_argument("--warm", action="store_true", help="fill the cache as `make setup` does, first")
    parser.add_argument("--tree", type=Path, help="time another source tree's rafnn_cli (e.g. main's, unpacked)")
    args = parser.parse_args()
    for name in args.only or ["simulate", "compare", "report"]:
        with tempfile.TemporaryDirectory(prefix="rafnn-cold-") as folder:
            scratch = Path(folder)
            log = scratch / "compiles.jsonl"
            environment = {**os.environ, "NUMBA_CACHE_DIR": str(scratch / "numba"), "RAFNN_COMPILE_LOG": str(log)}
            tree = HERE if args.tree is None else args.tree.resolve()
            environment["PYTHONPATH"] = str(tree)
            if args.warm:
                wall, cpu, code = _timed([sys.executable, "-m", "rafnn_cli.warm_kernels"], environment, tree)
                print(f"\nwarm_kernels (as at install): {wall:.1f} s wall, {cpu:.1f} s CPU (exit {code})", flush=True)
            wall, cpu, code = _timed([sys.executable, "-c", _BOOTSTRAP, *_command(name, scratch)], environment, tree)
            if code not in (0, 1):
                raise SystemExit(f"rafnn {name} exited {code}")
            lines = log.read_text(encoding="utf-8").splitlines() if log.exists() else []
            _report(name, wall, cpu, [json.loads(line) for line in lines])
            sys.stdout.flush()


if __name__ == "__main__":
    main()
