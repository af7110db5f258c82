"""Wall time of the commands users wait for: ``compare`` and ``report``, fresh and reused.

    .venv/bin/python benchmarks/pipeline.py [--repeat 3] [--only compare|report] [--tree DIR ...] [--json FILE]

Each command runs in a fresh process (``rafnn`` through this interpreter), warm numba caches:
*fresh* into an empty run store (every log made), then *reused* on that store (every log
verified and read again; the report's figures kept from the fresh run). ``compare`` is
``rafnn compare --world none`` (9 runs); ``report`` is ``rafnn report`` (the default pipeline:
39 logs, the sample-rate study, 23 figures). ``--tree DIR`` (repeatable) times the rafnn_cli of
another source tree too (e.g. ``git archive`` of an older commit unpacked in /tmp), interleaved
run by run with this one, so both see the same machine load: on a shared machine, compare only
side by side. Prints wall and CPU time (user + system, the command's worker processes included:
parallel work shows in the wall time only) per measurement, and the medians; a first fresh
compare per tree warms the numba cache and is not counted. ``--json FILE`` also writes this
tree's medians there (``python -m rafnn_cli.docs_tables --record-bench`` stores them).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
COMMANDS = {
    "compare": ["compare", "--world", "none", "--quiet"],
    "report": ["report", "--quiet"],
}


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)  # the command and its worker processes
    return usage.ru_utime + usage.ru_stime


def _run(tree: Path, command: str, store: Path, out: Path) -> tuple[float, float]:
    arguments = [*COMMANDS[command], "--runs", str(store)]
    if command == "report":
        arguments += ["--out", str(out)]
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    started, cpu = time.perf_counter(), _cpu_seconds()
    subprocess.run(
        [sys.executable, "-c", "from rafnn_cli.cli import main; main()", *arguments],
        check=True,
        cwd=tree,
        env=environment,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - started, _cpu_seconds() - cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", choices=sorted(COMMANDS), action="append")
    parser.add_argument("--tree", type=Path, action="append", default=[], help="another source tree to time")
    parser.add_argument("--json", type=Path, help="write this tree's medians here as JSON")
    args = parser.parse_args()
    trees = [HERE, *(tree.resolve() for tree in args.tree)]
    commands = args.only or list(COMMANDS)
    times: dict[tuple[str, str, str], list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory(prefix="rafnn-pipeline-") as scratch:
        for tree in trees:  # warm-up: the kernels into numba's cache
            _run(tree, "compare", Path(scratch) / "warm", Path(scratch) / "out")
            shutil.rmtree(Path(scratch) / "warm")
        for command in commands:
            for repeat in range(args.repeat):
                for index, tree in enumerate(trees):
                    store, out = Path(scratch) / f"runs-{index}", Path(scratch) / f"out-{index}"
                    for mode in ("fresh", "reused"):
                        if mode == "fresh":
                            shutil.rmtree(store, ignore_errors=True)
                        wall, cpu = _run(tree, command, store, out)
                        times.setdefault((command, mode, str(tree)), []).append((wall, cpu))
                        print(
                            f"{command} {mode} [{tree}] #{repeat + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU", flush=True
                        )
    print("\nmedians:")
    medians: dict[str, dict[str, dict[str, float]]] = {}
    for (command, mode, tree), values in times.items():
        wall = statistics.median(value[0] for value in values)
        cpu = statistics.median(value[1] for value in values)
        print(f"  {command:8s} {mode:7s} {wall:6.2f} s wall {cpu:6.2f} s CPU  [{tree}] (n={len(values)})")
        if tree == str(HERE):
            medians.setdefault(command, {})[mode] = {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2)}
    if args.json is not None:
        document = {"repeat": args.repeat, "commands": {c: " ".join(["rafnn", *COMMANDS[c]]) for c in medians}}
        args.json.write_text(json.dumps({**document, "medians": medians}, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
