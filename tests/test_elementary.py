"""The kernels' own exp (controllers/_elementary.py) against libm's, and the steps compiled for
the default sizes against the steps that read the sizes from the layout."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
from numba import njit

from rafnn_cli.config import load_case
from rafnn_cli.controllers import _elementary, _nn_kernels, _rafnn_kernels
from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.controllers.nn import NnController
from rafnn_cli.controllers.rafnn import RafnnController
from rafnn_cli.runner import build_controller, resolve_gain_sets


@njit(cache=True)
def _exp_all(values: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    out = np.empty_like(values)
    for i in range(values.size):
        out[i] = _elementary.exp_strict(values[i])
    return out


def _ulps(got: np.ndarray, expected: np.ndarray) -> np.ndarray:
    return np.abs(got - expected) / np.spacing(np.abs(expected))


def test_exp_is_within_two_ulp_of_libm_over_its_range() -> None:
    rng = np.random.default_rng(7)
    for low, high in ((-1.0, 0.0), (-50.0, 0.0), (-708.3, 709.7), (700.0, 709.7), (-708.3, -700.0)):
        x = rng.uniform(low, high, 20000)
        assert _ulps(_exp_all(x), np.exp(x)).max() <= 2.0, (low, high)
    exact = np.array([0.0, -0.0, 1.0, -1.0, math.log(2.0)])
    assert _ulps(_exp_all(exact), np.exp(exact)).max() <= 1.0


def test_exp_bounds_and_non_finite_inputs() -> None:
    got = _exp_all(np.array([np.nan, -np.inf, np.inf, -708.4, -1000.0, 709.8, 1000.0]))
    assert math.isnan(got[0])
    assert list(got[1:]) == [0.0, math.inf, 0.0, 0.0, math.inf, math.inf]
    assert _ulps(_exp_all(np.array([-708.2])), np.exp(np.array([-708.2])))[0] <= 2.0  # normal, above the flush


def test_exp_strict_stays_strict_when_a_fastmath_kernel_compiles_it_first() -> None:
    """A fresh process whose first caller of exp_strict is a fastmath kernel (NN's step), and a
    second process that loads it from that cache: the same bits as compiled on its own (numba
    hands the caller's fastmath to a callee that does not set its own)."""
    script = (
        "import sys\n"
        "if sys.argv[1] == 'nn':\n"
        "    from rafnn_cli.controllers import _nn_kernels  # compiled on import (its signature)\n"
        "from rafnn_cli.controllers import _elementary\n"
        "print(repr(_elementary.exp_strict(-45.7)))"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        values = [
            subprocess.run(
                [sys.executable, "-c", script, first], env=env, capture_output=True, text=True, check=True
            ).stdout.strip()
            for first in ("nn", "plain")
        ]
    expected = _exp_all(np.array([-45.7]))
    assert [float(value) for value in values] == [expected[0]] * 2
    assert _ulps(expected, np.exp(np.array([-45.7])))[0] <= 2.0  # the fastmath copy was 15 ulp off


def _session_outputs(kernel, steps: int = 200) -> list[np.ndarray]:
    session = ControllerSession(kernel, 3, 1e-3)
    rng = np.random.default_rng(3)
    outputs = []
    for k in range(steps):
        q, qd, q_ref, qd_ref, qdd_ref = (rng.normal(0.0, 0.5, 3) for _ in range(5))
        outputs.extend(session.step(k * 1e-3, q, qd, q_ref, qd_ref, qdd_ref))
    outputs.append(session.state.copy())
    return outputs


def test_default_gain_sets_get_the_steps_compiled_for_their_sizes() -> None:
    gain_sets = resolve_gain_sets(["rafnn", "nn"], ())
    rafnn_kernel = build_controller(gain_sets["rafnn"]).kernel(3, 1e-3, 0)
    nn_kernel = build_controller(gain_sets["nn"]).kernel(3, 1e-3, 0)
    assert rafnn_kernel.step is _rafnn_kernels.rafnn_step_compiled_sizes
    assert tuple(rafnn_kernel.layout[:3]) == _rafnn_kernels.COMPILED_SIZES
    assert nn_kernel.step is _nn_kernels.nn_step_compiled_sizes
    assert (nn_kernel.layout[0], nn_kernel.layout[1]) == _nn_kernels.COMPILED_SIZES


def test_other_sizes_get_the_step_that_reads_them() -> None:
    import copy

    from tests.test_controller_rafnn import load_table

    table = copy.deepcopy(load_table("default"))
    table["fnn"]["inputs"] = "errors"  # s = [z1, z2] / scale: 6 inputs
    table["fnn"]["input_scale"] = table["fnn"]["input_scale"][:6]
    rafnn_kernel = RafnnController.from_gains(table, "x.toml").kernel(3, 1e-3, 0)
    assert rafnn_kernel.step is _rafnn_kernels.rafnn_step
    nn_table = copy.deepcopy(build_controller(resolve_gain_sets(["nn"], ())["nn"]).gains_table())
    nn_table["network"]["nodes"] = 16
    assert NnController.from_gains(nn_table, "x.toml").kernel(3, 1e-3, 0).step is _nn_kernels.nn_step


def test_compiled_sizes_step_agrees_with_the_generic_step() -> None:
    """Same law: the two copies differ only in the order of fastmath-reassociated sums (rtol 1e-9
    over 200 steps of random inputs)."""
    case = load_case("simulation", duration=0.01)
    gain_sets = resolve_gain_sets(["rafnn", "nn"], ())
    for name, generic in (("rafnn", _rafnn_kernels.rafnn_step), ("nn", _nn_kernels.nn_step)):
        kernel = build_controller(gain_sets[name]).kernel(3, case.spec.control_period, 0)
        fast = _session_outputs(kernel)
        slow = _session_outputs(dataclasses.replace(kernel, step=generic))
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
