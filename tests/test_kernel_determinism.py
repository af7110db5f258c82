"""A run's numbers do not depend on which process compiled which kernel into numba's cache.

The bug this guards (docs/design.md#kernel-determinism): numba links a kernel's callee that is not
numba-inlined into the caller's module as a ``linkonce_odr`` copy that LLVM optimises again with
the caller, and the caller's machine code calls it by its mangled name. The JIT resolves that
name to a same-named definition already loaded in the process (the callee's own code) or else to
the caller's copy, and the name carries a per-process compile counter, so the choice depends on
which processes wrote the two cache entries. With fastmath flags the two copies differ: a cold
two-worker ``compare`` cached RAFNN's loop and step from different processes and every later run
gave other numbers. The rule the fix keeps: no kernel calls a fastmath kernel by name (loops call
RAFNN's and NN's steps through the function pointer).

* :func:`test_no_kernel_names_a_fastmath_kernel` checks the rule on the sources (no compiling);
* :func:`test_numbers_do_not_depend_on_who_cached_the_step` rebuilds the cache in the bad order
  (everything cached by one process, the fastmath steps re-made by another, as two racing
  workers do) and compares every entry point's arrays with those of an all-fresh process; the
  fresh process also checks that no call to a fastmath function is left in any compiled
  kernel's LLVM IR (what the allowed names below rely on).
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

import rafnn_cli
from rafnn_cli import _kernel_cache

PACKAGE = Path(rafnn_cli.__file__).parent

# fastmath kernels another kernel may name: a few multiplications, a select or one division each,
# which LLVM inlines into every caller (checked on the compiled IR below); numba-inlining them
# changes RAFNN's bits
ALLOWED_BY_NAME = {
    "rafnn_cli.controllers._rafnn_kernels.upsilon_entry",
    "rafnn_cli.controllers._rafnn_kernels.gamma_entry",
    "rafnn_cli.controllers._rafnn_kernels.deadzone_compensation",
    "rafnn_cli.controllers._rafnn_kernels.beta_shrink",
}


def _kernel_modules() -> list[str]:
    names = []
    for package in _kernel_cache.KERNEL_PACKAGES:
        for path in sorted((PACKAGE / package).glob("*.py")):
            if path.stem != "__init__":
                names.append(f"rafnn_cli.{package}.{path.stem}")
    return names


def _dispatchers() -> dict[str, CPUDispatcher]:
    found = {}
    for name in _kernel_modules():
        module = importlib.import_module(name)
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher) and value.py_func.__module__ == name:
                found[f"{name}.{value.py_func.__name__}"] = value
    return found


def _names_used(code) -> set[str]:
    names = set(code.co_names)
    for constant in code.co_consts:
        if hasattr(constant, "co_names"):
            names |= _names_used(constant)
    return names


def _named_by_name(dispatcher: CPUDispatcher) -> list[CPUDispatcher]:
    """The kernels ``dispatcher``'s source names (calls, or passes on to an inlined helper)."""
    scope = dispatcher.py_func.__globals__
    return [
        scope[name] for name in _names_used(dispatcher.py_func.__code__) if isinstance(scope.get(name), CPUDispatcher)
    ]


def _qualified(dispatcher: CPUDispatcher) -> str:
    return f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__name__}"


def test_no_kernel_names_a_fastmath_kernel() -> None:
    dispatchers = _dispatchers()
    assert "rafnn_cli.sim.sampled.sampled_chunk" in dispatchers and "rafnn_cli.sim.batch._chunk_kernel" in dispatchers
    violations = []
    for name, dispatcher in dispatchers.items():
        for callee in _named_by_name(dispatcher):
            options = callee.targetoptions
            if (
                options.get("fastmath")
                and options.get("inline") != "always"
                and _qualified(callee) not in ALLOWED_BY_NAME
            ):
                violations.append(f"{name} names {_qualified(callee)}")
    assert not violations, "a kernel calls a fastmath kernel by name (use the function pointer): " + "; ".join(
        violations
    )


def test_a_callee_of_a_fastmath_kernel_sets_its_own_fastmath() -> None:
    """numba compiles a callee that sets no ``fastmath`` with the flags of whichever caller
    compiles it first (``inherit_if_not_set("fastmath")``), and the cache keeps that copy for
    every later process (its key ignores the flags): so a kernel a fastmath kernel calls by name
    must say its own flags (FAST, or False for an IEEE-strict one like ``exp_strict``)."""
    violations = []
    for name, dispatcher in _dispatchers().items():
        if not dispatcher.targetoptions.get("fastmath"):
            continue
        for callee in _named_by_name(dispatcher):
            options = callee.targetoptions
            if "fastmath" not in options and options.get("inline") != "always":
                violations.append(f"{name} calls {_qualified(callee)}")
    assert not violations, "a fastmath kernel's callee inherits its flags: " + "; ".join(violations)


