"""Mutation testing of rafnn's numerics and analysis with cosmic-ray (``make mutate``).

    python tests/mutation/mutate.py                     # every mutant (hours: see docs/testing.md)
    python tests/mutation/mutate.py --sample 40 --seed 1 --fail-under 80   # what CI runs

The checkout's files (tracked and untracked-but-not-ignored) are copied to a scratch directory,
because cosmic-ray mutates the source in place; the tests there import that copy (``python -m
pytest`` puts the working directory first on ``sys.path``, ahead of the editable install). Per
group of tests/mutation/config.toml: ``cosmic-ray init``, every mutant whose operator is not kept
(or, with ``--sample``, not drawn) marked skipped, ``cosmic-ray exec``. The sample is drawn
uniformly over all groups' kept mutants with ``random.Random(seed)``, in a fixed order (module,
line, column, operator, occurrence), so the same code and seed give the same sample.

Printed: per module, mutants run / killed / survived, the score (killed + timed out over all
that ran; incompetent mutants, which do not even import, are left out) and each survivor with its
line and whether tests/mutation/accepted.toml lists it as equivalent (with the reason).
Exit 1 when the score is below ``--fail-under``.
"""

from __future__ import annotations

import argparse
import ast
import functools
import json
import os
import random
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cosmic_ray.plugins
from cosmic_ray.mutating import use_mutation
from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Outcome:
    group: str
    module: str
    line: int
    operator: str
    occurrence: int
    outcome: str  # "killed", "survived", "timeout", "incompetent"
    text: str  # the mutated source line, stripped
    function: str = ""  # the top-level def, class or assigned name holding it (cosmic-ray's definition_name)


def copy_checkout(target: Path) -> None:
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    for raw in listed:
        if not raw:
            continue
        source = ROOT / raw.decode()
        if source.is_file():
            destination = target / raw.decode()
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination)


