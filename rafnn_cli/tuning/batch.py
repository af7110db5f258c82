"""``--jobs N`` through the batch entry point: N trials' runs in one :func:`batch_headline` call.

When every case is in the sampled time model, nothing is pruned and the objective (and the
torque constraint's metric) are numbers the batch kernel reduces itself (``window.rms_error``,
``window.torque_total_variation``, …: :data:`BATCH_METRICS`), a batch of N reserved trials is
simulated in this process, in N threads over the nogil kernel of :mod:`rafnn_cli.sim.batch`, with
no frames and no worker processes. Anything else (the continuous model, ``--prune``, another
metric) goes through the worker processes, which run :meth:`Objective.score_gains`.

The batch's sums are the kernel's, so a trial's numbers agree with the frame path's to rounding
(relative 1e-12; tests/test_tuning_batch.py), not bit for bit; each configuration's numbers
depend on it alone, so ``--seed S --jobs N`` stays reproducible.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from rafnn_cli.tuning.objective import SIMULATION_SEED, SMOOTHNESS_METRIC, Diverged, Objective, Score

BATCH_METRICS = {
    "window.rms_error": "rms_error",
    "window.max_error": "max_error",
    "window.rms_torque": "rms_torque",
    "window.peak_torque": "peak_torque",
    "window.torque_total_variation": "torque_total_variation",
}
"""Objective metrics the batch kernel reduces itself → its summary column."""


def batch_unsupported(objective: Objective) -> str | None:
    """Why this objective's trials cannot go through the batch (None: they can)."""
    if objective.prunes:
        return "--prune reports the running objective per segment"
    if objective.request.objective not in BATCH_METRICS:
        return f"the batch does not reduce {objective.request.objective}"
    if any(case.spec.continuous for case in objective.cases):
        return "the batch kernel is the sampled loop's"
    return None


def score_batch(
    objective: Objective, points: Sequence[Mapping[str, float]], jobs: int
) -> list[Score | Diverged | ValueError]:
    """Every point's score on every case, simulated in one batch (``jobs`` threads).

    Per point: its :class:`Score`, or the :class:`Diverged` of its first case (in case order)
    that did not complete, or a ValueError for a run whose metric is not finite.
    """
    import math

    from rafnn_cli.analysis.batch_metrics import batch_headline
    from rafnn_cli.sim.batch import BatchConfig

    configs, settings = [], []
    for params in points:
        gain_set = objective.space.gain_set(params)
        controller = objective._controller_class.from_gains(gain_set.table, gain_set.source)
        for case, setting in zip(objective.cases, objective.settings, strict=True):
            spec = case.spec
            kernel = controller.kernel(len(spec.joint_names), spec.control_period, SIMULATION_SEED)
            configs.append(BatchConfig(spec, kernel, SIMULATION_SEED))
            settings.append(setting)
    runs = batch_headline(configs, settings, jobs=jobs, headline=False)
    metric, smoothness = BATCH_METRICS[objective.request.objective], BATCH_METRICS[SMOOTHNESS_METRIC]
    scores: list[Score | Diverged | ValueError] = []
    width = len(objective.cases)
    for index in range(len(points)):
        values: dict[str, float] = {}
        variations: dict[str, float] = {}
        outcome: Score | Diverged | ValueError | None = None
        for case, run in zip(objective.cases, runs[index * width : (index + 1) * width], strict=True):
            if run.failure is not None:
                outcome = Diverged(case.name, run.failure, run.failure_time)
                break
            values[case.name], variations[case.name] = run.summary[metric], run.summary[smoothness]
            if not (math.isfinite(values[case.name]) and math.isfinite(variations[case.name])):
                outcome = ValueError(f"{case.name}: non-finite {objective.request.objective} or {SMOOTHNESS_METRIC}")
                break
        scores.append(
            outcome
            or Score(
                objective=sum(values.values()) / len(values),
                torque_total_variation=sum(variations.values()) / len(variations),
                per_case=values,
                tv_per_case=variations,
            )
        )
    return scores
