"""`rafnn bench`: how fast the compiled loop and the logs are, as numbers (not a timed test)."""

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


def _median_ms(action: Callable[[], Any], repeat: int) -> float:
    timings = []
    for _ in range(repeat):
        started = time.perf_counter()
        action()
        timings.append(time.perf_counter() - started)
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
) -> dict[str, Any]:
    """Per controller: ms per run (median of ``repeat`` warm runs) and steps/s; log I/O; cold start;
    with ``continuous``, the same runs in the continuous time model (and RAFNN's ``paper`` set)."""
    from rafnn_cli import runner
    from rafnn_cli.config import load_case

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
        ms = _median_ms(functools.partial(runner.execute, request, controller_object), repeat)
        result["controllers"][name] = {
            "ms_per_run": round(ms, 3),
            "steps_per_second": round(steps / (ms / 1e3)),
            "status": runs[name].status,
        }
    result["logs"] = _log_timings(runs, case.spec, repeat=max(3, repeat // 3))
    result["store"] = _store_timings(
        [runner.RunRequest(case, gain_sets[name], 0) for name in names], max(3, repeat // 3)
    )
    if continuous:
        result["continuous"] = _continuous_timings(names, duration, max(1, min(repeat, 3)), progress)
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

    cases = {
        method: load_case("simulation", [f"integrator.method={method}"], duration=duration, control_rate="continuous")
        for method in ("dopri5", "rosenbrock23")
    }
    chosen = [(name, "default", "dopri5") for name in names]
    if "rafnn" in names and "paper" in known_gain_sets("rafnn"):  # the stiff one: both methods
        chosen[:0] = [("rafnn", "paper", "dopri5"), ("rafnn", "paper", "rosenbrock23")]
    timings = {}
    for name, gain_name, method in chosen:
        gain_set = load_gain_set(name, gain_name)
        request = runner.RunRequest(cases[method], gain_set, 0)
        controller_object = runner.build_controller(gain_set)
        progress(f"bench: continuous {name}/{gain_name} ({method})")
        run = runner.execute(request, controller_object)  # warm-up
        ms = _median_ms(functools.partial(runner.execute, request, controller_object), repeat)
        info = run.integration
        timings[f"{name}/{gain_name}" + ("" if method == "dopri5" else f" {method}")] = {
            "ms_per_run": round(ms, 3),
            "method": method,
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
            write_ms = _median_ms(functools.partial(write_run_log, path, run, metadata, arm=arm), repeat)
            read_ms = _median_ms(functools.partial(read_run_log, path), repeat)
            timings[name] = {"write_ms": round(write_ms, 2), "read_ms": round(read_ms, 2), "bytes": path.stat().st_size}
    return timings


def _store_timings(requests: list[Any], repeat: int) -> dict[str, dict[str, float]]:
    """Through the run store: a run made and published (``--force``), and a reuse (lookup + verify)."""
    from rafnn_cli import runner

    timings = {}
    with tempfile.TemporaryDirectory() as folder:
        store = Path(folder)
        for request in requests:
            made_ms = _median_ms(functools.partial(runner.run_to_log, request, store, reuse=False), repeat)
            reuse_ms = _median_ms(functools.partial(runner.run_to_log, request, store), repeat)
            timings[request.controller_name] = {"run_and_store_ms": round(made_ms, 2), "reuse_ms": round(reuse_ms, 2)}
    return timings
