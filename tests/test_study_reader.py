"""The report reads what `rafnn tune` really writes (not only a hand-made folder)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rafnn_cli.errors import InputError
from rafnn_cli.report.tuning_folder import read_tuning_folder
from tests.cli_helpers import invoke


def test_report_reads_a_real_tune_output(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    result = invoke(
        "tune", "--controller", "pid", "--case", "payload", "--trials", "4", "--set", "case.duration=1.5",
        "--out", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    for where in (out, out / "pid", out / "pid" / "summary.json"):
        study = read_tuning_folder(where)
        assert study.summary["controller"] == "pid"
        assert len(study.numbers) == 4
        assert study.best_gains is not None and study.best_gains.controller == "pid"


def test_several_studies_must_be_named(tmp_path: Path) -> None:
    for name in ("pid", "nn"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps({"controller": name}))
    with pytest.raises(InputError, match="several studies"):
        read_tuning_folder(tmp_path)
