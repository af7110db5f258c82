"""A trial's gains → closed-loop runs of every case, in memory → the objective (and pruning)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from rafnn_cli.config import Case, load_case
from rafnn_cli.errors import InputError
from rafnn_cli.tuning.request import TuneRequest
from rafnn_cli.tuning.space import SearchSpace, load_search_space, robot_gain_set

if TYPE_CHECKING:
    import optuna
    import polars as pl

    from rafnn_cli.analysis.metrics import MetricsSettings
    from rafnn_cli.sim.specs import Run

CONSTRAINT_NAME = "torque_smoothness"  # ≤ 0: torque total variation no worse than the defaults
STEPS_PER_CASE = 100_000  # intermediate step of case i, segment k: i * STEPS_PER_CASE + k
SEGMENTS_PER_CASE = 4  # a pruned trial's run advances in quarters of the case's duration
PRUNE_AFTER = 0.5  # the pruner judges the running objective from this fraction of the run on (after the transient)
SIMULATION_SEED = 0  # every trial runs with the seed `rafnn simulate` uses by default
SMOOTHNESS_METRIC = "window.torque_total_variation"
Direction = Literal["minimize", "maximize"]


@dataclass(frozen=True)
class Score:
    """What one gain set scores on the cases: the objective (mean over cases) and smoothness."""

    objective: float
    torque_total_variation: float
    per_case: Mapping[str, float]
    tv_per_case: Mapping[str, float]


class Diverged(Exception):
    """A run of the trial diverged: ``case``, ``reason``, ``time`` [s]."""

    def __init__(self, case: str, reason: str, at: float | None) -> None:
        super().__init__(f"{case}: {reason} at t = {at} s")
        self.case = case
        self.reason = reason
        self.at = at


def _metrics_settings(case: Case) -> MetricsSettings:
    from rafnn_cli.analysis.comparison import metrics_settings

    return metrics_settings(case)


SCORED_PREFIXES = ("error_position_", "effort_")  # the columns the tracking and torque metrics read


def scoring_frame(run: Run) -> pl.DataFrame:
    """The run's frame (:func:`rafnn_cli.logs.channels.run_columns`) with only the columns metrics read.

    Only those channel fields are copied out of the run (not every column, then filtered).
    """
    import polars as pl

    from rafnn_cli.logs.channels import ARRAY_CHANNELS, channel_arrays, joint_columns

    columns = {"time": run.time}
    arrays = channel_arrays(run)
    for channel in ARRAY_CHANNELS:
        for field, values in zip(channel.fields, arrays[channel.topic], strict=True):
            if f"{field.column}_".startswith(SCORED_PREFIXES):
                columns.update(joint_columns(field.column, values))
    return pl.DataFrame(columns)


class Objective:
    """A trial's gains → the mean of the objective metric over the cases (in memory, no files)."""

    def __init__(self, request: TuneRequest, space: SearchSpace | None = None, cases: Sequence[Case] = ()) -> None:
        from rafnn_cli.analysis.metrics import metric_spec

        self.request = request
        self.space = space or load_search_space(
            request.space, request.space_base or robot_gain_set(request.controller, request.cases)
        )
        self.cases = tuple(cases) or tuple(load_case(name, request.overrides) for name in request.cases)
        self.settings = tuple(_metrics_settings(case) for case in self.cases)
        spec = metric_spec(request.objective)
        if spec.per_joint:
            raise InputError("--objective", f"{request.objective!r} is a per-joint list; name its vector metric")
        if request.multi_objective and request.objective == SMOOTHNESS_METRIC:
            raise InputError(
                "--objective", f"with --multi-objective the second objective is already {SMOOTHNESS_METRIC}"
            )
        self.direction: Direction = "minimize" if spec.lower_is_better else "maximize"
        from rafnn_cli.controllers import controller_class

        self._controller_class = controller_class(self.space.controller)  # looked up once, not per trial
        self.prune_after = PRUNE_AFTER
        try:
            self.default = self.score_gains(self.space.default_params, trial=None)
        except ValueError as error:  # e.g. a case too short for its metrics window
            raise InputError("--case", f"the default gains cannot be scored: {error}") from None
        self.torque_limits = dict(self.default.tv_per_case)  # "own": no rougher than the defaults
        if request.torque_limits:
            given = dict(request.torque_limits)
            missing = [case.name for case in self.cases if case.name not in given]
            if missing:
                raise InputError("--torque-limit", f"no shared torque limit for case {missing[0]!r}")
            self.torque_limits = {case.name: float(given[case.name]) for case in self.cases}

    @property
    def directions(self) -> list[Direction]:
        return [self.direction, "minimize"] if self.request.multi_objective else [self.direction]

    @property
    def prunes(self) -> bool:
        # Optuna reports intermediate values for one objective only
        return self.request.prune and not self.request.multi_objective

    def fingerprint(self) -> str:
        """A hash of what defines the objective: metric, cases (their whole specs), seed, segments."""
        document = {
            "objective": self.request.objective,
            "multi_objective": self.request.multi_objective,
            "constraint": None if self.request.multi_objective else SMOOTHNESS_METRIC,
            "torque_limits": sorted(self.request.torque_limits) or "own",
            "prune_after": self.prune_after,
            "cases": [[case.name, dataclasses.asdict(case.spec), dict(case.metrics)] for case in self.cases],
            "simulation_seed": SIMULATION_SEED,
            "segments": SEGMENTS_PER_CASE,
        }
        return hashlib.sha256(json.dumps(document, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def score_gains(self, params: Mapping[str, float], trial: optuna.Trial | None) -> Score:
        """Run every case with these gains; report intermediate values to ``trial`` (may prune)."""
        gain_set = self.space.gain_set(params)
        controller = self._controller_class.from_gains(gain_set.table, gain_set.source)
        values: dict[str, float] = {}
        variations: dict[str, float] = {}
        for index, (case, settings) in enumerate(zip(self.cases, self.settings, strict=True)):
            spec = case.spec
            kernel = controller.kernel(len(spec.joint_names), spec.control_period, SIMULATION_SEED)
            run = self._run_case(case, kernel, settings, trial, step_offset=index * STEPS_PER_CASE)
            values[case.name], variations[case.name] = self._score_run(run, settings)
        return Score(
            objective=sum(values.values()) / len(values),
            torque_total_variation=sum(variations.values()) / len(variations),
            per_case=values,
            tv_per_case=variations,
        )

    def _run_case(
        self, case: Case, kernel: Any, settings: MetricsSettings, trial: optuna.Trial | None, step_offset: int
    ) -> Run:
        import optuna

        from rafnn_cli.sim.loop import run_in_segments

        run = None
        judged = trial is not None and self.prunes
        segments = SEGMENTS_PER_CASE if judged else 1  # unjudged runs (the defaults) go in one piece
        segment = case.spec.duration / segments
        for step, partial in enumerate(run_in_segments(case.spec, kernel, SIMULATION_SEED, segment)):
            run = partial
            if not partial.completed:
                raise Diverged(case.name, partial.failure or "diverged", partial.failure_time)
            if judged and self.prune_after <= (step + 1) / segments < 1.0:
                assert trial is not None
                value = self._running_value(partial, settings)
                if value is not None:
                    trial.report(value, step_offset + step)
                    if trial.should_prune():
                        raise optuna.TrialPruned(
                            f"{case.name}: running objective {value:.6g} at t = {partial.time[-1]:.3f} s"
                        )
        assert run is not None
        return run

    def _running_value(self, run: Run, settings: MetricsSettings) -> float | None:
        from rafnn_cli.analysis.metrics import metric_value

        value = metric_value(scoring_frame(run), self.request.objective, settings)
        # None: the window (or the after-disturbance window) is not reached yet
        return value if value is not None and math.isfinite(value) else None

    def _score_run(self, run: Run, settings: MetricsSettings) -> tuple[float, float]:
        from rafnn_cli.analysis.metrics import compute_metrics, scalar

        names = list(dict.fromkeys([self.request.objective, SMOOTHNESS_METRIC]))
        metrics = compute_metrics(scoring_frame(run), settings, names)
        objective, smoothness = (scalar(metrics.get(name)) for name in (self.request.objective, SMOOTHNESS_METRIC))
        if objective is None or smoothness is None:  # a completed run that does not reach the window
            raise ValueError(f"unavailable: {'; '.join(metrics.unavailable.values())}")
        return objective, smoothness

    def constraint(self, score: Score) -> float:
        """≤ 0 when no case's torque total variation exceeds its limit (the defaults', or shared)."""
        return max(
            score.tv_per_case[name] / self.torque_limits[name] - 1.0 if self.torque_limits[name] > 0 else 0.0
            for name in score.tv_per_case
        )

    def suggest(self, trial: optuna.Trial) -> dict[str, float]:
        return {p.name: trial.suggest_float(p.name, p.low, p.high, log=p.log) for p in self.space.parameters}


def check_default_score(objective: Objective) -> None:
    """The defaults must give finite numbers, else there is nothing to compare against."""
    score = objective.default
    if not (math.isfinite(score.objective) and math.isfinite(score.torque_total_variation)):
        raise InputError(
            "--objective", f"the default gains give a non-finite {objective.request.objective} ({score.objective})"
        )
