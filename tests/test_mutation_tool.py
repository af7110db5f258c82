"""The mutation tool's test selection (tests/mutation/mutate.py): a mutant runs only the tests that
can tell it apart, so a selection that leaves out such a test would weaken every kill silently.

On a hand-made coverage map: a statement executed by one test selects that test; one executed
while a fixture was set up selects every user of the fixture; one executed at import (the empty
context: module level, a def's defaults) or outside any statement selects every test; a test
file that caches between its tests is selected whole; a statement no test executes still runs
the cheapest test (the module must import). And the Wilson interval the score is printed with,
and how an accepted survivor is matched.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("cosmic_ray")

_PATH = Path(__file__).resolve().parent / "mutation" / "mutate.py"
_SPEC = importlib.util.spec_from_file_location("rafnn_mutate", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
mutate = importlib.util.module_from_spec(_SPEC)
sys.modules["rafnn_mutate"] = mutate
_SPEC.loader.exec_module(mutate)

MODULE = "rafnn_cli/analysis/baseline.py"


def _map(lines: dict[int, list[str]], caching: set[str] = frozenset()) -> dict:
    tests = {
        "tests/a.py::slow": {"file": "tests/a.py", "fixtures": ["run"], "seconds": 3.0, "shared": ""},
        "tests/a.py::quick": {"file": "tests/a.py", "fixtures": [], "seconds": 0.1, "shared": ""},
        "tests/b.py::other": {"file": "tests/b.py", "fixtures": ["run"], "seconds": 0.5, "shared": ""},
        "tests/b.py::alone": {"file": "tests/b.py", "fixtures": [], "seconds": 0.2, "shared": ""},
    }
    return {
        "tests": tests,
        "lines": {MODULE: {str(line): names for line, names in lines.items()}},
        "caching_files": set(caching),
    }


def _body_line() -> int:
    """A line inside a function body of MODULE (a one-line statement there)."""
    spans = mutate.statements(MODULE)
    return next(line for line, end in spans if line == end and any(a < line < b for a, b in spans))


def test_a_statement_selects_the_tests_that_executed_it() -> None:
    line = _body_line()
    assert mutate.select_tests(_map({line: ["test:tests/b.py::alone"]}), MODULE, line) == ["tests/b.py::alone"]


def test_a_fixture_context_selects_every_user_of_the_fixture() -> None:
    line = _body_line()
    chosen = mutate.select_tests(_map({line: ["fixture:run"]}), MODULE, line)
    assert sorted(chosen) == ["tests/a.py::slow", "tests/b.py::other"]


def test_import_time_selects_every_test_cheapest_file_first_and_cheapest_test_first() -> None:
    line = _body_line()
    chosen = mutate.select_tests(_map({line: ["", "test:tests/a.py::quick"]}), MODULE, line)
    assert chosen == ["tests/b.py::alone", "tests/b.py::other", "tests/a.py::quick", "tests/a.py::slow"]


def test_a_caching_file_is_selected_whole() -> None:
    line = _body_line()
    chosen = mutate.select_tests(_map({line: ["test:tests/a.py::quick"]}, {"tests/a.py"}), MODULE, line)
    assert chosen == ["tests/a.py::quick", "tests/a.py::slow"]


def test_a_statement_no_test_executes_still_runs_the_cheapest_test() -> None:
    line = _body_line()
    assert mutate.select_tests(_map({}), MODULE, line) == ["tests/a.py::quick"]


def test_a_line_of_a_multi_line_statement_counts_the_whole_statement() -> None:
    """A mutant on a continuation line: the statement's first line is what coverage records."""
    spans = mutate.statements(MODULE)
    first, last = next(
        (a, b) for a, b in spans if b > a and not any((a, b) != (c, d) and a <= c and d <= b for c, d in spans)
    )
    assert mutate.select_tests(_map({first: ["test:tests/b.py::other"]}), MODULE, last) == ["tests/b.py::other"]


def test_wilson_interval_of_the_documented_sample() -> None:
    low, high = mutate.wilson_interval(102, 114)  # docs/testing.md: 89.5 %, [82.5, 93.9]
    assert (round(low, 1), round(high, 1)) == (82.5, 93.9)
    assert mutate.wilson_interval(0, 0) == (0.0, 100.0)


def test_an_accepted_entry_with_a_function_matches_that_function_only() -> None:
    """The same line text in two functions: an entry naming one accepts only its mutant."""
    entry = {"module": MODULE, "line": "x = 1", "operator": "core/NumberReplacer", "function": "_one", "reason": "r"}

    def outcome(function: str):  # type: ignore[no-untyped-def]
        return mutate.Outcome("g", MODULE, 3, "core/NumberReplacer", 0, "survived", "x = 1", function)

    assert mutate.accepted_reason(outcome("_one"), [entry]) == "r"
    assert mutate.accepted_reason(outcome("_other"), [entry]) is None
    assert mutate.accepted_reason(outcome("_other"), [{**entry, "function": ".*"}]) == "r"


