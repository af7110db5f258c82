"""A controller from a user's own package: ``examples/rafnn-pd`` registered as an entry point.

The example is put on ``sys.path`` and under the ``rafnn.controllers`` group here, in-process, so
these tests need no install; ``.ci/run`` also installs it for real (a wheel in site-packages) and
runs it through simulate, compare, tune, report and its own tests.
"""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import pytest

from rafnn_cli import controllers
from rafnn_cli.config import load_gain_set
from rafnn_cli.testing import CONTRACT
from tests.cli_helpers import assert_one_line_error, invoke

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rafnn-pd"


@pytest.fixture
def plugin(monkeypatch: pytest.MonkeyPatch) -> str:
    """The example plug-in, registered as ``pd``."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.setattr(controllers, "_entry_points", lambda: (("pd", "rafnn_pd.controller:PdController"),))
    yield "pd"
    for name in [module for module in sys.modules if module.startswith("rafnn_pd")]:
        del sys.modules[name]
    controllers._load.cache_clear()


@pytest.mark.parametrize("check", CONTRACT, ids=lambda check: check.__name__)
def test_the_example_passes_the_contract(plugin: str, check) -> None:
    check(plugin)


def test_the_example_imports_only_the_public_api() -> None:
    """A plug-in needs no private module: everything it takes from rafnn is in controllers.api or testing."""
    taken = set()
    for path in EXAMPLE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rafnn_cli"):
                taken.add(node.module)
            if isinstance(node, ast.Import):
                taken.update(alias.name for alias in node.names if alias.name.startswith("rafnn_cli"))
    assert taken == {"rafnn_cli.controllers.api", "rafnn_cli.testing"}


def test_all_controllers_include_the_plug_in(plugin: str) -> None:
    from rafnn_cli.runner import resolve_controllers

    assert resolve_controllers("all") == ["rafnn", "nn", "pid", "pd"]


def test_the_plug_ins_own_gain_sets_are_found_by_name(plugin: str) -> None:
    soft = load_gain_set("pd", "soft")

    assert soft.table["proportional"] == [3000.0, 2250.0, 900.0]
    assert soft.source == "pd plug-in: soft.toml"  # not a site-packages path: logs are the same bytes anywhere


def test_an_unknown_gain_set_of_a_plug_in_lists_the_ones_it_ships(plugin: str, tmp_path: Path) -> None:
    result = invoke("simulate", "--controller", "pd", "--gains", "pd=stiff", "--runs", tmp_path)

    assert_one_line_error(result, "--gains: unknown gain set 'stiff' for controller pd (known: default, soft)")
    assert not any(tmp_path.iterdir())


def test_simulate_runs_the_plug_in_with_its_gain_set(plugin: str, tmp_path: Path) -> None:
    result = invoke(
        "simulate", "--controller", "pd", "--gains", "pd=soft", "--case", "payload", "--duration", "0.5",
        "--runs", tmp_path, "--format", "json",
    )  # fmt: skip

    assert result.exit_code == 0, result.stderr
    (record,) = json.loads(result.stdout)
    assert record["controller"] == "pd" and record["status"] == "completed"
    assert record["gain_set"] == "soft"


def test_tune_searches_the_plug_ins_own_space(plugin: str, tmp_path: Path) -> None:
    result = invoke(
        "tune", "--controller", "pd", "--trials", "2", "--set", "case.duration=1.5", "--out", tmp_path, "--quiet",
        "--format", "json",
    )  # fmt: skip

    assert result.exit_code == 0, result.stderr
    (summary,) = json.loads(result.stdout)
    assert summary["controller"] == "pd"
    assert summary["space"] == "pd plug-in: pd.toml"
    assert (tmp_path / "pd" / "best.toml").is_file()


def test_the_examples_report_pipeline_has_the_plug_in(plugin: str) -> None:
    from rafnn_cli.report.pipeline import load_pipeline

    pipeline = load_pipeline(str(EXAMPLE / "report.toml"))

    assert list(pipeline.gain_sets) == ["rafnn", "nn", "pid", "pd"]
    assert pipeline.gain_sets["pd"].source == "pd plug-in: default.toml"
