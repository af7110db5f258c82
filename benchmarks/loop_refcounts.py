"""Reference-count operations (NRT_incref / NRT_decref calls) in the compiled 1-kHz loop, per function.

    .venv/bin/python benchmarks/loop_refcounts.py [pid rafnn nn]

Compiles the sampled loops the built-in controllers run (PID's own copy; RAFNN's and NN's steps go
through the first-class loop, ``sampled_chunk``) in a fresh, temporary numba cache
(inspection is off for cached code; ~1 min of CPU) and prints, per compiled function, its NRT
calls per basic block. A loop without reference counting per period has them in two blocks only:
the entry (one incref per array argument) and the exit; any other block is in the loop body.
Each is an atomic (lock-prefixed) operation: 34 per period cost PID's loop 1.5 ms per
10-s run before they were removed (README, "The 1-kHz loop").
"""

from __future__ import annotations

import os
import re
import sys
import tempfile

os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="rafnn-refcounts-")  # before numba is imported

from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.sim import sampled
from rafnn_cli.sim.loop import run_closed_loop

_CHUNKS = {"pid": sampled._pid_chunk, "rafnn": sampled.sampled_chunk, "nn": sampled.sampled_chunk}
_CALL = re.compile(r"call void @NRT_(incref|decref)")


def main() -> None:
    names = sys.argv[1:] or list(_CHUNKS)
    case = load_case("simulation", duration=0.01)
    for name in names:
        gain_set = runner.resolve_gain_sets([name], ())[name]
        controller = runner.build_controller(gain_set)
        run_closed_loop(case.spec, runner.controller_kernel(runner.RunRequest(case, gain_set), controller))
        module = next(iter(_CHUNKS[name].inspect_llvm().values()))
        for function in re.split(r"\n(?=define )", module):
            head = function.split("\n", 1)[0]
            found = re.match(r"define [^@]*@(\S+?)\(", head)
            if not found or "cpython" in head or head.startswith("define [") or "cfunc" in head:
                continue
            per_block = [len(_CALL.findall(b)) for b in re.split(r"\n(?=[A-Za-z0-9_.]+:)", function)]
            per_block = [count for count in per_block if count]
            if per_block:
                symbol = found.group(1).split("B4v")[0]  # the mangled name up to its version tag
                print(f"{name:6s} {symbol:55s} NRT calls {sum(per_block):3d} in blocks {per_block}")


if __name__ == "__main__":
    main()
