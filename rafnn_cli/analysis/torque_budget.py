"""The equal budget of ``rafnn tune --controller all``: a torque-smoothness limit no controller defines.

On each case, a tuned gain set's ``window.torque_total_variation`` may be at most
:data:`BUDGET_FACTOR` × that of τ*, the torque a perfect tracker needs on the case's nominal
plant, averaged over each log period as the logged τ is (docs/metrics.md, "The equal budget").
τ* comes from the case alone (reference, plant, external torques), so the limit is the same
for every controller and no controller's own roughness sets it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from rafnn_cli.analysis.metrics import MetricsSettings
    from rafnn_cli.config import Case

BUDGET_FACTOR = 1.5
"""The budget's multiple of TV(τ*) (docs/metrics.md, "The equal budget")."""
BUDGET_METRIC = "window.torque_total_variation"
SOURCE = "TV(τ*) on the nominal plant"


@dataclass(frozen=True)
class CaseBudget:
    """One case's limit: ``factor`` × TV(τ*) [N m/s]."""

    case: str
    ideal_variation: float  # window.torque_total_variation of τ* [N m/s]
    factor: float = BUDGET_FACTOR

    @property
    def limit(self) -> float:
        return self.factor * self.ideal_variation

    def text(self) -> str:
        """``budget 1.5 × TV(τ*) = 1 234 N m/s on simulation``."""
        return f"budget {self.factor:g} × TV(τ*) = {grouped(self.limit)} N m/s on {self.case}"

    def as_json(self) -> dict[str, float | str]:
        return {
            "case": self.case,
            "ideal_torque_total_variation": self.ideal_variation,
            "factor": self.factor,
            "limit": self.limit,
            "source": f"{self.factor:g} × {SOURCE}",
        }


def grouped(value: float) -> str:
    """A number of N m/s with thin groups of three digits: ``1 234``, ``11 064``."""
    return f"{value:,.0f}".replace(",", " ")


def budget_from_ideal_torque(
    case_name: str, time: np.ndarray, ideal: np.ndarray, settings: MetricsSettings, factor: float = BUDGET_FACTOR
) -> CaseBudget:
    """The budget of a case from its τ* samples (``time`` [s], ``ideal`` (samples, joints) [N m]):
    ``factor`` × ``window.torque_total_variation`` of τ*, by the same metric code as a run's."""
    import numpy as np

    from rafnn_cli.analysis.metrics import compute_metrics, metrics_frame, scalar

    frame = metrics_frame(time, np.zeros_like(ideal), ideal)
    value = scalar(compute_metrics(frame, settings, [BUDGET_METRIC]).get(BUDGET_METRIC))
    if value is None:
        raise ValueError(f"{case_name}: τ* does not reach the metrics window")
    return CaseBudget(case_name, float(value), factor)


def case_budget(case: Case, factor: float = BUDGET_FACTOR) -> CaseBudget:
    """The budget of ``case``: τ* on its nominal plant over the case's log instants."""
    from rafnn_cli.analysis.comparison import metrics_settings

    time, ideal = nominal_ideal_torque(case)
    return budget_from_ideal_torque(case.name, time, ideal, metrics_settings(case), factor)


def torque_budgets(cases: Sequence[Case], factor: float = BUDGET_FACTOR) -> dict[str, CaseBudget]:
    """Every case's budget, by case name."""
    return {case.name: case_budget(case, factor) for case in cases}


def limits(budgets: Mapping[str, CaseBudget]) -> tuple[tuple[str, float], ...]:
    """The (case, limit) pairs of a tuning request's torque constraint."""
    return tuple((name, budget.limit) for name, budget in budgets.items())


def nominal_ideal_torque(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """τ* of ``case`` on its nominal plant (the case's own spec, no perturbation drawn): the log
    instants [s] and τ* averaged over each log period (samples, joints) [N m]."""
    from rafnn_cli.sim.ideal_torque import ideal_torque

    spec = case.spec
    return spec.sample_times(0, spec.n_samples), ideal_torque(spec)
