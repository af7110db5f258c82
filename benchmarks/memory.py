"""Peak resident memory of writing a long run log: ``python benchmarks/memory.py [--duration 1000]``.

Prints one JSON object: samples, log bytes, seconds, the process's peak RSS [MB] and the RSS
after the imports (what the writing added is the difference). Sources:

- ``synthetic`` (default): pieces of a run made from formulas, one at a time, so only the log
  writer's memory is measured (the loop's own buffers are not involved);
- ``sim``: the disturbance case under RAFNN, streamed from the loop (``iter_run_chunks`` when the
  loop has it, else the slices of ``run_in_segments``, whose buffers hold the whole run);
- ``cli``: the real path end to end, ``rafnn simulate --case payload --controller rafnn`` (run,
  log, summary) in a child process, whose peak RSS is reported (``--rate 100000`` for a
  100-kHz sampled run, which still writes a 1-kHz log).

  python benchmarks/memory.py --source cli --duration 1000
  python benchmarks/memory.py --source cli --duration 10 --rate 100000

Compare with ``/usr/bin/time -v .venv/bin/python benchmarks/memory.py`` ("Maximum resident set
size"). Numbers taken on a loaded machine are noisy; the peak RSS is not.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from rafnn_cli.logs.runlog import ArmModel, write_run_log_stream
from rafnn_cli.sim.specs import Run

PIECE = 2_048


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def synthetic_pieces(duration: float, rate: float) -> Iterator[Run]:
    total = round(duration * rate)
    names = ("w_norm", "m_norm", "b_norm", "beta_hat_1", "beta_hat_2", "beta_hat_3")
    for start in range(0, total, PIECE):
        k = np.arange(start, min(start + PIECE, total))
        t = k / rate
        wave = np.sin(np.outer(t, [1.0, 1.3, 1.7]))
        yield Run(
            time=t,
            position=0.5 * wave,
            velocity=0.5 * np.cos(np.outer(t, [1.0, 1.3, 1.7])),
            ref_position=0.5 * wave + 1e-3,
            ref_velocity=0.4 * wave,
            ref_acceleration=-0.5 * wave,
            desired=40 * wave,
            commanded=41 * wave,
            applied=39 * wave,
            disturbance=3 * wave,
            adaptation=np.outer(np.log1p(t), np.arange(1, len(names) + 1)),
            adaptation_names=names,
            joint_names=("joint1", "joint2", "joint3"),
        )


def sim_pieces(duration: float, rate: float) -> tuple[Iterator[Run], ArmModel]:
    from rafnn_cli.config import load_case, load_gain_set
    from rafnn_cli.runner import build_controller
    from rafnn_cli.sim import loop

    case = load_case("disturbance", duration=duration)
    spec = case.spec
    if rate != spec.control_rate:
        import dataclasses

        spec = dataclasses.replace(spec, control_rate=rate)
    kernel = build_controller(load_gain_set("rafnn")).kernel(len(spec.joint_names), spec.control_period, 0)
    arm = ArmModel("paper-3link", spec.joint_names, spec.arm.lengths, spec.arm.masses)
    if hasattr(loop, "iter_run_chunks"):
        return loop.iter_run_chunks(spec, kernel, 0, PIECE), arm

    def sliced() -> Iterator[Run]:
        done = 0
        for cumulative in loop.run_in_segments(spec, kernel, 0, PIECE / rate):
            yield _new_samples(cumulative, done)  # only the samples this segment added
            done = len(cumulative.time)

    return sliced(), arm


def _new_samples(cumulative: Run, done: int) -> Run:
    import dataclasses

    fields = [f.name for f in dataclasses.fields(cumulative) if f.type == "np.ndarray"]
    return dataclasses.replace(cumulative, **{name: getattr(cumulative, name)[done:] for name in fields})


def cli_peak(duration: float, rate: float) -> dict[str, object]:
    """``rafnn simulate`` of payload/RAFNN in a child process: its peak RSS, the log's size."""
    import subprocess

    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "rafnn_cli.cli", "simulate", "--case", "payload", "--controller", "rafnn"]
        command += ["--duration", f"{duration:g}", "--rate", f"{rate:g}", "--runs", folder, "--format", "json"]
        started = time.perf_counter()
        completed = subprocess.run(command, capture_output=True, text=True, check=False)
        seconds = time.perf_counter() - started
        if completed.returncode != 0:
            raise SystemExit(f"rafnn simulate failed ({completed.returncode}): {completed.stderr.strip()}")
        (record,) = json.loads(completed.stdout)
        size = Path(record["log"]).stat().st_size
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # Linux: KiB
    return {
        "source": "cli",
        "duration_s": duration,
        "control_rate_hz": rate,
        "log_samples": round(duration * 1000.0),
        "log_bytes": size,
        "wall_s": round(seconds, 1),
        "status": record["status"],
        "peak_rss_mb": round(peak, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1000.0, help="[s] simulated time")
    parser.add_argument("--rate", type=float, default=1000.0, help="[Hz] control rate")
    parser.add_argument("--source", choices=("synthetic", "sim", "cli"), default="synthetic")
    args = parser.parse_args(argv)
    if args.source == "cli":
        result = cli_peak(args.duration, args.rate)
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
        return 0
    baseline = _peak_rss_mb()
    arm = ArmModel("paper-3link", ("joint1", "joint2", "joint3"), (0.52, 0.42, 0.26), (5.4, 4.4, 2.0))
    if args.source == "sim":
        pieces, arm = sim_pieces(args.duration, args.rate)
    else:
        pieces = synthetic_pieces(args.duration, args.rate)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "long.mcap"
        started = time.perf_counter()
        write_run_log_stream(path, pieces, {"case": "memory-benchmark"}, arm=arm)
        seconds = time.perf_counter() - started
        size = path.stat().st_size
    result = {
        "source": args.source,
        "duration_s": args.duration,
        "samples": round(args.duration * args.rate),
        "log_bytes": size,
        "write_s": round(seconds, 2),
        "rss_after_imports_mb": round(baseline, 1),
        "peak_rss_mb": round(_peak_rss_mb(), 1),
    }
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
