"""The tables of numbers in README.md and docs/, generated from runs so that none is typed by hand.

A generated table sits between two comments in a Markdown file::

    <!-- generated: verdicts (python -m rafnn_cli.docs_tables) -->
    ...
    <!-- end generated -->

``python -m rafnn_cli.docs_tables`` rewrites every such block of :data:`FILES` from fresh runs:

* ``verdicts``: each of the paper's claims, per world and comparator set (``rafnn compare``'s
  verdicts: every world of ``data/worlds/``, its cases, seed 0, into a temporary run store);
* ``population-verdicts``: the same claims over :data:`POPULATION_SIZE` paired plants (``rafnn
  compare --samples 30 --seed 0``), with the win rates, intervals and tests that decide them;
* ``findings-<world>``: that world's headline metrics per case × controller × gain set, and the
  deciding numbers of each verdict;
* ``population-<world>``: that world's claims over its plants, every comparison's numbers;
* ``performance``: a dated ``rafnn bench`` result, read from :data:`BENCH_RECORD`.

``--record-bench`` runs ``rafnn bench --format json`` first and stores its result there with the
date and the machine. ``--check`` rewrites nothing and exits 1 naming each stale file.
``make docs-tables`` regenerates these tables and ``docs/reference.md``; tests compare the
committed text with :func:`render_files` (``tests/test_docs_tables.py``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rafnn_cli.analysis.worlds import WorldComparison

ROOT = Path(__file__).resolve().parents[1]
FILES = ("README.md", "docs/index.md", "docs/findings.md", "docs/performance.md")
"""The files, relative to the checkout, whose generated blocks this module fills."""
BENCH_RECORD = Path("benchmarks/results/bench.json")
"""The dated ``rafnn bench`` result the performance tables are made from (relative to the checkout)."""

BLOCK = re.compile(
    r"(?P<open><!-- generated: (?P<name>[a-z0-9-]+)[^>]*-->\n)(?P<body>.*?)(?P<close><!-- end generated -->)",
    re.DOTALL,
)
CLAIM_LABELS = {
    "faster_convergence": "RAFNN converges faster than NN and PID",
    "smoother_torque": "RAFNN's torque is smoother than NN's and PID's",
    "disturbance_rejection": "RAFNN is slightly affected by the disturbance, PID seriously",
}
FINDINGS_METRICS = (
    ("window.rms_error", "RMS e [rad]"),
    ("convergence_time", "t_conv [s]"),
    ("window.torque_total_variation", "TV(τ) [N m/s]"),
)
SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
VERDICT_WORDS = {"holds": "**holds**", "fails": "does not hold", "tie": "tie", "not evaluated": "not evaluated"}
POPULATION_SIZE = 30
"""Plants per world and case of the population tables (seed 0), as ``[report.population]``."""


# --------------------------------------------------------------------------- measuring


def measure_worlds(runs: Path, jobs: int | None = None, population: int = POPULATION_SIZE) -> list[WorldComparison]:
    """Every world of ``data/worlds/`` on the claims' cases, seed 0, logs under ``runs``; then
    each world over ``population`` paired plants (seed 0; 0: none)."""
    from rafnn_cli._workers import Workers
    from rafnn_cli.analysis.claims import ClaimSettings
    from rafnn_cli.analysis.comparison import start_runs
    from rafnn_cli.analysis.population import run_population
    from rafnn_cli.analysis.worlds import finish_world, load_worlds, with_population, world_requests

    cases = list(ClaimSettings().cases)
    with Workers(jobs) as workers:
        pending = []
        for world in load_worlds(["all"]):
            world_cases, requests, roots = world_requests(world, cases, seed=0, out=runs)
            pending.append((world, world_cases, start_runs(requests, roots, reuse=True, workers=workers)))
        results = [finish_world(world, world_cases, made) for world, world_cases, made in pending]
        if population:
            results = [
                with_population(
                    result,
                    run_population(
                        result.world, result.cases, size=population, seed=0, store=runs, workers=workers, jobs=jobs
                    ),
                )
                for result in results
            ]
        return results


def record_bench(root: Path) -> Path:
    """Run ``rafnn bench --format json`` and ``benchmarks/pipeline.py --repeat 1`` (the commands,
    fresh and reused) and store both with the date and the machine; the file written."""
    completed = subprocess.run(
        [sys.executable, "-m", "rafnn_cli.cli", "bench", "--format", "json", "--quiet"],
        capture_output=True,
        text=True,
        check=True,
        cwd=root,
    )
    with tempfile.TemporaryDirectory(prefix="rafnn-docs-tables-") as folder:
        pipeline_json = Path(folder) / "pipeline.json"
        subprocess.run(
            [sys.executable, "benchmarks/pipeline.py", "--repeat", "1", "--json", str(pipeline_json)],
            capture_output=True,
            check=True,
            cwd=root,
        )
        pipeline = json.loads(pipeline_json.read_text(encoding="utf-8"))
    record = {
        "date": datetime.date.today().isoformat(),
        "machine": machine_description(),
        "command": "rafnn bench --format json",
        "result": json.loads(completed.stdout),
        "pipeline": pipeline,
    }
    path = root / BENCH_RECORD
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    temporary.replace(path)
    return path


def machine_description() -> str:
    """The processor's model name, the core count and the system, e.g. ``Intel Xeon …, 2 cores, Linux``."""
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("model name"):
                model = line.partition(":")[2].strip()
                break
    return f"{model}, {os.cpu_count()} cores, {platform.system()}"


