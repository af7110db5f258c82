"""Each controller's continuous form (``rate``, ``project``) against its sampled form (``step``).

The sampled step is documented as one forward-Euler step of the same law, so from the same state
and measurement, with a tiny period dt, (state after the step − state before) / dt is the rate of
the continuous form, and the outputs are the same to O(dt). A law whose two forms drift apart
would make the continuous and sampled runs of one gain set different controllers. The
``project`` of the continuous form applies the law's constraints after an accepted step and
says whether it moved the state (the integrator re-evaluates the right-hand side then): checked
inside and outside the constraints, with the sliding-gain bound recomputed here from the state.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rafnn_cli.config import load_gain_set
from rafnn_cli.controllers import _rafnn_kernels as rafnn_kernels
from rafnn_cli.controllers import rafnn
from rafnn_cli.controllers.rafnn import RafnnController
from rafnn_cli.errors import InputError
from rafnn_cli.runner import build_controller

DT = 1e-7
FORMS = [("pid", "default"), ("nn", "default"), ("rafnn", "default"), ("rafnn", "paper")]


def _inputs(t: float) -> tuple[np.ndarray, ...]:
    """The arm lagging a sine reference, different on every joint."""
    phase = np.array([0.0, 0.7, 1.9])
    q_ref = 0.5 * np.sin(2 * np.pi * t + phase)
    qd_ref = np.pi * np.cos(2 * np.pi * t + phase)
    qdd_ref = -2 * np.pi**2 * np.sin(2 * np.pi * t + phase)
    q = 0.9 * q_ref - np.array([0.02, -0.03, 0.01])
    qd = 0.8 * qd_ref + np.array([0.1, 0.0, -0.2])
    return q, qd, q_ref, qd_ref, qdd_ref


def _driven(name: str, gains: str):
    """A kernel and a state after 300 sampled 1-ms steps (every adapted value has moved), inside
    the constraints (the sampled step projects beta before it uses it, the continuous form after
    each step: from a state that satisfies them, the two agree)."""
    kernel = build_controller(load_gain_set(name, gains)).kernel(3, 1e-3, 0)
    state = kernel.initial_state.copy()
    outputs = [np.empty(3), np.empty(3), np.empty(len(kernel.adaptation_names))]
    for k in range(300):
        kernel.step(k * 1e-3, 1e-3, *_inputs(k * 1e-3), kernel.gains, kernel.layout, state, *outputs)
    kernel.project(kernel.gains, kernel.layout, state)
    return kernel, state


@pytest.mark.parametrize(("name", "gains"), FORMS)
def test_the_sampled_step_is_an_euler_step_of_the_rate(name: str, gains: str) -> None:
    kernel, state = _driven(name, gains)
    t = 0.3
    n_int = kernel.n_integrated
    rate_state = state.copy()
    rates = np.zeros(n_int)
    rate_out = [np.empty(3), np.empty(3), np.empty(len(kernel.adaptation_names))]
    assert kernel.rate(t, *_inputs(t), kernel.gains, kernel.layout, rate_state, rates, *rate_out) == 0
    step_state = state.copy()
    step_out = [np.empty(3), np.empty(3), np.empty(len(kernel.adaptation_names))]
    kernel.step(t, DT, *_inputs(t), kernel.gains, kernel.layout, step_state, *step_out)
    increment = (step_state[:n_int] - state[:n_int]) / DT
    assert np.max(np.abs(rates)) > 0.0
    # the difference of two nearby states: rounding of state / DT, relative to the largest entry
    np.testing.assert_allclose(increment, rates, rtol=1e-5, atol=1e-8 * max(1.0, np.max(np.abs(state[:n_int]))))
    for rate_value, step_value, what in zip(rate_out, step_out, ("desired", "commanded", "adaptation"), strict=True):
        np.testing.assert_allclose(step_value, rate_value, rtol=1e-4, atol=1e-9, err_msg=what)
    # the rate leaves the integrated state alone (the integrator owns it)
    np.testing.assert_array_equal(rate_state[:n_int], state[:n_int])


@pytest.mark.parametrize(("name", "gains"), FORMS)
def test_project_inside_the_constraints_changes_nothing(name: str, gains: str) -> None:
    kernel, state = _driven(name, gains)
    if name == "rafnn":  # strictly inside the sliding-gain bound: on it, rounding may shrink beta by an ulp again
        x_beta = kernel.layout[rafnn.L_S_BETA]
        state[x_beta : x_beta + 4] *= 0.9
    again, projected = state.copy(), state.copy()
    assert kernel.project(kernel.gains, kernel.layout, again) == 0
    np.testing.assert_array_equal(again, projected)


def _sliding_gain(kernel, state: np.ndarray) -> float:
    """beta^T Omega0 with Omega0 = (1, ||m||, ||b||, ||W||) (the bound of (51))."""
    layout = kernel.layout
    size = layout[rafnn.L_INPUTS] * layout[rafnn.L_RULES]
    weights = layout[rafnn.L_RULES] * layout[rafnn.L_JOINTS]
    centres = state[layout[rafnn.L_S_CENTRES] :][:size]
    widths = state[layout[rafnn.L_S_WIDTHS] :][:size]
    w = state[layout[rafnn.L_S_WEIGHTS] :][:weights]
    beta = state[layout[rafnn.L_S_BETA] :][:4]
    return float(beta @ [1.0, np.linalg.norm(centres), np.linalg.norm(widths), np.linalg.norm(w)])


def test_rafnn_project_enforces_the_robust_constraints_and_says_so() -> None:
    """default.toml: a centre beyond its bound (either sign), a width under its floor and a
    sliding gain above its maximum are each put back, and project returns 1."""
    kernel, state = _driven("rafnn", "default")
    scalars = kernel.layout[rafnn.L_G_SCALARS]
    bound = kernel.gains[scalars + rafnn.G_CENTRE_BOUND]
    floor = kernel.gains[scalars + rafnn.G_WIDTH_MIN]
    gain_max = kernel.gains[scalars + rafnn.G_SLIDING_GAIN_MAX]
    assert bound > 0 and floor > 0 and gain_max > 0
    x_centres, x_widths = kernel.layout[rafnn.L_S_CENTRES], kernel.layout[rafnn.L_S_WIDTHS]
    x_beta = kernel.layout[rafnn.L_S_BETA]
    for change in ("centre+", "centre-", "width", "beta"):
        moved = state.copy()
        if change == "centre+":
            moved[x_centres + 1] = 3.0 * bound
        elif change == "centre-":
            moved[x_centres + 2] = -3.0 * bound
        elif change == "width":
            moved[x_widths + 3] = 0.5 * floor
        else:
            moved[x_beta : x_beta + 4] *= 2.0 * gain_max / _sliding_gain(kernel, moved)
        assert kernel.project(kernel.gains, kernel.layout, moved) == 1, change
        if change == "centre+":
            assert moved[x_centres + 1] == bound
        elif change == "centre-":
            assert moved[x_centres + 2] == -bound
        elif change == "width":
            assert moved[x_widths + 3] == floor
        assert _sliding_gain(kernel, moved) <= gain_max * (1 + 1e-12), change
        if change == "beta":
            assert math.isclose(_sliding_gain(kernel, moved), gain_max, rel_tol=1e-12)


def test_rafnn_constraint_helpers() -> None:
    """|m| <= bound for either sign (bound 0: off), b >= floor for any floor > 0 (0: off),
    beta's shrink factor only when the gain is above a positive maximum."""
    assert rafnn_kernels.bounded_centre(3.0, 2.0) == 2.0 and rafnn_kernels.bounded_centre(-3.0, 2.0) == -2.0
    assert rafnn_kernels.bounded_centre(1.5, 2.0) == 1.5 and rafnn_kernels.bounded_centre(-7.0, 0.0) == -7.0
    assert rafnn_kernels.floored_width(0.1, 0.5) == 0.5 and rafnn_kernels.floored_width(0.1, 2.0) == 2.0
    assert rafnn_kernels.floored_width(0.7, 0.5) == 0.7 and rafnn_kernels.floored_width(0.1, 0.0) == 0.1
    assert rafnn_kernels.beta_shrink(8.0, 2.0) == 0.25 and rafnn_kernels.beta_shrink(1.0, 2.0) == 1.0
    assert rafnn_kernels.beta_shrink(8.0, 0.0) == 1.0


