"""The regression gate: metrics of case × controller runs saved as a baseline, and compared to it.

Baseline JSON (schema ``rafnn.metrics/1``; docs/metrics.md)::

    {"schema": "rafnn.metrics/1",
     "records": [{"case": "simulation", "controller": "rafnn", "log": "runs/simulation-rafnn.mcap",
                  "metrics": {"window.rms_error": 0.0012, "rms_error_joints": [0.01, 0.02, 0.01],
                              "convergence_time": "nan"}}]}

Metric values are numbers, or lists of numbers in joint order for ``*_joints`` names; the
non-finite values JSON cannot hold are the strings ``"nan"``, ``"inf"`` and ``"-inf"``.
Only :func:`parse_baseline` and :func:`write_baseline` touch files.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rafnn_cli._atomic import write_new, write_text
from rafnn_cli.analysis.metrics import metric_spec
from rafnn_cli.errors import InputError

SCHEMA = "rafnn.metrics/1"
ABSOLUTE_FLOOR = 1e-12
"""Changes smaller than this in absolute value are no change (guards baselines that are 0)."""
TOLERANCE_ROUNDING = 16 * sys.float_info.epsilon
"""A relative change within this (a few ulps: the rounding of ``(current - base) / |base|``) of the
tolerance is at the tolerance, and passes: ``1.05`` against ``1.0`` at 5 % computes as
0.050000000000000044, which is 5 %, not more; anything measurably beyond (2^-40 relative) fails."""

MetricValues = Mapping[str, float | Sequence[float]]
_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


@dataclass(frozen=True)
class BaselineRecord:
    """The metrics of one case × controller run; ``log`` is the run's log path (or None)."""

    case: str
    controller: str
    log: str | None
    metrics: dict[str, float | list[float]]

    @property
    def key(self) -> tuple[str, str]:
        return (self.case, self.controller)


# ---------------------------------------------------------------------------------------------
# Saving and parsing


def _encode_number(value: float) -> float | str:
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return float(value)


def _encode_value(value: float | Sequence[float]) -> float | str | list[float | str]:
    if isinstance(value, int | float):
        return _encode_number(float(value))
    return [_encode_number(float(item)) for item in value]


def save_baseline(records: Iterable[BaselineRecord]) -> dict[str, Any]:
    """The JSON-ready baseline document of ``records`` (metric names checked against the registry)."""
    encoded = []
    for record in records:
        for name in record.metrics:
            metric_spec(name)
        encoded.append(
            {
                "case": record.case,
                "controller": record.controller,
                "log": record.log,
                "metrics": {name: _encode_value(value) for name, value in record.metrics.items()},
            }
        )
    return {"schema": SCHEMA, "records": encoded}


def check_baseline_target(path: Path, *, replace: bool) -> None:
    """Refuse, before anything runs, to write a baseline over a folder, or over a file unless ``replace``."""
    if path.is_dir():
        raise InputError("--save-baseline", f"{path} is a folder")
    if path.exists() and not replace:
        raise InputError("--save-baseline", f"{path} exists; pass --force to replace it")


def write_baseline(path: Path, records: Iterable[BaselineRecord], *, replace: bool = False) -> None:
    """Write the baseline document to ``path`` atomically; an existing file only when ``replace``."""
    text = json.dumps(save_baseline(records), indent=2, allow_nan=False) + "\n"
    if replace:
        write_text(path, text, where="--save-baseline")
    elif not write_new(path, lambda stream: stream.write(text.encode("utf-8")), where="--save-baseline"):
        raise InputError("--save-baseline", f"{path} exists; pass --force to replace it")