@functools.cache
def top_level_spans(module: str) -> tuple[tuple[int, int, str], ...]:
    """(first line, last line, name) of each top-level statement of ``module`` (a path under ROOT):
    a def's or class's name, an assignment's first target, else ``<module>``."""
    spans = []
    for node in ast.parse((ROOT / module).read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = node.name
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            target = node.targets[0] if isinstance(node, ast.Assign) else node.target
            if isinstance(target, ast.Tuple) and target.elts:
                target = target.elts[0]
            name = target.id if isinstance(target, ast.Name) else "<module>"
        else:
            name = "<module>"
        first = min([node.lineno, *(d.lineno for d in getattr(node, "decorator_list", []))])
        spans.append((first, node.end_lineno or node.lineno, name))
    return tuple(spans)


def enclosing_name(module: str, line: int) -> str:
    """The top-level def, class or assigned name that holds ``line`` of ``module``."""
    for first, last, name in top_level_spans(module):
        if first <= line <= last:
            return name
    return "<module>"


def owning_group(groups: list[dict], module: str, line: int) -> str | None:
    """The first group (in config order) whose modules hold ``module`` and whose ``functions``
    (regular expressions on the enclosing top-level name; none = all) match: that group's tests
    are the ones run on a mutant at ``line``."""
    name = enclosing_name(module, line)
    for group in groups:
        if module in group["modules"] and (
            "functions" not in group or any(re.fullmatch(pattern, name) for pattern in group["functions"])
        ):
            return group["name"]
    return None


def pytest_arguments(group: dict) -> list[str]:
    select = ["-k", group["select"]] if group.get("select") else []
    return ["-x", "-q", "-p", "no:cacheprovider", *select, *group["tests"]]


def cosmic_ray_config(group: dict, timeout: float) -> str:
    command = shlex.join([sys.executable, "-m", "pytest", *pytest_arguments(group)])
    modules = ", ".join(f'"{module}"' for module in group["modules"])
    return (
        "[cosmic-ray]\n"
        f"module-path = [{modules}]\n"
        f"timeout = {timeout}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(command)}\n"
        "[cosmic-ray.distributor]\n"
        'name = "local"\n'
    )


def sort_key(item) -> tuple:
    mutation = item.mutations[0]
    return (str(mutation.module_path), mutation.start_pos, mutation.operator_name, mutation.occurrence)


WORKER = "tests/mutation/worker.py"  # run from the group's copy: edits to the checkout during a run do not reach it
# a test file that caches results between its tests (a functools cache): a mutant executed by one
# of its tests may be observed by any other through the cache, so its tests are selected together
CACHING = re.compile(r"functools\.cache|lru_cache|@cache\b")


@functools.cache
def statements(module: str) -> tuple[tuple[int, int], ...]:
    """(first line, last line) of every statement of ``module`` (decorators included)."""
    spans = []
    for node in ast.walk(ast.parse((ROOT / module).read_text())):
        if isinstance(node, ast.stmt):
            first = min([node.lineno, *(d.lineno for d in getattr(node, "decorator_list", []))])
            spans.append((first, node.end_lineno or node.lineno))
    return tuple(spans)


def statement_span(module: str, line: int) -> tuple[int, int] | None:
    """The innermost statement holding ``line`` (None: not inside any statement)."""
    holding = [span for span in statements(module) if span[0] <= line <= span[1]]
    return min(holding, key=lambda span: span[1] - span[0]) if holding else None


def select_tests(mapped: dict, module: str, line: int) -> list[str]:
    """The tests to run on a mutant at ``line``: every test that executed its statement on the
    unmutated code (a test that never reaches the statement runs the same code under the mutant),
    every user of a fixture whose set-up executed it, all tests when it ran at import (module
    level, a def's defaults, a decorator), the whole file of a caching test file; files cheapest
    first. None executes it: the cheapest test (the module must import)."""
    tests = mapped["tests"]
    span = statement_span(module, line)
    by_line = mapped["lines"].get(module, {})
    contexts = set()
    if span is not None:
        for number in range(span[0], span[1] + 1):
            contexts.update(by_line.get(str(number), ()))
    if span is None or "" in contexts:
        chosen = set(tests)
    else:
        chosen = {name[5:] for name in contexts if name.startswith("test:")}
        fixtures = {name[8:] for name in contexts if name.startswith("fixture:")}
        chosen |= {test for test, info in tests.items() if fixtures.intersection(info["fixtures"])}
        caching = {tests[test]["file"] for test in chosen} & mapped["caching_files"]
        chosen |= {test for test, info in tests.items() if info["file"] in caching}
    if not chosen:
        chosen = {min(tests, key=lambda test: tests[test]["seconds"])}
    cost: dict[str, float] = {}
    for test in chosen:
        cost[tests[test]["file"]] = cost.get(tests[test]["file"], 0.0) + tests[test]["seconds"]
    # within a file the cheapest tests first (a killed mutant is found sooner), except that tests
    # sharing a parametrized module- or session-scoped fixture stay together, in pytest's order
    # (each such value is set up once); "shared" is absent in a map of an older worker
    rank = {test: index for index, test in enumerate(tests)}  # the run order of the map run
    together: dict[tuple[str, str], int] = {}
    for test in tests:
        together.setdefault((tests[test]["file"], tests[test].get("shared", "")), len(together))

    def order(test: str) -> tuple:
        info = tests[test]
        shared = info.get("shared", "")
        fixed = rank[test] if shared else info["seconds"]
        return (cost[info["file"]], info["file"], together[info["file"], shared], fixed, rank[test])

    return sorted(chosen, key=order)


def map_group(group: dict, directory: Path, env: dict[str, str]) -> dict | str:
    """Run the group's tests once on the unmutated code under coverage (worker.py map): which
    test executes which line. The unmutated code must pass, or every mutant would count as killed."""
    out = directory / "test-map.json"
    done = subprocess.run(
        [sys.executable, WORKER, "map", str(out), *group["modules"], "--", *pytest_arguments(group)],
        cwd=directory,
        env=env,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0 or not out.exists():
        return f"group {group['name']}: the tests fail on the unmutated code:\n{(done.stdout + done.stderr)[-3000:]}"
    mapped = json.loads(out.read_text())
    mapped["caching_files"] = {
        info["file"] for info in mapped["tests"].values() if CACHING.search((directory / info["file"]).read_text())
    }
    return mapped


class TestServer:
    """worker.py serve in a group's copy: the third-party imports done once, a fork per mutant."""

    def __init__(self, directory: Path, env: dict[str, str], modules: list[str], warm: list[str]) -> None:
        (directory / "server-setup.json").write_text(json.dumps({"modules": modules, "warm": warm}))
        self.directory = directory
        self.process = subprocess.Popen(
            [sys.executable, WORKER, "serve", "server-setup.json"],
            cwd=directory,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        ready = self.process.stdout.readline()
        if not ready:
            raise RuntimeError(f"the mutation test server in {directory} did not start")

    def run(self, tests: list[str], files: list[str], limits: dict[str, float], timeout: float) -> dict:
        log = str(self.directory / "mutant.log")
        request = {"tests": tests, "files": files, "limits": limits, "timeout": timeout, "log": log}
        self.process.stdin.write(json.dumps(request) + "\n")
        self.process.stdin.flush()
        reply = json.loads(self.process.stdout.readline())
        reply["output"] = (self.directory / "mutant.log").read_text(errors="replace")[-4000:]
        return reply

    def __enter__(self) -> TestServer:
        return self

    def __exit__(self, *exc) -> None:
        self.process.stdin.close()
        self.process.wait()


def forget_bytecode(module_file: Path) -> None:
    """Remove a module's cached bytecode: a mutant written within the same second as the file it
    replaces, at the same size, would otherwise look up to date (the pyc records mtime and size)."""
    for cached in module_file.parent.glob(f"__pycache__/{module_file.stem}.*.pyc"):
        cached.unlink(missing_ok=True)


def per_test_limits(mapped: dict, tests: list[str], run: dict) -> dict[str, float]:
    """Each selected test's limit in seconds of CPU time (worker.py's TestTimer): timeout_factor x
    (its CPU time in the map run + the longest set-up of each fixture it uses, which it may be the
    first to pay for in a selection where the map run's first user is left out), at least
    test_cpu_minimum. CPU time, unlike wall time, does not grow with the machine's load: a
    survivor's slow test beside other work is not taken for a crawling mutant. A map written
    before CPU times were recorded falls back on its wall times."""
    fixture_cpu = mapped.get("fixture_cpu", {})
    limits = {}
    for test in tests:
        info = mapped["tests"][test]
        own = info.get("cpu_seconds", info["seconds"])
        set_up = sum(fixture_cpu.get(name, 0.0) for name in info["fixtures"])
        limits[test] = max(run["test_cpu_minimum"], run["timeout_factor"] * (own + set_up))
    return limits


def run_mutant(item, directory: Path, mapped: dict, server: TestServer, run: dict) -> WorkResult:
    """Apply one mutant in ``directory``, run its selected tests in a fork of ``server``, restore."""
    mutation = item.mutations[0]
    module = str(mutation.module_path)
    tests = select_tests(mapped, module, mutation.start_pos[0])
    files = list(dict.fromkeys(mapped["tests"][test]["file"] for test in tests))
    limits = per_test_limits(mapped, tests, run)
    # and one for the whole selection in wall time (a hang that spends no CPU): hang_factor x the
    # tests' time in the map run, at least hang_minimum
    wall = sum(mapped["tests"][test]["seconds"] for test in tests)
    timeout = max(run["hang_minimum"], run["hang_factor"] * wall)
    operator = cosmic_ray.plugins.get_operator(mutation.operator_name)(**(mutation.operator_args or {}))
    path = directory / module
    try:
        with use_mutation(path, operator, mutation.occurrence) as (_original, mutated):
            if mutated is None:
                return WorkResult(worker_outcome=WorkerOutcome.NO_TEST)
            forget_bytecode(path)
            reply = server.run(tests, files, limits, timeout)
    finally:
        forget_bytecode(path)
    # the cost of this mutant: the fork's whole time and pytest's own session time (collection
    # and the tests), for docs/testing.md's breakdown
    session = re.findall(r" in ([0-9.]+)s", reply["output"])
    with (directory / "timings.jsonl").open("a") as timings:
        record = {"line": mutation.start_pos[0], "module": module, "selected": len(tests), "seconds": reply["seconds"]}
        timings.write(json.dumps({**record, "pytest": float(session[-1]) if session else None}) + "\n")
    if reply["timeout"]:
        return WorkResult(output="timeout", test_outcome=TestOutcome.KILLED, worker_outcome=WorkerOutcome.NORMAL)
    if reply["status"] in (3, 4, 5):  # pytest's internal error, usage error, no tests: the tool, not the mutant
        raise RuntimeError(f"{module}:{mutation.start_pos[0]}: pytest exit {reply['status']}:\n{reply['output']}")
    outcome = TestOutcome.SURVIVED if reply["status"] == 0 else TestOutcome.KILLED
    return WorkResult(output=reply["output"], test_outcome=outcome, worker_outcome=WorkerOutcome.NORMAL)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=None, help="run this many mutants, drawn with --seed")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--group", action="append", help="only these groups (repeatable)")
    parser.add_argument("--fail-under", type=float, default=0.0, help="exit 1 if the score [%%] is below this")
    parser.add_argument("--jobs", type=int, default=1, help="groups run at once (each in its own copy)")
    parser.add_argument("--report-only", type=Path, default=None, help="report a --keep directory's results so far")
    parser.add_argument("--keep", type=Path, default=None, help="work in this directory and keep it")
    parser.add_argument(
        "--combine",
        type=Path,
        nargs="+",
        default=None,
        help="report --keep directories together, a later one's outcome of a mutant replacing an earlier "
        "one's (a --survivors-of re-run after the whole): each group run whole or sampled, one score",
    )
    parser.add_argument(
        "--survivors-of",
        type=Path,
        default=None,
        help="run only the mutants that survived in this --keep directory (the same code: after adding tests)",
    )
    parser.add_argument(
        "--outcomes",
        default="survived",
        help="with --survivors-of: the outcomes there to run again, comma-separated (default survived; "
        "survived,timeout or timeout: a limit struck on a loaded machine judged again)",
    )
    parser.add_argument(
        "--executor",
        choices=("fork", "cosmic-ray"),
        default="fork",
        help="fork: each mutant runs only the tests that execute it, forked from a warm server (default); "
        "cosmic-ray: `cosmic-ray exec`, every test of the group in a fresh interpreter",
    )
    args = parser.parse_args(argv)

    config = tomllib.loads((HERE / "config.toml").read_text())
    if args.combine is not None:
        accepted_only = tomllib.loads((HERE / "accepted.toml").read_text()).get("accepted", [])
        outcomes, owned = combined_outcomes(args.combine, config)
        return report(outcomes, accepted_only, args.fail_under, owned)
    if args.report_only is not None:  # what a (possibly unfinished) --keep directory holds so far
        accepted_only = tomllib.loads((HERE / "accepted.toml").read_text()).get("accepted", [])
        found = [
            o
            for g in config["group"]
            if (args.report_only / g["name"] / "session.sqlite").exists()
            for o in read_outcomes(g["name"], args.report_only / g["name"])
        ]
        return report(found, accepted_only, args.fail_under)
    accepted = tomllib.loads((HERE / "accepted.toml").read_text()).get("accepted", [])
    kept = re.compile("|".join(f"(?:{pattern})" for pattern in config["run"]["operators"]))
    groups = [g for g in config["group"] if not args.group or g["name"] in args.group]

    work = args.keep or Path(tempfile.mkdtemp(prefix="rafnn-mutate-"))
    work.mkdir(parents=True, exist_ok=True)
    cosmic_ray = [sys.executable, "-m", "cosmic_ray.cli"]

    def environment(directory: Path) -> dict[str, str]:
        return {**os.environ, "NUMBA_DISABLE_JIT": "1", "NUMBA_CACHE_DIR": str(directory / ".numba-cache")}

    # each group in its own copy (groups may run at once: a mutant on disk must not leak into
    # another group's tests); init every group, then draw the sample over all of them
    candidates: list[tuple[str, object]] = []
    orphans = 0

    def init_group(group: dict) -> None:
        directory = work / group["name"]
        shutil.rmtree(directory, ignore_errors=True)
        copy_checkout(directory)
        (directory / "cosmic-ray.toml").write_text(cosmic_ray_config(group, config["run"]["timeout_minimum"]))
        subprocess.run(
            [*cosmic_ray, "init", "cosmic-ray.toml", "session.sqlite"],
            cwd=directory,
            env=environment(directory),
            check=True,
        )

    started = time.monotonic()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        list(pool.map(init_group, groups))
    print(f"{len(groups)} groups copied and initialised in {time.monotonic() - started:.0f} s", flush=True)
    for group in groups:
        directory = work / group["name"]
        with use_db(str(directory / "session.sqlite"), WorkDB.Mode.open) as db:
            skipped: dict[str, list[str]] = {}  # why -> job ids, written in one transaction each
            for item in sorted(db.pending_work_items, key=sort_key):
                mutation = item.mutations[0]
                owner = owning_group(config["group"], str(mutation.module_path), mutation.start_pos[0])
                if not kept.match(mutation.operator_name):
                    skipped.setdefault("operator not kept", []).append(item.job_id)
                elif owner != group["name"]:  # another group's tests run on it (or none: reported)
                    orphans += owner is None
                    skipped.setdefault(f"run by group {owner}", []).append(item.job_id)
                else:
                    candidates.append((group["name"], item))
            for why, job_ids in skipped.items():
                db.set_multiple_results(job_ids, WorkResult(output=why, worker_outcome=WorkerOutcome.SKIPPED))
    owned = {g["name"]: sum(name == g["name"] for name, _ in candidates) for g in groups}
    chosen = candidates
    if args.survivors_of is not None:
        # a mutant is known by its module, operator, source line and rank among the mutants of
        # that operator on that line (not its occurrence number: the code may have moved)
        again = set(args.outcomes.split(","))
        if not again <= {"survived", "timeout"}:
            parser.error(f"--outcomes: {args.outcomes!r}: only survived and timeout can be run again")
        survived = keys_with_outcome(args.survivors_of, again)
        keys = {}
        for group in groups:
            keys.update(mutant_keys(work / group["name"] / "session.sqlite"))
        chosen = [(name, item) for name, item in candidates if keys[item.job_id] in survived]
    elif args.sample is not None and args.sample < len(candidates):
        chosen = random.Random(args.seed).sample(candidates, args.sample)
    chosen_ids = {item.job_id for _, item in chosen}
    print(f"mutants: {len(candidates)} kept by the operator set, {len(chosen)} to run", flush=True)
    if orphans:
        print(f"error: {orphans} mutants are in no group's functions (tests/mutation/config.toml)")
        return 2

    def run_group(group: dict) -> list[Outcome] | str:
        if args.executor == "cosmic-ray":
            return run_group_cosmic_ray(group)
        directory = work / group["name"]
        mine = sorted((item for name, item in chosen if name == group["name"]), key=sort_key)
        started = time.monotonic()
        mapped = map_group(group, directory, environment(directory))
        clean_seconds = time.monotonic() - started
        if isinstance(mapped, str):
            return mapped
        started = time.monotonic()
        with (
            TestServer(directory, environment(directory), mapped["modules"], config["run"].get("warm", [])) as server,
            use_db(str(directory / "session.sqlite"), WorkDB.Mode.open) as db,
        ):
            not_drawn = [item.job_id for item in db.pending_work_items if item.job_id not in chosen_ids]
            db.set_multiple_results(not_drawn, WorkResult(output="not drawn", worker_outcome=WorkerOutcome.SKIPPED))
            for item in mine:
                db.set_result(item.job_id, run_mutant(item, directory, mapped, server, config["run"]))
        elapsed = time.monotonic() - started
        outcomes = read_outcomes(group["name"], directory, chosen_ids)
        each = elapsed / len(outcomes) if outcomes else 0.0
        ran = [len(select_tests(mapped, str(i.mutations[0].module_path), i.mutations[0].start_pos[0])) for i in mine]
        print(
            f"group {group['name']}: {len(outcomes)} mutants done in {elapsed:.0f} s ({each:.1f} s each; "
            f"map run {clean_seconds:.1f} s, {len(mapped['tests'])} tests, "
            f"{sum(ran) / max(len(ran), 1):.1f} selected per mutant; "
            f"{owned[group['name']]} mutants of this group in all)",
            flush=True,
        )
        return outcomes

    def run_group_cosmic_ray(group: dict) -> list[Outcome] | str:
        """The plain way: ``cosmic-ray exec``, a fresh interpreter and all the group's tests per mutant."""
        directory = work / group["name"]
        env = environment(directory)
        session = directory / "session.sqlite"
        # the unmutated code must pass the group's tests, or every mutant would count as killed
        started = time.monotonic()
        clean = subprocess.run(
            [sys.executable, "-m", "pytest", *pytest_arguments(group)],
            cwd=directory,
            env=env,
            capture_output=True,
            text=True,
        )
        clean_seconds = time.monotonic() - started
        if clean.returncode != 0:
            return f"group {group['name']}: the tests fail on the unmutated code:\n{clean.stdout[-3000:]}"
        # a mutant that makes the tests run far longer than the clean run counts as timed out (killed)
        run = config["run"]
        timeout = max(run["timeout_minimum"], run["timeout_factor"] * clean_seconds)
        (directory / "cosmic-ray.toml").write_text(cosmic_ray_config(group, timeout))
        with use_db(str(session), WorkDB.Mode.open) as db:
            not_drawn = [item.job_id for item in db.pending_work_items if item.job_id not in chosen_ids]
            db.set_multiple_results(not_drawn, WorkResult(output="not drawn", worker_outcome=WorkerOutcome.SKIPPED))
        started = time.monotonic()
        subprocess.run([*cosmic_ray, "exec", "cosmic-ray.toml", session.name], cwd=directory, env=env, check=True)
        elapsed = time.monotonic() - started
        outcomes = read_outcomes(group["name"], directory, chosen_ids)
        each = elapsed / len(outcomes) if outcomes else 0.0
        print(
            f"group {group['name']}: {len(outcomes)} mutants done in {elapsed:.0f} s ({each:.1f} s each; "
            f"clean run {clean_seconds:.1f} s, timeout {timeout:.0f} s; "
            f"{owned[group['name']]} mutants of this group in all)",
            flush=True,
        )
        return outcomes

    todo = [g for g in groups if any(name == g["name"] for name, _ in chosen)]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(run_group, todo))
    failures = [r for r in results if isinstance(r, str)]
    if failures:
        print("\n".join(failures))
        return 2
    outcomes = [o for r in results for o in r]
    return report(outcomes, accepted, args.fail_under, {name: owned[name] for name in owned if owned[name]})


def mutant_keys(session: Path) -> dict[str, tuple[str, str, str, int]]:
    """Each work item of a session's (module, operator, stripped source line, rank among the
    session's items of that module, operator and line), the source read beside the session."""
    directory = session.parent
    with use_db(str(session), WorkDB.Mode.open) as db:
        items = list(db.work_items)
    keys, seen = {}, {}
    for item in sorted(items, key=sort_key):
        mutation = item.mutations[0]
        lines = (directory / mutation.module_path).read_text().splitlines()
        base = (str(mutation.module_path), mutation.operator_name, lines[mutation.start_pos[0] - 1].strip())
        seen[base] = seen.get(base, -1) + 1
        keys[item.job_id] = (*base, seen[base])
    return keys


def keys_with_outcome(directory: Path, outcomes: set[str]) -> set[tuple[str, str, str, int]]:
    """The keys (see :func:`mutant_keys`) of a --keep directory's mutants whose outcome is one of
    ``outcomes``: what --survivors-of runs again (--outcomes: "survived", "timeout" or both)."""
    found = set()
    for session in sorted(directory.glob("*/session.sqlite")):
        keys = mutant_keys(session)
        found |= {keys[item.job_id] for item, outcome in completed(session) if outcome in outcomes}
    return found


def completed(session: Path) -> list[tuple[object, str]]:
    """(work item, outcome) of every mutant that ran in a session (skipped ones left out)."""
    with use_db(str(session), WorkDB.Mode.open) as db:
        return [
            (item, outcome_of(result))
            for item, result in db.completed_work_items
            if result.worker_outcome != WorkerOutcome.SKIPPED
        ]


def outcome_of(result: WorkResult) -> str:
    if result.worker_outcome == WorkerOutcome.ABNORMAL or (result.output or "").startswith("timeout"):
        return "timeout"
    if result.test_outcome == TestOutcome.SURVIVED:
        return "survived"
    if result.test_outcome == TestOutcome.INCOMPETENT:
        return "incompetent"
    return "killed"


def read_outcomes(name: str, directory: Path, chosen_ids: set[str] | None = None) -> list[Outcome]:
    """The finished mutants of one group's session (all that ran, when ``chosen_ids`` is None)."""
    outcomes = []
    with use_db(str(directory / "session.sqlite"), WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            if chosen_ids is not None and item.job_id not in chosen_ids:
                continue
            mutation = item.mutations[0]
            outcome = outcome_of(result)
            lines = (directory / mutation.module_path).read_text().splitlines()
            outcomes.append(
                Outcome(
                    name,
                    str(mutation.module_path),
                    mutation.start_pos[0],
                    mutation.operator_name,
                    mutation.occurrence,
                    outcome,
                    lines[mutation.start_pos[0] - 1].strip(),
                    mutation.definition_name or "",
                )
            )
    return outcomes


def accepted_reason(outcome: Outcome, accepted: list[dict]) -> str | None:
    for entry in accepted:
        if (
            re.fullmatch(entry.get("module", ".*"), outcome.module)
            and (entry["line"] == outcome.text if "line" in entry else re.match(entry["pattern"], outcome.text))
            and re.fullmatch(entry.get("operator", ".*"), outcome.operator)
            and re.fullmatch(entry.get("function", ".*"), outcome.function)
        ):
            return entry["reason"]
    return None


def wilson_interval(detected: int, scored: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval [%] of a sampled kill rate (the whole population's score)."""
    if not scored:
        return 0.0, 100.0
    rate = detected / scored
    centre = (rate + z * z / (2 * scored)) / (1 + z * z / scored)
    half = z * ((rate * (1 - rate) / scored + z * z / (4 * scored * scored)) ** 0.5) / (1 + z * z / scored)
    return 100.0 * (centre - half), 100.0 * (centre + half)


def tally(outcomes: list[Outcome], accepted: list[dict]) -> tuple[int, int, int, int, int]:
    """(ran, killed, timed out, survived, survivors accepted) of some mutants; incompetent ones
    (that do not import) are not counted as run."""
    ran = [o for o in outcomes if o.outcome != "incompetent"]
    survived = [o for o in ran if o.outcome == "survived"]
    return (
        len(ran),
        sum(o.outcome == "killed" for o in ran),
        sum(o.outcome == "timeout" for o in ran),
        len(survived),
        sum(accepted_reason(o, accepted) is not None for o in survived),
    )


def _rate(killed: int, timeout: int, scored: int) -> float:
    return 100.0 * (killed + timeout) / scored if scored else 100.0


def report(
    outcomes: list[Outcome], accepted: list[dict], fail_under: float, owned: dict[str, int] | None = None
) -> int:
    """The table per module, then the score: with ``owned`` (each group's mutants in all), a table
    per group, run whole or sampled, and the stratified score of the whole (exact when every group
    ran whole); without, the pooled score of what ran with its Wilson interval (a sample's)."""
    print(f"\n{'module':40} {'ran':>5} {'killed':>7} {'timeout':>8} {'survived':>9} {'accepted':>9} {'score':>7}")
    for module in sorted({o.module for o in outcomes}):
        ran, killed, timeout, survived, accepted_count = tally([o for o in outcomes if o.module == module], accepted)
        score = _rate(killed, timeout, ran - accepted_count)
        print(f"{module:40} {ran:5d} {killed:7d} {timeout:8d} {survived:9d} {accepted_count:9d} {score:6.1f}%")
    incompetent = sum(o.outcome == "incompetent" for o in outcomes)
    if owned is None:
        ran, killed, timeout, _, accepted_count = tally(outcomes, accepted)
        score = _rate(killed, timeout, ran - accepted_count)
        low, high = wilson_interval(killed + timeout, ran - accepted_count)
        print(
            f"\nscore: {score:.1f} % of {ran - accepted_count} mutants killed, 95 % interval [{low:.1f}, {high:.1f}] % "
            f"(Wilson; equivalent survivors accepted: {accepted_count}; incompetent, not counted: {incompetent})"
        )
    else:
        score = report_groups(outcomes, owned, accepted, incompetent)
    print_survivors(outcomes, accepted)
    return 1 if score < fail_under else 0


def report_groups(outcomes: list[Outcome], owned: dict[str, int], accepted: list[dict], incompetent: int) -> float:
    """A table per group (its mutants in all, how many ran: whole or sampled) and the stratified
    score of the whole population, which it returns."""
    print(
        f"\n{'group':12} {'mutants':>8} {'ran':>6} {'killed':>7} {'timeout':>8} {'survived':>9} "
        f"{'accepted':>9} {'score':>7}  run"
    )
    strata = []
    for name, count in owned.items():
        ran, killed, timeout, survived, accepted_count = tally([o for o in outcomes if o.group == name], accepted)
        how = "whole" if ran == count else f"sampled ({100.0 * ran / count:.0f} %)" if ran else "not run"
        score = f"{_rate(killed, timeout, ran - accepted_count):6.1f}%" if ran else "      —"
        print(
            f"{name:12} {count:8d} {ran:6d} {killed:7d} {timeout:8d} {survived:9d} {accepted_count:9d} {score}  {how}"
        )
        if ran:
            strata.append(Stratum(name, count, ran, killed + timeout, accepted_count))
    score, low, high = stratified_score(strata)
    population = sum(s.owned for s in strata)
    accepted_total = sum(s.accepted for s in strata)
    whole = sum(s.ran == s.owned for s in strata)
    left_out = f"; not run, so not in the score: {', '.join(n for n in owned if n not in {s.group for s in strata})}"
    left_out = left_out if len(strata) < len(owned) else ""
    if strata and whole == len(strata):
        detected, scored = sum(s.detected for s in strata), sum(s.ran - s.accepted for s in strata)
        print(
            f"\nscore: {score:.1f} % ({detected} of {scored} scored mutants killed), every mutant of the "
            f"{len(strata)} groups run: no sampling interval (equivalent survivors accepted: {accepted_total}; "
            f"incompetent, not counted: {incompetent}{left_out})"
        )
    else:
        print(
            f"\nscore: {score:.1f} % of the {population} mutants of {len(strata)} groups ({whole} run whole, the "
            f"others sampled), 95 % interval [{low:.1f}, {high:.1f}] % (stratified by group; equivalent survivors "
            f"accepted: {accepted_total}; incompetent, not counted: {incompetent}{left_out})"
        )
    return score


def print_survivors(outcomes: list[Outcome], accepted: list[dict]) -> None:
    survivors = sorted((o for o in outcomes if o.outcome == "survived"), key=lambda o: (o.module, o.line))
    if survivors:
        print("\nsurvivors:")
    for o in survivors:
        reason = accepted_reason(o, accepted)
        mark = f"  [accepted: {reason}]" if reason else ""
        print(f"  {o.module}:{o.line} {o.operator} #{o.occurrence}: {o.text}{mark}")


@dataclass(frozen=True)
class Stratum:
    """One group's mutants in a combined report: how many it owns (at the newest run of it), how
    many of them ran (incompetent ones left out), were detected, and survived but are accepted."""

    group: str
    owned: int
    ran: int
    detected: int
    accepted: int


def stratified_score(strata: list[Stratum], z: float = 1.959964) -> tuple[float, float, float]:
    """The whole population's score [%] and its 95 % interval from groups run whole or sampled.

    Each group's kill rate (detected / scored, scored = ran − accepted) is weighted by its scored
    mutants in the population, owned × scored / ran. A group run whole adds no variance; a sampled
    one adds (1 − ran / owned) p (1 − p) / (scored + 4) with Agresti–Coull's p = (detected + 2) /
    (scored + 4), so that a small sample with every mutant killed does not claim none."""
    weights, rates, variances = [], [], []
    for stratum in strata:
        scored = stratum.ran - stratum.accepted
        if scored <= 0:
            continue
        weights.append(stratum.owned * scored / stratum.ran)
        rates.append(stratum.detected / scored)
        sampled = 1.0 - stratum.ran / stratum.owned
        adjusted = (stratum.detected + 2) / (scored + 4)
        variances.append(sampled * adjusted * (1.0 - adjusted) / (scored + 4))
    total = sum(weights)
    if not total:
        return 100.0, 0.0, 100.0
    score = sum(w * r for w, r in zip(weights, rates, strict=True)) / total
    half = z * sum((w / total) ** 2 * v for w, v in zip(weights, variances, strict=True)) ** 0.5
    return 100.0 * score, 100.0 * max(0.0, score - half), 100.0 * min(1.0, score + half)


def combined_outcomes(directories: list[Path], config: dict) -> tuple[list[Outcome], dict[str, int]]:
    """The mutants of several --keep directories, in order: a group's mutants are those of the last
    directory that has the group (its code), each with the outcome of the last directory where it
    ran (matched by module, operator, source line and rank, as --survivors-of matches them)."""
    latest: dict[tuple, Outcome] = {}
    owned: dict[str, set[tuple]] = {}
    for directory in directories:
        for group in config["group"]:
            session = directory / group["name"] / "session.sqlite"
            if not session.exists():
                continue
            keys = mutant_keys(session)
            with use_db(str(session), WorkDB.Mode.open) as db:
                results = {item.job_id: result for item, result in db.completed_work_items}
            candidates = set()
            for job_id, key in keys.items():
                result = results.get(job_id)
                if result is None or result.worker_outcome != WorkerOutcome.SKIPPED or result.output == "not drawn":
                    candidates.add(key)
            owned[group["name"]] = candidates
            for item, outcome in completed(session):
                mutation = item.mutations[0]
                module, operator, text, _ = keys[item.job_id]
                latest[keys[item.job_id]] = Outcome(
                    group["name"],
                    module,
                    mutation.start_pos[0],
                    operator,
                    mutation.occurrence,
                    outcome,
                    text,
                    mutation.definition_name or "",
                )
    outcomes = [latest[key] for name in owned for key in sorted(owned[name], key=str) if key in latest]
    return outcomes, {name: len(keys) for name, keys in owned.items()}


if __name__ == "__main__":
    sys.exit(main())
