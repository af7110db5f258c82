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