@pytest.mark.parametrize("name", ["pid", "nn", "rafnn"])
def test_gains_for_three_joints_are_refused_for_another_robot_naming_file_and_key(name: str) -> None:
    """The default gain sets spell out 3 joints: a kernel for 2 or 7 joints is one input error that
    names the gain file, the first per-joint key and both sizes."""
    controller = build_controller(load_gain_set(name))
    first = {"pid": "proportional", "nn": "backstepping.lambda1", "rafnn": "backstepping.lambda1"}[name]
    for joints in (2, 7):
        with pytest.raises(InputError) as caught:
            controller.kernel(joints, 1e-3, 0)
        assert caught.value.where == f"data/gains/{name}/default.toml: {first}"
        assert caught.value.reason == f"has 3 entries, the robot has {joints} joints (give 1 or {joints})"


def test_rafnn_input_scale_takes_one_per_group_or_groups_times_n() -> None:
    """The FNN's input scales (q, qd, alpha1, alpha1_dot of every joint): one per group packs as that
    group's scale on every joint; 4 n as given; any other length names the key and both sizes."""
    gain_set = load_gain_set("rafnn")
    table = {**gain_set.table, "backstepping": {"lambda1": 6.0, "lambda2": 100.0}}
    table["adaptation"] = {**table["adaptation"], "centre_rate": 50.0, "width_rate": 50.0}
    table["robust"] = {**table["robust"], "z2_gain_max": 0.0}
    grouped = {**table, "fnn": {**table["fnn"], "input_scale": [0.5, 3.2, 3.2, 20.0]}}
    kernel = RafnnController.from_gains(grouped, "g.toml").kernel(7, 1e-3, 0)
    scales = kernel.gains[kernel.layout[rafnn.L_G_SCALE] : kernel.layout[rafnn.L_G_WEIGHT_RATE]]
    np.testing.assert_array_equal(scales, np.repeat([0.5, 3.2, 3.2, 20.0], 7))
    wrong = {**table, "fnn": {**table["fnn"], "input_scale": [1.0] * 8}}
    with pytest.raises(InputError) as caught:
        RafnnController.from_gains(wrong, "w.toml").kernel(7, 1e-3, 0)
    assert caught.value.where == "w.toml: fnn.input_scale"
    assert caught.value.reason == "has 8 entries, the robot has 7 joints (give 1, 4 (one per group) or 28)"
    with pytest.raises(InputError, match=r"fnn\.input_scale"):  # no robot takes 13 inputs in 4 groups
        RafnnController.from_gains({**table, "fnn": {**table["fnn"], "input_scale": [1.0] * 13}}, "w.toml")


