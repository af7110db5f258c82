"""`rafnn bench`: how fast the compiled loop and every stage around it are, as numbers (not a timed test).

Kernel: ms per warm run and steps/s per controller, split two ways: the compiled loop alone
(its outputs written once beforehand) and the rest of a run (``setup_ms``: a run's time less
that loop's, so it also holds what writing into fresh output memory costs the loop); and, timed
inside one real run, its compiled calls (``loop_in_run_ms``, fresh outputs) and its Python work
(``python_ms``: packing the controller, the engine, the arrays, the Run). Pipeline (``pipeline``): what a
command pays around the kernel, per stage: start-up (a fresh ``rafnn --version`` and a fresh import of
what ``compare`` loads), simulate (Python set-up + kernel of one run), write and read of its
log, metrics of its frame (the headline set on the lean frame, and every metric on the log's
frame), one tracking figure, and the batch entry point's sims/s per controller. Store (``store``): a run made
and published, a reuse (lookup and verify), a reuse as compare and report make it (verified and
read in one pass) and a log's headline metrics from the metrics cache. Medians of warm repeats.
"""

from __future__ import annotations

import functools
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

_COLD_SCRIPT = """
import json, sys, time
started = time.perf_counter()
from rafnn_cli import runner
from rafnn_cli.config import load_case
imported = time.perf_counter()
case = load_case("simulation", duration={duration!r}, control_rate={rate!r})
names = {names!r}
gain_sets = runner.resolve_gain_sets(names, ())
for name in names:
    runner.execute(runner.RunRequest(case, gain_sets[name], 0))
done = time.perf_counter()
print(json.dumps({{"import_s": imported - started, "first_run_s": done - imported}}))
"""


def _median_ms(action: Callable[[], Any], repeat: int, clock: Callable[[], float] = time.perf_counter) -> float:
    """Median over ``repeat`` calls of ``action`` [ms] on ``clock`` (wall time, or e.g. thread time)."""
    timings = []
    for _ in range(repeat):
        started = clock()
        action()
        timings.append(clock() - started)
    return 1e3 * statistics.median(timings)


