"""The paper's qualitative claims as checks on headline metrics, with the deciding numbers.

On the nominal plant (:func:`check_claims`): ``results[(case, controller)]`` → headline metrics
(``metrics.headline``) and a :class:`ClaimSettings` give one :class:`ClaimResult` per claim. A
claim holds, fails (a finding, reported as such), ties (a difference within the claim's
resolution decides it) or is not evaluated (data missing), never an exception for missing data.

Over a paired population of plants (:func:`check_population_claims`): ``population[(case,
controller)]`` → one metrics mapping per plant (plant i the same for every controller) give one
:class:`PopulationClaim` per claim, judged by the statistics of :mod:`rafnn_cli.analysis.paired`.
The definitions are fixed in advance (docs/metrics.md); they are not tuned to pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from rafnn_cli.analysis import paired
from rafnn_cli.analysis.metrics import metric_spec
from rafnn_cli.analysis.paired import PairedComparison, Proportion, Resolution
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
    amplitude_metric:             claim 3's paired part: the subject's value below the victim's on
                                  the disturbance case (None: no paired part).
    *_resolution:                 the difference within which a pair ties (docs/metrics.md).
    """

    slightly_affected_max_ratio: float = CLAIMS_DEFAULTS.slightly_affected_max_ratio
    seriously_affected_min_ratio: float = CLAIMS_DEFAULTS.seriously_affected_min_ratio
    subject: str = "rafnn"
    rivals: tuple[str, ...] = ("nn", "pid")
    victim: str = "pid"
    cases: tuple[str, ...] = ("simulation", "payload", "disturbance")
    disturbance_case: str = "disturbance"
    convergence_metric: str = "convergence_time"
    smoothness_metric: str = "window.excess_torque_variation"
    disturbance_metric: str = "ratio.rms_error"
    disturbance_reference_case: str | None = None
    reference_metric: str = "window.rms_error"
    amplitude_metric: str | None = "disturbance.error_amplitude"
    convergence_resolution: Resolution = paired.CONVERGENCE_RESOLUTION
    smoothness_resolution: Resolution = paired.RELATIVE_RESOLUTION
    amplitude_resolution: Resolution = paired.RELATIVE_RESOLUTION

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
        if self.amplitude_metric is not None and metric_spec(self.amplitude_metric).per_joint:
            raise InputError("ClaimSettings.amplitude_metric", "must name a scalar (joint-vector) metric")
        if not self.rivals:
            raise InputError("ClaimSettings.rivals", "needs at least one controller")


class Evidence(NamedTuple):
    """The numbers one case contributes to a claim: ``values`` by controller (or by label)."""

    case: str
    metric: str
    values: dict[str, float]


@dataclass(frozen=True)
class ClaimResult:
    """One claim: ``holds`` True / False, or None when it ties (``tie``: a difference within the
    resolution decides it) or could not be evaluated (see ``detail``)."""

    name: str
    statement: str
    holds: bool | None
    evidence: list[Evidence] = field(default_factory=list)
    detail: str = ""
    tie: bool = False

    @property
    def status(self) -> str:
        if self.holds is None and self.tie:
            return paired.TIE
        return {True: "holds", False: "fails", None: "not evaluated"}[self.holds]


def _lookup(results: Results, case: str, controller: str, metric: str) -> float | str:
    """The value, or the reason it is missing."""
    record = results.get((case, controller))
    if record is None:
        return f"no run of {controller} on {case}"
    if metric not in record:
        return f"{controller} on {case} has no {metric}"
    return float(record[metric])


def _verdict(failures: list[str], missing: list[str], ties: Sequence[str] = ()) -> tuple[bool | None, str]:
    """Fails if any evaluated case fails; else not evaluated if anything is missing; else a tie
    (None, the ties named) if any pair is within the resolution; else holds."""
    parts = failures + [f"not evaluated: {reason}" for reason in missing] + [f"tie: {t}" for t in ties]
    if failures:
        return False, "; ".join(parts)
    if missing or ties:
        return None, "; ".join(parts)
    return True, ""


def _beats_rivals_everywhere(
    results: Results,
    settings: ClaimSettings,
    name: str,
    statement: str,
    metric: str,
    wording: str,
    resolution: Resolution,
) -> ClaimResult:
    evidence: list[Evidence] = []
    failures: list[str] = []
    missing: list[str] = []
    ties: list[str] = []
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
            if rival not in values:
                continue
            sign = paired.paired_sign(values[settings.subject], values[rival], resolution)
            pair = f"{settings.subject} {metric} = {values[settings.subject]:.6g}"
            if sign < 0:
                failures.append(f"{case}: {pair} is not {wording} {rival}'s {values[rival]:.6g}")
            elif sign == 0:
                ties.append(f"{case}: {pair} and {rival}'s {values[rival]:.6g} are within {resolution.text()}")
    holds, detail = _verdict(failures, missing, ties)
    if holds:
        detail = f"{settings.subject} has the lower {metric} on every case, each by more than {resolution.text()}"
    return ClaimResult(name, statement, holds, evidence, detail, tie=holds is None and bool(ties) and not missing)


