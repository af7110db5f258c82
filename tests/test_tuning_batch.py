"""rafnn tune --jobs N through the batch entry point (sim/batch.py): the same scores as the
one-trial-at-a-time path, the same failures, exact counts, and where the batch is not used."""

from __future__ import annotations

import json
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState
from typer.testing import CliRunner

from rafnn_cli.cli import app
from rafnn_cli.tuning import Diverged, StorageSpec, TuneRequest, open_storage, validate
from rafnn_cli.tuning.batch import batch_unsupported, score_batch

QUICK = ("case.duration=2",)
runner = CliRunner()


def points(space: object, factors: list[float]) -> list[dict[str, float]]:
    """The defaults with every parameter times each factor (clipped to its range)."""
    chosen = []
    for factor in factors:
        chosen.append(
            {p.name: min(max(p.default * factor, p.low), p.high) for p in space.parameters}  # type: ignore[attr-defined]
        )
    return chosen


@pytest.mark.parametrize("controller", ["rafnn", "nn", "pid"])
def test_batch_scores_equal_the_single_trial_path(controller: str) -> None:
    """Every case's objective and torque variation, and a diverged point's case and reason."""
    objective = validate(
        TuneRequest(controller=controller, space=controller, cases=("payload", "disturbance"), overrides=QUICK)
    )
    chosen = points(objective.space, [1.0, 0.7, 1.3, 3.0])
    batched = score_batch(objective, chosen, jobs=2)
    for params, got in zip(chosen, batched, strict=True):
        try:
            expected = objective.score_gains(params, trial=None)
        except Diverged as diverged:
            assert isinstance(got, Diverged)
            assert (got.case, got.reason) == (diverged.case, diverged.reason)
            continue
        assert not isinstance(got, Exception), got
        assert got.per_case == pytest.approx(expected.per_case, rel=1e-12)
        assert got.tv_per_case == pytest.approx(expected.tv_per_case, rel=1e-12)
        assert got.objective == pytest.approx(expected.objective, rel=1e-12)
        assert got.torque_total_variation == pytest.approx(expected.torque_total_variation, rel=1e-12)


def test_a_diverging_point_is_reported_as_diverged() -> None:
    objective = validate(TuneRequest(controller="pid", space="pid", cases=("simulation", "payload"), overrides=QUICK))
    low_damping = {**objective.space.default_params, **{f"K_d{joint}": 0.4 for joint in (1, 2, 3)}}
    with pytest.raises(Diverged) as single:
        objective.score_gains(low_damping, trial=None)
    (got,) = score_batch(objective, [low_damping], jobs=1)
    assert isinstance(got, Diverged) and "tracking error" in got.reason
    assert (got.case, got.reason) == (single.value.case, single.value.reason)


def test_what_the_batch_cannot_run_goes_to_the_worker_processes() -> None:
    def reason(*extra: str, **fields: object) -> str | None:
        request = TuneRequest(controller="pid", space="pid", cases=("payload",), overrides=(*QUICK, *extra), **fields)  # type: ignore[arg-type]
        return batch_unsupported(validate(request))

    assert reason() is None
    assert reason(prune=True) is not None
    assert reason(objective="window.iae") is not None
    assert reason('case.control_rate="continuous"') is not None


def test_jobs_through_the_batch_hold_exact_counts_and_record_how(tmp_path: Path) -> None:
    result = runner.invoke(
        app,
        ["tune", "--controller", "pid", "--trials", "9", "--jobs", "4", "--set", QUICK[0], "--out", str(tmp_path)],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "pid" / "summary.json").read_text())
    assert "sim/batch.py" in summary["evaluation"]
    study = optuna.load_study(study_name="pid-payload", storage=open_storage(StorageSpec.parse(None, tmp_path)))
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(complete) == 9 and complete[0].user_attrs["defaults"] is True
    # each complete trial's recorded value is its own gains' score (one trial at a time)
    objective = validate(TuneRequest(controller="pid", space="pid", cases=("payload",), overrides=QUICK))
    for trial in complete[:4]:
        assert trial.value == pytest.approx(objective.score_gains(trial.params, None).objective, rel=1e-12)
