"""Text renderings of comparison results: aligned table, Markdown, CSV; claims; the gate."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

from rafnn_cli.analysis.baseline import GateResult
from rafnn_cli.analysis.claims import ClaimResult, PopulationClaim
from rafnn_cli.analysis.comparison import Comparison, RobustnessRecord
from rafnn_cli.analysis.metrics import metric_spec
from rafnn_cli.analysis.population import WorldPopulation
from rafnn_cli.analysis.worlds import WorldComparison

SHORT_NAMES = {
    "window.rms_error": "RMS e [rad]",
    "window.max_error": "max |e| [rad]",
    "convergence_time": "t_conv [s]",
    "window.rms_torque": "RMS τ [N m]",
    "window.peak_torque": "peak τ [N m]",
    "window.torque_total_variation": "TV(τ) [N m/s]",
    "window.torque_high_frequency_fraction": "HF frac",
    "ratio.rms_error": "dist. ratio",
}
BEST_MARK = "*"


def column_title(name: str) -> str:
    return SHORT_NAMES.get(name, name)


def format_number(value: float | None) -> str:
    """Four significant digits; scientific outside [1e-3, 1e5); an en dash for missing/NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    magnitude = abs(value)
    if magnitude != 0 and (magnitude < 1e-3 or magnitude >= 1e5):
        return f"{value:.3e}"
    return f"{value:.4g}"


def _best_per_case(comparison: Comparison) -> set[tuple[str, str, str]]:
    """(case, controller, metric) holding the best value of its column within its case."""
    best: set[tuple[str, str, str]] = set()
    for case in comparison.cases:
        rows = [r for r in comparison.records if r.case == case]
        for name in comparison.headline_columns:
            values = [(r.headline.get(name, math.nan), r.controller) for r in rows]
            finite = [(v, c) for v, c in values if v is not None and math.isfinite(v)]
            if len(finite) < 2:
                continue
            pick = min if metric_spec(name).lower_is_better else max
            target = pick(v for v, _ in finite)
            best.update((case, c, name) for v, c in finite if v == target)
    return best


def table_rows(comparison: Comparison, mark_best: bool = True) -> tuple[list[str], list[list[str]]]:
    """Header and rows: case, controller, status, then the headline columns (best marked)."""
    best = _best_per_case(comparison) if mark_best else set()
    header = ["case", "controller", "status", *(column_title(n) for n in comparison.headline_columns)]
    rows = []
    for record in comparison.records:
        cells = [record.case, record.controller, "reused" if record.reused else record.status]
        if record.status != "completed":
            cells[2] = f"diverged@{record.failure_time:.3f}s" if record.failure_time is not None else "diverged"
        for name in comparison.headline_columns:
            text = format_number(record.headline.get(name, math.nan))
            if (record.case, record.controller, name) in best:
                text += BEST_MARK
            cells.append(text)
        rows.append(cells)
    return header, rows


def aligned(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(cell)) for cell in column) for column in zip(header, *rows, strict=True)]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(header, widths, strict=True)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    return "\n".join(lines)


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + "|".join("---" for _ in header) + "|", *(line(r) for r in rows)])


