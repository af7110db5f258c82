"""``compare`` and ``report`` end their process without the interpreter's teardown: still every
byte of output, the exit code, and the one-line error."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ENTRY = "from rafnn_cli.cli import main; main()"


def _rafnn(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", ENTRY, *map(str, args)], capture_output=True, text=True, timeout=600, check=False
    )


@pytest.mark.slow
def test_compare_output_and_exit_codes_survive_the_quick_ending(tmp_path: Path) -> None:
    common = ("compare", "--world", "none", "--set", "case.duration=0.3", "--runs", tmp_path / "runs", "--quiet")
    done = _rafnn(*common, "--format", "json", "--controller", "pid")
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)  # every byte of a ~10 kB document through a pipe
    assert len(document["records"]) == 3
    baseline = tmp_path / "baseline.json"
    assert _rafnn(*common, "--controller", "pid", "--save-baseline", baseline).returncode == 0
    worse = json.loads(baseline.read_text())
    for record in worse["records"]:
        metrics = record["metrics"]  # nothing can be as good as 0
        record["metrics"] = {k: [0.0] * len(v) if isinstance(v, list) else 0.0 for k, v in metrics.items()}
    baseline.write_text(json.dumps(worse))
    gated = _rafnn(*common, "--controller", "pid", "--baseline", baseline)
    assert gated.returncode == 1 and gated.stdout.strip()
    bad = _rafnn(*common, "--controller", "nope")
    assert bad.returncode == 2 and bad.stderr.startswith("error: --controller") and len(bad.stderr.splitlines()) == 1