def benchmark(
    controller: str,
    *,
    repeat: int,
    duration: float,
    rate: float,
    cold: bool,
    progress: Callable[[str], None],
    continuous: bool = True,
    pipeline: bool = True,
) -> dict[str, Any]:
    """Per controller: ms per run (median of ``repeat`` warm runs) and steps/s; log I/O; cold start;
    with ``continuous``, the same runs in the continuous time model (and RAFNN's ``paper`` set)."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_case
    from rafnn_cli.sim.loop import loop_seconds, run_split_seconds

    case = load_case("simulation", duration=duration, control_rate=rate)
    names = runner.resolve_controllers(controller)
    gain_sets = runner.resolve_gain_sets(names, ())
    steps = case.spec.n_steps
    result: dict[str, Any] = {
        "case": case.name,
        "duration_s": duration,
        "rate_hz": rate,
        "steps": steps,
        "repeat": repeat,
        "python": sys.version.split()[0],
        "controllers": {},
    }
    runs = {}
    for name in names:
        request = runner.RunRequest(case, gain_sets[name], 0)
        controller_object = runner.build_controller(gain_sets[name])
        progress(f"bench: compiling / warming {name}")
        runs[name] = runner.execute(request, controller_object)  # warm-up (compiles or loads the cache)
        kernel = runner.controller_kernel(request, controller_object)
        run_s, loop_s, python_s, in_run_s = [], [], [], []
        for _ in range(repeat):  # interleaved, so that all see the same load (a shared machine)
            started = time.perf_counter()
            runner.execute(request, controller_object)
            run_s.append(time.perf_counter() - started)
            loop_s.append(loop_seconds(case.spec, kernel))
            started = time.perf_counter()
            packed = runner.controller_kernel(request, controller_object)
            packing = time.perf_counter() - started
            whole, compiled = run_split_seconds(case.spec, packed)
            python_s.append(packing + whole - compiled)
            in_run_s.append(compiled)
        ms = 1e3 * statistics.median(run_s)
        loop_ms = 1e3 * statistics.median(loop_s)
        setup_ms = 1e3 * statistics.median(r - k for r, k in zip(run_s, loop_s, strict=True))
        result["controllers"][name] = {
            "ms_per_run": round(ms, 3),
            "loop_ms": round(loop_ms, 3),  # the compiled loop alone (outputs already written once)
            "setup_ms": round(setup_ms, 3),  # the rest of a run (packing, outputs, the Run): median of pairs
            "loop_in_run_ms": round(1e3 * statistics.median(in_run_s), 3),  # the compiled calls of a real run
            "python_ms": round(1e3 * statistics.median(python_s), 3),  # a real run's Python work, timed directly
            "steps_per_second": round(steps / (ms / 1e3)),
            "status": runs[name].status,
        }
    result["logs"] = _log_timings(runs, case.spec, repeat=max(3, repeat // 3))
    result["store"] = _store_timings(
        [runner.RunRequest(case, gain_sets[name], 0) for name in names], max(3, repeat // 3)
    )
    if continuous:
        result["continuous"] = _continuous_timings(names, duration, max(1, min(repeat, 3)), progress)
    if pipeline:
        progress("bench: pipeline stages (start-up, metrics, figure, batch)")
        result["pipeline"] = _pipeline_timings(case, gain_sets, runs, repeat=max(1, repeat // 3))
    if cold:
        progress("bench: timing a fresh process (kernels from the on-disk cache)")
        script = _COLD_SCRIPT.format(duration=duration, rate=rate, names=names)
        completed = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, check=False, timeout=600
        )
        if completed.returncode == 0:
            result["cold_start"] = {k: round(v, 3) for k, v in json.loads(completed.stdout).items()}
        else:
            result["cold_start_error"] = completed.stderr.strip().splitlines()[-1:] or ["failed"]
    return result


def _continuous_timings(
    names: list[str], duration: float, repeat: int, progress: Callable[[str], None]
) -> dict[str, dict[str, Any]]:
    """ms per continuous run (median of ``repeat`` warm runs) with the integrator's step counts."""
    from rafnn_cli import runner
    from rafnn_cli.config import known_gain_sets, load_case, load_gain_set

    # the case file's integrator (ros34pw2 at rtol 1e-3) for every controller; for the stiff paper
    # set also rosenbrock23 at that tolerance and dopri5 at the 1e-6 it needs (docs/controllers.md)
    variants = {"": [], " rosenbrock23": ["integrator.method=rosenbrock23"]}
    variants[" dopri5"] = ["integrator.method=dopri5", "integrator.rtol=1e-6"]
    cases = {
        key: load_case("simulation", overrides, duration=duration, control_rate="continuous")
        for key, overrides in variants.items()
    }
    chosen = [(name, "default", "") for name in names]
    if "rafnn" in names and "paper" in known_gain_sets("rafnn"):  # the stiff one: every method
        chosen[:0] = [("rafnn", "paper", key) for key in variants]
    timings = {}
    for name, gain_name, variant in chosen:
        gain_set = load_gain_set(name, gain_name)
        case = cases[variant]
        request = runner.RunRequest(case, gain_set, 0)
        controller_object = runner.build_controller(gain_set)
        progress(f"bench: continuous {name}/{gain_name} ({case.spec.tolerances.method})")
        run = runner.execute(request, controller_object)  # warm-up
        ms = _median_ms(functools.partial(runner.execute, request, controller_object), repeat)
        info = run.integration
        timings[f"{name}/{gain_name}{variant}"] = {
            "ms_per_run": round(ms, 3),
            "method": case.spec.tolerances.method,
            "steps_accepted": info["steps_accepted"],
            "steps_rejected": info["steps_rejected"],
            "rhs_evaluations": info["rhs_evaluations"],
            "rtol": info["rtol"],
            "atol": info["atol"],
            "repeat": repeat,
            "status": run.status,
        }
    return timings


def _log_timings(runs: dict[str, Any], spec: Any, repeat: int) -> dict[str, dict[str, float]]:
    """Per run: the log's size, the time to write it (with /tf and URDF) and to read it into a frame."""
    from rafnn_cli.logs.robot_model import arm_model
    from rafnn_cli.logs.runlog import read_run_log, write_run_log

    arm = arm_model(spec, "paper-3link")
    timings = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, run in runs.items():
            path = Path(folder) / f"{name}.mcap"
            metadata = {"case": "bench", "controller": name}
            write = functools.partial(write_run_log, path, run, metadata, arm=arm)
            write_ms = _median_ms(write, repeat)
            write_thread_ms = _median_ms(write, repeat, clock=time.thread_time)
            read_ms = _median_ms(functools.partial(read_run_log, path), repeat)
            timings[name] = {
                "write_ms": round(write_ms, 2),
                # the caller's thread CPU (the compression runs on a worker): what a loaded machine still shows
                "write_thread_ms": round(write_thread_ms, 2),
                "read_ms": round(read_ms, 2),
                "bytes": path.stat().st_size,
            }
    return timings


