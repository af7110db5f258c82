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
* ``performance``: a dated ``rafnn bench`` result, read from :data:`BENCH_RECORD`;
* ``tuned-<world>`` and ``tuned``: the equal budget tuned per world, read from the results
  folder :data:`TUNED_RESULTS` that ``python -m rafnn_cli.tuning.worlds`` writes (the budget per
  case, each controller's tuned numbers over the seeds, the claims per seed).

``--record-bench`` runs ``rafnn bench --format json`` first and stores its result there with the
date and the machine; ``--record-fresh-clone`` runs ``benchmarks/fresh_clone.py`` (``make report``
on a fresh clone, step by step) and stores its times there too. ``--tuned-only`` rewrites only the
tuned tables (nothing runs). ``--check`` rewrites nothing and exits 1 naming each stale file.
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
FILES = ("README.md", "docs/index.md", "docs/findings.md", "docs/performance.md", "docs/tuning.md")
"""The files, relative to the checkout, whose generated blocks this module fills."""
BENCH_RECORD = Path("benchmarks/results/bench.json")
"""The dated ``rafnn bench`` result the performance tables are made from (relative to the checkout)."""
TUNED_RESULTS = Path("benchmarks/results/tuned")
"""The per-world equal-budget results the tuned tables are made from (relative to the checkout)."""
TUNED_METRICS = (
    ("window.rms_error", "RMS e [rad]"),
    ("convergence_time", "t_conv [s]"),
    ("window.torque_total_variation", "TV(τ) [N m/s]"),
    ("window.excess_torque_variation", "TV(τ − τ*) [N m/s]"),
)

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


def record_fresh_clone(root: Path) -> Path:
    """Run ``benchmarks/fresh_clone.py`` and store its times in :data:`BENCH_RECORD` (``fresh_clone``,
    with the date); the file written."""
    with tempfile.TemporaryDirectory(prefix="rafnn-docs-tables-") as folder:
        times = Path(folder) / "fresh_clone.json"
        subprocess.run(
            [sys.executable, "benchmarks/fresh_clone.py", "--json", str(times)],
            capture_output=True,
            check=True,
            cwd=root,
        )
        measured = json.loads(times.read_text(encoding="utf-8"))
    path = root / BENCH_RECORD
    record = json.loads(path.read_text(encoding="utf-8"))
    record["fresh_clone"] = {"date": datetime.date.today().isoformat(), "machine": machine_description(), **measured}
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
    clone = record.get("fresh_clone")
    if isinstance(clone, Mapping):
        facts.append(
            f"`make report` on a fresh clone ({clone['date']}): {_number(clone['total']['wall_s'])} s, of which "
            f"the packages {_number(clone['packages']['wall_s'])} s (pip's cache warm), numba's kernels "
            f"{_number(clone['kernels']['wall_s'])} s and the report {_number(clone['report']['wall_s'])} s"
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


def _spread(value: Mapping[str, Any] | None, percent: bool = False) -> str:
    """Median [min, max] CI [95 % bootstrap interval of the median], each as :func:`_number`
    writes it (``percent``: a relative change, in % with one decimal)."""
    if value is None:
        return "–"

    def number(x: float) -> str:
        return f"{100 * x:+.1f}" if percent else _number(x)

    low, high = value["interval"]
    text = (
        f"{number(value['median'])} [{number(value['min'])}, {number(value['max'])}] CI [{number(low)}, {number(high)}]"
    )
    return f"{text}, {value['missing']} never" if value.get("missing") else text


def _trials(row: Mapping[str, Any]) -> str:
    completes = [seed["complete"] for seed in row["seeds"].values()]
    return str(min(completes)) if min(completes) == max(completes) else f"{min(completes)}–{max(completes)}"


def tuned_world_block(document: Mapping[str, Any]) -> list[str]:
    """One world's equal budget: the budget per case, each controller's tuned numbers over the
    seeds beside its search dimension, the claim metrics of the tuned gains, the claims per seed."""
    from rafnn_cli.analysis.torque_budget import CaseBudget, grouped
    from rafnn_cli.analysis.tuned_worlds import smaller_run_note

    run = document["run"]
    seeds = ", ".join(str(seed) for seed in run["seeds"])
    lines = [
        f"{document['world']['name']} world, {document['world']['time_model']}: {len(run['seeds'])} seeds "
        f"({seeds}) × {run['trials']} trials per controller, objective {run['objective']} (`{run['command']}`).",
        "Each number: median over the seeds [min, max] CI [95 % bootstrap interval of the median].",
        *([note] if (note := smaller_run_note(document)) else []),
        "",
        *_table(
            ["case", "TV(τ*) [N m/s]", "budget"],
            [
                [
                    row["case"],
                    grouped(row["ideal_torque_total_variation"]),
                    CaseBudget(row["case"], row["ideal_torque_total_variation"], row["factor"]).text(),
                ]
                for row in document["budget"]
            ],
        ),
        "",
    ]
    rows = [
        [
            name,
            f"`{row['start']}`",
            str(row["search_dimension"]),
            _trials(row),
            _spread(row["spread"]["objective"]),
            _spread(row["spread"]["improvement"], percent=True),
        ]
        for name, row in document["controllers"].items()
    ]
    lines += _table(["controller", "start", "search dimension", "trials", "objective", "change [%]"], rows)
    shown = [
        (metric, label)
        for metric, label in TUNED_METRICS
        if any(
            metrics.get(metric) is not None
            for row in document["controllers"].values()
            for metrics in row["spread"]["metrics"].values()
        )
    ]
    metric_rows = []
    for name, row in document["controllers"].items():
        for case, metrics in row["spread"]["metrics"].items():
            metric_rows.append([case, name, *(_spread(metrics.get(metric)) for metric, _ in shown)])
    lines += ["", *_table(["case", "controller", *(label for _, label in shown)], metric_rows), ""]
    counts = document["claim_counts"]
    claim_rows = [
        [
            CLAIM_LABELS.get(name, name),
            f"{c['holds']} of {len(document['claims'])}",
            str(c["fails"]),
            str(c["not evaluated"]),
        ]
        for name, c in counts.items()
    ]
    return lines + _table(["claim, each seed's tuned gains", "holds", "does not hold", "not evaluated"], claim_rows)


def tuned_summary_block(documents: Sequence[Mapping[str, Any]]) -> list[str]:
    """Per world and controller: the tuned objective over the seeds, its search dimension, and the
    number of seeds at which each claim holds."""
    from rafnn_cli.analysis.tuned_worlds import smaller_run_note

    rows = []
    for document in documents:
        run = document["run"]
        for name, row in document["controllers"].items():
            rows.append(
                [
                    f"{document['world']['name']} ({document['world']['time_model']})",
                    name,
                    str(row["search_dimension"]),
                    f"{len(run['seeds'])} × {_trials(row)}",
                    _spread(row["spread"]["objective"]),
                ]
            )
    header = ["world", "controller", "search dimension", "seeds × trials", "objective: mean RMS e over the cases [rad]"]
    lines = _table(header, rows)
    for document in documents:
        held = [
            f"{name.replace('_', ' ')} {c['holds']} of {len(document['claims'])}"
            for name, c in document["claim_counts"].items()
        ]
        lines.append("")
        lines.append(f"- {document['world']['name']}: the claims hold at {', '.join(held)} seeds.")
        note = smaller_run_note(document)
        if note:
            lines.append(f"  {note}")
    return lines


def render_blocks(
    worlds: Sequence[WorldComparison], bench: Mapping[str, Any], tuned: Sequence[Mapping[str, Any]] = ()
) -> dict[str, list[str]]:
    """Every generated block by name."""
    blocks = {
        "verdicts": verdict_block(worlds),
        "population-verdicts": population_verdict_block(worlds),
        "performance": performance_block(bench),
    }
    for result in worlds:
        blocks[f"findings-{result.world.name}"] = findings_block(result)
        blocks[f"population-{result.world.name}"] = population_block(result)
    if tuned:
        blocks["tuned"] = tuned_summary_block(tuned)
    for document in tuned:
        blocks[f"tuned-{document['world']['name']}"] = tuned_world_block(document)
    return blocks


def read_tuned(root: Path) -> list[dict[str, Any]]:
    """The committed per-world equal-budget results (none: an empty list)."""
    from rafnn_cli.analysis.tuned_worlds import is_results_folder, read_results

    folder = root / TUNED_RESULTS
    return read_results(folder) if is_results_folder(folder) else []


def fill(text: str, blocks: Mapping[str, list[str]], where: str = "text", only: str | None = None) -> str:
    """``text`` with the body of each generated block replaced; an unknown block name is an error.
    ``only``: replace only the blocks whose name starts with it (the others are kept as they are)."""

    def replace(match: re.Match[str]) -> str:
        name = match["name"]
        if only is not None and not name.startswith(only):
            return match[0]
        if name not in blocks:
            raise ValueError(f"{where}: unknown generated block {name!r} (known: {', '.join(sorted(blocks))})")
        return match["open"] + "\n".join(blocks[name]) + "\n" + match["close"]

    return BLOCK.sub(replace, text)


def read_bench(root: Path) -> dict[str, Any]:
    record: dict[str, Any] = json.loads((root / BENCH_RECORD).read_text(encoding="utf-8"))
    return record


def render_files(root: Path, worlds: Sequence[WorldComparison], only: str | None = None) -> dict[Path, str]:
    """Each file of :data:`FILES` as it should read, with ``worlds``, the stored bench record and
    the tuned results (``only``: the blocks whose name starts with it, see :func:`fill`)."""
    blocks = render_blocks(worlds, read_bench(root), read_tuned(root))
    return {root / name: fill((root / name).read_text(encoding="utf-8"), blocks, name, only) for name in FILES}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rafnn_cli.docs_tables", description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkout (default: this one)")
    parser.add_argument("--check", action="store_true", help="rewrite nothing; exit 1 naming each stale file")
    parser.add_argument("--record-bench", action="store_true", help="run rafnn bench first and store its result")
    parser.add_argument(
        "--record-fresh-clone", action="store_true", help="time `make report` on a fresh clone first and store it"
    )
    parser.add_argument("--jobs", type=int, default=None, help="worker processes for the runs (default: the cores)")
    parser.add_argument(
        "--tuned-only", action="store_true", help=f"only the tuned tables, from {TUNED_RESULTS} (nothing runs)"
    )
    parser.add_argument(
        "--runs", type=Path, default=None, help="a run store to make or reuse the runs in (default: a temporary one)"
    )
    args = parser.parse_args(argv)
    if args.record_bench:
        print(f"docs-tables: {record_bench(args.root)}", file=sys.stderr)
    if args.record_fresh_clone:
        print(f"docs-tables: {record_fresh_clone(args.root)}", file=sys.stderr)
    if args.tuned_only:
        worlds: list[WorldComparison] = []
    elif args.runs is not None:
        worlds = measure_worlds(args.runs, args.jobs)
    else:
        with tempfile.TemporaryDirectory(prefix="rafnn-docs-tables-") as runs:
            worlds = measure_worlds(Path(runs), args.jobs)
    stale = []
    for path, text in render_files(args.root, worlds, only="tuned" if args.tuned_only else None).items():
        if path.read_text(encoding="utf-8") != text:
            stale.append(path)
            if not args.check:
                path.write_text(text, encoding="utf-8")
    for path in stale:
        print(f"docs-tables: {'stale' if args.check else 'rewrote'} {path.relative_to(args.root)}", file=sys.stderr)
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
