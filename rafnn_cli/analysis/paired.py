"""Statistics of a paired population of plants: summaries, paired comparisons, verdicts.

Pure numbers in, numbers out (numpy and scipy only; no runs, files or printing). The rules are
those fixed in docs/metrics.md, "Verdicts over populations (fixed before the numbers)":

- a metric over the plants: its mean with a 95 % Student-t interval of the mean and the
  2.5–97.5 % percentile interval over plants (:func:`summarize`);
- a paired comparison of a subject against one rival: d_i = rival_i − subject_i (positive: the
  subject is better, lower is better), d_i = 0 within the :class:`Resolution`; wins, ties and
  losses; the win rate P(better) + ½ P(tie) with a 95 % percentile bootstrap interval (resampled
  over plants, within each stratum); the Wilcoxon signed-rank test (two-sided, ``zsplit``);
  the verdict holds / fails / tie (:func:`compare_paired`);
- a claim's comparisons judged together at a Holm-adjusted level (:func:`claim_verdict`);
- a proportion of plants with its 95 % Wilson interval (:func:`proportion`).

A stopped run's value is given as +∞ (NaN for a convergence time, "never", is read as +∞ too):
it loses against every finite value, and two of them tie.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
ALPHA = 0.05
BOOTSTRAP_RESAMPLES = 2000
HOLDS, FAILS, TIE = "holds", "fails", "tie"
ROUNDING = 1e-12
"""Relative slack on a resolution's edge, so 1.05 − 1.00 (0.0500…04 in binary) is within 0.05."""


@dataclass(frozen=True)
class Summary:
    """One metric over the plants (finite values only; ``count`` of them, ``stopped`` not)."""

    mean: float
    mean_low: float  # 95 % Student-t interval of the mean
    mean_high: float
    low: float  # 2.5–97.5 % percentile interval over plants
    high: float
    count: int
    stopped: int  # plants whose value is not finite (a run that stopped, or "never")


def summarize(values: Sequence[float]) -> Summary:
    """Mean, its 95 % t interval and the 2.5–97.5 % interval over the finite ``values``."""
    from scipy import stats

    array = np.asarray(values, dtype=float)
    finite = array[np.isfinite(array)]
    stopped = int(array.size - finite.size)
    if finite.size == 0:
        return Summary(math.nan, math.nan, math.nan, math.nan, math.nan, 0, stopped)
    mean = float(finite.mean())
    if finite.size >= 2:
        half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, finite.size - 1) * finite.std(ddof=1) / math.sqrt(finite.size))
    else:
        half = math.nan
    low, high = np.percentile(finite, [2.5, 97.5])
    return Summary(mean, mean - half, mean + half, float(low), float(high), int(finite.size), stopped)


@dataclass(frozen=True)
class Resolution:
    """The difference below which a paired pair ties: ``absolute`` (|Δ| ≤ value, in the metric's
    unit) or ``relative`` (|ln(subject / rival)| ≤ ln(1 + value))."""

    kind: str
    value: float

    def __post_init__(self) -> None:
        if self.kind not in ("absolute", "relative"):
            raise ValueError(f"resolution kind must be 'absolute' or 'relative', not {self.kind!r}")
        if not (math.isfinite(self.value) and self.value >= 0):
            raise ValueError(f"resolution must be a finite number >= 0, not {self.value!r}")

    def text(self) -> str:
        return f"±{self.value:g}" if self.kind == "absolute" else f"±{self.value:.0%} (relative)"


CONVERGENCE_RESOLUTION = Resolution("absolute", 0.05)
RELATIVE_RESOLUTION = Resolution("relative", 0.05)


def _as_ranked(value: float) -> float:
    """NaN ("never", a stopped run) ranks as +∞."""
    return math.inf if math.isnan(value) else float(value)


def paired_sign(subject: float, rival: float, resolution: Resolution) -> int:
    """+1 when the subject is better (lower) beyond the resolution, −1 when worse, 0 a tie."""
    s, r = _as_ranked(subject), _as_ranked(rival)
    if s == r:  # two "never"s, two stopped runs, or equal numbers
        return 0
    if math.isinf(s) or math.isinf(r):
        return 1 if s < r else -1
    if resolution.kind == "absolute":
        if abs(r - s) <= resolution.value + ROUNDING * max(abs(r), abs(s), 1.0):
            return 0
    else:
        if s <= 0 or r <= 0:  # a ratio is undefined: the plain order decides, no tie band
            return 1 if s < r else -1
        if abs(math.log(s / r)) <= math.log1p(resolution.value) + ROUNDING:
            return 0
    return 1 if s < r else -1


def paired_differences(
    subject: Sequence[float], rival: Sequence[float], resolution: Resolution
) -> tuple[np.ndarray, np.ndarray]:
    """The signs (+1 subject better, 0 tie, −1 worse) and d_i = rival_i − subject_i, set to 0 for
    a tie; an infinite d (one side stopped) is replaced by ±(2 max |finite d| + 1), so it takes
    the largest rank in the signed-rank test, as +∞ would."""
    if len(subject) != len(rival):
        raise ValueError(f"a paired comparison needs as many subject values ({len(subject)}) as rival ({len(rival)})")
    signs = np.asarray([paired_sign(s, r, resolution) for s, r in zip(subject, rival, strict=True)], dtype=int)
    diffs = np.zeros(len(signs))
    infinite = np.zeros(len(signs), dtype=bool)
    for i, (s, r) in enumerate(zip(subject, rival, strict=True)):
        if signs[i] == 0:
            continue
        s_value, r_value = _as_ranked(s), _as_ranked(r)
        if math.isinf(s_value) or math.isinf(r_value):
            infinite[i] = True
        else:
            diffs[i] = r_value - s_value
    finite_max = float(np.max(np.abs(diffs[~infinite]), initial=0.0))
    diffs[infinite] = signs[infinite] * (2.0 * finite_max + 1.0)
    return signs, diffs


def win_rate(signs: np.ndarray) -> float:
    """P(subject better) + ½ P(tie)."""
    return float(np.mean((signs > 0) + 0.5 * (signs == 0))) if signs.size else math.nan


def bootstrap_interval(
    signs: np.ndarray, strata: Sequence[str] | None, seed: int, resamples: int = BOOTSTRAP_RESAMPLES
) -> tuple[float, float]:
    """The 95 % percentile bootstrap interval of the win rate: ``resamples`` resamples of the plants
    with replacement, within each stratum (the case, when cases are pooled), from ``seed``."""
    if signs.size == 0:
        return math.nan, math.nan
    scores = (signs > 0) + 0.5 * (signs == 0)
    labels = np.asarray(strata if strata is not None else [""] * signs.size)
    if labels.size != signs.size:
        raise ValueError("one stratum label per plant")
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    total = np.zeros(resamples)
    for label in dict.fromkeys(labels.tolist()):
        members = scores[labels == label]
        picks = rng.integers(0, members.size, size=(resamples, members.size))
        total += members[picks].sum(axis=1)
    rates = total / signs.size
    low, high = np.percentile(rates, [100 * (1 - CONFIDENCE) / 2, 100 * (1 + CONFIDENCE) / 2])
    return float(low), float(high)


def signed_rank_p(diffs: np.ndarray) -> float:
    """The two-sided Wilcoxon signed-rank p-value (``zero_method="zsplit"``); 1 when every
    difference is a tie (nothing the test could resolve)."""
    from scipy import stats

    if diffs.size == 0 or not np.any(diffs):
        return 1.0
    result = stats.wilcoxon(diffs, zero_method="zsplit", alternative="two-sided")
    p = float(result.pvalue)
    return 1.0 if math.isnan(p) else p


def decide(low: float, high: float, p: float, alpha: float = ALPHA) -> str:
    """holds when the win rate's interval lies above ½ and p < alpha, fails when below, else tie."""
    if p < alpha and low > 0.5:
        return HOLDS
    if p < alpha and high < 0.5:
        return FAILS
    return TIE


