"""The contract every controller plug-in passes: :mod:`rafnn_cli.testing`'s suite (what a
plug-in runs from its own tests), parametrised over the built-ins, plus what only they promise."""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli import controllers
from rafnn_cli.config import load_gain_set
from rafnn_cli.controllers.base import ControllerSession
from rafnn_cli.runner import build_controller
from rafnn_cli.testing import CONTRACT, PERIOD, drive

NAMES = sorted(controllers.BUILTIN)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("check", CONTRACT, ids=lambda check: check.__name__)
def test_the_contract(check, name: str) -> None:
    check(name)


@pytest.mark.parametrize("name", NAMES)
def test_state_persists_between_steps(name: str) -> None:
    """Every built-in adapts: its state moves (a plug-in may be stateless)."""
    kernel = build_controller(load_gain_set(name, "default")).kernel(3, PERIOD, seed=0)
    session = ControllerSession(kernel, 3, PERIOD)
    drive(session, 50)
    assert not np.array_equal(session.state, kernel.initial_state), "the state never changed"


def test_the_numba_signatures_are_served_from_base_for_plug_ins() -> None:
    """``from rafnn_cli.controllers.base import STEP_SIGNATURE`` (what a plug-in writes) gives the
    signatures module's objects; a name that is not one of them is still an AttributeError."""
    from rafnn_cli.controllers import base, signatures

    for name in ("STEP_SIGNATURE", "RATE_SIGNATURE", "RATE_FUNCTION_TYPE", "PROJECT_SIGNATURE", "no_projection"):
        assert getattr(base, name) is getattr(signatures, name)
    with pytest.raises(AttributeError, match=r"module 'rafnn_cli.controllers.base' has no attribute 'no_such_name'"):
        base.no_such_name  # noqa: B018
