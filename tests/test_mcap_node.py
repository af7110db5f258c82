"""rafnn's logs read by a second, independent MCAP implementation: Foxglove's ``@mcap/core``.

``tests/node/read_mcap.mjs`` (Node, packages pinned by ``tests/node/package-lock.json``) opens
each log with ``McapIndexedReader``, the reader the Foxglove app uses for indexed files, reads
every message through the index (it refuses a message whose log time differs from its index
entry) and again front to back, checks the chunks' and the summary's time ranges and counts, and
prints a JSON summary. Here it reads a log of every controller in each time model (sampled and
continuous), a ROS 2 export and the partial log of a diverged run, and its per-channel message
counts and first and last log times must equal the project's reader's (``scan_log``, and the
frame of ``read_run_log`` decoded from the messages).

Needs ``node`` and ``npm ci`` run in ``tests/node`` (``.ci/run`` does both). Without them the
tests are skipped with the reason; with ``RAFNN_REQUIRE_SERVICES=1`` (CI) they fail instead.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rafnn_cli.logs import _mcap_bulk
from rafnn_cli.logs.integrity import scan_log
from rafnn_cli.logs.runlog import read_log_metadata, read_run_log
from tests.cli_helpers import invoke

NODE_FOLDER = Path(__file__).parent / "node"
SCRIPT = NODE_FOLDER / "read_mcap.mjs"
CONTROLLERS = ("rafnn", "nn", "pid")


@pytest.fixture(scope="module")
def node() -> str:
    """The ``node`` executable, with ``@mcap/core`` installed beside the script."""
    node = shutil.which("node")
    if node is None:
        reason = "no `node` on PATH (.ci/run installs nodejs and npm)"
    elif not (NODE_FOLDER / "node_modules" / "@mcap" / "core").is_dir():
        reason = f"no {NODE_FOLDER / 'node_modules'}: run `npm ci` in tests/node (.ci/run does)"
    else:
        return node
    if os.environ.get("RAFNN_REQUIRE_SERVICES") == "1":
        pytest.fail(f"RAFNN_REQUIRE_SERVICES=1: {reason}")
    pytest.skip(reason)


def read_with_node(node: str, paths: list[Path]) -> tuple[dict[str, dict[str, Any]], str, int]:
    """Each file's summary (by path) as the Node reader prints it, its stderr and exit code."""
    done = subprocess.run(
        [node, str(SCRIPT), *map(str, paths)], capture_output=True, text=True, timeout=300, check=False
    )
    summaries = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    return {summary["path"]: summary for summary in summaries}, done.stderr, done.returncode


def _simulate(runs: Path, *arguments: str | Path, controller: str = "all") -> dict[str, Path]:
    result = invoke("simulate", "--controller", controller, "--runs", runs, "--format", "json", "-q", *arguments)
    assert result.exit_code == 0, result.stderr
    return {record["controller"]: Path(record["log"]) for record in json.loads(result.stdout)}


def _diverged_log(folder: Path) -> Path:
    gains = folder / "weak.toml"
    gains.write_text(
        'controller = "pid"\nproportional = 1.0\nintegral = 0.0\nderivative = 0.0\n'
        "output_limit = 300.0\nintegral_limit = 1.0\n"
    )
    result = invoke(
        "simulate", "--controller", "pid", "--gains", gains, "--duration", "3", "--runs", folder / "runs",
        "--set", "case.max_position_error=0.3", "--format", "json", "-q",
    )  # fmt: skip
    assert result.exit_code == 1, result.stderr
    (record,) = json.loads(result.stdout)
    assert record["status"] == "diverged"
    return Path(record["log"])


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Name → log: every controller sampled (6 s: more than one chunk) and continuous, a ROS 2
    export of the RAFNN log, a diverged run's partial log."""
    folder = tmp_path_factory.mktemp("node-logs")
    sampled = _simulate(folder / "runs", "--duration", "6")
    continuous = _simulate(folder / "runs", "--duration", "1.5", "--rate", "continuous")
    logs = {f"{name} sampled": path for name, path in sampled.items()}
    logs.update({f"{name} continuous": path for name, path in continuous.items()})
    ros2 = folder / "rafnn-ros2.mcap"
    result = invoke("export", sampled["rafnn"], "--ros2", ros2)
    assert result.exit_code == 0, result.stderr
    logs["rafnn ROS 2 export"] = ros2
    logs["pid diverged (partial)"] = _diverged_log(folder)
    return logs


@pytest.fixture(scope="module")
def node_read(node: str, logs: dict[str, Path]) -> tuple[dict[str, dict[str, Any]], str, int]:
    return read_with_node(node, list(logs.values()))


LOG_NAMES = [f"{name} {model}" for model in ("sampled", "continuous") for name in CONTROLLERS]
LOG_NAMES += ["rafnn ROS 2 export", "pid diverged (partial)"]


@pytest.mark.parametrize("name", LOG_NAMES)
def test_foxglove_reads_the_log_as_the_project_does(
    node_read: tuple[dict[str, dict[str, Any]], str, int], logs: dict[str, Path], name: str
) -> None:
    summaries, stderr, _code = node_read
    path = logs[name]
    assert str(path) in summaries, [line for line in stderr.splitlines() if str(path) in line]  # why refused
    summary = summaries[str(path)]
    scan = scan_log(path)
    project = {
        scan.channels[channel].topic: (span.count, span.first_log_time, span.last_log_time)
        for channel, span in scan.channel_messages.items()
    }
    foxglove = {
        topic: (entry["count"], int(entry["first_log_time"]), int(entry["last_log_time"]))
        for topic, entry in summary["topics"].items()
    }
    assert foxglove == project
    assert scan.statistics is not None and summary["message_count"] == scan.statistics.message_count
    assert summary["chunk_count"] == scan.chunk_count
    assert scan.chunk_count > 1 or not name.endswith("sampled")  # the chunks' time ranges meet
    joint_states, first, last = foxglove["/joint_states"]
    frame = read_run_log(path, use_columnar=False).frame  # decoded from the messages
    assert frame.height == joint_states
    assert frame["time"][-1] == (last - first) / 1e9
    if "ROS 2" in name:
        assert summary["profile"] == "ros2" and {e["message_encoding"] for e in summary["topics"].values()} == {"cdr"}
        return
    metadata = read_log_metadata(path)
    assert first == metadata["start_epoch_ns"]  # the first sample at the start epoch, exactly
    if "diverged" in name:
        assert metadata["status"] == "diverged" and frame["time"][-1] < 3.0


def test_foxglove_refuses_a_log_with_a_float_rounded_index(
    node: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The check can fail: a log whose index times went through float64, as the writer once made
    them, is refused by the Node reader (and by the project's, see test_log_index.py)."""

    def float_rounded(times: np.ndarray, offsets: np.ndarray) -> bytes:
        return np.column_stack((times, offsets)).astype("<u8").tobytes()

    monkeypatch.setattr(_mcap_bulk, "message_index_entries", float_rounded)
    (bad,) = _simulate(tmp_path / "runs", "--duration", "1", controller="pid").values()
    monkeypatch.undo()
    summaries, stderr, code = read_with_node(node, [bad])
    assert code == 1 and not summaries
    assert stderr.startswith(f"error: {bad}: ") and len(stderr.strip().splitlines()) == 1, stderr