def _decode_number(value: Any, where: str, source: str) -> float:
    if isinstance(value, bool):
        raise InputError(source, f"{where}: expected a number, got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str) and value in _NON_FINITE:
        return _NON_FINITE[value]
    raise InputError(source, f"{where}: expected a number or one of 'nan', 'inf', '-inf', got {value!r}")


def _decode_metrics(raw: Any, where: str, source: str) -> dict[str, float | list[float]]:
    if not isinstance(raw, dict):
        raise InputError(source, f"{where}: expected an object of metric values")
    metrics: dict[str, float | list[float]] = {}
    for name, value in raw.items():
        try:
            spec = metric_spec(name)
        except InputError as error:
            raise InputError(source, f"{where}: {error.reason}") from None
        if spec.per_joint:
            if not isinstance(value, list) or not value:
                raise InputError(source, f"{where}.{name}: expected a non-empty list (one value per joint)")
            metrics[name] = [_decode_number(item, f"{where}.{name}[{i}]", source) for i, item in enumerate(value)]
        else:
            metrics[name] = _decode_number(value, f"{where}.{name}", source)
    return metrics


def records_from_document(document: Any, source: str) -> list[BaselineRecord]:
    """Check a parsed baseline document; every error names ``source`` and the offending part."""
    if not isinstance(document, dict):
        raise InputError(source, "a baseline must be a JSON object")
    if document.get("schema") != SCHEMA:
        raise InputError(source, f"schema must be {SCHEMA!r}, got {document.get('schema')!r}")
    raw_records = document.get("records")
    if not isinstance(raw_records, list):
        raise InputError(source, "records: missing or not a list")
    records: list[BaselineRecord] = []
    seen: set[tuple[str, str]] = set()
    for index, raw in enumerate(raw_records):
        where = f"records[{index}]"
        if not isinstance(raw, dict):
            raise InputError(source, f"{where}: expected an object")
        missing = [key for key in ("case", "controller", "metrics") if key not in raw]
        if missing:
            raise InputError(source, f"{where}: missing key(s) {', '.join(missing)}")
        for key in ("case", "controller"):
            if not isinstance(raw[key], str) or not raw[key]:
                raise InputError(source, f"{where}.{key}: expected a non-empty string")
        log = raw.get("log")
        if log is not None and not isinstance(log, str):
            raise InputError(source, f"{where}.log: expected a path string or null")
        record = BaselineRecord(raw["case"], raw["controller"], log, _decode_metrics(raw["metrics"], where, source))
        if record.key in seen:
            raise InputError(source, f"{where}: duplicate record for {record.case} × {record.controller}")
        seen.add(record.key)
        records.append(record)
    return records


def parse_baseline(path: Path) -> list[BaselineRecord]:
    """Read and check the baseline at ``path``; anything wrong is an :class:`InputError`."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(str(path), "baseline file not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(str(path), f"cannot read baseline ({error})") from None
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise InputError(str(path), f"malformed JSON ({error})") from None
    return records_from_document(document, str(path))


# ---------------------------------------------------------------------------------------------
# Comparison


@dataclass(frozen=True)
class Regression:
    """A metric that got worse than the baseline by more than the tolerance."""

    case: str
    controller: str
    metric: str  # "name" or "name[j]" (1-based joint) for an element of a *_joints list
    baseline: float
    current: float
    relative_change: float  # (current − baseline) / |baseline|; ±inf when the baseline is 0 or ±inf


@dataclass(frozen=True)
class Missing:
    """A record or metric the gate could not compare (counts as a failure)."""

    case: str
    controller: str
    metric: str | None  # None: the whole record
    reason: str


@dataclass(frozen=True)
class GateResult:
    """Outcome of :func:`compare_to_baseline`; ``passed`` is what the CLI's exit code follows."""

    tolerance: float
    compared: int  # number of scalar values compared
    regressions: list[Regression] = field(default_factory=list)
    missing: list[Missing] = field(default_factory=list)  # not covered by both sides
    new_records: list[tuple[str, str]] = field(default_factory=list)  # in current, not in baseline
    allow_missing: bool = False

    @property
    def passed(self) -> bool:
        """No regression, something compared, and (unless allowed) both sides cover the same set."""
        return not self.regressions and self.compared > 0 and (self.allow_missing or not self.missing)


def relative_change(baseline: float, current: float, lower_is_better: bool = True) -> float:
    """(current − baseline) / |baseline| with the gate's rules for special values.

    NaN counts as the worst value (+inf when lower is better, −inf otherwise): a run that no
    longer converges has regressed. Equal values, and changes below :data:`ABSOLUTE_FLOOR`, are 0.
    A baseline of 0 or ±inf gives ±inf for any larger change (its sign says the direction).
    """
    worst = math.inf if lower_is_better else -math.inf
    baseline = worst if math.isnan(baseline) else baseline
    current = worst if math.isnan(current) else current
    if baseline == current:
        return 0.0
    if math.isfinite(baseline) and math.isfinite(current) and abs(current - baseline) <= ABSOLUTE_FLOOR:
        return 0.0
    if baseline == 0 or math.isinf(baseline):
        return math.copysign(math.inf, current - baseline)
    return (current - baseline) / abs(baseline)


def _is_worse(change: float, tolerance: float, lower_is_better: bool) -> bool:
    """Worse by more than ``tolerance`` (a change at the tolerance, to rounding, is not)."""
    limit = tolerance + TOLERANCE_ROUNDING * max(1.0, tolerance)
    return change > limit if lower_is_better else change < -limit


def _pairs(name: str, baseline: Any, current: Any) -> list[tuple[str, float, float]] | str:
    """(label, baseline, current) per scalar; a string says why the values cannot be compared."""
    if isinstance(baseline, list) != isinstance(current, list):
        return "one value is a list, the other a number"
    if not isinstance(baseline, list):
        return [(name, float(baseline), float(current))]
    if len(baseline) != len(current):
        return f"{len(baseline)} joints in the baseline, {len(current)} now"
    return [(f"{name}[{j}]", float(b), float(c)) for j, (b, c) in enumerate(zip(baseline, current, strict=True), 1)]


def compare_to_baseline(
    current: Sequence[BaselineRecord],
    baseline: Sequence[BaselineRecord],
    tolerance: float = 0.05,
    metrics: Sequence[str] | None = None,
    *,
    allow_missing: bool = False,
) -> GateResult:
    """Every regression of ``current`` against ``baseline`` beyond ``tolerance`` (a fraction).

    The compared set is every case × controller of either side and, per record, ``metrics`` or
    (None) every metric of either side. Whatever one side lacks is listed in ``missing``: a
    baseline record or metric with no current value, a current record or metric the baseline does
    not cover. The gate fails on a regression, on anything missing (unless ``allow_missing``) and
    when nothing at all was compared. Unknown metric names are an :class:`InputError`.
    """
    if not (isinstance(tolerance, int | float) and math.isfinite(tolerance) and tolerance >= 0):
        raise InputError("tolerance", f"must be a finite fraction ≥ 0 (0.05 = 5 %), got {tolerance!r}")
    if metrics is not None:
        for name in metrics:
            metric_spec(name)
    now = {record.key: record for record in current}
    regressions: list[Regression] = []
    missing: list[Missing] = []
    compared = 0
    for old in baseline:
        new = now.get(old.key)
        if new is None:
            missing.append(Missing(old.case, old.controller, None, "no current run for this baseline record"))
            continue
        names = metrics if metrics is not None else list(dict.fromkeys([*old.metrics, *new.metrics]))
        for name in names:
            if name not in old.metrics:
                missing.append(Missing(old.case, old.controller, name, "not in the baseline"))
                continue
            if name not in new.metrics:
                missing.append(Missing(old.case, old.controller, name, "not in the current metrics"))
                continue
            pairs = _pairs(name, old.metrics[name], new.metrics[name])
            if isinstance(pairs, str):
                missing.append(Missing(old.case, old.controller, name, pairs))
                continue
            lower_is_better = metric_spec(name).lower_is_better
            for label, before, after in pairs:
                compared += 1
                change = relative_change(before, after, lower_is_better)
                if _is_worse(change, tolerance, lower_is_better):
                    regressions.append(Regression(old.case, old.controller, label, before, after, change))
    known = {record.key for record in baseline}
    new_records = [record.key for record in current if record.key not in known]
    missing += [Missing(case, controller, None, "not in the baseline") for case, controller in new_records]
    return GateResult(float(tolerance), compared, regressions, missing, new_records, allow_missing)
