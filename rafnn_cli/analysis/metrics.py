"""A run's frame → tracking, effort and smoothness metrics (pure functions on polars frames).

Input: a polars DataFrame with one row per sample, sorted by ``time`` [s], with columns
``error_position_j`` (q_d − q, rad) and ``effort_j`` (applied joint torque, N m) for the joints
j = 1..n. Other columns are ignored, so a foreign robot log works as long as it has these.

Two optional inputs serve the claims' metrics: columns ``ideal_effort_j``, τ* (the torque a
perfect tracker needs on the run's true plant, averaged over each log period as τ is; see
:func:`with_ideal_torque`), for ``excess_torque_variation``; and the injected disturbance's
angular frequency (a setting), for ``disturbance.error_amplitude``.

Every metric has a stable name ``[scope.]base[_joints]`` (see :data:`METRICS` and
docs/metrics.md): the scope says over which samples it is computed (none: the whole run;
``window.``: t ≥ window_start; ``before.`` / ``after.``: either side of the disturbance onset;
``ratio.``: after / before; ``disturbance.``: t ≥ onset + :data:`DISTURBANCE_SETTLING`), the
suffix ``_joints`` gives the per-joint list (joint order 1..n) instead of the value of the joint
vector (Euclidean norm per sample, ‖e(t)‖, ‖τ(t)‖).

Aggregations are polars expressions; the spectrum is Welch's (:func:`welch_density`, numpy).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from rafnn_cli.case_tables import METRICS_DEFAULTS, METRICS_METADATA
from rafnn_cli.errors import InputError

if TYPE_CHECKING:
    from rafnn_cli.sim.specs import Run, SimulationSpec

TIME = "time"
ERROR_PREFIX = "error_position_"
EFFORT_PREFIX = "effort_"
IDEAL_PREFIX = "ideal_effort_"
"""Columns ``ideal_effort_j``: τ* [N m], the mean over each log period of the torque a perfect
tracker needs on the run's true plant (:func:`with_ideal_torque`)."""
JOINTS_SUFFIX = "_joints"
EDGE_TOLERANCE = 1e-9
WELCH_MIN_SEGMENT = 8  # samples: the shortest Welch segment; a scope holding fewer has no spectrum
SPECTRAL_BASE = "torque_high_frequency_fraction"
"""[s] window edges are compared to sample times with this slack (log times are integer ns)."""
EXCESS_BASE = "excess_torque_variation"
AMPLITUDE_BASE = "error_amplitude"
DISTURBANCE_SETTLING = 0.5
"""[s] the disturbance's error amplitude is fitted over t ≥ onset + this."""
AMPLITUDE_MIN_SAMPLES = 3  # the fit's three unknowns (c, a, b)

# ---------------------------------------------------------------------------------------------
# Settings


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(f"MetricsSettings.{name}", f"must be a finite number > 0, got {value!r}")


def _check_finite(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise InputError(f"MetricsSettings.{name}", f"must be a finite number, got {value!r}")


@dataclass(frozen=True)
class MetricsSettings:
    """How the metrics are computed; every field is validated on construction. The defaults of
    the first three are a case's ``[metrics]`` defaults (:class:`rafnn_cli.case_tables.MetricsTable`).

    window_start:          [s] the "steady" window is t ≥ window_start.
    convergence_threshold: [rad] |e| (or ‖e‖) must stay below this to count as converged.
    cutoff_frequency:      [Hz] torque power above this counts as high-frequency (chattering).
    disturbance_onset:     [s] when an injected disturbance starts; None: no before/after metrics.
    disturbance_frequency: [rad/s] the injected disturbance's angular frequency ω; with an onset,
                           enables ``disturbance.error_amplitude`` (the error's amplitude at ω).
    comparison_window:     [s] length L of the before window [onset − L, onset) and of the after
                           window [onset, onset + L); None: L = onset − (first sample time), i.e.
                           everything before the onset and as long after it.
    welch_segment:         [s] Welch segment length (frequency resolution 1 / welch_segment).
    """

    window_start: float = METRICS_DEFAULTS.window_start
    convergence_threshold: float = METRICS_DEFAULTS.convergence_threshold
    cutoff_frequency: float = METRICS_DEFAULTS.cutoff_frequency
    disturbance_onset: float | None = None
    comparison_window: float | None = None
    welch_segment: float = 0.5
    disturbance_frequency: float | None = None

    def __post_init__(self) -> None:
        _check_finite("window_start", self.window_start)
        _check_positive("convergence_threshold", self.convergence_threshold)
        _check_positive("cutoff_frequency", self.cutoff_frequency)
        _check_positive("welch_segment", self.welch_segment)
        if self.disturbance_onset is not None:
            _check_finite("disturbance_onset", self.disturbance_onset)
        if self.comparison_window is not None:
            _check_positive("comparison_window", self.comparison_window)
        if self.disturbance_frequency is not None:
            _check_positive("disturbance_frequency", self.disturbance_frequency)

    @property
    def amplitude_applies(self) -> bool:
        """Whether ``disturbance.error_amplitude`` applies: an injected disturbance of known ω."""
        return self.disturbance_onset is not None and self.disturbance_frequency is not None


def settings_for_log(metadata: Mapping[str, object], **given: float | None) -> MetricsSettings:
    """The settings to measure a log with: the defaults, then the settings its case was measured
    with (``metadata["metrics"]`` of a rafnn log), then the ``given`` ones that are not None."""
    names = ("window_start", "convergence_threshold", "cutoff_frequency", "disturbance_onset")
    stored = metadata.get(METRICS_METADATA)
    chosen: dict[str, float] = {}
    for name, value in stored.items() if isinstance(stored, dict) else ():
        if name in names and value is not None:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"metadata {METRICS_METADATA}.{name}", f"expected a number, got {value!r}")
            chosen[name] = float(value)
    chosen.update({name: float(value) for name, value in given.items() if value is not None})
    return MetricsSettings(**chosen)