_FRESH_IMPORT = "import rafnn_cli.analysis.comparison, rafnn_cli.logs.runlog, rafnn_cli.cli"
_FIGURE_SCRIPT = """
import json, statistics, time
from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.report import figures
case = load_case({case!r}, duration={duration!r}, control_rate={rate!r})
names = {names!r}
gain_sets = runner.resolve_gain_sets(names, ())
runs = {{n: runner.execute(runner.RunRequest(case, gain_sets[n], 0)) for n in names}}
traces = [
    figures.ControllerTrace(n, n, r.time, r.ref_position, r.position, r.tracking_error, r.applied)
    for n, r in runs.items()
]
figures.tracking_figure("bench", traces)  # warm: matplotlib loaded, fonts cached
timings = []
for _ in range({repeat!r}):
    started = time.perf_counter()
    figures.tracking_figure("bench", traces)
    timings.append(time.perf_counter() - started)
print(json.dumps(1e3 * statistics.median(timings)))
"""
BATCH_SIZE = 32


def _fresh_process_s(arguments: list[str], repeat: int) -> float:
    timings = []
    for _ in range(repeat):
        started = time.perf_counter()
        subprocess.run([sys.executable, *arguments], capture_output=True, check=False, timeout=600)
        timings.append(time.perf_counter() - started)
    return statistics.median(timings)


def _pipeline_timings(case: Any, gain_sets: dict[str, Any], runs: dict[str, Any], repeat: int) -> dict[str, Any]:
    """Start-up, metrics, one figure and the batch's throughput (see the module docstring)."""
    import numpy as np

    from rafnn_cli import runner
    from rafnn_cli.analysis.batch_metrics import batch_headline
    from rafnn_cli.analysis.comparison import metrics_settings, perturbed_case
    from rafnn_cli.analysis.metrics import compute_available, headline_names
    from rafnn_cli.logs.runlog import read_run_log, write_run_log
    from rafnn_cli.sim.batch import BatchConfig

    version = ["-c", "from rafnn_cli.cli import main; main()", "--version"]
    stages: dict[str, Any] = {
        "startup_version_s": round(_fresh_process_s(version, repeat), 3),
        "startup_compare_imports_s": round(_fresh_process_s(["-c", _FRESH_IMPORT], repeat), 3),
        "per_run": {},
    }
    settings = metrics_settings(case)
    names = headline_names(settings)
    with tempfile.TemporaryDirectory() as folder:
        for name, run in runs.items():
            path = write_run_log(Path(folder) / f"{name}.mcap", run, {"case": "bench", "controller": name})
            frame = read_run_log(path).frame
            lean = functools.partial(_lean_headline, run, settings, names)
            full = functools.partial(compute_available, frame, settings)
            stages["per_run"][name] = {
                "metrics_headline_lean_ms": round(_median_ms(lean, repeat), 2),
                "metrics_all_from_log_ms": round(_median_ms(full, repeat), 2),
            }
    stages["figure_tracking_ms"] = _figure_ms(case, list(runs), repeat)
    plants = [perturbed_case(case, case.perturbation, np.random.default_rng(i)) for i in range(BATCH_SIZE)]
    per_controller: dict[str, Any] = {}
    for name, gain_set in gain_sets.items():
        controller = runner.build_controller(gain_set)
        configs = [
            BatchConfig(p.spec, controller.kernel(len(p.spec.joint_names), p.spec.control_period, i), i)
            for i, p in enumerate(plants)
        ]
        batch_headline(configs[:2], [settings] * 2)  # warm-up
        seconds = _median_ms(functools.partial(batch_headline, configs, [settings] * BATCH_SIZE), 1) / 1e3
        per_controller[name] = {"size": BATCH_SIZE, "sims_per_second": round(BATCH_SIZE / seconds, 1)}
    first = next(iter(gain_sets))
    stages["batch"] = {"controller": first, **per_controller[first]}
    stages["batch_per_controller"] = per_controller
    return stages


def _lean_headline(run: Any, settings: Any, names: Any) -> Any:
    from rafnn_cli.analysis.metrics import compute_available, run_metrics_frame

    return compute_available(run_metrics_frame(run), settings, names)


def _figure_ms(case: Any, names: list[str], repeat: int) -> float | None:
    """ms to draw one tracking figure of ``names`` (warm), in a fresh process: the figures are the
    report's, a stage after this one (None when that process fails)."""
    script = _FIGURE_SCRIPT.format(
        case=case.name, duration=case.spec.duration, rate=case.spec.control_rate, names=names, repeat=repeat
    )
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False, timeout=600)
    return round(float(completed.stdout.strip()), 1) if completed.returncode == 0 else None


