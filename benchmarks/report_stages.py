"""Where a fresh ``rafnn report``'s CPU goes, stage by stage (the worker jobs by kind, the rest).

    .venv/bin/python benchmarks/report_stages.py [--repeat 1] [--tree DIR ...] [--jobs N]

Runs ``rafnn report`` into an empty run store in a fresh process (warm numba caches; the first
run per tree warms them and the figure code), with every job handed to the worker processes
timed on its thread's CPU clock and the command's stages on the command process's: the
sample-rate study's runs (simulated, reduced, sent back), the logs (run, write, publish; the
compression runs on a thread of its own, counted under "workers outside jobs"), the figures, the
workers' CPU outside their jobs (compression threads, results sent back, garbage collection),
and the command process: imports, reading back and measuring every log, the study's numbers,
the page. ``--tree DIR`` (repeatable) times another source tree's ``rafnn_cli`` too (e.g.
``git archive`` of main unpacked in /tmp), interleaved run by run: on a shared machine compare
only side by side. The CPU times exclude nothing the command's processes spend; wall time is
printed too.
"""

from __future__ import annotations

import argparse
import collections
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
import json, os, sys, time
LOG = os.environ["RAFNN_STAGE_LOG"]
STARTED = time.perf_counter()

def record(kind, name, cpu):
    with open(LOG, "a", encoding="utf-8") as stream:
        stream.write(json.dumps({"pid": os.getpid(), "kind": kind, "name": name, "cpu": cpu,
                                 "process": time.process_time(), "at": time.perf_counter() - STARTED}) + "\n")

from rafnn_cli import _workers

def _timed(function, *args):
    started = time.thread_time()
    try:
        return function(*args)
    finally:
        record("job", getattr(function, "__name__", "job"), time.thread_time() - started)

_submit = _workers.Workers.submit
_workers.Workers.submit = lambda self, function, *args: _submit(self, _timed, function, *args)

def _stage(module, attribute, label):
    function = getattr(module, attribute)
    def timed(*args, **kwargs):
        started = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            record("stage", label, time.thread_time() - started)
    setattr(module, attribute, timed)

from rafnn_cli.analysis import comparison
from rafnn_cli.report import build, rate_study
_stage(comparison, "_record", "read and measure a log")
_stage(rate_study, "_summary", "measure a study run")
_stage(build, "page_context", "page: sections and figure keys")
_stage(build, "render_page", "page: render")
_exit = os._exit
def _final(code=0):
    if os.getpid() == PARENT:
        record("end", "command", 0.0)
    _exit(code)
PARENT = os.getpid()
os._exit = _final
from rafnn_cli.cli import main
record("stage", "imports", time.thread_time())
main()
"""

JOB_STAGES = {
    "_execute": "rate-study runs",
    "make_log": "logs: run, write, publish",
    "_draw_job": "figures",
    "measure_runs": "stiffness-sweep runs",
}


def _run(tree: Path, scratch: Path, jobs: int | None) -> dict[str, object]:
    store, out, log = scratch / "runs", scratch / "out", scratch / "stages.jsonl"
    for path in (store, out):
        shutil.rmtree(path, ignore_errors=True)
    log.unlink(missing_ok=True)
    arguments = ["report", "--quiet", "--runs", str(store), "--out", str(out)]
    if jobs is not None:
        arguments += ["--jobs", str(jobs)]
    environment = {**os.environ, "PYTHONPATH": str(tree), "RAFNN_STAGE_LOG": str(log)}
    before = os.times()
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", _BOOTSTRAP, *arguments], check=True, cwd=tree, env=environment, stdout=subprocess.DEVNULL
    )
    wall = time.perf_counter() - started
    after = os.times()
    total = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    rows = [json.loads(line) for line in log.read_text(encoding="utf-8").splitlines()]
    parent = next(row["pid"] for row in rows if row["kind"] == "end")
    stages: dict[str, list[float]] = collections.defaultdict(list)
    last_process: dict[int, float] = {}
    for row in rows:
        last_process[row["pid"]] = max(last_process.get(row["pid"], 0.0), row["process"])
        if row["kind"] == "job":
            stages[JOB_STAGES.get(row["name"], row["name"])].append(row["cpu"])
        elif row["kind"] == "stage":
            stages[f"command: {row['name']}"].append(row["cpu"])
    job_cpu = sum(row["cpu"] for row in rows if row["kind"] == "job")
    worker_cpu = sum(cpu for pid, cpu in last_process.items() if pid != parent)
    stage_cpu = sum(sum(values) for name, values in stages.items() if name.startswith("command: "))
    summary = {name: (len(values), sum(values)) for name, values in stages.items()}
    summary["workers outside jobs (compression threads, results, GC)"] = (0, max(0.0, worker_cpu - job_cpu))
    summary["command: the rest (waiting, receiving results, writing)"] = (
        0,
        max(0.0, last_process.get(parent, 0.0) - stage_cpu),
    )
    return {"wall": wall, "cpu": total, "stages": summary}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--tree", type=Path, action="append", default=[], help="another source tree to time")
    parser.add_argument("--jobs", type=int, default=None, help="rafnn report --jobs (default: the cores)")
    args = parser.parse_args()
    trees = [HERE, *(tree.resolve() for tree in args.tree)]
    results: dict[Path, list[dict[str, object]]] = collections.defaultdict(list)
    with tempfile.TemporaryDirectory(prefix="rafnn-stages-") as folder:
        scratch = Path(folder)
        for tree in trees:  # warm-up: numba's cache, the figure code
            _run(tree, scratch, args.jobs)
        for repeat in range(args.repeat):
            for tree in trees:
                result = _run(tree, scratch, args.jobs)
                results[tree].append(result)
                print(f"[{tree}] #{repeat + 1}: {result['wall']:.2f} s wall, {result['cpu']:.2f} s CPU", flush=True)
    for tree, runs in results.items():
        print(f"\n{tree}: medians of {len(runs)}")
        print(f"  {'stage':58s} {'n':>4s} {'CPU s':>7s} {'per item':>9s}")
        names = list(dict.fromkeys(name for run in runs for name in run["stages"]))  # type: ignore[union-attr]
        for name in names:
            counts = [run["stages"][name][0] for run in runs if name in run["stages"]]  # type: ignore[index]
            seconds = statistics.median(run["stages"].get(name, (0, 0.0))[1] for run in runs)  # type: ignore[union-attr]
            count = int(statistics.median(counts)) if counts else 0
            each = f"{1e3 * seconds / count:7.0f} ms" if count else ""
            print(f"  {name:58s} {count or '':>4} {seconds:7.2f} {each:>9s}")
        wall = statistics.median(run["wall"] for run in runs)  # type: ignore[misc]
        cpu = statistics.median(run["cpu"] for run in runs)  # type: ignore[misc]
        print(f"  {'all processes (user + system)':58s} {'':>4s} {cpu:7.2f}   wall {wall:.2f} s")


if __name__ == "__main__":
    main()
