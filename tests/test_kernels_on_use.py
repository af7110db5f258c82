"""Kernels compile when a run needs them, not when their module is imported; ``make setup``'s
warm-up leaves a cache from which the default runs compile nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

_KERNELS = r"""
from rafnn_cli.controllers import _nn_kernels, _pid_kernels, _rafnn_kernels, signatures
from rafnn_cli.sim import batch, continuous, sampled
KERNELS = {
    "rafnn_step": _rafnn_kernels.rafnn_step,
    "rafnn_step_compiled_sizes": _rafnn_kernels.rafnn_step_compiled_sizes,
    "rafnn_rate": _rafnn_kernels.rafnn_rate,
    "rafnn_project": _rafnn_kernels.rafnn_project,
    "nn_step": _nn_kernels.nn_step,
    "nn_step_compiled_sizes": _nn_kernels.nn_step_compiled_sizes,
    "nn_rate": _nn_kernels.nn_rate,
    "no_projection": signatures.no_projection,
    "pid_step": _pid_kernels.pid_step,
    "pid_rate": _pid_kernels.pid_rate,
    "pid_project": _pid_kernels.pid_project,
    "sampled_chunk": sampled.sampled_chunk,
    "continuous_chunk": continuous.continuous_chunk,
    "batch_chunk": batch._chunk_kernel,
}
def compiled():
    return sorted(name for name, kernel in KERNELS.items() if signatures.is_ready(kernel))
"""

_SAMPLED_THEN_CONTINUOUS = (
    _KERNELS
    + r"""
import json, math
from rafnn_cli import runner
from rafnn_cli.config import load_case, with_spec
seen = {"import": compiled()}
gain_sets = runner.resolve_gain_sets(["rafnn", "nn", "pid"], ())
for world, rate in (("sampled", 1000.0), ("continuous", math.inf)):
    case = with_spec(load_case("simulation"), control_rate=rate, duration=0.005)
    for request in runner.requests_for([case], gain_sets, 0):
        runner.execute(request)
    seen[world] = compiled()
print(json.dumps(seen))
"""
)

SAMPLED = ["nn_step_compiled_sizes", "pid_step", "rafnn_step_compiled_sizes", "sampled_chunk"]
CONTINUOUS = ["continuous_chunk", "nn_rate", "no_projection", "pid_project", "pid_rate", "rafnn_project", "rafnn_rate"]


def _python(script: str, **environment: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, env={**os.environ, **environment}, capture_output=True, text=True
    )


def test_a_run_compiles_only_the_kernels_of_its_time_model() -> None:
    result = _python(_SAMPLED_THEN_CONTINUOUS)
    assert result.returncode == 0, result.stderr
    seen = json.loads(result.stdout)
    assert seen["import"] == []  # importing the loop, the batch and every kernel module compiles nothing
    assert seen["sampled"] == SAMPLED  # not the continuous world's, the batch's or the any-size steps
    assert seen["continuous"] == sorted(SAMPLED + CONTINUOUS)


def test_ready_compiles_the_one_signature_and_closes_the_kernel() -> None:
    import numpy as np

    from rafnn_cli.controllers.signatures import PROJECT_SIGNATURE, is_ready, njit_on_use, ready

    @njit_on_use(PROJECT_SIGNATURE)
    def project(gains, layout, state):  # pragma: no cover - compiled
        return layout.shape[0]

    assert not is_ready(project) and project.signatures == []
    assert ready(project) is project and is_ready(project)
    assert len(project.signatures) == 1
    assert project(np.zeros(1), np.zeros(3, dtype=np.int64), np.zeros(2)) == 3
    with pytest.raises(TypeError):  # as njit(signature): no other specialisation is compiled
        project(np.zeros(1), np.zeros(3), np.zeros(2))
    assert len(project.signatures) == 1
    ready(project)  # a second time: nothing to do
    assert len(project.signatures) == 1


_COMPILES = r"""
from numba.core import event
COMPILED = []
class Compiles(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        COMPILED.append(ev.data["dispatcher"].py_func.__qualname__)
event.register("numba:compile", Compiles())
import json, math, tempfile
from pathlib import Path
from rafnn_cli import runner
from rafnn_cli.config import load_case, with_spec
gain_sets = runner.resolve_gain_sets(["rafnn", "nn", "pid"], ())
with tempfile.TemporaryDirectory() as store:
    for rate in (1000.0, math.inf):
        case = with_spec(load_case("simulation"), control_rate=rate, duration=0.005)
        for request in runner.requests_for([case], gain_sets, 0):
            runner.run_to_log(request, Path(store), reuse=False)
print(json.dumps(COMPILED))
"""


@pytest.mark.slow
def test_after_the_warm_up_the_default_runs_compile_nothing(tmp_path: Path) -> None:
    cache = {"NUMBA_CACHE_DIR": str(tmp_path / "numba")}  # empty: everything compiles once, in the warm-up
    warm = subprocess.run(
        [sys.executable, "-m", "rafnn_cli.warm_kernels"],
        cwd=ROOT,
        env={**os.environ, **cache},
        capture_output=True,
        text=True,
    )
    assert warm.returncode == 0, warm.stderr
    result = _python(_COMPILES, **cache)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == []
