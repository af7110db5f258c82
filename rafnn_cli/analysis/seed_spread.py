"""A tuned number over the seeds of its studies: the median, the min–max spread and a 95 %
percentile-bootstrap interval of the median (docs/metrics.md, "The equal budget").

The interval is ``scipy.stats.bootstrap`` (percentile method, :data:`RESAMPLES` resamples,
seeded), so the same values give the same interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

RESAMPLES = 2000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class SeedSpread:
    """The median over seeds, the smallest and largest value, and the bootstrap interval of the median."""

    median: float
    low: float  # min over seeds
    high: float  # max over seeds
    interval: tuple[float, float]  # 95 % percentile bootstrap interval of the median
    seeds: int  # how many finite values it is made of

    def as_json(self) -> dict[str, float | int | list[float]]:
        return {
            "median": self.median,
            "min": self.low,
            "max": self.high,
            "interval": [self.interval[0], self.interval[1]],
            "seeds": self.seeds,
        }


def seed_spread(values: Sequence[float], seed: int = BOOTSTRAP_SEED) -> SeedSpread | None:
    """The spread of ``values`` (one per seed; non-finite ones left out). None: no finite value."""
    import numpy as np
    from scipy.stats import bootstrap

    finite = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return None
    median = float(np.median(finite))
    if finite.size == 1 or np.all(finite == finite[0]):  # nothing to resample: the interval is the point
        interval = (median, median)
    else:
        result = bootstrap(
            (finite,),
            np.median,
            n_resamples=RESAMPLES,
            confidence_level=CONFIDENCE,
            method="percentile",
            vectorized=True,
            rng=np.random.default_rng(seed),
        )
        interval = (float(result.confidence_interval.low), float(result.confidence_interval.high))
    return SeedSpread(median, float(finite.min()), float(finite.max()), interval, int(finite.size))


def spread_text(spread: SeedSpread | None, digits: int = 3) -> str:
    """``0.0123 [0.0101, 0.015] CI [0.011, 0.0141]``: the median, [min, max] and the 95 % bootstrap
    interval of the median."""
    if spread is None:
        return "–"

    def number(value: float) -> str:
        return f"{value:.{digits}g}"

    low, high = spread.interval
    return f"{number(spread.median)} [{number(spread.low)}, {number(spread.high)}] CI [{number(low)}, {number(high)}]"


def spread_percent(spread: SeedSpread) -> str:
    """A relative change's spread in %, one decimal: ``-46.3 % [-54.7, -39.1] CI [-54.7, -39.1]``."""
    low, high = spread.interval

    def number(value: float) -> str:
        return f"{100 * value:+.1f}"

    return f"{number(spread.median)} % [{number(spread.low)}, {number(spread.high)}] CI [{number(low)}, {number(high)}]"
