"""The skip rule of the tests that need Pinocchio or example-robot-data (``requirements-robots.lock``,
about 800 MB, which ``.ci/run`` installs): without them those tests skip and say why, unless
``RAFNN_REQUIRE_SERVICES=1`` (CI), where they fail."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest


def _missing(reason: str) -> None:
    if os.environ.get("RAFNN_REQUIRE_SERVICES") == "1":
        pytest.fail(f"RAFNN_REQUIRE_SERVICES=1: {reason}")
    pytest.skip(reason)


def need_module(module: str) -> None:
    """Skip (or, in CI, fail) the test when ``module`` does not import."""
    if importlib.util.find_spec(module) is None:
        _missing(f"{module} is not installed (.ci/run installs pin and example-robot-data)")


def robots_share() -> Path:
    """example-robot-data's ``robots`` folder (skip, or in CI fail, when it is not installed)."""
    roots = sorted(Path(sys.prefix).glob("lib/python*/site-packages/cmeel.prefix/share/example-robot-data/robots"))
    if not roots:
        _missing("example-robot-data is not installed (.ci/run installs it)")
    return roots[0]
