"""The paper's qualitative claims as checks on headline metrics, with the deciding numbers.

Input: ``results[(case, controller)]`` → headline metrics (``metrics.headline``) and a
:class:`ClaimSettings`. Output: one :class:`ClaimResult` per claim. A claim holds, fails (a
finding, reported as such), or is not evaluated (data missing), never an exception for missing
data. The definitions are fixed in advance (docs/metrics.md); they are not tuned to pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from rafnn_cli.analysis.metrics import metric_spec
from rafnn_cli.case_tables import CLAIMS_DEFAULTS
from rafnn_cli.errors import InputError

Results = Mapping[tuple[str, str], Mapping[str, float]]
"""(case, controller) → metric name → value."""


@dataclass(frozen=True)
class ClaimSettings:
    """The numbers and names that decide the claims (the ratios come from the case file).

    slightly_affected_max_ratio:  the subject is "slightly affected" if its disturbance ratio ≤ this.
    seriously_affected_min_ratio: the victim is "seriously affected" if its disturbance ratio ≥ this.
    subject / rivals:             the controller the claims are about, and those it must beat.
    victim:                       the controller claimed to be seriously affected by the disturbance.
    cases:                        the cases of claims 1 and 2 ("every case").
    disturbance_case:             the case of claim 3.
    convergence_metric / smoothness_metric / disturbance_metric: the metric each claim compares.
    disturbance_reference_case:   None: claim 3 uses ``disturbance_metric`` (after/before the onset
                                  within the disturbance run). A case name (e.g. "simulation"):
                                  the ratio is instead ``reference_metric`` of the disturbance case
                                  over the same metric of that undisturbed case, per controller.
    """

    slightly_affected_max_ratio: float = CLAIMS_DEFAULTS.slightly_affected_max_ratio
    seriously_affected_min_ratio: float = CLAIMS_DEFAULTS.seriously_affected_min_ratio
    subject: str = "rafnn"
    rivals: tuple[str, ...] = ("nn", "pid")
    victim: str = "pid"
    cases: tuple[str, ...] = ("simulation", "payload", "disturbance")
    disturbance_case: str = "disturbance"
    convergence_metric: str = "convergence_time"
    smoothness_metric: str = "window.torque_total_variation"
    disturbance_metric: str = "ratio.rms_error"
    disturbance_reference_case: str | None = None
    reference_metric: str = "window.rms_error"

    def __post_init__(self) -> None:
        for name in ("slightly_affected_max_ratio", "seriously_affected_min_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 1):
                raise InputError(f"ClaimSettings.{name}", f"must be a finite number ≥ 1, got {value!r}")
        if self.slightly_affected_max_ratio >= self.seriously_affected_min_ratio:
            raise InputError(
                "ClaimSettings.slightly_affected_max_ratio",
                f"{self.slightly_affected_max_ratio:g} must be below seriously_affected_min_ratio "
                f"{self.seriously_affected_min_ratio:g}",
            )
        for name in ("convergence_metric", "smoothness_metric", "disturbance_metric", "reference_metric"):
            if metric_spec(getattr(self, name)).per_joint:
                raise InputError(f"ClaimSettings.{name}", "must name a scalar (joint-vector) metric")
        if not self.rivals:
            raise InputError("ClaimSettings.rivals", "needs at least one controller")


class Evidence(NamedTuple):
    """The numbers one case contributes to a claim: ``values`` by controller (or by label)."""

    case: str
    metric: str
    values: dict[str, float]


@dataclass(frozen=True)
class ClaimResult:
    """One claim: ``holds`` True / False, or None when it could not be evaluated (see ``detail``)."""

    name: str
    statement: str
    holds: bool | None
    evidence: list[Evidence] = field(default_factory=list)
    detail: str = ""

    @property
    def status(self) -> str:
        return {True: "holds", False: "fails", None: "not evaluated"}[self.holds]


def _lookup(results: Results, case: str, controller: str, metric: str) -> float | str:
    """The value, or the reason it is missing."""
    record = results.get((case, controller))
    if record is None:
        return f"no run of {controller} on {case}"
    if metric not in record:
        return f"{controller} on {case} has no {metric}"
    return float(record[metric])


def _faster_or_lower(subject: float, rival: float) -> bool:
    """subject < rival, where NaN means "never" (convergence) and is worse than any number."""
    if math.isnan(subject):
        return False
    return math.isnan(rival) or subject < rival


def _verdict(failures: list[str], missing: list[str]) -> tuple[bool | None, str]:
    """Fails if any evaluated case fails; else not evaluated if anything is missing; else holds."""
    parts = failures + [f"not evaluated: {reason}" for reason in missing]
    if failures:
        return False, "; ".join(parts)
    if missing:
        return None, "; ".join(parts)
    return True, ""


def _beats_rivals_everywhere(
    results: Results, settings: ClaimSettings, name: str, statement: str, metric: str, wording: str
) -> ClaimResult:
    evidence: list[Evidence] = []
    failures: list[str] = []
    missing: list[str] = []
    for case in settings.cases:
        values: dict[str, float] = {}
        for controller in (settings.subject, *settings.rivals):
            value = _lookup(results, case, controller, metric)
            if isinstance(value, str):
                missing.append(value)
            else:
                values[controller] = value
        if values:
            evidence.append(Evidence(case, metric, values))
        if settings.subject not in values:
            continue
        for rival in settings.rivals:
            if rival in values and not _faster_or_lower(values[settings.subject], values[rival]):
                failures.append(
                    f"{case}: {settings.subject} {metric} = {values[settings.subject]:.6g} is not {wording} "
                    f"{rival}'s {values[rival]:.6g}"
                )
    holds, detail = _verdict(failures, missing)
    if holds:
        detail = f"{settings.subject} has the lower {metric} on every case"
    return ClaimResult(name, statement, holds, evidence, detail)


def convergence_claim(results: Results, settings: ClaimSettings) -> ClaimResult:
    """Claim 1: on every case the subject converges faster than every rival."""
    rivals = " and ".join(settings.rivals)
    statement = (
        f"On every case ({', '.join(settings.cases)}), {settings.subject} converges faster than {rivals}: "
        f"lower {settings.convergence_metric} (a run that never converges, NaN, is slower than any that does)."
    )
    return _beats_rivals_everywhere(
        results, settings, "faster_convergence", statement, settings.convergence_metric, "below"
    )


def smoothness_claim(results: Results, settings: ClaimSettings) -> ClaimResult:
    """Claim 2: on every case the subject's torque is smoother (lower smoothness metric)."""
    rivals = " and ".join(settings.rivals)
    statement = (
        f"On every case ({', '.join(settings.cases)}), {settings.subject}'s torque is smoother than {rivals}'s: "
        f"lower {settings.smoothness_metric}."
    )
    return _beats_rivals_everywhere(
        results, settings, "smoother_torque", statement, settings.smoothness_metric, "below"
    )