@pytest.mark.parametrize(("centre_bound", "width_min"), [(3.0, 0.0), (0.5, 0.0), (0.0, 1.0), (0.0, 0.25)])
def test_rafnn_centre_bound_or_width_floor_alone_is_enforced(centre_bound: float, width_min: float) -> None:
    """A gain set with only the centre bound on (width_min = 0; a bound under 1 too) still bounds
    the centres and leaves a narrow width alone; with only the width floor on (centre_bound = 0)
    it floors the widths and leaves a far centre alone."""
    gain_set = load_gain_set("rafnn")
    robust = {**gain_set.table["robust"], "centre_bound": centre_bound, "width_min": width_min}
    kernel = build_controller(dataclasses.replace(gain_set, table={**gain_set.table, "robust": robust})).kernel(
        3, 1e-3, 0
    )
    state = kernel.initial_state.copy()
    x_centres, x_widths = kernel.layout[rafnn.L_S_CENTRES], kernel.layout[rafnn.L_S_WIDTHS]
    state[x_centres] = -7.0
    state[x_widths] = 1e-3
    assert kernel.project(kernel.gains, kernel.layout, state) == 1
    assert state[x_centres] == (-centre_bound if centre_bound > 0 else -7.0)
    assert state[x_widths] == (width_min if width_min > 0 else 1e-3)


@pytest.mark.parametrize(("name", "gains"), FORMS)
def test_the_session_rate_is_the_kernels_rate(name: str, gains: str) -> None:
    """``ControllerSession.rate`` (the Python face of the continuous form) returns the kernel's
    rate and outputs from the session's state, which it leaves as it was."""
    from rafnn_cli.controllers.base import ControllerSession

    kernel, state = _driven(name, gains)
    t = 0.3
    rates = np.zeros(kernel.n_integrated)
    outputs = [np.empty(3), np.empty(3), np.empty(len(kernel.adaptation_names))]
    assert kernel.rate(t, *_inputs(t), kernel.gains, kernel.layout, state.copy(), rates, *outputs) == 0
    session = ControllerSession(kernel, 3, 1e-3)
    session.state[:] = state
    got = session.rate(t, *_inputs(t))
    for value, expected in zip(got, (rates, *outputs), strict=True):
        np.testing.assert_array_equal(value, expected)
    np.testing.assert_array_equal(session.state[: kernel.n_integrated], state[: kernel.n_integrated])
