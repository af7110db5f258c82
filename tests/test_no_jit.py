"""Compiled and interpreted kernels agree: with NUMBA_DISABLE_JIT=1 the same source runs as plain Python.

What this is: a check of the *compilation*, not of the physics. It fails when numba changes the
numbers beyond rounding (fastmath flags that are not value-safe, integer or typing semantics that
differ from Python's, a kernel that only works compiled) and it keeps ``NUMBA_DISABLE_JIT=1`` usable
for debugging and for mutation testing (tests/mutation). It cannot catch a bug in the shared source
— both sides run it. The independent checks are elsewhere: test_arm_reference.py (the arm against a
sympy Lagrangian), test_integrator.py (RK4 against DOP853), test_closed_loop_reference.py (a whole
run against a plain-Python loop), test_metrics_reference.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute

SCRIPT = """
import json, sys
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.runner import RunRequest, execute
out = {}
for name in ("rafnn", "nn", "pid"):
    run = execute(RunRequest(load_case("disturbance", duration=0.6), load_gain_set(name), 3))
    out[name] = {"applied": run.applied.tolist(), "position": run.position.tolist()}
json.dump(out, sys.stdout)
"""


def test_compiled_and_interpreted_kernels_give_the_same_run() -> None:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    completed = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    python_runs = json.loads(completed.stdout)
    for name, arrays in python_runs.items():
        compiled = execute(RunRequest(load_case("disturbance", duration=0.6), load_gain_set(name), 3))
        np.testing.assert_allclose(np.array(arrays["position"]), compiled.position, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.array(arrays["applied"]), compiled.applied, rtol=1e-7, atol=1e-7)
