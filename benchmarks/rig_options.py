"""Named options for RAFNN's 1-kHz set, measured on the three cases (issue #8 item 4).

    .venv/bin/python benchmarks/rig_options.py [--base rig-1khz] [--option NAME:KEY=VALUE[;KEY=VALUE]]...

Each option is the base gain file with the listed keys replaced (``lambda2=[80.0, 88.0, 80.0]``;
a key is replaced wherever its line starts with ``KEY =``). Per option and case (10 s, 1 kHz):
the window RMS error and torque total variation (t >= 1 s, joint vector: the metrics of
``rafnn compare``), the RMS error over [1, 3] s and [3, 10] s, and joint 3's torque variation
over the first 0.3 s against [0.3, 0.6] s (the start-up oscillation). ``default`` and
``pid/default`` are printed first: the goal is RMS <= default's on every case with TV <= 2 x
PID's. Deterministic; no timing.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np

from rafnn_cli import runner
from rafnn_cli.analysis.metrics import MetricsSettings, metric_value
from rafnn_cli.config import gains_folder, load_case, load_gain_set
from rafnn_cli.logs.channels import run_frame

CASES = ("simulation", "payload", "disturbance")


def _variant(base: Path, assignments: str, folder: Path, name: str) -> str:
    text = base.read_text()
    for assignment in filter(None, assignments.split(";")):
        key, value = (part.strip() for part in assignment.split("=", 1))
        text, count = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text)
        if count == 0:
            raise SystemExit(f"error: --option: no key {key!r} in {base}")
    path = folder / f"{name}.toml"
    path.write_text(text)
    return str(path)


def _numbers(run) -> dict[str, float]:
    t = run.time
    error = run.ref_position - run.position

    def rms(lo: float, hi: float) -> float:
        keep = (t >= lo) & (t < hi)
        return float(np.sqrt(np.mean(np.sum(error[keep] ** 2, axis=1))))

    def tv(lo: float, hi: float, joint: slice = slice(None)) -> float:
        keep = (t >= lo) & (t < hi)
        return float(np.sum(np.abs(np.diff(run.applied[keep][:, joint], axis=0))) / (hi - lo))

    frame, window = run_frame(run), MetricsSettings(window_start=1.0)
    return {
        "rms": metric_value(frame, "window.rms_error", window),
        "rms_1_3": rms(1.0, 3.0),
        "rms_3_10": rms(3.0, 1e9),
        "tv": metric_value(frame, "window.torque_total_variation", window),
        "tv3_start": tv(0.0, 0.3, slice(2, 3)),
        "tv3_next": tv(0.3, 0.6, slice(2, 3)),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--base", default="rig-1khz")
    parser.add_argument("--option", action="append", default=[])
    parser.add_argument("--duration", type=float, default=10.0)
    args = parser.parse_args()
    base = gains_folder("rafnn") / f"{args.base}.toml"
    with tempfile.TemporaryDirectory() as folder:
        sets = [("pid/default", load_gain_set("pid")), ("default", load_gain_set("rafnn")), (args.base, None)]
        sets[2] = (args.base, load_gain_set("rafnn", args.base))
        for option in args.option:
            name, _, assignments = option.partition(":")
            sets.append((name, load_gain_set("rafnn", _variant(base, assignments, Path(folder), name))))
        columns = ("RMS e", "[1,3)", "[3,10)", "TV", "TV3 0-.3", "TV3 .3-.6")
        print(f"{'set':28s} {'case':12s} " + " ".join(f"{c:>9s}" for c in columns))
        for name, gain_set in sets:
            for case_name in CASES:
                case = load_case(case_name, duration=args.duration)
                run = runner.execute(runner.RunRequest(case, gain_set, 0))
                v = _numbers(run)
                print(
                    f"{name:28s} {case_name:12s} {v['rms']:9.5f} {v['rms_1_3']:9.5f} {v['rms_3_10']:9.5f} "
                    f"{v['tv']:9.1f} {v['tv3_start']:9.1f} {v['tv3_next']:9.1f} {run.status}"
                )


if __name__ == "__main__":
    main()
