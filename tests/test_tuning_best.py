"""Which trial a tuning run reports as best (tuning/outputs.best_trial), on a hand-made study.

Trial 0 of a real run is the default gain set, so a run's "best ≤ default" holds whatever is
chosen; here the trials are constructed so that each rule of the choice decides the answer:
feasibility (torque total variation no worse than the default's: constraint ≤ 0), the direction,
and ties to the lowest number.
"""

from __future__ import annotations

from types import SimpleNamespace

import optuna
import pytest
from optuna.distributions import FloatDistribution

from rafnn_cli.tuning.outputs import best_trial


def study_of(trials: list[tuple[float, float]], direction: str = "minimize") -> optuna.Study:
    """(objective, constraint) per trial, numbered in order."""
    study = optuna.create_study(direction=direction)
    for value, constraint in trials:
        study.add_trial(
            optuna.trial.create_trial(
                params={"x": 0.5},
                distributions={"x": FloatDistribution(0.0, 1.0)},
                value=value,
                user_attrs={"constraint": constraint},
            )
        )
    return study


def objective(direction: str = "minimize") -> SimpleNamespace:
    return SimpleNamespace(request=SimpleNamespace(multi_objective=False), direction=direction)


@pytest.mark.parametrize(
    ("trials", "expected"),
    [
        ([(1.0, 0.0), (0.5, 0.0), (0.7, 0.0)], 1),  # the lowest feasible
        ([(1.0, 0.0), (0.2, 0.3), (0.7, 0.0)], 2),  # trial 1 is lower but rougher than the default: infeasible
        ([(1.0, 0.0), (0.5, 0.0), (0.5, -0.1)], 1),  # tie: the lowest number
        ([(1.0, 0.0), (2.0, 0.0)], 0),  # nothing beats the default
        ([(1.0, 0.1), (2.0, 0.2)], None),  # nothing feasible
    ],
)
def test_best_is_the_lowest_feasible_trial(trials: list[tuple[float, float]], expected: int | None) -> None:
    best = best_trial(study_of(trials), objective())
    assert (best.number if best is not None else None) == expected


def test_maximise_picks_the_highest_feasible_trial() -> None:
    study = study_of([(1.0, 0.0), (3.0, 0.0), (5.0, 1.0)], direction="maximize")
    assert best_trial(study, objective("maximize")).number == 1
