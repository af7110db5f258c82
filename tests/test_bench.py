"""`rafnn bench` reports every pipeline stage beside the kernel's numbers (values are not asserted)."""

from __future__ import annotations

import json
import math
import re

from tests.cli_helpers import invoke


def test_bench_json_has_every_stage() -> None:
    result = invoke(
        "bench", "--controller", "pid", "--repeat", "1", "--duration", "0.3", "--no-cold", "--format", "json"
    )
    assert result.exit_code == 0, result.stderr
    document = json.loads(result.stdout)
    stages = document["pipeline"]
    numbers = [
        document["controllers"]["pid"]["ms_per_run"],
        document["controllers"]["pid"]["loop_ms"],
        document["controllers"]["pid"]["loop_in_run_ms"],
        document["controllers"]["pid"]["python_ms"],
        document["logs"]["pid"]["write_ms"],
        document["logs"]["pid"]["write_thread_ms"],
        document["logs"]["pid"]["read_ms"],
        document["logs"]["pid"]["bytes"],
        stages["startup_version_s"],
        stages["startup_compare_imports_s"],
        stages["per_run"]["pid"]["metrics_headline_lean_ms"],
        stages["per_run"]["pid"]["metrics_all_from_log_ms"],
        stages["figure_tracking_ms"],
        document["store"]["pid"]["reuse_and_read_ms"],
        document["store"]["pid"]["metrics_kept_ms"],
        stages["batch"]["sims_per_second"],
        stages["batch_per_controller"]["pid"]["sims_per_second"],
    ]
    assert all(isinstance(value, int | float) and math.isfinite(value) and value > 0 for value in numbers)


def test_bench_text_names_the_stages() -> None:
    result = invoke("bench", "--controller", "pid", "--repeat", "1", "--duration", "0.3", "--no-cold")
    assert result.exit_code == 0, result.stderr
    for word in ("ms/run", "write", "read", "start-up", "metrics", "figure", "batch", "one pass", "kept metrics"):
        assert word in result.stdout, word
    (log_line,) = [line for line in result.stdout.splitlines() if line.strip().startswith("log pid")]
    assert re.search(r"\d\.\d\d MB +write +\d+\.\d ms", log_line), log_line  # the log's size and write time