# --------------------------------------------------------------------------- rendering


def _number(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and math.isnan(value):
        return "never"
    if isinstance(value, float) and math.isinf(value):
        return "∞"
    if abs(value) >= 10**digits:  # d.dd·10ⁿ: no more digits than measured, no "e+04"
        mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
        return f"{mantissa}·10{str(int(exponent)).translate(SUPERSCRIPTS)}"
    return f"{value:.{digits}g}"


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [_row(header), "|" + "|".join("---" for _ in header) + "|", *(_row(r) for r in rows)]


def verdict_block(worlds: Sequence[WorldComparison]) -> list[str]:
    """One row per claim, one column per world × comparator set."""
    columns = [(w, v) for w in worlds for v in w.verdicts]
    header = ["claim", *(f"{w.world.name}, {v.comparator_set}" for w, v in columns)]
    names = [claim.name for claim in columns[0][1].claims] if columns else []
    rows = []
    for index, name in enumerate(names):
        cells = [CLAIM_LABELS.get(name, name)]
        cells += [VERDICT_WORDS[v.claims[index].status] for _, v in columns]
        rows.append(cells)
    return _table(header, rows)


def _short(comparison: Any) -> str:
    """E.g. "27/30 (0.90 [0.74, 0.97], p = 1e-05)": wins of plants, win rate, interval, Holm p."""
    p = comparison.p_adjusted if comparison.p_adjusted is not None else comparison.p_value
    return (
        f"{comparison.wins}/{comparison.plants} ({comparison.win_rate:.2f} "
        f"[{comparison.win_rate_low:.2f}, {comparison.win_rate_high:.2f}], p = {p:.2g})"
    )


def population_verdict_block(worlds: Sequence[WorldComparison]) -> list[str]:
    """One row per claim, one column per world × comparator set: the verdict over the plants and,
    per rival, the pooled win rate (plants won / plants, interval, p)."""
    columns = [(w, v) for w in worlds if w.population is not None for v in w.population.verdicts]
    header = ["claim", *(f"{w.world.name}, {v.comparator_set}" for w, v in columns)]
    names = [claim.name for claim in columns[0][1].claims] if columns else []
    rows = []
    for index, name in enumerate(names):
        cells = [CLAIM_LABELS.get(name, name)]
        for _, verdict in columns:
            claim = verdict.claims[index]
            shown = [f"{c.label.split(': ', 1)[1].split(' vs ')[1]} {_short(c)}" for c in claim.pooled]
            shown += [f"{p.label}: {p.count}/{p.plants} [{p.low:.2f}, {p.high:.2f}]" for p in claim.proportions]
            shown += [f"amplitude {_short(c)}" for c in claim.comparisons if not claim.pooled]
            cells.append("<br>".join([VERDICT_WORDS[claim.verdict], *shown]))
        rows.append(cells)
    return _table(header, rows)


def population_block(result: WorldComparison) -> list[str]:
    """A world's claims over its plants: every comparison that decides a verdict, with its numbers."""
    population = result.population
    if population is None:
        return []
    rows = []
    for verdict in population.verdicts:
        for claim in verdict.claims:
            label = CLAIM_LABELS.get(claim.name, claim.name)
            parts = [(p.label, p.text()) for p in claim.proportions] + [(c.label, c.text()) for c in claim.comparisons]
            for where, text in parts or [("", claim.detail)]:
                rows.append([verdict.comparator_set, label, VERDICT_WORDS[claim.verdict], where, text])
    lines = [
        f"Over {population.size} paired plants (seed {population.seed}; Holm-adjusted over each claim's comparisons):",
        "",
    ]
    return lines + _table(["comparators", "claim", "verdict", "comparison", "numbers"], rows)


def findings_block(result: WorldComparison) -> list[str]:
    """A world's headline metrics per run, then the deciding numbers of each of its verdicts."""
    header = ["case", "controller", "gain set", *(label for _, label in FINDINGS_METRICS), "status"]
    rows = []
    for record in result.records:
        metrics = record.metrics
        values = [_number(metrics.get(name)) for name, _ in FINDINGS_METRICS]
        rows.append([record.case, record.controller, f"`{record.gain_set}`", *values, record.status])
    lines = [*_table(header, rows), ""]
    claim_rows = []
    for verdict in result.verdicts:
        for claim in verdict.claims:
            label = CLAIM_LABELS.get(claim.name, claim.name)
            claim_rows.append([verdict.comparator_set, label, VERDICT_WORDS[claim.status], claim.detail])
    return lines + _table(["comparators", "claim", "verdict", "deciding numbers"], claim_rows)


def performance_block(record: Mapping[str, Any]) -> list[str]:
    """A short table of ``rafnn bench``'s result: a run, its log, the continuous model, start-up."""
    from rafnn_cli.runner import CONTROLLER_ORDER

    result = record["result"]
    order = {name: index for index, name in enumerate(CONTROLLER_ORDER)}
    names = sorted(result["controllers"], key=lambda name: (order.get(name, len(order)), name))
    logs, store = result.get("logs", {}), result.get("store", {})
    continuous = result.get("continuous", {})
    pipeline = result.get("pipeline", {})

    def per_controller(value: Any) -> list[str]:
        return [value(name) for name in names]

    def at(table: Mapping[str, Any], name: str, key: str, scale: float = 1.0) -> str:
        entry = table.get(name, {})
        return _number(entry[key] * scale) if isinstance(entry, Mapping) and key in entry else "–"

    duration, rate = f"{result['duration_s']:g}", f"{result['rate_hz']:g}"
    per_run = pipeline.get("per_run", {})
    rows = [
        [
            f"one {duration}-s run at {rate} Hz [ms]",
            *per_controller(lambda n: at(result["controllers"], n, "ms_per_run")),
        ],
        ["its compiled loop alone [ms]", *per_controller(lambda n: at(result["controllers"], n, "loop_ms"))],
        [
            f"one {duration}-s continuous run, default gains [ms]",
            *per_controller(lambda n: at(continuous, f"{n}/default", "ms_per_run")),
        ],
        ["log write [ms]", *per_controller(lambda n: at(logs, n, "write_ms"))],
        ["verified read into a frame [ms]", *per_controller(lambda n: at(logs, n, "read_ms"))],
        ["log size [MB]", *per_controller(lambda n: at(logs, n, "bytes", 1e-6))],
        ["run and store / verified reuse [ms]", *per_controller(lambda n: _pair(store.get(n, {})))],
        ["every metric from the log [ms]", *per_controller(lambda n: at(per_run, n, "metrics_all_from_log_ms"))],
    ]
    lines = [
        f"Measured on {record['date']} on {record['machine']}, Python {result['python']}, "
        f"`{record['command']}` (medians of {result['repeat']} warm runs, `{result['case']}` case):",
        "",
        *_table(["", *(name.upper() for name in names)], rows),
        "",
    ]
    facts = []
    if "rafnn/paper" in continuous:
        facts.append(
            f"RAFNN's `paper` gains, continuous: {_number(continuous['rafnn/paper']['ms_per_run'] / 1e3)} s a run"
        )
    if "startup_version_s" in pipeline:
        facts.append(f"`rafnn --version` in a fresh process: {_number(pipeline['startup_version_s'])} s")
    if "figure_tracking_ms" in pipeline and pipeline["figure_tracking_ms"] is not None:
        facts.append(f"one tracking figure: {_number(pipeline['figure_tracking_ms'] / 1e3)} s")
    batch = pipeline.get("batch")
    if isinstance(batch, Mapping):
        facts.append(
            f"batch of {batch['size']} perturbed {batch['controller']} plants: "
            f"{_number(batch['sims_per_second'])} runs/s"
        )
    lines += [f"- {fact}." for fact in facts]
    commands = record.get("pipeline")
    if isinstance(commands, Mapping):
        rows = [
            [f"`{commands['commands'][name]}`", *(_seconds(modes.get(mode)) for mode in ("fresh", "reused"))]
            for name, modes in commands["medians"].items()
        ]
        lines += [
            "",
            f"Commands in a fresh process (`benchmarks/pipeline.py --repeat {commands['repeat']}`, "
            "wall / CPU of the command and its workers):",
            "",
            *_table(["command", "fresh store", "every log reused"], rows),
        ]
    return lines


def _seconds(entry: Mapping[str, float] | None) -> str:
    return "–" if entry is None else f"{_number(entry['wall_s'])} s / {_number(entry['cpu_s'])} s"


def _pair(entry: Mapping[str, Any]) -> str:
    if "run_and_store_ms" not in entry:
        return "–"
    return f"{_number(entry['run_and_store_ms'])} / {_number(entry['reuse_ms'])}"


def render_blocks(worlds: Sequence[WorldComparison], bench: Mapping[str, Any]) -> dict[str, list[str]]:
    """Every generated block by name."""
    blocks = {
        "verdicts": verdict_block(worlds),
        "population-verdicts": population_verdict_block(worlds),
        "performance": performance_block(bench),
    }
    for result in worlds:
        blocks[f"findings-{result.world.name}"] = findings_block(result)
        blocks[f"population-{result.world.name}"] = population_block(result)
    return blocks


def fill(text: str, blocks: Mapping[str, list[str]], where: str = "text") -> str:
    """``text`` with the body of each generated block replaced; an unknown block name is an error."""

    def replace(match: re.Match[str]) -> str:
        name = match["name"]
        if name not in blocks:
            raise ValueError(f"{where}: unknown generated block {name!r} (known: {', '.join(sorted(blocks))})")
        return match["open"] + "\n".join(blocks[name]) + "\n" + match["close"]

    return BLOCK.sub(replace, text)


def read_bench(root: Path) -> dict[str, Any]:
    record: dict[str, Any] = json.loads((root / BENCH_RECORD).read_text(encoding="utf-8"))
    return record


def render_files(root: Path, worlds: Sequence[WorldComparison]) -> dict[Path, str]:
    """Each file of :data:`FILES` as it should read, with ``worlds`` and the stored bench record."""
    blocks = render_blocks(worlds, read_bench(root))
    return {root / name: fill((root / name).read_text(encoding="utf-8"), blocks, name) for name in FILES}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rafnn_cli.docs_tables", description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkout (default: this one)")
    parser.add_argument("--check", action="store_true", help="rewrite nothing; exit 1 naming each stale file")
    parser.add_argument("--record-bench", action="store_true", help="run rafnn bench first and store its result")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes for the runs (default: the cores)")
    parser.add_argument(
        "--runs", type=Path, default=None, help="a run store to make or reuse the runs in (default: a temporary one)"
    )
    args = parser.parse_args(argv)
    if args.record_bench:
        print(f"docs-tables: {record_bench(args.root)}", file=sys.stderr)
    if args.runs is not None:
        worlds = measure_worlds(args.runs, args.jobs)
    else:
        with tempfile.TemporaryDirectory(prefix="rafnn-docs-tables-") as runs:
            worlds = measure_worlds(Path(runs), args.jobs)
    stale = []
    for path, text in render_files(args.root, worlds).items():
        if path.read_text(encoding="utf-8") != text:
            stale.append(path)
            if not args.check:
                path.write_text(text, encoding="utf-8")
    for path in stale:
        print(f"docs-tables: {'stale' if args.check else 'rewrote'} {path.relative_to(args.root)}", file=sys.stderr)
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
