"""One CLI style: the --format vocabulary, stable JSON shapes, one-line usage errors, units in --help,
progress on stderr (Rich on a terminal, silenced by --quiet), a log measured with its case's settings."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from rafnn_cli._output import Progress
from rafnn_cli.cli import app
from tests.cli_helpers import assert_one_line_error, invoke


@pytest.fixture(scope="module")
def two_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    runs = tmp_path_factory.mktemp("style") / "runs"
    for case in ("simulation", "payload"):
        result = invoke("simulate", "--case", case, "--controller", "pid", "--duration", "1.5", "--runs", runs)
        assert result.exit_code == 0, result.stderr
    return [next((runs / case / "pid").glob("*.mcap")) for case in ("simulation", "payload")]


def test_metrics_renders_every_format(two_logs: list[Path]) -> None:
    markdown = invoke("metrics", *two_logs, "--format", "markdown")
    assert markdown.exit_code == 0, markdown.stderr
    lines = markdown.stdout.splitlines()
    assert lines[0].startswith(f"| metric | unit | {two_logs[0].name} | {two_logs[1].name} |") and set(lines[1]) <= {
        "|",
        "-",
    }
    text = invoke("metrics", *two_logs, "--format", "text")
    assert text.stdout.splitlines()[0].split()[:2] == ["metric", "unit"] and "|" not in text.stdout
    csv = invoke("metrics", *two_logs, "--format", "csv")
    assert csv.stdout.splitlines()[0].startswith("log,") and len(csv.stdout.splitlines()) == 3


@pytest.mark.parametrize("count", [1, 2])
def test_json_is_a_list_whatever_the_count(two_logs: list[Path], count: int) -> None:
    result = invoke("metrics", *two_logs[:count], "--format", "json")
    entries = json.loads(result.stdout)
    assert isinstance(entries, list) and len(entries) == count
    assert all(set(entry) == {"log", "metadata", "settings", "metrics"} for entry in entries)


def test_simulate_json_is_a_list_of_runs(tmp_path: Path) -> None:
    result = invoke("simulate", "--controller", "pid", "--duration", "0.5", "--runs", tmp_path, "--format", "json")
    (run,) = json.loads(result.stdout)
    assert run["case"] == "simulation" and run["controller"] == "pid"


def test_a_format_a_command_cannot_render_is_a_usage_error(tmp_path: Path) -> None:
    assert_one_line_error(invoke("simulate", "--runs", tmp_path, "--format", "csv"), "--format", "text, json")
    assert list(tmp_path.iterdir()) == []


COMMANDS = sorted(typer.main.get_command(app).commands)


def test_every_command_is_covered() -> None:
    assert {"simulate", "compare", "metrics", "bench", "tune", "report"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_a_usage_error_is_one_line(command: str) -> None:
    assert_one_line_error(invoke(command, "--no-such-option"), "--no-such-option", "no such option")


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("metrics",), ("logs", "missing argument")),
        (("compare", "--tolerance"), ("--tolerance", "requires an argument", "rafnn compare --help")),
        (("tune", "--trials", "many"), ("--trials", "integer")),
        (("no-such-command",), ("No such command",)),
    ],
)
def test_usage_errors_name_what_is_wrong(args: tuple[str, ...], fragments: tuple[str, ...]) -> None:
    assert_one_line_error(invoke(*args), *fragments)


def test_help_keeps_the_units() -> None:
    result = invoke("simulate", "--help")
    assert result.exit_code == 0
    assert "Simulated time [s]." in result.stdout and "sample rate [Hz]" in result.stdout
    assert "[rad]" in invoke("metrics", "--help").stdout


SUMMARY_LIMIT = 45  # Click's default cut of a command's summary (with "..."); less on a narrow terminal


def test_help_lists_every_command_summary_whole() -> None:
    """Each command's (and sub-command's) first docstring line is its summary in its group's
    ``--help``; Click cuts a longer one with "...", so every first line fits within the limit."""
    pending: list[tuple[tuple[str, ...], typer.core.TyperGroup]] = [((), typer.main.get_command(app))]
    listed = 0
    while pending:
        path, group = pending.pop()
        shown = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "80"}).stdout
        listing = shown.split("\nCommands:\n", 1)[1]  # the usage line above ends in "[ARGS]..."
        assert "..." not in listing and "…" not in listing, listing
        for name, command in group.commands.items():
            summary = (command.help or "").splitlines()[0]
            assert 0 < len(summary) <= SUMMARY_LIMIT, (name, len(summary), summary)
            assert command.get_short_help_str(SUMMARY_LIMIT) == summary, name  # e.g. no "Figs." inside
            assert re.search(rf"^  {re.escape(name)} +{re.escape(summary)}$", listing, re.MULTILINE), listing
            if isinstance(command, typer.core.TyperGroup):
                pending.append(((*path, name), command))
            listed += 1
    assert listed >= len(COMMANDS)


def test_metrics_measures_a_rafnn_log_with_its_case_settings(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    short = ("--case", "disturbance", "--controller", "pid", "--set", "case.duration=2.0", "--runs", runs)
    compared = invoke("compare", *short, "--format", "json")
    assert compared.exit_code == 0, compared.stderr
    (record,) = json.loads(compared.stdout)["records"]
    (entry,) = json.loads(invoke("metrics", record["log"], "--format", "json").stdout)
    assert entry["settings"]["convergence_threshold"] == 0.05 and entry["settings"]["disturbance_onset"] == 0.5
    assert entry["metrics"]["convergence_time"] == record["metrics"]["convergence_time"]
    assert entry["metrics"]["ratio.rms_error"] == record["metrics"]["ratio.rms_error"]
    (given,) = json.loads(invoke("metrics", record["log"], "--threshold", "0.2", "--format", "json").stdout)
    assert given["settings"]["convergence_threshold"] == 0.2


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_a_rich_bar_on_a_terminal_nothing_off_one_or_when_quiet() -> None:
    terminal = _Terminal()
    Progress(stream=terminal)("[1/9] simulation/pid: reused")
    with Progress(stream=terminal).counter("pid", 4) as update:
        update(4, "complete")
    shown = terminal.getvalue()
    assert "\x1b[" in shown and "[1/9] simulation/pid" in shown and "4/4" in shown
    for stream, quiet in ((io.StringIO(), False), (_Terminal(), True)):
        Progress(quiet=quiet, stream=stream)("a message")
        with Progress(quiet=quiet, stream=stream).counter("pid", 4) as update:
            update(4, "complete")
        assert stream.getvalue() == ""


@pytest.fixture
def on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI's stderr taken for a terminal (the test runner's is not one)."""
    monkeypatch.setattr("rafnn_cli._output.is_terminal", lambda stream: True)


