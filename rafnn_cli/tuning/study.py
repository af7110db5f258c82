"""Creating or loading a study: fingerprints, sampler, pruner, the defaults as the first trial."""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

from rafnn_cli.errors import InputError
from rafnn_cli.tuning.objective import Objective
from rafnn_cli.tuning.request import TuneRequest
from rafnn_cli.tuning.space import SearchSpace
from rafnn_cli.tuning.storage import StorageSpec

if TYPE_CHECKING:
    import optuna


PRUNER_STARTUP_TRIALS = 10
CMA_SIGMA0 = 0.25  # CMA-ES's first step: a quarter of each range (ranges are mapped to [0, 1], log ones in log)
ATTR_SPACE = "rafnn.space_fingerprint"
ATTR_OBJECTIVE = "rafnn.objective_fingerprint"


def _quiet_optuna() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # The CMA-ES sampler reads the constraint through its ranking (constrained_cma_sampler)
    warnings.filterwarnings("ignore", message="Constraints have been set, but CmaEsSampler")


def check_existing_study(
    storage: optuna.storages.BaseStorage, spec: StorageSpec, name: str, space: SearchSpace, objective: Objective
) -> bool:
    """True if the study exists and was made with this space and objective; refuse a mismatch."""
    try:
        study_id = storage.get_study_id_from_name(name)
    except KeyError:
        return False
    attrs = storage.get_study_user_attrs(study_id)
    where = f"--study {name!r} in {spec.shown}"
    if ATTR_SPACE not in attrs:
        if storage.get_all_trials(study_id, deepcopy=False):
            raise InputError("--study", f"{where} exists and is not a rafnn tuning study")
        return True  # created by a run killed before it wrote its attributes: finished by prepare_study
    if attrs[ATTR_SPACE] != space.fingerprint():
        raise InputError(
            "--study",
            f"{where} was made with a different search space (fingerprint {attrs[ATTR_SPACE]}, "
            f"this space {space.fingerprint()} from {space.source}); use another --study",
        )
    if attrs.get(ATTR_OBJECTIVE) != objective.fingerprint():
        raise InputError(
            "--study",
            f"{where} was made with a different objective or case (fingerprint {attrs.get(ATTR_OBJECTIVE)}, "
            f"this one {objective.fingerprint()}); use another --study",
        )
    directions = [d.name.lower() for d in storage.get_study_directions(study_id)]
    if directions != objective.directions:
        raise InputError("--study", f"{where} optimises {directions}, this run {objective.directions}")
    return True


def make_sampler(objective: Objective, seed: int) -> optuna.samplers.BaseSampler:
    import optuna

    if objective.request.multi_objective:
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=20)
    return constrained_cma_sampler(objective.space.default_params, seed)


RERUN_OUTCOMES = ("abandoned", "interrupted")
"""Outcomes of a trial that never finished (its worker killed, or Ctrl-C): its parameters are
run again by a later trial (``rerun_of``), and it does not count in :func:`trial_index`."""


def trial_index(study: optuna.Study, number: int) -> int:
    """Trial ``number``'s place among the trials that count: the earlier trials, less those that
    never finished (:data:`RERUN_OUTCOMES`). An uninterrupted study and one killed and resumed
    give the same index to the trials that make up the same sequence."""
    return sum(
        1
        for t in study.get_trials(deepcopy=False)
        if t.number < number and t.user_attrs.get("outcome") not in RERUN_OUTCOMES
    )


