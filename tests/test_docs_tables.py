"""The tables of numbers in README.md and docs/ are what the code produces (rafnn_cli.docs_tables)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from rafnn_cli import docs_tables

ROOT = Path(__file__).resolve().parent.parent
STALE = "stale: run `python -m rafnn_cli.docs_tables` (or `make docs-tables`) and commit the result"


def _blocks(text: str) -> dict[str, str]:
    return {match["name"]: match["body"] for match in docs_tables.BLOCK.finditer(text)}


def test_every_file_has_its_generated_blocks() -> None:
    found = {name: set(_blocks((ROOT / name).read_text(encoding="utf-8"))) for name in docs_tables.FILES}
    assert {"verdicts", "population-verdicts", "performance"} <= found["README.md"]
    assert "verdicts" in found["docs/index.md"]
    assert {"verdicts", "population-verdicts", "findings-paper", "findings-rig"} <= found["docs/findings.md"]
    assert {"population-paper", "population-rig"} <= found["docs/findings.md"]
    assert "performance" in found["docs/performance.md"]
    assert "tuned" in found["README.md"]
    assert {"tuned-paper", "tuned-rig"} <= found["docs/tuning.md"]


def test_the_bench_record_says_when_and_where() -> None:
    record = json.loads((ROOT / docs_tables.BENCH_RECORD).read_text(encoding="utf-8"))
    assert record["date"] and record["machine"] and record["command"].startswith("rafnn bench")
    assert set(record["result"]["controllers"]) == {"rafnn", "nn", "pid"}
    assert set(record["pipeline"]["medians"]) == {"compare", "report"}


def test_the_performance_tables_are_current() -> None:
    block = "\n".join(docs_tables.performance_block(docs_tables.read_bench(ROOT))) + "\n"
    for name in ("README.md", "docs/performance.md"):
        assert _blocks((ROOT / name).read_text(encoding="utf-8"))["performance"] == block, f"{name}: {STALE}"


def test_the_tuned_tables_are_current() -> None:
    """The README's and docs/tuning.md's tuned results are what the committed per-world results
    (benchmarks/results/tuned, written by python -m rafnn_cli.tuning.worlds) give."""
    tuned = docs_tables.read_tuned(ROOT)
    assert {document["world"]["name"] for document in tuned} == {"paper", "rig"}
    blocks = docs_tables.render_blocks([], docs_tables.read_bench(ROOT), tuned)
    for name, block in (("README.md", "tuned"), ("docs/tuning.md", "tuned-paper"), ("docs/tuning.md", "tuned-rig")):
        body = _blocks((ROOT / name).read_text(encoding="utf-8"))[block]
        assert body == "\n".join(blocks[block]) + "\n", f"{name} ({block}): {STALE}"


@pytest.mark.slow
def test_the_verdict_and_findings_tables_are_current(tmp_path: Path) -> None:
    """Every world's runs made afresh (seed 0, the claims' cases): the committed text must match."""
    worlds = docs_tables.measure_worlds(tmp_path, jobs=2)
    for path, text in docs_tables.render_files(ROOT, worlds).items():
        assert path.read_text(encoding="utf-8") == text, f"{path.relative_to(ROOT)}: {STALE}"


def test_fill_replaces_only_the_block_bodies() -> None:
    text = "before\n<!-- generated: verdicts (x) -->\nold\nlines\n<!-- end generated -->\nafter\n"
    filled = docs_tables.fill(text, {"verdicts": ["| a |", "|---|"]})
    assert filled == "before\n<!-- generated: verdicts (x) -->\n| a |\n|---|\n<!-- end generated -->\nafter\n"
    assert docs_tables.fill(filled, {"verdicts": ["| a |", "|---|"]}) == filled


def test_an_unknown_block_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=re.escape("page.md: unknown generated block 'nothing'")):
        docs_tables.fill("<!-- generated: nothing -->\n<!-- end generated -->", {"verdicts": []}, "page.md")


def test_numbers_are_written_as_measured() -> None:
    assert docs_tables._number(0.013847) == "0.0138"
    assert docs_tables._number(float("nan")) == "never"
    assert docs_tables._number(None) == "–"
    assert docs_tables._number(10587.3) == "1.06·10⁴"
    assert docs_tables._number(874.26) == "874"
    assert docs_tables._number(1000.0) == "1.00·10³"


def test_the_metrics_page_gives_the_codes_defaults() -> None:
    """docs/metrics.md's settings table and its API line state MetricsSettings' defaults."""
    from rafnn_cli.analysis.metrics import MetricsSettings

    text = (ROOT / "docs" / "metrics.md").read_text(encoding="utf-8")
    defaults = MetricsSettings()
    api = re.search(r"MetricsSettings\((?P<arguments>[^)]*)\)", text)
    assert api is not None, "docs/metrics.md: no MetricsSettings(...) line"
    stated = dict(re.findall(r"(\w+)=([^,\s]+)", api["arguments"]))
    settings = text[text.index("## Settings") :]
    settings = settings[: settings.index("\n## ", 1)]
    rows = dict(re.findall(r"^\| `(\w+)` *\| (\S+) *\|", settings, re.MULTILINE))
    assert stated.keys() == rows.keys() >= {"window_start", "convergence_threshold", "cutoff_frequency"}
    for name in stated:
        assert stated[name] == rows[name] == repr(getattr(defaults, name)), f"docs/metrics.md: {name}"