def test_the_configuration_covers_the_numerics() -> None:
    """Every module a group names exists; every ``functions`` pattern matches a top-level name of
    its modules (a moved function would leave its group empty); every module of sim/ and
    controllers/ is mutated by a group or listed in ``[run.not_mutated]`` with a reason."""
    import tomllib

    root = _PATH.parents[2]
    config = tomllib.loads((_PATH.parent / "config.toml").read_text())
    mutated = {module for group in config["group"] for module in group["modules"]}
    assert all((root / module).is_file() for module in mutated), sorted(mutated)
    for group in config["group"]:
        names = {name for module in group["modules"] for _, _, name in mutate.top_level_spans(module)}
        for pattern in group.get("functions", []):
            assert any(__import__("re").fullmatch(pattern, name) for name in names), (group["name"], pattern)
    numerics = {
        str(path.relative_to(root))
        for folder in ("rafnn_cli/sim", "rafnn_cli/controllers")
        for path in (root / folder).glob("*.py")
        if path.name != "__init__.py"
    }
    left_out = config["run"].get("not_mutated", {})
    assert all(reason for reason in left_out.values())
    assert numerics - mutated - set(left_out) == set()


def test_a_test_limit_counts_its_cpu_time_and_its_fixtures_set_up() -> None:
    """The limit is factor x (the test's CPU time + the longest set-up of each fixture it uses),
    floored: a selected test may be the first to set up a module fixture whose map-run cost was
    booked to a test left out, and must not time out for paying it."""
    mapped = _map({})
    mapped["tests"]["tests/a.py::slow"]["cpu_seconds"] = 2.0
    mapped["tests"]["tests/b.py::other"]["cpu_seconds"] = 0.25
    mapped["fixture_cpu"] = {"run": 5.0, "unused": 100.0}
    run = {"timeout_factor": 4.0, "test_cpu_minimum": 3.0}
    limits = mutate.per_test_limits(mapped, ["tests/a.py::slow", "tests/b.py::other", "tests/a.py::quick"], run)
    assert limits == {"tests/a.py::slow": 28.0, "tests/b.py::other": 21.0, "tests/a.py::quick": 3.0}
    del mapped["fixture_cpu"]  # a map written before CPU times: its wall times
    del mapped["tests"]["tests/a.py::slow"]["cpu_seconds"]
    assert mutate.per_test_limits(mapped, ["tests/a.py::slow"], run) == {"tests/a.py::slow": 12.0}


def test_the_server_limits_each_test_by_cpu_time_and_the_selection_by_wall_time(tmp_path: Path) -> None:
    """worker.py serve on a scratch copy: a test that spins past its CPU limit ends with TIMED_OUT
    (the limit, not the wall-time guard, struck); a test that sleeps past that many seconds while
    spending no CPU is not stopped by it (the machine's load cannot time a mutant out); and the
    wall-time guard still ends a selection that hangs."""
    (tmp_path / "tests" / "mutation").mkdir(parents=True)
    (tmp_path / "tests" / "mutation" / "worker.py").write_text((_PATH.parent / "worker.py").read_text())
    (tmp_path / "tests" / "test_probe.py").write_text(
        "import time\n\n\ndef test_spins():\n    while True:\n        pass\n\n\n"
        "def test_sleeps():\n    time.sleep(1.5)\n"
    )
    spins, sleeps = "tests/test_probe.py::test_spins", "tests/test_probe.py::test_sleeps"
    with mutate.TestServer(tmp_path, dict(__import__("os").environ), [], []) as server:
        spun = server.run([spins], ["tests/test_probe.py"], {spins: 0.5}, 60.0)
        slept = server.run([sleeps], ["tests/test_probe.py"], {sleeps: 0.5}, 60.0)
        hung = server.run([sleeps], ["tests/test_probe.py"], {sleeps: 30.0}, 0.5)
    assert (spun["timeout"], spun["status"]) == (True, 75)  # worker.TIMED_OUT: the test's own limit
    assert (slept["timeout"], slept["status"]) == (False, 0), slept["output"]
    assert hung["timeout"] is True and hung["status"] != 75  # killed by the server's guard


def test_the_stratified_score_weights_each_group_by_its_scored_mutants() -> None:
    """Two groups run whole: the score is the pooled rate of the whole population, with no
    uncertainty. A sampled group adds some even when its sample had every mutant killed."""
    a, b = mutate.Stratum("a", 10, 10, 9, 0), mutate.Stratum("b", 30, 30, 27, 2)
    score, low, high = mutate.stratified_score([a, b])
    assert score == pytest.approx(100.0 * 36 / 38) and low == pytest.approx(score) and high == pytest.approx(score)
    sampled = mutate.Stratum("c", 100, 10, 10, 0)  # 10 of 100 ran, all killed
    score, low, high = mutate.stratified_score([a, b, sampled])
    assert score == pytest.approx(100.0 * (36 + 100) / (38 + 100))
    assert low < score - 1.0 and score < high <= 100.0  # the sample's 10 of 100 are not the 100
    weighted = mutate.stratified_score([mutate.Stratum("d", 200, 20, 10, 0), a])  # 50 % over 200 weighs 20x
    assert weighted[0] == pytest.approx(100.0 * (100 + 9) / 210)


