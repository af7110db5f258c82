"""The continuous time model per plant: the paper's arm on its fast path and through the kernel for
any plant, and serial chains (the Franka Panda and the UR5 of example-robot-data, when installed).

    .venv/bin/python benchmarks/continuous_plants.py [--duration 10] [--repeat 3] [--robots panda,ur5]

Per row: warm ms per run (best of ``--repeat``, after one warm-up run that compiles or loads the
kernels), accepted / rejected steps and right-hand-side evaluations, µs per evaluation. The paper's
arm rows run the ``simulation`` case in continuous time with each controller's ``default`` gains;
a chain runs a 0.3-rad sine per joint under PID with gains from M(0)'s diagonal at 30 rad/s (the
rule of tests/test_continuous_plants.py), the case's default integrator (ROS34PW2, rtol 1e-3).
Numbers depend on the machine's load: compare rows side by side, interleaved.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from rafnn_cli import runner
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.controllers import _pid_kernels
from rafnn_cli.controllers.base import ControllerKernel
from rafnn_cli.controllers.signatures import ready
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import plant
from rafnn_cli.sim.loop import run_closed_loop
from rafnn_cli.sim.specs import ChainArm, SensorModel, SimulationSpec, SineReference

ROBOTS = {  # below example-robot-data's robots folder: the URDF and the chain's tip
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", None),
}


def _best_ms(run, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return 1e3 * min(times)


def _row(label: str, ms: float, info: dict) -> str:
    evaluations = info["rhs_evaluations"]
    return (
        f"{label:<38} {ms:9.1f} {info['steps_accepted']:9,d} {info['steps_rejected']:9,d} {evaluations:12,d}"
        f" {1e3 * ms / evaluations:9.2f}"
    )


def _chain_pid(robot: ChainArm, bandwidth: float = 30.0) -> ControllerKernel:
    """PID per joint: k_p = M_jj ω², k_i = k_p ω / 5, k_d = 2 M_jj ω from M(0)'s diagonal."""
    n = robot.n_joints
    model = plant.pack_chain(robot.chain, np.zeros(n), np.zeros(n))
    ready(plant.chain_inverse)
    gravity, column = np.empty(n), np.empty(n)
    plant.chain_inverse(np.zeros(n), np.zeros(n), np.zeros(n), model, gravity)
    diagonal = np.empty(n)
    for j in range(n):
        unit = np.zeros(n)
        unit[j] = 1.0
        plant.chain_inverse(np.zeros(n), np.zeros(n), unit, model, column)
        diagonal[j] = column[j] - gravity[j]
    kp = diagonal * bandwidth**2
    return ControllerKernel(
        step=_pid_kernels.pid_step,
        gains=np.concatenate([kp, kp * bandwidth / 5.0, 2.0 * diagonal * bandwidth, np.full(n, 150.0), np.ones(n)]),
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(2 * n),
        adaptation_names=tuple(f"integral_{j + 1}" for j in range(n)),
        rate=_pid_kernels.pid_rate,
        project=_pid_kernels.pid_project,
        n_integrated=n,
    )


def _robots_share() -> Path | None:
    roots = sorted(Path(sys.prefix).glob("lib/python*/site-packages/cmeel.prefix/share/example-robot-data/robots"))
    return roots[0] if roots else None


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--robots", default=",".join(ROBOTS), help="chains to run, of " + ", ".join(ROBOTS))
    args = parser.parse_args()
    print(f"continuous runs of {args.duration:g} s, best of {args.repeat}")
    print(
        f"{'plant / controller':<38} {'ms/run':>9} {'accepted':>9} {'rejected':>9} {'evaluations':>12} {'µs/eval':>9}"
    )
    case = load_case("simulation", duration=args.duration, control_rate="continuous")
    for name in ("pid", "rafnn", "nn"):
        gain_set = load_gain_set(name, "default")
        request = runner.RunRequest(case, gain_set, 0)
        controller = runner.build_controller(gain_set)
        for loop_path in ("auto", "generic"):
            kernel = runner.controller_kernel(request, controller)
            run = run_closed_loop(case.spec, kernel, plant=loop_path)  # warm-up
            ms = _best_ms(lambda: run_closed_loop(case.spec, kernel, plant=loop_path), args.repeat)  # noqa: B023
            path = "any-plant kernel" if loop_path == "generic" else "fast path"
            print(_row(f"paper arm / {name} ({path})", ms, run.integration), flush=True)
    share = _robots_share()
    if share is None:
        print("(example-robot-data is not installed: no chain rows)")
        return
    for robot_name in [name for name in args.robots.split(",") if name]:
        relative, tip = ROBOTS[robot_name]
        serial = read_urdf_chain(share / relative, tip=tip)
        n = serial.n_joints
        robot = ChainArm(serial, (0.1,) * n, (0.01,) * n, (0.0,) * n, (0.0,) * n, str(share / relative))
        spec = SimulationSpec(
            arm=robot,
            reference=SineReference(amplitude=(0.3,) * n, frequency=(0.5,) * n, phase=(0.0,) * n, offset=(0.1,) * n),
            duration=args.duration,
            control_rate=math.inf,
            torque_limit=(200.0,) * n,
            initial_position=(0.1,) * n,
            initial_velocity=(0.0,) * n,
            sensor=SensorModel(),
            joint_names=serial.joint_names,
        )
        kernel = _chain_pid(robot)
        run = run_closed_loop(spec, kernel)  # warm-up
        ms = _best_ms(lambda: run_closed_loop(spec, kernel), args.repeat)  # noqa: B023
        print(_row(f"{robot_name} ({n} joints) / pid", ms, run.integration) + f"  {run.status}", flush=True)


if __name__ == "__main__":
    main()