# ---------------------------------------------------------------------------------------------
# The registry


@dataclass(frozen=True)
class MetricSpec:
    """What one named metric is: unit, window, formula and which direction is better."""

    name: str
    base: str
    scope: str
    per_joint: bool
    unit: str
    window: str
    formula: str
    lower_is_better: bool = True


@dataclass(frozen=True)
class _Base:
    family: str  # "tracking", "torque" or "fit"
    unit: str
    formula: str


_BASES: dict[str, _Base] = {
    "rms_error": _Base("tracking", "rad", "sqrt(mean(e²)) over the samples"),
    "max_error": _Base("tracking", "rad", "max |e|"),
    "iae": _Base("tracking", "rad s", "∫ |e| dt (trapezoid)"),
    "itae": _Base("tracking", "rad s²", "∫ (t − t_start) |e| dt (trapezoid; t_start = the window's first sample)"),
    "convergence_time": _Base(
        "tracking",
        "s",
        "T − t_start, T the first time after which |e| < threshold to the window's end (linear "
        "interpolation between the last sample with |e| ≥ threshold and the next); 0 if |e| is "
        "always below; NaN if |e| ≥ threshold at the last sample (never converges)",
    ),
    "rms_torque": _Base("torque", "N m", "sqrt(mean(τ²))"),
    "peak_torque": _Base("torque", "N m", "max |τ|"),
    "torque_total_variation": _Base("torque", "N m/s", "Σ |τ_{k+1} − τ_k| / (t_last − t_first)"),
    "rms_torque_rate": _Base("torque", "N m/s", "sqrt(mean(((τ_{k+1} − τ_k) / (t_{k+1} − t_k))²))"),
    "torque_high_frequency_fraction": _Base(
        "torque",
        "1",
        "Σ_{f > cutoff} P(f) / Σ_f P(f), P the Welch PSD (Hann window, segments of welch_segment, "
        "50 % overlap, no per-segment detrend) of the mean-removed τ at fs = 1 / median(Δt); 0 for "
        "a constant τ",
    ),
    EXCESS_BASE: _Base(
        "torque",
        "N m/s",
        "Σ |Δ(τ − τ*)_k| / (t_last − t_first), τ* the torque a perfect tracker needs on the run's "
        "true plant (mean over each log period, as τ); unavailable without τ* (a log of unknown plant)",
    ),
    AMPLITUDE_BASE: _Base(
        "fit",
        "rad",
        "sqrt(a² + b²) of the least-squares fit e ≈ c + a sin ωt + b cos ωt, ω the injected "
        "disturbance's angular frequency",
    ),
}

TRACKING_BASES: tuple[str, ...] = tuple(name for name, base in _BASES.items() if base.family == "tracking")
TORQUE_BASES: tuple[str, ...] = tuple(name for name, base in _BASES.items() if base.family == "torque")

_VECTOR_TEXT = {
    "tracking": "; the vector value uses ‖e(t)‖ = sqrt(Σ_j e_j(t)²) for |e|",
    "torque": "; the vector value uses ‖τ(t)‖ (and ‖Δτ‖, Σ_j of the powers for the spectrum)",
    "fit": "; the vector value uses the Euclidean norm of the joints' amplitudes",
}

SCOPE_RUN = ""
SCOPE_WINDOW = "window"
SCOPE_BEFORE = "before"
SCOPE_AFTER = "after"
SCOPE_RATIO = "ratio"
SCOPE_DISTURBANCE = "disturbance"

_SCOPES: dict[str, tuple[str, tuple[str, ...]]] = {
    SCOPE_RUN: ("whole run", TRACKING_BASES + TORQUE_BASES),
    SCOPE_WINDOW: ("t ≥ window_start", TRACKING_BASES + TORQUE_BASES),
    SCOPE_BEFORE: ("onset − L ≤ t < onset", TRACKING_BASES),
    SCOPE_AFTER: ("onset ≤ t < onset + L", TRACKING_BASES),
    SCOPE_RATIO: ("after / before", TRACKING_BASES),
    SCOPE_DISTURBANCE: ("t ≥ onset + 0.5 s", (AMPLITUDE_BASE,)),
}
DISTURBANCE_SCOPES = (SCOPE_BEFORE, SCOPE_AFTER, SCOPE_RATIO)


def _metric_name(scope: str, base: str, per_joint: bool) -> str:
    return f"{scope + '.' if scope else ''}{base}{JOINTS_SUFFIX if per_joint else ''}"


