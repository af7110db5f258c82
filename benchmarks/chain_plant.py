"""The serial-chain plant's cost: µs per ``acceleration`` call and a 10-s 1-kHz RK4 hold, per robot.

    .venv/bin/python benchmarks/chain_plant.py [--calls 200000] [--repeat 7]

Robots: the paper's arm on its hand-written fast path (``arm.acceleration``, scalars), the paper's
arm as a serial chain (its exact URDF, ``rafnn export --urdf``'s) through the generic plant, and
the UR5 and the Franka Panda of example-robot-data (``pip install -r requirements-robots.lock``;
skipped with a line when it is not installed). Every call of the chain plant goes through the
plant contract's function pointer, as the generic loops call it.

- µs/call: ``--calls`` accelerations at states that change every call (q drifts), in one compiled
  loop, its time divided by the calls;
- hold [ms]: 10 s at 1 kHz of classic RK4, one step per period (4 accelerations), from rest at
  a fixed torque (zero: the arm swings under gravity) and no controller: the plant's share of a
  sampled run.

Thread CPU times, the minimum and the median of ``--repeat`` (the first call of each compiles or
loads the kernels and is not counted). Numbers depend on the machine's load: compare side by side.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numba import njit

from rafnn_cli.config import load_robot
from rafnn_cli.controllers.signatures import ready
from rafnn_cli.logs.robot_model import ArmModel, urdf
from rafnn_cli.robot_files import read_urdf_chain
from rafnn_cli.sim import arm, plant
from rafnn_cli.sim.specs import ChainArm

PERIOD = 1e-3
PERIODS = 10_000  # 10 s at 1 kHz
ECOSYSTEM = {  # name → (URDF below example-robot-data's robots folder, the chain's tip)
    "UR5": ("ur_description/urdf/ur5_robot.urdf", None),
    "Panda": ("panda_description/urdf/panda.urdf", "panda_hand"),
}


@njit(cache=True, error_model="numpy")
def _calls_fast(calls, q, qd, tau, model):  # pragma: no cover - compiled
    total = 0.0
    for k in range(calls):
        a1, a2, a3 = arm.acceleration(q[0] + 1e-6 * k, q[1], q[2], qd[0], qd[1], qd[2], tau[0], tau[1], tau[2], model)
        total += a1 + a2 + a3
    return total


@njit(cache=True, error_model="numpy")
def _calls_plant(function, calls, q, qd, tau, model):  # pragma: no cover - compiled
    out = np.empty(q.shape[0])
    at = q.copy()
    total = 0.0
    for k in range(calls):
        at[0] = q[0] + 1e-6 * k
        function(at, qd, tau, model, out)
        total += out[0]
    return total


@njit(cache=True, error_model="numpy")
def _hold_fast(periods, h, q, qd, tau, model):  # pragma: no cover - compiled
    q1, q2, q3, w1, w2, w3 = q[0], q[1], q[2], qd[0], qd[1], qd[2]
    u1, u2, u3 = tau[0], tau[1], tau[2]
    half = 0.5 * h
    for _ in range(periods):
        a1, a2, a3 = arm.acceleration(q1, q2, q3, w1, w2, w3, u1, u2, u3, model)
        v1, v2, v3 = w1 + half * a1, w2 + half * a2, w3 + half * a3
        b1, b2, b3 = arm.acceleration(q1 + half * w1, q2 + half * w2, q3 + half * w3, v1, v2, v3, u1, u2, u3, model)
        x1, x2, x3 = w1 + half * b1, w2 + half * b2, w3 + half * b3
        c1, c2, c3 = arm.acceleration(q1 + half * v1, q2 + half * v2, q3 + half * v3, x1, x2, x3, u1, u2, u3, model)
        y1, y2, y3 = w1 + h * c1, w2 + h * c2, w3 + h * c3
        d1, d2, d3 = arm.acceleration(q1 + h * x1, q2 + h * x2, q3 + h * x3, y1, y2, y3, u1, u2, u3, model)
        sixth = h / 6.0
        q1 += sixth * (w1 + 2.0 * v1 + 2.0 * x1 + y1)
        q2 += sixth * (w2 + 2.0 * v2 + 2.0 * x2 + y2)
        q3 += sixth * (w3 + 2.0 * v3 + 2.0 * x3 + y3)
        w1 += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        w2 += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        w3 += sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    return q1 + q2 + q3 + w1 + w2 + w3


@njit(cache=True, error_model="numpy")
def _hold_plant(function, periods, h, q0, qd0, tau, model):  # pragma: no cover - compiled
    n = q0.shape[0]
    q, qd = q0.copy(), qd0.copy()
    stage_q, stage_qd = np.empty(n), np.empty(n)
    a, b, c, d = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    half = 0.5 * h
    sixth = h / 6.0
    for _ in range(periods):
        function(q, qd, tau, model, a)
        for j in range(n):
            stage_q[j] = q[j] + half * qd[j]
            stage_qd[j] = qd[j] + half * a[j]
        function(stage_q, stage_qd, tau, model, b)
        for j in range(n):
            stage_q[j] = q[j] + half * (qd[j] + half * a[j])
            stage_qd[j] = qd[j] + half * b[j]
        function(stage_q, stage_qd, tau, model, c)
        for j in range(n):
            stage_q[j] = q[j] + h * (qd[j] + half * b[j])
            stage_qd[j] = qd[j] + h * c[j]
        function(stage_q, stage_qd, tau, model, d)
        for j in range(n):
            q[j] += sixth * (qd[j] + 2.0 * (qd[j] + half * a[j]) + 2.0 * (qd[j] + half * b[j]) + qd[j] + h * c[j])
            qd[j] += sixth * (a[j] + 2.0 * b[j] + 2.0 * c[j] + d[j])
    return q.sum() + qd.sum()


def _thread_times(work: Callable[[], object], repeat: int) -> tuple[float, float]:
    """(min, median) thread CPU seconds of ``work`` over ``repeat`` calls, after one uncounted call."""
    work()
    times = []
    for _ in range(repeat):
        started = time.thread_time()
        work()
        times.append(time.thread_time() - started)
    times.sort()
    return times[0], times[len(times) // 2]


def _robots_share() -> Path | None:
    roots = sorted(Path(sys.prefix).glob("lib/python*/site-packages/cmeel.prefix/share/example-robot-data/robots"))
    return roots[0] if roots else None


def _chain_robots(folder: Path) -> dict[str, ChainArm]:
    """The paper's arm as a chain (its exact URDF written to ``folder``) and the ecosystem's robots
    that are installed, each without friction (the chain alone)."""
    parameters, names, _ = load_robot("paper-3link")
    path = folder / "paper-3link.urdf"
    path.write_text(urdf(ArmModel("paper-3link", names, tuple(parameters.lengths), tuple(parameters.masses))))
    robots = {"paper arm (chain)": read_urdf_chain(path, gravity=(0.0, 0.0, -parameters.gravity))}
    share = _robots_share()
    if share is None:
        print("UR5, Panda: example-robot-data is not installed (pip install -r requirements-robots.lock)")
    else:
        for name, (relative, tip) in ECOSYSTEM.items():
            robots[name] = read_urdf_chain(share / relative, tip=tip)
    chains = {}
    for name, serial in robots.items():
        zeros = (0.0,) * serial.n_joints
        chains[name] = ChainArm(serial, zeros, zeros, zeros, zeros)
    return chains


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--calls", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    print(f"{'robot':>18} {'n':>2} {'µs/call min':>11} {'median':>7} {'hold ms min':>11} {'median':>7}")

    def row(name: str, n: int, calls: tuple[float, float], hold: tuple[float, float]) -> None:
        per_call = [1e6 * t / args.calls for t in calls]
        print(f"{name:>18} {n:2d} {per_call[0]:11.3f} {per_call[1]:7.3f} {1e3 * hold[0]:11.2f} {1e3 * hold[1]:7.2f}")

    parameters, _, _ = load_robot("paper-3link")
    model = arm.plant_vector(parameters)
    q, qd, tau = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), rng.uniform(-5, 5, 3)
    row(
        "paper arm (fast)",
        3,
        _thread_times(lambda: _calls_fast(args.calls, q, qd, tau, model), args.repeat),
        _thread_times(lambda: _hold_fast(PERIODS, PERIOD, q, np.zeros(3), np.zeros(3), model), args.repeat),
    )
    with tempfile.TemporaryDirectory() as folder:
        robots = _chain_robots(Path(folder))
    for name, robot in robots.items():
        generic = plant.plant_of(robot)
        function = ready(generic.acceleration)
        n = generic.n_joints
        q, qd = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        hold_torque = np.zeros(n)  # the hold falls from rest under gravity, its torque fixed at 0
        tau = rng.uniform(-5, 5, n)
        row(
            name,
            n,
            _thread_times(lambda: _calls_plant(function, args.calls, q, qd, tau, generic.model), args.repeat),
            _thread_times(
                lambda: _hold_plant(function, PERIODS, PERIOD, q, np.zeros(n), hold_torque, generic.model), args.repeat
            ),
        )


if __name__ == "__main__":
    main()
