"""The contract every controller plug-in passes (one suite, parametrised over the registry)."""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli import controllers
from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.controllers.base import Controller, ControllerSession
from rafnn_cli.runner import RunRequest, build_controller, execute

NAMES = sorted(controllers.BUILTIN)
PERIOD = 1e-3


def make(name: str) -> Controller:
    return build_controller(load_gain_set(name, "default"))


def drive(session: ControllerSession, steps: int = 200) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A fixed input sequence: the arm lagging a sine reference."""
    outputs = []
    for k in range(steps):
        t = k * PERIOD
        q_ref = 0.5 * np.sin(2 * np.pi * t) * np.ones(3)
        qd_ref = np.pi * np.cos(2 * np.pi * t) * np.ones(3)
        qdd_ref = -2 * np.pi**2 * np.sin(2 * np.pi * t) * np.ones(3)
        q = 0.8 * q_ref - 0.05
        qd = 0.8 * qd_ref
        outputs.append(session.step(t, q, qd, q_ref, qd_ref, qdd_ref))
    return outputs


@pytest.mark.parametrize("name", NAMES)
def test_is_a_registered_controller(name: str) -> None:
    cls = controllers.controller_class(name)
    assert issubclass(cls, Controller)
    assert cls.name == name
    assert cls.label and cls.summary


@pytest.mark.parametrize("name", NAMES)
def test_state_persists_between_steps(name: str) -> None:
    kernel = make(name).kernel(3, PERIOD, seed=0)
    session = ControllerSession(kernel, 3, PERIOD)
    drive(session, 50)
    assert not np.array_equal(session.state, kernel.initial_state), "the state never changed"


@pytest.mark.parametrize("name", NAMES)
def test_reset_restores_initial_state(name: str) -> None:
    kernel = make(name).kernel(3, PERIOD, seed=0)
    session = ControllerSession(kernel, 3, PERIOD)
    first = drive(session)
    session.reset()
    np.testing.assert_array_equal(session.state, kernel.initial_state)
    second = drive(session)
    for (d1, u1, a1), (d2, u2, a2) in zip(first, second, strict=True):
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_array_equal(u1, u2)
        np.testing.assert_array_equal(a1, a2)


@pytest.mark.parametrize("name", NAMES)
def test_outputs_are_finite_and_shaped(name: str) -> None:
    kernel = make(name).kernel(3, PERIOD, seed=0)
    session = ControllerSession(kernel, 3, PERIOD)
    for desired, commanded, adaptation in drive(session, 500):
        assert desired.shape == (3,) and commanded.shape == (3,)
        assert adaptation.shape == (len(kernel.adaptation_names),)
        assert np.all(np.isfinite(desired)) and np.all(np.isfinite(commanded)) and np.all(np.isfinite(adaptation))
    assert len(set(kernel.adaptation_names)) == len(kernel.adaptation_names)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_run(name: str) -> None:
    case = load_case("simulation", duration=1.0)
    request = RunRequest(case, load_gain_set(name, "default"), seed=7)
    first, second = execute(request), execute(request)
    for field in ("position", "velocity", "desired", "commanded", "applied", "adaptation"):
        np.testing.assert_array_equal(getattr(first, field), getattr(second, field))


@pytest.mark.parametrize("name", NAMES)
def test_gains_table_round_trips(name: str) -> None:
    controller = make(name)
    again = type(controller).from_gains(controller.gains_table(), "round-trip")
    a, b = controller.kernel(3, PERIOD, 0), again.kernel(3, PERIOD, 0)
    np.testing.assert_array_equal(a.gains, b.gains)
    np.testing.assert_array_equal(a.layout, b.layout)
    np.testing.assert_array_equal(a.initial_state, b.initial_state)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("other", [*NAMES, "aaa", "zzz"])
def test_a_gain_file_for_another_controller_is_refused(name: str, other: str) -> None:
    """A gain file is read only by the controller it names: every other name (sorting before or
    after this one's) is an input error naming the key."""
    from rafnn_cli.errors import InputError

    controller = make(name)
    table = {**controller.gains_table(), "controller": other}
    if other == name:
        assert type(controller).from_gains(table, "gains.toml").gains_table() == controller.gains_table()
        return
    with pytest.raises(InputError, match=rf"must be {name} \(got '{other}'\)") as error:
        type(controller).from_gains(table, "gains.toml")
    assert error.value.where == "gains.toml: controller"


def test_the_numba_signatures_are_served_from_base_for_plug_ins() -> None:
    """``from rafnn_cli.controllers.base import STEP_SIGNATURE`` (what a plug-in writes) gives the
    signatures module's objects; a name that is not one of them is still an AttributeError."""
    from rafnn_cli.controllers import base, signatures

    for name in ("STEP_SIGNATURE", "RATE_SIGNATURE", "RATE_FUNCTION_TYPE", "PROJECT_SIGNATURE", "no_projection"):
        assert getattr(base, name) is getattr(signatures, name)
    with pytest.raises(AttributeError, match=r"module 'rafnn_cli.controllers.base' has no attribute 'no_such_name'"):
        base.no_such_name  # noqa: B018
