"""The reference's cost inside the loops: the paper's sine and every other kind.

Prints, per reference kind, the median over ``--repeat`` warm runs of the compiled loop of a
10-s run of the ``simulation`` case (PID) at 1 kHz and in the continuous time model, and of τ*
over the run's log periods. Run from the repository root:
``.venv/bin/python benchmarks/references.py --repeat 15``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.sim.ideal_torque import ideal_torque
from rafnn_cli.sim.loop import loop_seconds


def _references() -> dict[str, object]:
    """The case's sine, and (when this checkout has them) the other kinds, by name."""
    kinds: dict[str, object] = {"sine": None}
    try:
        from rafnn_cli.sim.specs import MinimumJerkReference, MultisineReference
    except ImportError:
        return kinds
    kinds["multisine"] = MultisineReference(
        offset=(0.0, 0.0, 0.0),
        terms=(((0.3, 1.0, 0.0), (0.1, 3.0, 0.5)),) * 3,
    )
    kinds["minimum-jerk"] = MinimumJerkReference(
        start=(0.0, 0.0, 0.0), goal=(0.5, -0.3, 0.2), start_time=1.0, duration=6.0, waypoints=((0.2, 0.1, -0.1),)
    )
    return kinds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--controller", default="pid")
    parser.add_argument("--kinds", default="", help="comma-separated kinds to time (default: every kind)")
    parser.add_argument("--models", default="1000,continuous", help="time models: a rate in Hz, continuous")
    arguments = parser.parse_args()
    print(f"medians of {arguments.repeat} warm runs, 10 s of the simulation case, {arguments.controller}")
    wanted = set(arguments.kinds.split(",")) if arguments.kinds else None
    for model in arguments.models.split(","):
        case = load_case("simulation", duration=10.0, control_rate=model)
        gain_set = runner.resolve_gain_sets([arguments.controller], ())[arguments.controller]
        controller = runner.build_controller(gain_set)
        for kind, reference in _references().items():
            if wanted is not None and kind not in wanted:
                continue
            spec = case.spec if reference is None else replace(case.spec, reference=reference)
            request = runner.RunRequest(replace(case, spec=spec), gain_set, 0)
            kernel = runner.controller_kernel(request, controller)
            loop_seconds(spec, kernel)  # warm-up: compiles or loads the cache
            samples = [loop_seconds(spec, kernel) for _ in range(arguments.repeat)]
            print(f"loop {model:>10} {kind:>12}: {1e3 * statistics.median(samples):8.3f} ms")
            if model == "1000":
                ideal_torque(spec)
                times = []
                for _ in range(arguments.repeat):
                    started = time.perf_counter()
                    ideal_torque(spec)
                    times.append(time.perf_counter() - started)
                print(f"tau*            {kind:>12}: {1e3 * statistics.median(times):8.3f} ms")


if __name__ == "__main__":
    main()