@dataclass(frozen=True)
class PairedComparison:
    """The subject against one rival over the plants (one case, or cases pooled)."""

    label: str  # e.g. "simulation: rafnn vs pid"
    plants: int
    wins: int
    ties: int
    losses: int
    win_rate: float
    win_rate_low: float
    win_rate_high: float
    p_value: float
    verdict: str
    resolution: Resolution
    p_adjusted: float | None = None  # Holm-adjusted over the claim's comparisons (None: not part of one)

    def text(self) -> str:
        """E.g. "holds on 27 of 30 plants (win rate 0.90 [0.74, 0.97], p = 1e-05)"; a tie or a
        failure names the plants the subject is better on, and the ties and losses."""
        head = f"holds on {self.wins}" if self.verdict == HOLDS else f"{self.verdict}: better on {self.wins}"
        adjusted = "" if self.p_adjusted is None else f", Holm p = {self.p_adjusted:.2g}"
        return (
            f"{head} of {self.plants} plants (win rate {self.win_rate:.2f} "
            f"[{self.win_rate_low:.2f}, {self.win_rate_high:.2f}], p = {self.p_value:.2g}{adjusted}; "
            f"ties {self.ties}, losses {self.losses})"
        )


def compare_paired(
    label: str,
    subject: Sequence[float],
    rival: Sequence[float],
    resolution: Resolution,
    *,
    seed: int,
    strata: Sequence[str] | None = None,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> PairedComparison:
    """The paired comparison of ``subject`` against ``rival`` (value i: plant i, lower is better)."""
    signs, diffs = paired_differences(subject, rival, resolution)
    low, high = bootstrap_interval(signs, strata, seed, resamples)
    p = signed_rank_p(diffs)
    return PairedComparison(
        label=label,
        plants=int(signs.size),
        wins=int(np.sum(signs > 0)),
        ties=int(np.sum(signs == 0)),
        losses=int(np.sum(signs < 0)),
        win_rate=win_rate(signs),
        win_rate_low=low,
        win_rate_high=high,
        p_value=p,
        verdict=decide(low, high, p),
        resolution=resolution,
    )


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (monotone, capped at 1), in the given order."""
    count = len(p_values)
    order = sorted(range(count), key=lambda i: p_values[i])
    adjusted = [1.0] * count
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (count - rank) * p_values[index]))
        adjusted[index] = running
    return adjusted


def with_holm(comparisons: Sequence[PairedComparison]) -> list[PairedComparison]:
    """The comparisons with their Holm-adjusted p-values and their verdicts at that level."""
    import dataclasses

    adjusted = holm([c.p_value for c in comparisons])
    return [
        dataclasses.replace(c, p_adjusted=p, verdict=decide(c.win_rate_low, c.win_rate_high, p))
        for c, p in zip(comparisons, adjusted, strict=True)
    ]


def combine(verdicts: Sequence[str]) -> str:
    """fails when any part fails; holds when every part holds; else a tie (also for no parts)."""
    if FAILS in verdicts:
        return FAILS
    if verdicts and all(v == HOLDS for v in verdicts):
        return HOLDS
    return TIE


def claim_verdict(comparisons: Sequence[PairedComparison]) -> tuple[str, list[PairedComparison]]:
    """A claim over its comparisons: each judged at the Holm-adjusted level, then :func:`combine`."""
    adjusted = with_holm(comparisons)
    return combine([c.verdict for c in adjusted]), adjusted


@dataclass(frozen=True)
class Proportion:
    """A share of plants meeting a threshold, with its 95 % Wilson interval and verdict."""

    label: str
    count: int
    plants: int
    share: float
    low: float
    high: float
    verdict: str

    def text(self) -> str:
        head = f"holds on {self.count}" if self.verdict == HOLDS else f"{self.verdict}: met on {self.count}"
        return f"{head} of {self.plants} plants (share {self.share:.2f} [{self.low:.2f}, {self.high:.2f}], Wilson)"


def wilson_interval(count: int, total: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of ``count`` / ``total``."""
    from scipy import stats

    if total == 0:
        return math.nan, math.nan
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    share = count / total
    centre = (share + z * z / (2 * total)) / (1 + z * z / total)
    half = z * math.sqrt(share * (1 - share) / total + z * z / (4 * total * total)) / (1 + z * z / total)
    return max(0.0, centre - half), min(1.0, centre + half)


def proportion(label: str, meets: Sequence[bool]) -> Proportion:
    """The share of plants for which ``meets`` is true: holds when its Wilson interval lies above
    ½, fails when below, else a tie."""
    count, total = int(sum(bool(m) for m in meets)), len(meets)
    low, high = wilson_interval(count, total)
    verdict = HOLDS if low > 0.5 else FAILS if high < 0.5 else TIE
    return Proportion(label, count, total, count / total if total else math.nan, low, high, verdict)
