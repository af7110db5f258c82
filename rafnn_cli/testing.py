"""The controller contract as checks any package can run: rafnn's built-ins pass them, and so
must a plug-in, from its own tests::

    import pytest
    from rafnn_cli.testing import CONTRACT

    @pytest.mark.parametrize("check", CONTRACT, ids=lambda check: check.__name__)
    def test_the_rafnn_contract(check):
        check("pd")          # the name the plug-in registers under rafnn.controllers

Each check takes a controller's name, builds it from its ``default`` gain set (the one it ships),
and raises :class:`AssertionError` saying what is wrong. They need no pytest: a check is a plain
function (:func:`check_contract` runs them all). The kernel checks run for every robot size of
:data:`JOINT_COUNTS`: the paper's 3-link arm with the default gains, and a 7-joint robot with
the default gains cut to one number per joint vector (what any robot can take).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from rafnn_cli import controllers
from rafnn_cli._tables import field_entries, one_per_group
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.controllers.base import Controller, ControllerSession
from rafnn_cli.errors import InputError
from rafnn_cli.runner import RunRequest, build_controller, execute

PERIOD = 1e-3  # [s] the control period the checks step at
JOINTS = 3  # the paper's arm, on which the closed-loop check runs
JOINT_COUNTS = (JOINTS, 7)  # the robot sizes the kernel checks step: the paper's arm and a 7-joint arm


def _build(name: str, n_joints: int = JOINTS) -> Controller:
    """The controller from its default gains; for another robot than the paper's arm, those gains
    with every joint vector cut to one number per group (the default gains are the arm's)."""
    gain_set = load_gain_set(name, "default")
    controller = build_controller(gain_set)
    if n_joints == JOINTS:
        return controller
    table = one_per_group(controller.gains_table(), type(controller).gains_model)
    return type(controller).from_gains(table, f"{gain_set.source} (one number per joint vector)")


def _session(name: str, n_joints: int = JOINTS) -> ControllerSession:
    return ControllerSession(_build(name, n_joints).kernel(n_joints, PERIOD, seed=0), n_joints, PERIOD)


def drive(session: ControllerSession, steps: int = 200) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A fixed input sequence: the arm lagging a sine reference."""
    outputs = []
    ones = np.ones(session.n_joints)
    for k in range(steps):
        t = k * PERIOD
        q_ref = 0.5 * np.sin(2 * np.pi * t) * ones
        qd_ref = np.pi * np.cos(2 * np.pi * t) * ones
        qdd_ref = -2 * np.pi**2 * np.sin(2 * np.pi * t) * ones
        outputs.append(session.step(t, 0.8 * q_ref - 0.05, 0.8 * qd_ref, q_ref, qd_ref, qdd_ref))
    return outputs


def check_is_registered(name: str) -> None:
    """``name`` is a :class:`Controller` subclass registered under its own name, with a label and summary."""
    cls = controllers.controller_class(name)
    assert issubclass(cls, Controller), f"{cls!r} is not a rafnn Controller"
    assert cls.name == name, f"the class says its name is {cls.name!r}, registered as {name!r}"
    assert cls.label and cls.summary, "a controller has a label (tables, legends) and a one-line summary"


def check_has_a_default_gain_set(name: str) -> None:
    """The controller's ``default`` gain set loads and builds (rafnn resolves it before any --gains)."""
    try:
        _build(name)
    except InputError as error:
        raise AssertionError(f"the default gain set of {name}: {error}") from None


def check_gains_table_round_trips(name: str) -> None:
    """``from_gains(gains_table())`` packs the same kernel arrays, for every robot size."""
    for n in JOINT_COUNTS:
        controller = _build(name, n)
        again = type(controller).from_gains(controller.gains_table(), "round-trip")
        first, second = controller.kernel(n, PERIOD, 0), again.kernel(n, PERIOD, 0)
        for field in ("gains", "layout", "initial_state"):
            assert np.array_equal(getattr(first, field), getattr(second, field)), (
                f"{field} differs after a round trip ({n} joints)"
            )


def check_sizes_its_joint_vectors(name: str) -> None:
    """One number in a joint vector packs as that number on every joint (the kernel for the
    paper's arm from the cut gains equals the one from the same number written 3 times), and a
    joint vector whose length fits no robot size is an :class:`InputError` naming the gain file
    and the key when the kernel is made."""
    controller = _build(name, JOINT_COUNTS[-1])
    model = type(controller).gains_model
    cut = controller.gains_table()
    vectors = [key for key in _keys(cut) if _is_joint_vector(model, key)]
    if not vectors:
        return  # no per-joint gains: nothing is sized by the robot
    spelled = {**cut}
    for key in vectors:
        spelled = _with(spelled, key, [v for v in _at(cut, key) for _ in range(JOINTS)])
    single = type(controller).from_gains(cut, "cut.toml").kernel(JOINTS, PERIOD, 0)
    written = type(controller).from_gains(spelled, "spelled.toml").kernel(JOINTS, PERIOD, 0)
    for field in ("gains", "layout", "initial_state"):
        assert np.array_equal(getattr(single, field), getattr(written, field)), (
            f"{field} differs between one number and the same number per joint"
        )
    n = JOINT_COUNTS[-1]
    for key in vectors:
        groups = len(_at(cut, key))
        wrong = type(controller).from_gains(_with(cut, key, [1.0] * (2 * groups)), "wrong.toml")
        try:
            wrong.kernel(n, PERIOD, 0)
        except InputError as error:
            assert error.where == f"wrong.toml: {key}", f"the error names {error.where!r}, not wrong.toml: {key}"
            assert str(n) in error.reason and str(2 * groups) in error.reason, f"both sizes in {error.reason!r}"
        else:
            raise AssertionError(f"{key} with {2 * groups} entries was taken for a {n}-joint robot")


def _keys(table: dict[str, object], prefix: str = "") -> list[str]:
    keys: list[str] = []
    for key, value in table.items():
        if isinstance(value, dict):
            keys.extend(_keys(value, f"{prefix}{key}."))
        else:
            keys.append(f"{prefix}{key}")
    return keys


def _is_joint_vector(model: type, key: str) -> bool:
    try:
        entries = field_entries(model, key)
    except KeyError:
        return False
    return entries is not None and entries.joints


def _at(table: dict[str, Any], key: str) -> Any:
    for part in key.split("."):
        table = table[part]
    return table


def _with(table: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    head, _, rest = key.partition(".")
    return {**table, head: _with(table[head], rest, value) if rest else value}


def check_refuses_another_controllers_gain_file(name: str) -> None:
    """A gain file naming another controller is an input error naming the ``controller`` key."""
    controller = _build(name)
    for other in ("aaa", "zzz", *(n for n in controllers.available() if n != name)):
        try:
            type(controller).from_gains({**controller.gains_table(), "controller": other}, "gains.toml")
        except InputError as error:
            assert error.where == "gains.toml: controller", f"the error names {error.where!r}"
        else:
            raise AssertionError(f"a gain file for {other!r} was accepted by {name}")


def check_outputs_are_finite_and_shaped(name: str) -> None:
    """Every step writes finite τ_d, u (one per joint) and one value per adaptation name (unique
    names), for every robot size."""
    for n in JOINT_COUNTS:
        session = _session(name, n)
        names = session.kernel.adaptation_names
        assert len(set(names)) == len(names), f"adaptation names repeat: {names}"
        for desired, commanded, adaptation in drive(session, 500):
            assert desired.shape == (n,) and commanded.shape == (n,), f"τ_d and u have one entry per joint ({n})"
            assert adaptation.shape == (len(names),), "one adaptation value per adaptation name"
            assert np.all(np.isfinite(desired)) and np.all(np.isfinite(commanded)) and np.all(np.isfinite(adaptation))


def check_reset_restores_the_run(name: str) -> None:
    """After ``reset`` the kernel gives the same outputs again: all it remembers is in ``state``."""
    for n in JOINT_COUNTS:
        session = _session(name, n)
        first = drive(session)
        session.reset()
        assert np.array_equal(session.state, session.kernel.initial_state)
        second = drive(session)
        for step, (a, b) in enumerate(zip(first, second, strict=True)):
            for label, x, y in zip(("τ_d", "u", "adaptation"), a, b, strict=True):
                assert np.array_equal(x, y), f"{label} differs at step {step} after a reset ({n} joints)"


def check_leaves_its_constants_alone(name: str) -> None:
    """The kernel never writes its ``gains`` or ``layout`` (the loop shares them between runs)."""
    for n in JOINT_COUNTS:
        session = _session(name, n)
        gains, layout = session.kernel.gains.copy(), session.kernel.layout.copy()
        drive(session, 100)
        assert np.array_equal(session.kernel.gains, gains), f"the step wrote its gains ({n} joints)"
        assert np.array_equal(session.kernel.layout, layout), f"the step wrote its layout ({n} joints)"


def check_runs_the_closed_loop_deterministically(name: str) -> None:
    """A 0.5-s run of the paper's simulation case completes, and the same seed gives the same run."""
    request = RunRequest(load_case("simulation", duration=0.5), load_gain_set(name, "default"), seed=7)
    first, second = execute(request), execute(request)
    assert first.status == "completed", f"the run stopped: {first.status}"
    for field in ("position", "velocity", "desired", "commanded", "applied", "adaptation"):
        assert np.array_equal(getattr(first, field), getattr(second, field)), f"{field} differs between two runs"


CONTRACT: tuple[Callable[[str], None], ...] = (
    check_is_registered,
    check_has_a_default_gain_set,
    check_gains_table_round_trips,
    check_sizes_its_joint_vectors,
    check_refuses_another_controllers_gain_file,
    check_outputs_are_finite_and_shaped,
    check_reset_restores_the_run,
    check_leaves_its_constants_alone,
    check_runs_the_closed_loop_deterministically,
)
"""Every check of the contract, in the order to run them."""


def check_contract(name: str) -> None:
    """Run every check of :data:`CONTRACT` on controller ``name``."""
    for check in CONTRACT:
        check(name)
