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