_PROBE = r"""
import hashlib, json, sys
import numpy as np
from numba.core.registry import CPUDispatcher
from rafnn_cli import runner
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.sim import batch, loop

def digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]

out = {}
sampled = load_case("disturbance", ["sensor.position_noise=0.001"], duration=0.3)
continuous = load_case("disturbance", [], duration=0.05, control_rate="continuous")
for name in ("rafnn", "nn", "pid"):
    controller = runner.build_controller(load_gain_set(name))
    kernel = controller.kernel(3, sampled.spec.control_period, 0)
    for direct in (True, False):
        run = loop.run_closed_loop(sampled.spec, kernel, seed=0, direct=direct)
        out[f"{name} sampled direct={direct}"] = digest(*(getattr(run, f) for f in loop.OUTPUTS))
    for flag in (True, False):
        batch.DIRECT = flag
        result = batch.simulate_batch([batch.BatchConfig(sampled.spec, kernel, 0)], batch.Windows(100))
        out[f"{name} batch direct={flag}"] = digest(result.status, result.recorded, result.summary)
    run = loop.run_closed_loop(continuous.spec, controller.kernel(3, continuous.spec.control_period, 0), seed=0)
    out[f"{name} continuous"] = digest(*(getattr(run, f) for f in loop.OUTPUTS))

if sys.argv[1] == "inspect":  # compiled here, not loaded: the IR is there to read
    kernels = {}
    for module in list(sys.modules):
        if module.startswith(("rafnn_cli.sim.", "rafnn_cli.controllers.")):
            for value in vars(sys.modules[module]).values():
                if isinstance(value, CPUDispatcher) and value.py_func.__module__ == module:
                    kernels[module + "." + value.py_func.__name__] = value
    from rafnn_cli.controllers.signatures import ready
    for dispatcher in kernels.values():  # every kernel with a signature, the runs' or not (other sizes, the batch)
        ready(dispatcher)
    def mangled(qualified):  # numba's mangled-name prefix of a module-level function
        return "_ZN" + "".join(f"{len(p)}{p}" for p in qualified.split("."))
    fast = {mangled(q): q for q, d in kernels.items() if d.targetoptions.get("fastmath")}
    calls = []
    for q, d in kernels.items():
        for ir in d.inspect_llvm().values():
            for line in ir.splitlines():
                line = line.strip()
                if " call " not in f" {line}" and not line.startswith("call "):
                    continue
                for prefix, callee in fast.items():
                    if "@" + prefix in line and callee != q:
                        calls.append(f"{q} -> {callee}")
    out["fastmath calls left"] = sorted(set(calls))
    out["kernels inspected"] = sum(bool(d.signatures) for d in kernels.values())
print(json.dumps(out))
"""


def _probe(cache: Path, mode: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env.pop("RAFNN_NUMBA_CACHE_DIR", None)
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, mode], env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_numbers_do_not_depend_on_who_cached_the_step(tmp_path: Path) -> None:
    """One process compiles everything into an empty cache (its numbers are the reference and it
    reads the compiled IR); the fastmath steps' entries are then dropped, as when a second
    worker re-made them, and a new process (steps compiled, loops loaded) must give the same
    arrays on every entry point. Failed before the fix: RAFNN's and NN's direct loops differed."""
    cache = tmp_path / "numba"
    fresh = _probe(cache, "inspect")
    calls_left, inspected = fresh.pop("fastmath calls left"), fresh.pop("kernels inspected")
    # the default gain sets run the steps compiled for their sizes, other sizes the plain ones
    steps = ("rafnn_step", "nn_step", "rafnn_step_compiled_sizes", "nn_step_compiled_sizes")
    for pattern in (f"*.{step}-*" for step in steps):
        entries = list(cache.rglob(pattern))
        assert entries, pattern
        for entry in entries:
            entry.unlink()
    mixed = _probe(cache, "run")
    assert mixed == fresh
    assert fresh["rafnn sampled direct=True"] == fresh["rafnn sampled direct=False"]
    again = _probe(cache, "run")  # all from the cache now
    assert again == fresh
    assert inspected > 20
    assert calls_left == []  # LLVM inlined the allowed names; nothing else calls a fastmath kernel