def test_quiet_silences_progress_but_not_the_result(two_logs: list[Path], on_a_terminal: None) -> None:
    runs = two_logs[0].parent.parent.parent  # RUNS/<case>/<controller>/<hash16>.mcap
    args = ("compare", "--case", "simulation", "--controller", "pid", "--set", "case.duration=1.5", "--runs", runs)
    loud, quiet = invoke(*args), invoke(*args, "--quiet")
    assert "[1/1] simulation/pid: reused" in loud.stderr and quiet.stderr == ""
    assert quiet.stdout == loud.stdout and "simulation" in quiet.stdout


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_takes_quiet(command: str) -> None:
    parameters = typer.main.get_command(app).commands[command].params
    options = {option for parameter in parameters for option in parameter.opts}
    assert {"--quiet", "-q"} <= options


def test_simulate_shows_its_runs_progress_on_a_terminal_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    args = ("simulate", "--controller", "pid", "--duration", "2.5", "--force", "--runs", tmp_path)
    off_a_terminal = invoke(*args)
    assert off_a_terminal.exit_code == 0 and off_a_terminal.stderr == ""
    monkeypatch.setattr("rafnn_cli._output.is_terminal", lambda stream: True)
    loud, quiet, short = invoke(*args), invoke(*args, "--quiet"), invoke(*args, "-q")
    assert "simulation/pid" in loud.stderr and "2500/2500" in loud.stderr and "samples" in loud.stderr
    assert quiet.stderr == short.stderr == ""
    assert quiet.stdout.split("->")[0] == loud.stdout.split("->")[0] == off_a_terminal.stdout.split("->")[0]


def test_metrics_export_and_plot_are_silent_off_a_terminal_and_quiet(
    two_logs: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    commands = [
        ("metrics", *two_logs),
        ("export", two_logs[0], "--format", "csv", "--out", tmp_path / "run.csv"),
        ("plot", two_logs[0], "--out", tmp_path / "run.svg"),
    ]
    for args in commands:
        result = invoke(*args)
        assert result.exit_code == 0 and result.stderr == "", args
    monkeypatch.setattr("rafnn_cli._output.is_terminal", lambda stream: True)
    for args in commands:
        loud, quiet = invoke(*args), invoke(*args, "-q")
        assert loud.stderr and quiet.stderr == "" and quiet.stdout == loud.stdout, args