def comparison_csv(comparison: Comparison) -> str:
    """One row per case × controller, one column per headline metric (plain numbers, no marks)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["case", "controller", "gain_set", "status", "log", *comparison.headline_columns])
    for r in comparison.records:
        values = [repr(float(r.headline.get(n, math.nan))) for n in comparison.headline_columns]
        writer.writerow([r.case, r.controller, r.gain_set, r.status, str(r.log), *values])
    return buffer.getvalue()


def claims_text(claims: Sequence[ClaimResult], *, markdown_style: bool = False) -> str:
    lines = []
    for claim in claims:
        verdict = claim.status.upper()
        if markdown_style:
            lines.append(f"- **{verdict}** — {claim.statement.rstrip('.')}: {claim.detail}")
        else:
            lines.append(f"[{verdict}] {claim.statement}")
            if claim.detail:
                lines.append(f"    {claim.detail}")
    return "\n".join(lines)


def gate_text(result: GateResult) -> str:
    if result.passed and not result.missing:
        return f"gate: passed ({result.compared} values within {result.tolerance:.1%} of the baseline)"
    if result.passed:
        lines = [
            f"gate: passed ({result.compared} values within {result.tolerance:.1%} of the baseline; "
            f"{len(result.missing)} not covered, allowed by --allow-missing)"
        ]
    elif result.compared == 0 and not result.regressions:
        lines = [
            "gate: FAILED (nothing compared: the baseline covers none of this comparison; "
            f"{len(result.missing)} missing)"
        ]
    else:
        lines = [f"gate: FAILED ({len(result.regressions)} regressions, {len(result.missing)} missing)"]
    for r in result.regressions:
        lines.append(
            f"  regression: {r.case}/{r.controller} {r.metric}: {format_number(r.baseline)} -> "
            f"{format_number(r.current)} ({r.relative_change:+.1%})"
        )
    for m in result.missing:
        lines.append(f"  missing: {m.case}/{m.controller} {m.metric or '(record)'}: {m.reason}")
    return "\n".join(lines)


def robustness_rows(records: Sequence[RobustnessRecord]) -> tuple[list[str], list[list[str]]]:
    names: list[str] = []
    for record in records:
        names += [n for n in record.metrics if n not in names]
    header = ["case", "controller", "samples", "diverged", *(f"{column_title(n)} mean [95% int.]" for n in names)]
    rows = []
    for record in records:
        cells = [record.case, record.controller, str(record.samples), str(record.diverged)]
        for name in names:
            spread = record.metrics.get(name)
            if spread is None or spread.count == 0:
                cells.append("–")
            else:
                cells.append(
                    f"{format_number(spread.mean)} [{format_number(spread.low)}, {format_number(spread.high)}]"
                )
        rows.append(cells)
    return header, rows


def world_text(result: WorldComparison, *, markdown_style: bool = False) -> str:
    """A world: its definition, the runs' headline table, then each comparator set's claims with
    the comparators' gains relative to RAFNN's."""
    from rafnn_cli.analysis.worlds import relative_gains_text

    world = result.world
    header = ["case", "controller", "gain set", "status", *(column_title(n) for n in result.headline_columns)]
    rows = []
    for record in result.records:
        status = record.status
        if status != "completed":
            status = f"diverged@{record.failure_time:.3f}s" if record.failure_time is not None else "diverged"
        cells = [record.case, record.controller, record.gain_set, status]
        cells += [format_number(record.headline.get(name, math.nan)) for name in result.headline_columns]
        rows.append(cells)
    title = f"World {world.name}: {world.title} (time: {world.time_model}; RAFNN gain set {world.subject.name})"
    lines = [("## " if markdown_style else "") + title, ""]
    lines.append(markdown(header, rows) if markdown_style else aligned(header, rows))
    for verdict in result.verdicts:
        held = sum(1 for claim in verdict.claims if claim.holds is True)
        chosen = ", ".join(f"{c} {g}" for c, g in verdict.gain_sets.items())
        lines += [
            "",
            f"{world.name} world against the {verdict.comparator_set} comparators ({chosen}): "
            f"{held} of {len(verdict.claims)} claims hold",
        ]
        for rival, ratios in verdict.relative_gains.items():
            lines.append(f"  {rival} gains relative to RAFNN's: {relative_gains_text(ratios)}")
        lines.append(claims_text(verdict.claims, markdown_style=markdown_style))
    if result.population is not None:
        lines += ["", population_text(result.population, markdown_style=markdown_style)]
    return "\n".join(lines)


def population_rows(population: WorldPopulation) -> tuple[list[str], list[list[str]]]:
    """Each case × gain set over the plants: per metric the mean [95 % CI of the mean] and the
    2.5–97.5 % interval over plants."""
    names: list[str] = []
    for summaries in population.summaries.values():
        names += [n for n in summaries if n not in names]
    header = ["case", "controller", "gain set", "stopped", *(column_title(n) for n in names)]
    rows = []
    for run in population.runs:
        summaries = population.summaries[(run.case, run.controller, run.gain_set)]
        cells = [run.case, run.controller, run.gain_set, f"{run.stopped}/{len(run.statuses)}"]
        for name in names:
            s = summaries.get(name)
            if s is None or s.count == 0:
                cells.append("–")
            else:
                cells.append(
                    f"{format_number(s.mean)} [{format_number(s.mean_low)}, {format_number(s.mean_high)}] "
                    f"({format_number(s.low)}–{format_number(s.high)})"
                )
        rows.append(cells)
    return header, rows


def population_claims_text(claims: Sequence[PopulationClaim], *, markdown_style: bool = False) -> str:
    """Each claim's verdict over the plants, then the numbers that decide it."""
    lines = []
    for claim in claims:
        verdict = claim.verdict.upper()
        lines.append(f"- **{verdict}** — {claim.name}" if markdown_style else f"[{verdict}] {claim.name}")
        indent = "  - " if markdown_style else "    "
        parts = [f"{p.label}: {p.text()}" for p in claim.proportions]
        parts += [f"{c.label}: {c.text()}" for c in claim.comparisons]
        parts += [f"{c.label} (stratified by case; shown, not deciding): {c.text()}" for c in claim.pooled]
        if not parts and claim.detail:
            parts = [claim.detail]
        lines += [indent + part for part in parts]
    return "\n".join(lines)


def population_text(population: WorldPopulation, *, markdown_style: bool = False) -> str:
    """A world's population: the metrics over the plants, then each comparator set's verdicts."""
    header, rows = population_rows(population)
    lines = [
        f"{population.world} world over {population.size} paired plants (seed {population.seed}; "
        "mean [95 % CI of the mean] (2.5–97.5 % of the plants)):",
        "",
        markdown(header, rows) if markdown_style else aligned(header, rows),
    ]
    for verdict in population.verdicts:
        held = sum(1 for claim in verdict.claims if claim.verdict == "holds")
        chosen = ", ".join(f"{c} {g}" for c, g in verdict.gain_sets.items())
        lines += [
            "",
            f"{population.world} world against the {verdict.comparator_set} comparators ({chosen}), over "
            f"{population.size} plants: {held} of {len(verdict.claims)} claims hold",
            population_claims_text(verdict.claims, markdown_style=markdown_style),
        ]
    return "\n".join(lines)