def _session(path: Path, outcomes: dict[tuple[str, int], str]) -> None:
    """A cosmic-ray session of baseline.py's mutants: {(operator, line): outcome or 'not drawn'}."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import MutationSpec, TestOutcome, WorkerOutcome, WorkItem, WorkResult

    path.mkdir(parents=True)
    (path / "rafnn_cli" / "analysis").mkdir(parents=True)
    (path / MODULE).write_text((_PATH.parents[2] / MODULE).read_text())
    with use_db(str(path / "session.sqlite"), WorkDB.Mode.create) as db:
        for index, ((operator, line), outcome) in enumerate(outcomes.items()):
            spec = MutationSpec(MODULE, operator, 0, (line, 0), (line, 1))
            db.add_work_item(WorkItem(job_id=f"job{index}", mutations=[spec]))
            if outcome == "pending":
                continue
            if outcome == "not drawn":
                result = WorkResult(output="not drawn", worker_outcome=WorkerOutcome.SKIPPED)
            elif outcome == "operator not kept":
                result = WorkResult(output=outcome, worker_outcome=WorkerOutcome.SKIPPED)
            else:
                test = TestOutcome.SURVIVED if outcome == "survived" else TestOutcome.KILLED
                result = WorkResult(output=outcome, test_outcome=test, worker_outcome=WorkerOutcome.NORMAL)
            db.set_result(f"job{index}", result)


def test_combined_runs_take_each_mutants_latest_outcome_and_the_newest_runs_mutants(tmp_path: Path) -> None:
    """A whole run, then a re-run of its survivors: the re-run's outcomes replace the first run's,
    the mutants not re-run keep theirs, and a group counts as run whole. Mutants another group owns
    or whose operator is not kept are not the group's; one not drawn or still pending is."""
    lines = sorted({line for line, end in mutate.statements(MODULE) if line == end})[:4]
    first = {("core/NumberReplacer", lines[0]): "killed", ("core/NumberReplacer", lines[1]): "survived"}
    first |= {("core/AddNot", lines[2]): "survived", ("core/AddNot", lines[3]): "operator not kept"}
    _session(tmp_path / "whole" / "analysis", first)
    again = {
        key: ("killed" if key[1] == lines[1] else "not drawn") for key in first if first[key] != "operator not kept"
    }
    again[("core/AddNot", lines[3])] = "operator not kept"
    _session(tmp_path / "again" / "analysis", again)
    config = {"group": [{"name": "analysis"}, {"name": "metrics"}]}
    outcomes, owned = mutate.combined_outcomes([tmp_path / "whole", tmp_path / "again"], config)
    assert owned == {"analysis": 3}
    assert sorted((o.line, o.outcome) for o in outcomes) == [
        (lines[0], "killed"),
        (lines[1], "killed"),
        (lines[2], "survived"),
    ]
    outcomes, owned = mutate.combined_outcomes([tmp_path / "again"], config)  # the re-run alone: a sample
    assert owned == {"analysis": 3} and [(o.line, o.outcome) for o in outcomes] == [(lines[1], "killed")]


def test_a_whole_run_reports_an_exact_score_and_names_the_groups_that_did_not_run(capsys) -> None:
    """Every mutant of a group run: the score has no sampling interval, and a group that did not
    run is named as left out of it, not counted as 100 %."""
    outcomes = [mutate.Outcome("analysis", MODULE, 10 + k, "core/AddNot", 0, "killed", "x") for k in range(3)]
    outcomes.append(mutate.Outcome("analysis", MODULE, 20, "core/AddNot", 0, "survived", "y"))
    status = mutate.report(outcomes, [], 80.0, {"analysis": 4, "metrics": 7})
    printed = capsys.readouterr().out
    assert status == 1  # 75 % < 80 %
    assert (
        "score: 75.0 % (3 of 4 scored mutants killed), every mutant of the 1 groups run: no sampling interval"
        in printed
    )
    assert "not run, so not in the score: metrics" in printed
    assert mutate.report(outcomes, [], 70.0, {"analysis": 8}) == 0
    assert "sampled (50 %)" in capsys.readouterr().out


def test_a_re_run_takes_the_survivors_and_with_and_timeouts_the_timed_out_too(tmp_path: Path) -> None:
    lines = sorted({line for line, end in mutate.statements(MODULE) if line == end})[:3]
    outcomes = {("core/AddNot", lines[0]): "survived", ("core/AddNot", lines[1]): "timeout"}
    outcomes[("core/AddNot", lines[2])] = "killed"
    _session(tmp_path / "run" / "analysis", outcomes)
    survived = mutate.keys_with_outcome(tmp_path / "run", {"survived"})
    both = mutate.keys_with_outcome(tmp_path / "run", {"survived", "timeout"})
    assert len(survived) == 1 and len(both) == 2 and survived < both