def per_trial_seed(seed: int, index: int) -> int:
    """The sampler's seed for the trial at ``index`` (:func:`trial_index`) of a study seeded ``seed``."""
    import numpy as np

    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def constrained_cma_sampler(start: dict[str, float], seed: int) -> optuna.samplers.BaseSampler:
    """CMA-ES started at the defaults (``x0``), step ``CMA_SIGMA0`` of each range, that ranks
    infeasible trials after every feasible one (by their violation), as Deb's rule does, and
    that is seeded per trial.

    Optuna's CMA-ES ignores constraints; it reads the COMPLETE trials through ``_get_trials``
    (optuna 5.1), which is where the ranking goes. The trials themselves keep their true values.

    Optuna's CMA-ES draws each trial's seed from one random stream that starts again at ``seed``
    in every process, and adds the trial's number: a study stopped after k trials and resumed
    would sample other points than one run through. Here the stream is seeded again before each
    trial from ``seed`` and the trial's :func:`trial_index`, which also stands in for the trial's
    number, so a resumed study (a killed trial run again) samples exactly what an uninterrupted
    one does. The optimizer's state itself is kept in the trials (Optuna's own).
    """
    import copy

    import optuna
    from optuna.samplers._lazy_random_state import LazyRandomState
    from optuna.trial import TrialState

    class ConstrainedCmaEsSampler(optuna.samplers.CmaEsSampler):
        def sample_relative(
            self, study: optuna.Study, trial: optuna.trial.FrozenTrial, search_space: dict[str, Any]
        ) -> dict[str, Any]:
            index = trial_index(study, trial.number)
            self._cma_rng = LazyRandomState(per_trial_seed(seed, index))
            counted = copy.copy(trial)  # shallow: the number its seed is drawn with
            counted.number = index
            return super().sample_relative(study, counted, search_space)

        def sample_independent(
            self, study: optuna.Study, trial: optuna.trial.FrozenTrial, param_name: str, distribution: Any
        ) -> Any:
            index = trial_index(study, trial.number)
            self._independent_sampler = optuna.samplers.RandomSampler(seed=per_trial_seed(seed, index) ^ 1)
            return super().sample_independent(study, trial, param_name, distribution)

        def _get_trials(self, study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
            complete = [t for t in study._get_trials(deepcopy=False, use_cache=True) if t.state == TrialState.COMPLETE]
            feasible = [t.value for t in complete if _violation(t) == 0.0 and t.value is not None]
            worst = max(feasible, default=0.0) if study.direction.name == "MINIMIZE" else min(feasible, default=0.0)
            sign = 1.0 if study.direction.name == "MINIMIZE" else -1.0
            ranked = []
            for trial in complete:
                violation = _violation(trial)
                if violation > 0.0:
                    trial = copy.copy(trial)  # shallow: only the value CMA-ES reads changes
                    trial.value = worst + sign * (abs(worst) + 1.0) * (1.0 + violation)
                ranked.append(trial)
            return ranked

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # x0 / sigma0 are deprecated for optuna 6
        return ConstrainedCmaEsSampler(x0=dict(start), sigma0=CMA_SIGMA0, seed=seed, n_startup_trials=0)


def _violation(trial: optuna.trial.FrozenTrial) -> float:
    return max(0.0, *trial.constraints.values()) if trial.constraints else 0.0


def make_pruner() -> optuna.pruners.BasePruner:
    import optuna

    # Reports start after the transient (objective.PRUNE_AFTER), so no warm-up steps are needed.
    return optuna.pruners.MedianPruner(n_startup_trials=PRUNER_STARTUP_TRIALS, n_warmup_steps=0)


def load_study(storage: Any, request: TuneRequest, objective: Objective, seed: int) -> optuna.Study:
    import optuna

    return optuna.create_study(
        storage=storage,
        study_name=request.study_name,
        sampler=make_sampler(objective, seed),
        pruner=make_pruner() if objective.prunes else optuna.pruners.NopPruner(),
        directions=objective.directions,
        load_if_exists=True,
    )


def prepare_study(study: optuna.Study, space: SearchSpace, objective: Objective) -> None:
    """Mark a new study with the space and objective and enqueue the defaults (under the lock)."""
    if ATTR_SPACE in study.user_attrs:
        return
    study.set_user_attr("rafnn.controller", space.controller)
    study.set_user_attr("rafnn.space", space.source)
    study.set_user_attr("rafnn.objective", objective.request.objective)
    study.set_user_attr("rafnn.cases", [case.name for case in objective.cases])
    study.set_user_attr("rafnn.default_objective", objective.default.objective)
    study.set_user_attr("rafnn.default_torque_total_variation", objective.default.torque_total_variation)
    study.set_user_attr(ATTR_OBJECTIVE, objective.fingerprint())
    enqueue_defaults(study, space)
    study.set_user_attr(ATTR_SPACE, space.fingerprint())


def enqueue_defaults(study: optuna.Study, space: SearchSpace) -> None:
    study.enqueue_trial(space.default_params, user_attrs={"defaults": True})