def _build_registry() -> dict[str, MetricSpec]:
    registry: dict[str, MetricSpec] = {}
    for scope, (window, bases) in _SCOPES.items():
        for base in bases:
            info = _BASES[base]
            for per_joint in (False, True):
                name = _metric_name(scope, base, per_joint)
                if scope == SCOPE_RATIO:
                    unit = "1"
                    formula = f"after.{base} / before.{base} (1 if both are 0, inf if only before is 0)"
                else:
                    unit = info.unit
                    formula = info.formula
                if not per_joint:
                    formula += _VECTOR_TEXT[info.family]
                registry[name] = MetricSpec(name, base, scope, per_joint, unit, window, formula)
    return registry


METRICS: Mapping[str, MetricSpec] = MappingProxyType(_build_registry())
"""Every metric name → its :class:`MetricSpec`. The names are stable (baselines store them)."""

HEADLINE_METRICS: tuple[str, ...] = (
    "window.rms_error",
    "window.max_error",
    "convergence_time",
    "window.rms_torque",
    "window.peak_torque",
    "window.torque_total_variation",
    "window.torque_high_frequency_fraction",
    "window.excess_torque_variation",
)
"""The numbers a table shows; ``ratio.rms_error`` is added when there is a disturbance onset, and
``disturbance.error_amplitude`` when its angular frequency is known too. ``window.excess_torque_variation``
is NaN for a run whose τ* is not known (a log of unknown plant)."""
HEADLINE_DISTURBANCE_METRIC = "ratio.rms_error"
HEADLINE_AMPLITUDE_METRIC = "disturbance.error_amplitude"
EXCESS_METRIC = "window.excess_torque_variation"


def metric_spec(name: str) -> MetricSpec:
    """The spec of ``name``; an unknown name is an :class:`InputError`."""
    spec = METRICS.get(name)
    if spec is None:
        raise InputError(
            "metric",
            f"unknown metric {name!r} (names are [scope.]base[_joints] with scope in "
            f"window/before/after/ratio and base in {', '.join(_BASES)}; see docs/metrics.md)",
        )
    return spec


def headline_names(settings: MetricsSettings) -> tuple[str, ...]:
    """The headline metric names for these settings (the ratio only with an onset, the error's
    amplitude at the disturbance's frequency only with an onset and that frequency)."""
    if settings.disturbance_onset is None:
        return HEADLINE_METRICS
    if not settings.amplitude_applies:
        return (*HEADLINE_METRICS, HEADLINE_DISTURBANCE_METRIC)
    return (*HEADLINE_METRICS, HEADLINE_DISTURBANCE_METRIC, HEADLINE_AMPLITUDE_METRIC)


# ---------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class MetricValue:
    """One base metric over one scope: the joint vector's value and the per-joint values."""

    vector: float
    joints: tuple[float, ...]