def _disturbance_ratio(results: Results, settings: ClaimSettings, controller: str) -> float | str:
    case = settings.disturbance_case
    if settings.disturbance_reference_case is None:
        return _lookup(results, case, controller, settings.disturbance_metric)
    disturbed = _lookup(results, case, controller, settings.reference_metric)
    undisturbed = _lookup(results, settings.disturbance_reference_case, controller, settings.reference_metric)
    if isinstance(disturbed, str):
        return disturbed
    if isinstance(undisturbed, str):
        return undisturbed
    if undisturbed == 0:
        return 1.0 if disturbed == 0 else math.inf
    return disturbed / undisturbed


def disturbance_claim(results: Results, settings: ClaimSettings) -> ClaimResult:
    """Claim 3: the subject is slightly affected by the disturbance, the victim seriously."""
    slight, serious = settings.slightly_affected_max_ratio, settings.seriously_affected_min_ratio
    if settings.disturbance_reference_case is None:
        measure = f"{settings.disturbance_metric} on {settings.disturbance_case}"
    else:
        measure = (
            f"{settings.reference_metric} on {settings.disturbance_case} / {settings.reference_metric} on "
            f"{settings.disturbance_reference_case}"
        )
    statement = (
        f"Under the injected disturbance {settings.subject} is slightly affected (ratio ≤ {slight:g}) while "
        f"{settings.victim} is seriously affected (ratio ≥ {serious:g}); ratio = {measure}."
    )
    values: dict[str, float] = {}
    failures: list[str] = []
    missing: list[str] = []
    checks = (
        (settings.subject, lambda ratio: ratio <= slight, f"above the 'slightly' bound {slight:g}"),
        (settings.victim, lambda ratio: ratio >= serious, f"below the 'seriously' bound {serious:g}"),
    )
    for controller, within_bound, wording in checks:
        ratio = _disturbance_ratio(results, settings, controller)
        if isinstance(ratio, str):
            missing.append(ratio)
        elif math.isnan(ratio):
            missing.append(f"{controller}'s ratio is undefined (NaN)")
        else:
            values[controller] = ratio
            if not within_bound(ratio):
                failures.append(f"{controller}'s ratio {ratio:.6g} is {wording}")
    values["slightly_affected_max_ratio"] = slight
    values["seriously_affected_min_ratio"] = serious
    holds, detail = _verdict(failures, missing)
    if holds:
        detail = (
            f"{settings.subject} ratio {values[settings.subject]:.6g}, {settings.victim} ratio "
            f"{values[settings.victim]:.6g}"
        )
    evidence = [Evidence(settings.disturbance_case, measure, values)]
    return ClaimResult("disturbance_rejection", statement, holds, evidence, detail)


def check_claims(results: Results, settings: ClaimSettings | None = None) -> list[ClaimResult]:
    """All three claims, in the paper's order."""
    settings = settings if settings is not None else ClaimSettings()
    return [
        convergence_claim(results, settings),
        smoothness_claim(results, settings),
        disturbance_claim(results, settings),
    ]


def claims_hold(claims: Sequence[ClaimResult]) -> bool:
    """True when every claim was evaluated and holds (what a claims gate checks)."""
    return all(claim.holds is True for claim in claims)
