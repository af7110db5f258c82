"""The continuous time model's methods and tolerances on one case: time, steps and the numbers.

    .venv/bin/python benchmarks/continuous_methods.py [--case simulation] [--gains paper]
        [--methods dopri5,rosenbrock23,ros34pw2] [--rtols 1e-6,1e-5,1e-4] [--duration 10] [--repeat 1]

Per method and rtol: warm ms per run (best of ``--repeat``, after one warm-up run that compiles
or loads the kernels), accepted / rejected steps, right-hand-side evaluations, and the window
RMS error and torque total variation (t >= 1 s) with their change against the first row, so a
looser tolerance or another method is judged by the numbers it gives, not only its speed.
Numbers depend on the machine's load: compare side by side, interleaved.
"""

from __future__ import annotations

import argparse
import time

from rafnn_cli import runner
from rafnn_cli.analysis.metrics import MetricsSettings, metric_value
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs.channels import run_frame


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", default="simulation")
    parser.add_argument("--controller", default="rafnn")
    parser.add_argument("--gains", default="paper")
    parser.add_argument("--methods", default="dopri5,rosenbrock23,ros34pw2")
    parser.add_argument("--rtols", default="1e-6")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    gain_set = load_gain_set(args.controller, args.gains)
    controller = runner.build_controller(gain_set)
    window = MetricsSettings(window_start=min(1.0, args.duration / 2))
    first = None
    print("method        rtol     ms/run   accepted  rejected  evaluations  RMS e [rad]   TV [N m/s]   dRMS     dTV")
    for method in args.methods.split(","):
        for rtol in args.rtols.split(","):
            overrides = [f"integrator.method={method}", f"integrator.rtol={rtol}"]
            case = load_case(args.case, overrides, duration=args.duration, control_rate="continuous")
            request = runner.RunRequest(case, gain_set, 0)
            run = runner.execute(request, controller)  # warm-up: compiles or loads the kernels
            best = float("inf")
            for _ in range(args.repeat):
                start = time.perf_counter()
                run = runner.execute(request, controller)
                best = min(best, time.perf_counter() - start)
            frame = run_frame(run)
            rms = metric_value(frame, "window.rms_error", window)
            tv = metric_value(frame, "window.torque_total_variation", window)
            first = first or (rms, tv)
            info = run.integration
            print(
                f"{method:13s} {float(rtol):7.0e} {1e3 * best:9.1f} {info['steps_accepted']:10d} "
                f"{info['steps_rejected']:9d} {info['rhs_evaluations']:12d}  {rms:.6f}  {tv:11.2f}  "
                f"{100 * (rms / first[0] - 1):+6.2f}%  {100 * (tv / first[1] - 1):+6.2f}%  {run.status}"
            )


if __name__ == "__main__":
    main()
