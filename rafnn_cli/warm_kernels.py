"""Fill numba's cache with the kernels the default commands run: ``python -m rafnn_cli.warm_kernels``.

``make setup`` runs it after installing, so a first ``rafnn report``, ``compare`` or
``simulate`` loads every kernel from the cache instead of compiling it (on a cold cache each
worker process of a command compiles what its runs need, the same kernels in every worker). Two
groups, one per worker process (both cores): the sampled world (each built-in controller's step,
the loop and the log writer, through a short run written to a temporary store) and the
continuous world (each controller's rate and projection and the integrator, through a short run
in memory). The kernels are the ones a command compiles itself (the same calls, signatures and
cache entries): the cache only saves the time. Other kernels (the batch of ``--samples`` and
tuning, a controller of other sizes) compile when first used. Prints one line per group.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from rafnn_cli import runner
from rafnn_cli._workers import Workers
from rafnn_cli.config import load_case, with_spec

CASE = "simulation"
DURATION = 0.01  # [s]: ten control periods; a kernel compiles the same for any length


def _requests(control_rate: float) -> list[runner.RunRequest]:
    case = with_spec(load_case(CASE), control_rate=control_rate, duration=DURATION)
    gain_sets = runner.resolve_gain_sets(list(runner.CONTROLLER_ORDER), ())
    return runner.requests_for([case], gain_sets, seed=0)


def warm_sampled() -> str:
    """Each built-in controller's sampled run, written as a log (the loop, the steps, the log writer)."""
    started = time.perf_counter()
    case = load_case(CASE)
    with tempfile.TemporaryDirectory(prefix="rafnn-warm-") as store:
        for request in _requests(case.spec.control_rate):
            runner.run_to_log(request, Path(store), reuse=False)
    return f"sampled world: {time.perf_counter() - started:.1f} s"


def warm_continuous() -> str:
    """Each built-in controller's continuous run, in memory (the rates, projections, integrator)."""
    started = time.perf_counter()
    for request in _requests(math.inf):
        runner.execute(request)
    return f"continuous world: {time.perf_counter() - started:.1f} s"


def main() -> None:
    """Both groups side by side in two worker processes (in this one where it cannot fork)."""
    started = time.perf_counter()
    with Workers(2) as workers:
        lines = [future.result() for future in [workers.submit(warm_sampled), workers.submit(warm_continuous)]]
    for line in lines:
        print(f"numba kernels compiled or loaded, {line}", file=sys.stderr)
    print(f"numba kernels ready in {time.perf_counter() - started:.1f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