def convergence_claim(results: Results, settings: ClaimSettings) -> ClaimResult:
    """Claim 1: on every case the subject converges faster than every rival."""
    rivals = " and ".join(settings.rivals)
    statement = (
        f"On every case ({', '.join(settings.cases)}), {settings.subject} converges faster than {rivals}: "
        f"lower {settings.convergence_metric} (a run that never converges, NaN, is slower than any that does; "
        f"a difference within {settings.convergence_resolution.text()} s is a tie)."
    )
    return _beats_rivals_everywhere(
        results,
        settings,
        "faster_convergence",
        statement,
        settings.convergence_metric,
        "below",
        settings.convergence_resolution,
    )


def smoothness_claim(results: Results, settings: ClaimSettings) -> ClaimResult:
    """Claim 2: on every case the subject's torque is smoother (lower smoothness metric)."""
    rivals = " and ".join(settings.rivals)
    statement = (
        f"On every case ({', '.join(settings.cases)}), {settings.subject}'s torque is smoother than {rivals}'s: "
        f"lower {settings.smoothness_metric} (a difference within {settings.smoothness_resolution.text()} is a tie)."
    )
    return _beats_rivals_everywhere(
        results,
        settings,
        "smoother_torque",
        statement,
        settings.smoothness_metric,
        "below",
        settings.smoothness_resolution,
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
    evidence = [Evidence(settings.disturbance_case, measure, values)]
    ties: list[str] = []
    if settings.amplitude_metric is not None:  # the paired part: the subject's amplitude below the victim's
        statement = (
            statement[:-1] + f"; and {settings.subject}'s {settings.amplitude_metric} is below {settings.victim}'s."
        )
        metric, case = settings.amplitude_metric, settings.disturbance_case
        amplitudes: dict[str, float] = {}
        for controller in (settings.subject, settings.victim):
            value = _lookup(results, case, controller, metric)
            if isinstance(value, str):
                missing.append(value)
            else:
                amplitudes[controller] = value
        if len(amplitudes) == 2:
            subject, victim = amplitudes[settings.subject], amplitudes[settings.victim]
            sign = paired.paired_sign(subject, victim, settings.amplitude_resolution)
            pair = f"{settings.subject} {metric} = {subject:.6g}"
            if sign < 0:
                failures.append(f"{pair} is not below {settings.victim}'s {victim:.6g}")
            elif sign == 0:
                ties.append(
                    f"{pair} and {settings.victim}'s {victim:.6g} are within {settings.amplitude_resolution.text()}"
                )
        evidence.append(Evidence(case, metric, amplitudes))
    holds, detail = _verdict(failures, missing, ties)
    if holds:
        detail = (
            f"{settings.subject} ratio {values[settings.subject]:.6g}, {settings.victim} ratio "
            f"{values[settings.victim]:.6g}"
        )
    tie = holds is None and bool(ties) and not missing
    return ClaimResult("disturbance_rejection", statement, holds, evidence, detail, tie=tie)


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


# --------------------------------------------------------------------------- over a population of plants

Population = Mapping[tuple[str, str], Sequence[Mapping[str, float]]]
"""(case, controller) → one metrics mapping per plant, plant i the same for every controller. A
run that stopped early has NaN (or +∞) for every metric: it loses every comparison it is in."""

NOT_EVALUATED = "not evaluated"


@dataclass(frozen=True)
class PopulationClaim:
    """One claim over the plants: its verdict (holds / fails / tie / not evaluated), the paired
    comparisons that decide it (per case × rival, Holm-adjusted over the claim), the same with the
    cases pooled (per rival, stratified by case; shown, not deciding) and claim 3's threshold parts."""

    name: str
    statement: str
    verdict: str
    comparisons: list[PairedComparison] = field(default_factory=list)
    pooled: list[PairedComparison] = field(default_factory=list)
    proportions: list[Proportion] = field(default_factory=list)
    detail: str = ""


def _plant_values(population: Population, case: str, controller: str, metric: str) -> list[float] | str:
    """The metric of every plant (NaN where a stopped run has none), or why it is missing."""
    runs = population.get((case, controller))
    if runs is None:
        return f"no population of {controller} on {case}"
    if runs and all(metric not in run for run in runs):
        return f"{controller} on {case} has no {metric}"
    return [float(run.get(metric, math.nan)) for run in runs]


def _paired_claim(
    population: Population,
    settings: ClaimSettings,
    name: str,
    statement: str,
    metric: str,
    resolution: Resolution,
    seed: int,
) -> PopulationClaim:
    comparisons: list[PairedComparison] = []
    pooled: list[PairedComparison] = []
    missing: list[str] = []
    for rival in settings.rivals:
        pooled_subject: list[float] = []
        pooled_rival: list[float] = []
        strata: list[str] = []
        for case in settings.cases:
            subject = _plant_values(population, case, settings.subject, metric)
            other = _plant_values(population, case, rival, metric)
            if isinstance(subject, str) or isinstance(other, str):
                missing += [reason for reason in (subject, other) if isinstance(reason, str)]
                continue
            if len(subject) != len(other):
                missing.append(f"{case}: {len(subject)} plants of {settings.subject}, {len(other)} of {rival}")
                continue
            label = f"{case}: {settings.subject} vs {rival}"
            comparisons.append(paired.compare_paired(label, subject, other, resolution, seed=seed))
            pooled_subject += subject
            pooled_rival += other
            strata += [case] * len(subject)
        if pooled_subject:
            label = f"pooled: {settings.subject} vs {rival}"
            pooled.append(
                paired.compare_paired(label, pooled_subject, pooled_rival, resolution, seed=seed, strata=strata)
            )
    if missing:
        return PopulationClaim(
            name, statement, NOT_EVALUATED, comparisons, pooled, [], "; ".join(dict.fromkeys(missing))
        )
    verdict, adjusted = paired.claim_verdict(comparisons)
    detail = "; ".join(f"{c.label} {c.text()}" for c in adjusted)
    return PopulationClaim(name, statement, verdict, adjusted, pooled, [], detail)


def _plant_ratios(population: Population, settings: ClaimSettings, controller: str) -> list[float] | str:
    """Claim 3's ratio per plant (+∞ where a run stopped: it is affected without bound)."""
    case = settings.disturbance_case
    if settings.disturbance_reference_case is None:
        values = _plant_values(population, case, controller, settings.disturbance_metric)
        return values if isinstance(values, str) else [math.inf if math.isnan(v) else v for v in values]
    disturbed = _plant_values(population, case, controller, settings.reference_metric)
    undisturbed = _plant_values(population, settings.disturbance_reference_case, controller, settings.reference_metric)
    if isinstance(disturbed, str):
        return disturbed
    if isinstance(undisturbed, str):
        return undisturbed
    if len(disturbed) != len(undisturbed):
        return f"{controller}: {len(disturbed)} plants on {case}, {len(undisturbed)} on the reference case"
    ratios = []
    for after, before in zip(disturbed, undisturbed, strict=True):
        if math.isnan(after) or math.isnan(before):
            ratios.append(math.inf)
        elif before == 0:
            ratios.append(1.0 if after == 0 else math.inf)
        else:
            ratios.append(after / before)
    return ratios


def _population_disturbance_claim(population: Population, settings: ClaimSettings, seed: int) -> PopulationClaim:
    nominal = disturbance_claim({}, settings)  # the statement only
    slight, serious = settings.slightly_affected_max_ratio, settings.seriously_affected_min_ratio
    proportions: list[Proportion] = []
    comparisons: list[PairedComparison] = []
    missing: list[str] = []
    parts = (
        (settings.subject, lambda ratio: ratio <= slight, f"{settings.subject} ratio ≤ {slight:g}"),
        (settings.victim, lambda ratio: ratio >= serious, f"{settings.victim} ratio ≥ {serious:g}"),
    )
    for controller, within_bound, label in parts:
        ratios = _plant_ratios(population, settings, controller)
        if isinstance(ratios, str):
            missing.append(ratios)
        else:
            proportions.append(paired.proportion(label, [within_bound(r) for r in ratios]))
    if settings.amplitude_metric is not None:
        case, metric = settings.disturbance_case, settings.amplitude_metric
        subject = _plant_values(population, case, settings.subject, metric)
        victim = _plant_values(population, case, settings.victim, metric)
        if isinstance(subject, str) or isinstance(victim, str):
            missing += [reason for reason in (subject, victim) if isinstance(reason, str)]
        elif len(subject) != len(victim):
            missing.append(f"{case}: {len(subject)} plants of {settings.subject}, {len(victim)} of {settings.victim}")
        else:
            label = f"{case}: {settings.subject} vs {settings.victim} {metric}"
            comparisons.append(paired.compare_paired(label, subject, victim, settings.amplitude_resolution, seed=seed))
    if missing:
        detail = "; ".join(dict.fromkeys(missing))
        return PopulationClaim(nominal.name, nominal.statement, NOT_EVALUATED, comparisons, [], proportions, detail)
    adjusted = paired.with_holm(comparisons)
    verdict = paired.combine([p.verdict for p in proportions] + [c.verdict for c in adjusted])
    detail = "; ".join([f"{p.label}: {p.text()}" for p in proportions] + [f"{c.label} {c.text()}" for c in adjusted])
    return PopulationClaim(nominal.name, nominal.statement, verdict, adjusted, [], proportions, detail)


def check_population_claims(
    population: Population, settings: ClaimSettings | None = None, *, seed: int
) -> list[PopulationClaim]:
    """All three claims over the plants of ``population`` (bootstrap seeded from ``seed``)."""
    settings = settings if settings is not None else ClaimSettings()
    statements = {claim.name: claim.statement for claim in check_claims({}, settings)}
    return [
        _paired_claim(
            population,
            settings,
            "faster_convergence",
            statements["faster_convergence"],
            settings.convergence_metric,
            settings.convergence_resolution,
            seed,
        ),
        _paired_claim(
            population,
            settings,
            "smoother_torque",
            statements["smoother_torque"],
            settings.smoothness_metric,
            settings.smoothness_resolution,
            seed,
        ),
        _population_disturbance_claim(population, settings, seed),
    ]