def _store_timings(requests: list[Any], repeat: int) -> dict[str, dict[str, float]]:
    """Through the run store: a run made and published (``--force``); a reuse (lookup + verify);
    a reuse as ``compare`` and ``report`` make it (verified and read into its frame in one pass);
    and the log's metrics taken from the metrics cache (the file hashed, the kept file verified)."""
    from rafnn_cli import runner
    from rafnn_cli.analysis.comparison import log_metrics, metrics_settings
    from rafnn_cli.analysis.metrics import headline_names

    timings = {}
    with tempfile.TemporaryDirectory() as folder:
        store = Path(folder)
        for request in requests:
            made_ms = _median_ms(functools.partial(runner.run_to_log, request, store, reuse=False), repeat)
            reuse_ms = _median_ms(functools.partial(runner.run_to_log, request, store), repeat)
            found = runner.read_stored_log(request, store)
            assert found is not None  # just made
            read_ms = _median_ms(functools.partial(runner.read_stored_log, request, store), repeat)
            outcome, log = found
            settings = metrics_settings(request.case)
            names = list(headline_names(settings))
            log_metrics(outcome.path, log.frame, settings, names)  # measured once and kept
            kept_ms = _median_ms(functools.partial(log_metrics, outcome.path, log.frame, settings, names), repeat)
            timings[request.controller_name] = {
                "run_and_store_ms": round(made_ms, 2),
                "reuse_ms": round(reuse_ms, 2),
                "reuse_and_read_ms": round(read_ms, 2),
                "metrics_kept_ms": round(kept_ms, 2),
            }
    return timings


def bench_text(result: dict[str, Any], duration: float, rate: float, repeat: int) -> str:
    """What ``rafnn bench`` prints: a line per controller and per measured stage."""
    lines = [f"closed loop, {duration:g} s at {rate:g} Hz ({result['steps']} steps), median of {repeat} warm runs"]
    for name, row in result["controllers"].items():
        lines.append(
            f"  {name:<6} {row['ms_per_run']:8.2f} ms/run  {row['steps_per_second']:12,.0f} steps/s"
            f"  (loop {row['loop_ms']:.2f} ms + set-up {row['setup_ms']:.2f} ms;"
            f" in a run: compiled {row['loop_in_run_ms']:.2f} ms + Python {row['python_ms']:.2f} ms)"
        )
    for name, row in result.get("logs", {}).items():
        lines.append(
            f"  log {name:<6} {row['bytes'] / 1e6:5.2f} MB  write {row['write_ms']:7.1f} ms"
            f" (caller's thread {row['write_thread_ms']:.1f} ms)  read {row['read_ms']:7.1f} ms"
        )
    for name, row in result.get("store", {}).items():
        lines.append(
            f"  store {name:<6} run + store {row['run_and_store_ms']:7.1f} ms  "
            f"reuse (verified) {row['reuse_ms']:7.1f} ms  reuse + read (one pass) {row['reuse_and_read_ms']:7.1f} ms  "
            f"kept metrics {row['metrics_kept_ms']:5.1f} ms"
        )
    for name, row in result.get("continuous", {}).items():
        lines.append(
            f"  continuous {name:<26} {row['ms_per_run']:9.1f} ms/run  steps {row['steps_accepted']:,} accepted, "
            f"{row['steps_rejected']:,} rejected, {row['rhs_evaluations']:,} evaluations "
            f"({row['method']}, rtol {row['rtol']:g}, median of {row['repeat']})"
        )
    if "pipeline" in result:
        stages = result["pipeline"]
        lines.append(
            f"  start-up: rafnn --version {stages['startup_version_s']:.2f} s, "
            f"compare's imports {stages['startup_compare_imports_s']:.2f} s (fresh processes)"
        )
        for name, row in stages["per_run"].items():
            lines.append(
                f"  metrics {name:<6} headline (lean) {row['metrics_headline_lean_ms']:6.1f} ms  "
                f"all (log frame) {row['metrics_all_from_log_ms']:6.1f} ms"
            )
        figure_ms = stages["figure_tracking_ms"]
        lines.append(f"  figure: one tracking figure {'failed' if figure_ms is None else f'{figure_ms:.0f} ms'}")
        per_controller = stages.get("batch_per_controller") or {stages["batch"]["controller"]: stages["batch"]}
        for name, batch in per_controller.items():
            lines.append(
                f"  batch {name:<6} {batch['sims_per_second']:6.0f} sims/s "
                f"(B = {batch['size']}, headline metrics, no logs)"
            )
    if "cold_start" in result:
        cold_row = result["cold_start"]
        lines.append(
            f"  cold start (new process, cached kernels): import {cold_row['import_s']:.2f} s, "
            f"first run {cold_row['first_run_s']:.2f} s"
        )
    return "\n".join(lines)
