"""Shared fixtures: the paper's arm, its cases, quick specs."""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli.config import load_robot
from rafnn_cli.sim import arm


@pytest.fixture(scope="session")
def paper_arm() -> arm.ArmParameters:
    parameters, _, _ = load_robot("paper-3link")
    return parameters


@pytest.fixture(scope="session")
def plant(paper_arm: arm.ArmParameters) -> np.ndarray:
    return arm.plant_vector(paper_arm)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The files that hold a ``slow`` test first, each file's tests in their order: ``make test``
    hands whole files to its workers in this order (``--dist loadfile --no-loadscope-reorder``),
    so the longest ones do not start last and leave one core idle at the end."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow") is not None}
    items.sort(key=lambda item: item.path not in slow_files)  # stable: the order within a file stays
