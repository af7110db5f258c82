"""The installed wheel, not the checkout, renders the report (templates, data and pipelines inside it).

Builds the wheel with the project's own backend (no network, no build isolation), installs it
with ``--no-deps --target`` into a temporary folder that is put first on ``PYTHONPATH`` (the
dependencies come from the test's environment), and runs ``python -m rafnn_cli.cli report``
from a working directory outside the checkout.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.report_helpers import write_quick_pipeline

pytestmark = pytest.mark.slow
CHECKOUT = Path(__file__).resolve().parents[1]


def _run(command: list[str], cwd: Path, env: dict[str, str], timeout: float = 300) -> subprocess.CompletedProcess:
    completed = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert completed.returncode == 0, (command, completed.stdout[-2000:], completed.stderr[-4000:])
    return completed


def test_installed_wheel_renders_the_report_from_its_own_templates(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAFNN_TEST_CHROMIUM")}
    wheels = tmp_path / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--quiet",
            "-w",
            str(wheels),
            str(CHECKOUT),
        ],
        tmp_path,
        env,
    )
    (wheel,) = wheels.glob("rafnn-*.whl")
    site = tmp_path / "site"
    _run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(site), str(wheel)],
        tmp_path,
        env,
    )

    env["PYTHONPATH"] = str(site)
    where = _run(
        [
            sys.executable,
            "-c",
            "import rafnn_cli; from rafnn_cli._resources import resource_dir; "
            "print(rafnn_cli.__file__); print(resource_dir('templates'))",
        ],
        tmp_path,
        env,
    ).stdout.split()
    assert all(Path(p).resolve().is_relative_to(site.resolve()) for p in where), where
    assert not any(Path(p).resolve().is_relative_to(CHECKOUT) for p in where), where
    assert (Path(where[1]) / "report.html.j2").is_file()

    work = tmp_path / "elsewhere"
    pipeline = write_quick_pipeline(work)
    _run([sys.executable, "-m", "rafnn_cli.cli", "report", "--pipeline", str(pipeline), "--out", "report"], work, env)
    page = (work / "report" / "index.html").read_text(encoding="utf-8")
    assert 'data-figure="fig6"' in page and 'data-figure="fig7-simulation"' in page
    assert "Reading of the paper" in page
    assert "not a git checkout" in page  # the installed copy is not the checkout
    assert (work / "report" / "metrics.json").is_file()