@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one run: ``values[scope][base]`` (scope "" is the whole run).

    ``unavailable[scope]`` says why a scope that was asked for has no values: its window is
    not within the run (a short or diverged run). ``unavailable["<scope.>base"]`` (the vector
    metric's name) says why one metric of a scope that has values is missing: the scope holds
    too few samples for it (the torque spectrum needs :data:`WELCH_MIN_SEGMENT`). Both are
    results, not errors.
    """

    joint_count: int
    settings: MetricsSettings
    values: Mapping[str, Mapping[str, MetricValue]] = field(default_factory=dict)
    unavailable: Mapping[str, str] = field(default_factory=dict)

    def get(self, name: str) -> float | list[float] | None:
        """The value of the metric ``name`` (a list in joint order for ``*_joints``); None when it
        is unavailable for this run (see :attr:`unavailable`)."""
        spec = metric_spec(name)
        if spec.scope in self.unavailable or _metric_name(spec.scope, spec.base, False) in self.unavailable:
            return None
        value = self.values.get(spec.scope, {}).get(spec.base)
        if value is None:
            raise KeyError(f"{name!r} was not asked for")
        return list(value.joints) if spec.per_joint else value.vector

    def as_dict(self) -> dict[str, float | list[float]]:
        """The flat view: every computed metric by its stable name."""
        flat: dict[str, float | list[float]] = {}
        for spec in METRICS.values():  # registry order: stable output
            value = self.values.get(spec.scope, {}).get(spec.base)
            if value is not None:
                flat[spec.name] = list(value.joints) if spec.per_joint else value.vector
        return flat


# ---------------------------------------------------------------------------------------------
# Frame checks and windows


def joint_count(frame: pl.DataFrame, need_effort: bool = True) -> int:
    """Number of joints n in ``frame`` (columns error_position_1..n); checks the needed columns."""
    if TIME not in frame.columns:
        raise InputError("frame", f"no {TIME!r} column")
    indices = sorted(
        int(name.removeprefix(ERROR_PREFIX))
        for name in frame.columns
        if name.startswith(ERROR_PREFIX) and name.removeprefix(ERROR_PREFIX).isdigit()
    )
    if not indices:
        raise InputError("frame", f"no {ERROR_PREFIX}j columns")
    if indices != list(range(1, len(indices) + 1)):
        raise InputError("frame", f"{ERROR_PREFIX}j columns must be numbered 1..n, found {indices}")
    count = len(indices)
    needed = [TIME, *(f"{ERROR_PREFIX}{j}" for j in range(1, count + 1))]
    if need_effort:
        needed += [f"{EFFORT_PREFIX}{j}" for j in range(1, count + 1)]
    missing = [name for name in needed if name not in frame.columns]
    if missing:
        raise InputError("frame", f"missing column(s) {', '.join(missing)}")
    if frame.height < 2:
        raise InputError("frame", f"needs at least 2 samples, has {frame.height}")
    nulls = frame.select(pl.col(needed).null_count()).row(0)
    with_nulls = [name for name, null_count in zip(needed, nulls, strict=True) if null_count]
    if with_nulls:
        raise InputError("frame", f"null values in {', '.join(with_nulls)}")
    return count


def _sample_times(frame: pl.DataFrame) -> np.ndarray:
    times = frame.get_column(TIME).cast(pl.Float64).to_numpy()
    if not np.all(np.diff(times) > 0):
        raise InputError("frame", "time must be strictly increasing")
    return times


@dataclass(frozen=True)
class Unavailable:
    """A window the run does not reach: ``where`` (a setting) and ``why``."""

    where: str
    why: str

    def __str__(self) -> str:
        return f"metrics: {self.where}: {self.why}"


def _slice(
    frame: pl.DataFrame, times: np.ndarray, start: float, stop: float | None, label: str
) -> pl.DataFrame | Unavailable:
    """Rows with start ≤ time < stop (stop None: to the end), or :class:`Unavailable` under 2 samples."""
    first = int(np.searchsorted(times, start - EDGE_TOLERANCE, side="left"))
    last = len(times) if stop is None else int(np.searchsorted(times, stop - EDGE_TOLERANCE, side="left"))
    if last - first < 2:
        return Unavailable(
            label,
            f"window [{start:g}, {'end' if stop is None else f'{stop:g}'}) holds {max(last - first, 0)} "
            f"sample(s) of a run spanning [{times[0]:g}, {times[-1]:g}] s; it needs at least 2",
        )
    return frame.slice(first, last - first)


def _disturbance_windows(
    frame: pl.DataFrame, times: np.ndarray, onset: float, settings: MetricsSettings
) -> tuple[pl.DataFrame, pl.DataFrame] | Unavailable:
    """The before and after windows around ``onset``, or why the run does not hold them."""
    length = settings.comparison_window if settings.comparison_window is not None else onset - times[0]
    if length <= 0:
        return Unavailable("disturbance_onset", f"onset {onset:g} s is not after the run's start {times[0]:g} s")
    if onset - length < times[0] - EDGE_TOLERANCE:
        return Unavailable(
            "comparison_window", f"before window [{onset - length:g}, {onset:g}) starts before the run ({times[0]:g} s)"
        )
    period = float(np.median(np.diff(times)))
    if onset + length - period > times[-1] + EDGE_TOLERANCE:
        return Unavailable(
            "comparison_window", f"after window [{onset:g}, {onset + length:g}) ends after the run ({times[-1]:g} s)"
        )
    before = _slice(frame, times, onset - length, onset, "before window")
    if isinstance(before, Unavailable):
        return before
    after = _slice(frame, times, onset, onset + length, "after window")
    if isinstance(after, Unavailable):
        return after
    return before, after


# ---------------------------------------------------------------------------------------------
# Aggregations over one scope


def _trapezoid(values: pl.Expr) -> pl.Expr:
    return (0.5 * (values + values.shift(1)) * pl.col(TIME).diff()).sum()


def _tracking_exprs(signals: dict[str, pl.Expr], bases: set[str], threshold: float) -> list[pl.Expr]:
    """``signals``: key → |e| expression. Output columns are named ``base|key[|part]``."""
    time = pl.col(TIME)
    since_start = time - time.first()
    exprs: list[pl.Expr] = []
    for key, magnitude in signals.items():
        if "rms_error" in bases:
            exprs.append(magnitude.pow(2).mean().sqrt().alias(f"rms_error|{key}"))
        if "max_error" in bases:
            exprs.append(magnitude.max().alias(f"max_error|{key}"))
        if "iae" in bases:
            exprs.append(_trapezoid(magnitude).alias(f"iae|{key}"))
        if "itae" in bases:
            exprs.append(_trapezoid(since_start * magnitude).alias(f"itae|{key}"))
        if "convergence_time" in bases:
            above = magnitude >= threshold
            crossing = time + (magnitude - threshold) / (magnitude - magnitude.shift(-1)) * (time.shift(-1) - time)
            exprs.append(pl.int_range(pl.len()).filter(above).max().alias(f"convergence_time|{key}|last_above"))
            exprs.append((crossing.filter(above).last() - time.first()).alias(f"convergence_time|{key}|crossing"))
    return exprs


def _variation_exprs(torques: list[pl.Expr], base: str) -> list[pl.Expr]:
    """Σ ‖Δτ_k‖ / duration (output ``base|vector``) and Σ |Δτ_j,k| / duration per joint (``base|j``)."""
    time = pl.col(TIME)
    duration = time.last() - time.first()
    steps = [torque.diff().fill_null(0.0) for torque in torques]
    return [
        (pl.sum_horizontal([step.pow(2) for step in steps]).sqrt().sum() / duration).alias(f"{base}|vector"),
        *((step.abs().sum() / duration).alias(f"{base}|{j}") for j, step in enumerate(steps, start=1)),
    ]


def _torque_exprs(torques: list[pl.Expr], bases: set[str], excess: list[pl.Expr] | None = None) -> list[pl.Expr]:
    """``excess``: the columns τ − τ* (None: τ* unknown, no ``excess_torque_variation``)."""
    time = pl.col(TIME)
    exprs: list[pl.Expr] = []
    norm = pl.sum_horizontal([torque.pow(2) for torque in torques]).sqrt()
    keyed = {"vector": norm, **{str(j): torque.abs() for j, torque in enumerate(torques, start=1)}}
    for key, magnitude in keyed.items():
        if "rms_torque" in bases:
            exprs.append(magnitude.pow(2).mean().sqrt().alias(f"rms_torque|{key}"))
        if "peak_torque" in bases:
            exprs.append(magnitude.max().alias(f"peak_torque|{key}"))
    if "torque_total_variation" in bases:
        exprs += _variation_exprs(torques, "torque_total_variation")
    if EXCESS_BASE in bases and excess is not None:
        exprs += _variation_exprs(excess, EXCESS_BASE)
    if "rms_torque_rate" in bases:
        # mean square rate per joint; the vector's RMS rate is sqrt of their sum (same samples)
        exprs += [
            (torque.diff() / time.diff()).pow(2).mean().alias(f"rms_torque_rate|{j}|mean_square")
            for j, torque in enumerate(torques, start=1)
        ]
    return exprs


def _fraction(high: float, total: float) -> float:
    return high / total if total > 0 else 0.0


def _high_frequency_fraction(part: pl.DataFrame, count: int, settings: MetricsSettings) -> MetricValue:
    """Welch PSD of each mean-removed joint torque; fraction of the summed bins above the cut-off."""
    times = part.get_column(TIME).to_numpy()
    torques = part.select(pl.col(f"{EFFORT_PREFIX}{j}").cast(pl.Float64) for j in range(1, count + 1)).to_numpy()
    return high_frequency_fraction(times, torques, settings)


def high_frequency_fraction(times: np.ndarray, torques: np.ndarray, settings: MetricsSettings) -> MetricValue:
    """``torque_high_frequency_fraction`` of the samples at ``times`` (s,) of ``torques`` (s, n)."""
    rate = 1.0 / float(np.median(np.diff(times)))
    if settings.cutoff_frequency >= rate / 2:
        raise InputError(
            "metrics: cutoff_frequency",
            f"{settings.cutoff_frequency:g} Hz is not below the Nyquist frequency {rate / 2:g} Hz of the log",
        )
    torques = np.ascontiguousarray(torques, dtype=np.float64)  # one memory order: the same sums
    segment = max(WELCH_MIN_SEGMENT, min(len(torques), round(settings.welch_segment * rate)))
    frequencies, density = welch_density(torques - torques.mean(axis=0), rate, segment)
    high = density[frequencies > settings.cutoff_frequency].sum(axis=0)
    total = density.sum(axis=0)
    return MetricValue(
        _fraction(float(high.sum()), float(total.sum())),
        tuple(_fraction(float(h), float(p)) for h, p in zip(high, total, strict=True)),
    )


def welch_density(signals: np.ndarray, rate: float, segment: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch's one-sided PSD of each column of ``signals`` (samples, k): (frequencies, (bins, k)).

    The same steps as ``scipy.signal.welch(x, fs=rate, window="hann", nperseg=segment,
    detrend=False, axis=0)`` (periodic Hann window, 50 % overlap, density scaling, mean over
    segments) in numpy, so that a command does not import ``scipy.signal`` (0.8 s) for it;
    tests/test_metrics_lean.py checks it against scipy (relative 1e-12).
    """
    overlap = segment // 2
    step = segment - overlap
    extended = np.linspace(-np.pi, np.pi, segment + 1)  # scipy's general_cosine, periodic
    window = (np.zeros(segment + 1) + 0.5 * np.cos(0 * extended) + 0.5 * np.cos(extended))[:-1]
    count = (signals.shape[0] - overlap) // step
    frames = np.lib.stride_tricks.sliding_window_view(signals.T, segment, axis=-1)[:, : count * step : step]
    spectra = np.fft.rfft(window * frames, n=segment)  # (k, segments, bins)
    power = (np.conjugate(spectra) * spectra).real * (1.0 / (rate * (window * window).sum()))
    if segment % 2:
        power[..., 1:] *= 2
    else:
        power[..., 1:-1] *= 2  # the Nyquist bin is unpaired
    return np.fft.rfftfreq(segment, 1 / rate), power.mean(axis=1).T


def _convergence(row: dict[str, float | int | None], key: str) -> float:
    if row[f"convergence_time|{key}|last_above"] is None:
        return 0.0
    crossing = row[f"convergence_time|{key}|crossing"]
    return math.nan if crossing is None else float(crossing)


def _scope_values(part: pl.DataFrame, count: int, bases: set[str], settings: MetricsSettings) -> dict[str, MetricValue]:
    """Compute ``bases`` over the rows of ``part`` (one scope)."""
    joints = [str(j) for j in range(1, count + 1)]
    errors = [pl.col(f"{ERROR_PREFIX}{j}") for j in joints]
    torques = [pl.col(f"{EFFORT_PREFIX}{j}") for j in joints]
    excess = (
        [torque - pl.col(f"{IDEAL_PREFIX}{j}") for j, torque in zip(joints, torques, strict=True)]
        if has_ideal_torque(part, count)
        else None
    )
    signals = {"vector": pl.sum_horizontal([error.pow(2) for error in errors]).sqrt()}
    signals.update({j: error.abs() for j, error in zip(joints, errors, strict=True)})
    exprs = _tracking_exprs(signals, bases, settings.convergence_threshold) + _torque_exprs(torques, bases, excess)
    row = part.select(exprs).row(0, named=True) if exprs else {}

    def number(value: float | int | None) -> float:
        return math.nan if value is None else float(value)

    values: dict[str, MetricValue] = {}
    for base in bases:
        if base == "convergence_time":
            values[base] = MetricValue(_convergence(row, "vector"), tuple(_convergence(row, j) for j in joints))
        elif base == "rms_torque_rate":
            squares = [number(row[f"{base}|{j}|mean_square"]) for j in joints]
            values[base] = MetricValue(math.sqrt(sum(squares)), tuple(math.sqrt(square) for square in squares))
        elif base == SPECTRAL_BASE:
            if part.height >= WELCH_MIN_SEGMENT:  # else unavailable (compute_metrics says why)
                values[base] = _high_frequency_fraction(part, count, settings)
        elif base == EXCESS_BASE:
            if excess is not None:  # else unavailable (compute_metrics says why)
                values[base] = MetricValue(
                    number(row[f"{base}|vector"]), tuple(number(row[f"{base}|{j}"]) for j in joints)
                )
        elif base == AMPLITUDE_BASE:
            assert settings.disturbance_frequency is not None  # the scope exists only with it
            times = part.get_column(TIME).cast(pl.Float64).to_numpy()
            error = part.select(pl.col(f"{ERROR_PREFIX}{j}").cast(pl.Float64) for j in joints).to_numpy()
            values[base] = error_amplitude(times, error, settings.disturbance_frequency)
        else:
            values[base] = MetricValue(number(row[f"{base}|vector"]), tuple(number(row[f"{base}|{j}"]) for j in joints))
    return values


def needs_ideal_torque(key: str) -> bool:
    """Whether ``key`` of :attr:`RunMetrics.unavailable` is a metric that only τ* makes available."""
    spec = METRICS.get(key)
    return spec is not None and spec.base == EXCESS_BASE


def has_ideal_torque(frame: pl.DataFrame, count: int) -> bool:
    """Whether ``frame`` holds τ* (``ideal_effort_1..n``) for its ``count`` joints."""
    return all(f"{IDEAL_PREFIX}{j}" in frame.columns for j in range(1, count + 1))


def error_amplitude(times: np.ndarray, error: np.ndarray, omega: float) -> MetricValue:
    """``error_amplitude`` of the errors ``error`` (samples, n) at ``times`` (samples,) [s]: per joint
    sqrt(a² + b²) of the least-squares fit e_j ≈ c + a sin ωt + b cos ωt; the vector value is the
    joints' amplitudes' Euclidean norm."""
    angle = omega * np.asarray(times, dtype=np.float64)
    design = np.column_stack([np.ones_like(angle), np.sin(angle), np.cos(angle)])
    coefficients = np.linalg.lstsq(design, np.ascontiguousarray(error, dtype=np.float64), rcond=None)[0]
    amplitudes = np.hypot(coefficients[1], coefficients[2])
    return MetricValue(float(np.sqrt(np.sum(amplitudes * amplitudes))), tuple(float(a) for a in amplitudes))


def after_before_ratio(after: float, before: float) -> float:
    """``after / before`` of a disturbance ratio: NaN when either is NaN, 1 for 0 / 0, inf for x / 0."""
    if math.isnan(after) or math.isnan(before):
        return math.nan
    if before == 0:
        return 1.0 if after == 0 else math.inf
    return after / before


def _ratio_value(after: MetricValue, before: MetricValue) -> MetricValue:
    return MetricValue(
        after_before_ratio(after.vector, before.vector),
        tuple(after_before_ratio(a, b) for a, b in zip(after.joints, before.joints, strict=True)),
    )


# ---------------------------------------------------------------------------------------------
# Public API


def compute_metrics(
    frame: pl.DataFrame, settings: MetricsSettings | None = None, names: Iterable[str] | None = None
) -> RunMetrics:
    """Metrics of the run in ``frame``.

    ``names`` None: every metric that applies (before/after/ratio only with an onset);
    otherwise the named metrics (and their vector/per-joint twins) only. Unknown names,
    before/after/ratio names without an onset, and frames that cannot hold a metric raise
    :class:`InputError`; a window the run does not reach is reported in
    :attr:`RunMetrics.unavailable` (its metrics are None).
    """
    settings = settings if settings is not None else MetricsSettings()
    if names is None:
        scopes = [SCOPE_RUN, SCOPE_WINDOW]
        if settings.disturbance_onset is not None:
            scopes += DISTURBANCE_SCOPES
        if settings.amplitude_applies:
            scopes.append(SCOPE_DISTURBANCE)
        wanted = {scope: set(_SCOPES[scope][1]) for scope in scopes}
    else:
        wanted = {}
        for name in names:
            spec = metric_spec(name)
            wanted.setdefault(spec.scope, set()).add(spec.base)
    if SCOPE_RATIO in wanted:
        for scope in (SCOPE_BEFORE, SCOPE_AFTER):
            wanted.setdefault(scope, set()).update(wanted[SCOPE_RATIO])
    need_effort = any(base in TORQUE_BASES for bases in wanted.values() for base in bases)
    count = joint_count(frame, need_effort=need_effort)
    times = _sample_times(frame)

    parts: dict[str, pl.DataFrame] = {}
    unavailable: dict[str, str] = {}
    if SCOPE_RUN in wanted:
        parts[SCOPE_RUN] = frame
    if SCOPE_WINDOW in wanted:
        window = _slice(frame, times, settings.window_start, None, "window_start")
        if isinstance(window, Unavailable):
            unavailable[SCOPE_WINDOW] = str(window)
        else:
            parts[SCOPE_WINDOW] = window
    if SCOPE_BEFORE in wanted or SCOPE_AFTER in wanted:
        if settings.disturbance_onset is None:
            raise InputError(
                "metric", "before./after./ratio. metrics need a disturbance onset (MetricsSettings.disturbance_onset)"
            )
        windows = _disturbance_windows(frame, times, settings.disturbance_onset, settings)
        if isinstance(windows, Unavailable):
            unavailable.update({scope: str(windows) for scope in DISTURBANCE_SCOPES if scope in wanted})
        else:
            parts[SCOPE_BEFORE], parts[SCOPE_AFTER] = windows
    if SCOPE_DISTURBANCE in wanted:
        onset, omega = settings.disturbance_onset, settings.disturbance_frequency
        if onset is None or omega is None:
            raise InputError(
                "metric",
                "disturbance. metrics need a disturbance onset and its angular frequency "
                "(MetricsSettings.disturbance_onset, disturbance_frequency)",
            )
        fitted = _slice(frame, times, onset + DISTURBANCE_SETTLING, None, "disturbance_onset")
        if isinstance(fitted, Unavailable) or fitted.height < AMPLITUDE_MIN_SAMPLES:
            unavailable[SCOPE_DISTURBANCE] = str(
                Unavailable(
                    "disturbance_onset",
                    f"the fit over t ≥ {onset + DISTURBANCE_SETTLING:g} s needs at least "
                    f"{AMPLITUDE_MIN_SAMPLES} samples of a run spanning [{times[0]:g}, {times[-1]:g}] s",
                )
            )
        else:
            parts[SCOPE_DISTURBANCE] = fitted

    values: dict[str, dict[str, MetricValue]] = {
        scope: _scope_values(part, count, wanted[scope], settings)
        for scope, part in parts.items()
        if scope in wanted  # "before.x" alone slices both disturbance windows
    }
    for scope, part in parts.items():
        if EXCESS_BASE in wanted.get(scope, ()) and not has_ideal_torque(part, count):
            unavailable[_metric_name(scope, EXCESS_BASE, False)] = str(
                Unavailable(
                    "ideal torque",
                    f"the frame has no {IDEAL_PREFIX}j columns: τ*, the torque a perfect tracker "
                    f"needs, is known only for a run of known plant ({EXCESS_BASE})",
                )
            )
        if SPECTRAL_BASE in wanted.get(scope, ()) and part.height < WELCH_MIN_SEGMENT:
            unavailable[_metric_name(scope, SPECTRAL_BASE, False)] = str(
                Unavailable(
                    "welch_segment",
                    f"{_SCOPES[scope][0]} holds {part.height} sample(s); the torque spectrum "
                    f"({SPECTRAL_BASE}) needs at least {WELCH_MIN_SEGMENT}",
                )
            )
    if SCOPE_RATIO in wanted and SCOPE_RATIO not in unavailable:
        values[SCOPE_RATIO] = {
            base: _ratio_value(values[SCOPE_AFTER][base], values[SCOPE_BEFORE][base]) for base in wanted[SCOPE_RATIO]
        }
    return RunMetrics(count, settings, values, unavailable)


def run_metrics_frame(run: Run, spec: SimulationSpec | None = None) -> pl.DataFrame:
    """The lean frame of an in-memory run: only ``time``, ``error_position_j`` and ``effort_j``,
    and τ* (``ideal_effort_j``) when the run's ``spec`` is given.

    The same values as those columns of :func:`rafnn_cli.logs.channels.run_frame` (e = q_d − q,
    effort = the applied torque τ), without building the other columns the metrics never read.
    """
    frame = metrics_frame(run.time, run.tracking_error, run.applied)
    return frame if spec is None else with_ideal_torque(frame, spec)


def with_ideal_torque(frame: pl.DataFrame, spec: SimulationSpec) -> pl.DataFrame:
    """``frame`` (a run of ``spec``, its first samples) with τ* of ``spec`` as ``ideal_effort_j``.

    Row k is the mean of τ* over the log period [t_k, t_k + period) of ``spec``'s sample k, as the
    logged τ is a mean over it (a stopped run's last sample is a mean over less; its τ* is not).
    A frame whose times are not ``spec``'s first sample times (to 1 µs) is an :class:`InputError`.
    """
    from rafnn_cli.sim.ideal_torque import ideal_torque

    count = frame.height
    if count > spec.n_samples:
        raise InputError("frame", f"holds {count} samples; its run has {spec.n_samples}")
    expected = spec.sample_times(0, count)
    times = frame.get_column(TIME).cast(pl.Float64).to_numpy()
    if count and not np.allclose(times, expected, rtol=0.0, atol=1e-6):
        raise InputError("frame", "its times are not the sample times of the run's spec (τ* would be misaligned)")
    ideal = ideal_torque(spec, 0, count)
    return frame.with_columns(
        pl.Series(f"{IDEAL_PREFIX}{j + 1}", np.ascontiguousarray(ideal[:, j])) for j in range(ideal.shape[1])
    )


def metrics_frame(time: np.ndarray, error: np.ndarray, applied: np.ndarray) -> pl.DataFrame:
    """The lean frame of ``time`` [s], the errors e = q_d − q and the applied torques τ (samples, joints)."""
    columns: dict[str, np.ndarray] = {TIME: time}
    for j in range(error.shape[1]):
        columns[f"{ERROR_PREFIX}{j + 1}"] = np.ascontiguousarray(error[:, j])
    for j in range(applied.shape[1]):
        columns[f"{EFFORT_PREFIX}{j + 1}"] = np.ascontiguousarray(applied[:, j])
    return pl.DataFrame(columns)


def compute_available(
    frame: pl.DataFrame, settings: MetricsSettings, names: Iterable[str] | None = None
) -> dict[str, float | list[float]]:
    """The metrics ``names`` (None: all) that the frame's time span allows, by name.

    Without a disturbance onset, before/after/ratio names are left out. A window the run does
    not reach is left out (:attr:`RunMetrics.unavailable`); a run that ends
    before ``window_start`` has its window metrics over the whole run instead, and no
    before/after/ratio ones. For every name it returns, the value equals the one the same rule
    gives with ``names`` None (tests/test_metrics_lean.py checks each metric, tolerance 0).
    """
    import dataclasses

    wanted = None if names is None else list(dict.fromkeys(names))
    if wanted is not None and settings.disturbance_onset is None:  # as with names None: none of these
        wanted = [name for name in wanted if metric_spec(name).scope not in DISTURBANCE_SCOPES]
    if wanted is not None and not settings.amplitude_applies:
        wanted = [name for name in wanted if metric_spec(name).scope != SCOPE_DISTURBANCE]
    if wanted is None or any(metric_spec(name).scope == SCOPE_WINDOW for name in wanted):
        computed = compute_metrics(frame, settings, wanted)
        if SCOPE_WINDOW not in computed.unavailable:
            return computed.as_dict()
    else:  # is the window reached? (it decides the rule, though no window metric is asked for)
        joint_count(frame, need_effort=False)
        window = _slice(frame, _sample_times(frame), settings.window_start, None, "window_start")
        if not isinstance(window, Unavailable):
            return compute_metrics(frame, settings, wanted).as_dict()
    reduced = dataclasses.replace(settings, disturbance_onset=None, window_start=0.0)
    if wanted is not None:
        wanted = [name for name in wanted if metric_spec(name).scope not in (*DISTURBANCE_SCOPES, SCOPE_DISTURBANCE)]
    return compute_metrics(frame, reduced, wanted).as_dict()


def headline(frame: pl.DataFrame, settings: MetricsSettings | None = None) -> dict[str, float]:
    """The few numbers a table shows, by metric name (see :data:`HEADLINE_METRICS`); NaN when unavailable."""
    settings = settings if settings is not None else MetricsSettings()
    names = headline_names(settings)
    result = compute_metrics(frame, settings, names)
    return {name: math.nan if (value := scalar(result.get(name))) is None else value for name in names}


def metric_value(frame: pl.DataFrame, name: str, settings: MetricsSettings | None = None) -> float | None:
    """One scalar metric of the run (e.g. for a tuning objective), None when the run does not reach
    its window; ``*_joints`` names are refused."""
    spec = metric_spec(name)
    if spec.per_joint:
        raise InputError("metric", f"{name!r} is a per-joint list; metric_value returns one number")
    return scalar(compute_metrics(frame, settings, [name]).get(name))


def metric_value_or_none(
    frame: pl.DataFrame, name: str, settings: MetricsSettings | None = None
) -> float | list[float] | list[None] | None:
    """The metric ``name`` (a list for ``*_joints``), or None (a list of None) when the run does
    not reach the metric's window, e.g. a run that diverged before ``window_start``."""
    computed = compute_metrics(frame, settings, [name])
    value = computed.get(name)
    if value is None and metric_spec(name).per_joint:
        return [None] * computed.joint_count
    return value


def scalar(value: float | list[float] | None) -> float | None:
    """A joint-vector metric's value (None stays None); a per-joint list is a programming error."""
    if isinstance(value, list):
        raise TypeError("a per-joint metric where a scalar was expected")
    return value
