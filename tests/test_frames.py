"""The frame of a run in memory (what tuning scores) equals the frame of its log (what compare reads)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.config import load_case, load_gain_set
from rafnn_cli.logs.channels import run_frame
from rafnn_cli.logs.runlog import read_run_log, write_run_log
from rafnn_cli.runner import RunRequest, execute


@pytest.mark.parametrize("columnar", [True, False])
def test_in_memory_frame_equals_the_logs_frame(tmp_path: Path, columnar: bool) -> None:
    run = execute(RunRequest(load_case("disturbance", duration=0.8), load_gain_set("rafnn"), 0))
    path = write_run_log(tmp_path / "run.mcap", run, {"case": "disturbance", "controller": "rafnn"})
    from_log = read_run_log(path, use_columnar=columnar).frame
    in_memory = run_frame(run)
    assert from_log.columns == in_memory.columns
    assert from_log.height == in_memory.height == 800
    np.testing.assert_allclose(from_log["time"].to_numpy(), in_memory["time"].to_numpy(), rtol=0, atol=1e-12)
    for name in in_memory.columns[1:]:
        np.testing.assert_array_equal(from_log[name].to_numpy(), in_memory[name].to_numpy(), err_msg=name)
