"""The test runner of tests/mutation/mutate.py, started in a group's scratch copy (its cwd).

    python tests/mutation/worker.py map OUT.json MODULE... -- PYTEST-ARGS
    python tests/mutation/worker.py serve SETUP.json

``map`` runs the group's tests once on the unmutated code under coverage.py, with one coverage
context per test (its setup, call and teardown) and one per fixture set-up (``fixture:NAME``:
what a module- or session-scoped fixture computes once serves every test that uses it). OUT.json
gets, per mutated module, the contexts that executed each line (the empty context: at import,
i.e. at collection), each test's file, fixtures, duration and CPU time, each fixture's longest
set-up in CPU time, and the third-party modules the run imported. mutate.py turns that into each
mutant's tests: only a test that executes the mutated statement can tell the mutant apart,
because up to that statement the mutant runs the same code.

``serve`` imports those third-party modules (numpy, scipy, polars, sympy, numba, pytest: the bulk
of a test run's start-up) once, and builds the references listed in config.toml's ``warm`` (test
code that imports nothing of rafnn_cli: the sympy arm), never rafnn_cli itself, then answers one request per line
on stdin (JSON: the test ids in order, the files holding them, a limit per test in seconds of
CPU and one in wall time for the whole, a log path) by forking
a child that runs ``pytest.main`` on exactly those tests and imports the (mutated) checkout
afresh. The reply (one JSON line): pytest's exit status, whether the timeout struck, the seconds.
The child writes no bytecode, so a mutant's source is always compiled from the file on disk.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import select
import signal
import sys
import time
from pathlib import Path

CWD = Path.cwd()
TIMED_OUT = 75  # the child's exit status when a test ran past its limit
sys.path.insert(0, str(CWD))  # the scratch copy ahead of the editable install (as `python -m pytest`)


def _inside_checkout(module: object) -> bool:
    file = getattr(module, "__file__", None)
    return file is not None and Path(file).resolve().is_relative_to(CWD)


class Selector:
    """A pytest plugin: keep exactly the requested test ids, in the requested order."""

    def __init__(self, order: list[str]) -> None:
        self.order = {nodeid: index for index, nodeid in enumerate(order)}
        self.collection_failed = False

    def pytest_collectreport(self, report) -> None:
        self.collection_failed |= report.failed  # e.g. the mutant breaks a test module's import

    def pytest_collection_modifyitems(self, config, items) -> None:
        keep = sorted((item for item in items if item.nodeid in self.order), key=lambda item: self.order[item.nodeid])
        # requested ids that are not collected although the collection had no error: the mutant
        # changed the tests' parameters (a constant in an id); then every collected
        # parametrization of the requested test functions runs, so the tests still decide (with a
        # collection error pytest stops with status 2, which counts as killed)
        if len(keep) != len(self.order) and not self.collection_failed:
            missing = sorted(set(self.order) - {item.nodeid for item in keep})
            sys.stderr.write(f"mutation worker: {len(missing)} requested tests not collected: {missing[:3]}\n")
            functions = {nodeid.split("[")[0] for nodeid in self.order}
            keep = [item for item in items if item.nodeid.split("[")[0] in functions]
            config.hook.pytest_deselected(items=[item for item in items if item.nodeid.split("[")[0] not in functions])
            items[:] = keep
            return
        config.hook.pytest_deselected(items=[item for item in items if item.nodeid not in self.order])
        items[:] = keep


def _shared_parameters(item) -> str:
    """The parameters of ``item``'s fixtures wider than a function (module, class, session): tests
    with the same ones share those fixtures' values, so mutate.py keeps them together."""
    callspec = getattr(item, "callspec", None)
    definitions = item._fixtureinfo.name2fixturedefs  # pytest has no public accessor
    shared = [
        f"{name}={callspec.params[name]!r}"
        for name in item.fixturenames
        if callspec is not None
        and name in callspec.params
        and name in definitions
        and definitions[name][-1].scope != "function"
    ]
    return ",".join(shared)


def map_tests(out: Path, modules: list[str], pytest_args: list[str]) -> int:
    import coverage

    files = [str(CWD / module) for module in modules]
    cov = coverage.Coverage(data_file=None, include=files, config_file=False)
    cov.start()
    import pytest

    class Contexts:
        def __init__(self) -> None:
            self.stack = [""]
            self.tests: dict[str, dict] = {}
            self.fixture_cpu: dict[str, float] = {}  # the longest set-up of each fixture [s of CPU]

        @pytest.hookimpl(hookwrapper=True)
        def pytest_runtest_protocol(self, item, nextitem):
            self.stack.append(f"test:{item.nodeid}")
            cov.switch_context(self.stack[-1])
            started, started_cpu = time.perf_counter(), time.process_time()
            yield
            self.tests[item.nodeid] = {
                "file": str(item.path.relative_to(CWD)),
                "fixtures": sorted(item.fixturenames),
                "seconds": time.perf_counter() - started,
                "cpu_seconds": time.process_time() - started_cpu,
                "shared": _shared_parameters(item),
            }
            self.stack.pop()
            cov.switch_context(self.stack[-1])

        @pytest.hookimpl(hookwrapper=True)
        def pytest_fixture_setup(self, fixturedef, request):
            self.stack.append(f"fixture:{fixturedef.argname}")
            cov.switch_context(self.stack[-1])
            started_cpu = time.process_time()
            yield
            spent = time.process_time() - started_cpu
            self.fixture_cpu[fixturedef.argname] = max(spent, self.fixture_cpu.get(fixturedef.argname, 0.0))
            self.stack.pop()
            cov.switch_context(self.stack[-1])

    contexts = Contexts()
    status = int(pytest.main(pytest_args, plugins=[contexts]))
    cov.stop()
    data = cov.get_data()
    lines = {}
    for module, file in zip(modules, files, strict=True):
        by_line = data.contexts_by_lineno(file) if file in data.measured_files() else {}
        lines[module] = {str(line): sorted(names) for line, names in by_line.items()}
    third_party = sorted(
        name
        for name, module in list(sys.modules.items())
        if module is not None
        and not _inside_checkout(module)
        and name.split(".")[0] not in {"rafnn_cli", "tests", "conftest", "coverage", "__main__"}
        and getattr(module, "__file__", None) is not None
    )
    record = {"status": status, "tests": contexts.tests, "fixture_cpu": contexts.fixture_cpu}
    out.write_text(json.dumps({**record, "lines": lines, "modules": third_party}))
    return status


def serve(setup_file: Path) -> int:
    setup = json.loads(setup_file.read_text())
    for name in setup["modules"]:
        with contextlib.suppress(Exception):  # one that does not import alone is left to the tests
            importlib.import_module(name)
    for target in setup["warm"]:  # "module:function": a reference that shares no code with rafnn_cli
        module, _, function = target.partition(":")
        getattr(importlib.import_module(module), function)()
    leaked = [name for name in sys.modules if name.split(".")[0] == "rafnn_cli"]
    if leaked:  # a checkout module imported here would hide every mutant of it
        sys.stderr.write(f"mutation worker: checkout modules imported by the server: {leaked[:5]}\n")
        return 2
    import pytest

    class TestTimer:
        """A pytest plugin: each test (set-up, call, teardown) gets its own limit in seconds of the
        child's CPU time (ITIMER_PROF: what other processes do to the machine does not move it);
        past it the child ends with TIMED_OUT (a mutant that makes one test crawl is found at that
        test, not after the whole selection's limit in wall time)."""

        def __init__(self, limits: dict[str, float]) -> None:
            self.limits = limits

        @pytest.hookimpl(hookwrapper=True)
        def pytest_runtest_protocol(self, item, nextitem):
            signal.setitimer(signal.ITIMER_PROF, self.limits.get(item.nodeid, 0.0))
            yield
            signal.setitimer(signal.ITIMER_PROF, 0.0)

    sys.stdout.write(json.dumps({"ready": True}) + "\n")
    sys.stdout.flush()
    for request_line in sys.stdin:
        request = json.loads(request_line)
        started = time.monotonic()
        child = os.fork()
        if child == 0:  # the child: one pytest session on the checkout as it is on disk now
            os.setpgid(0, 0)
            log = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            null = os.open(os.devnull, os.O_RDONLY)
            os.dup2(null, 0)
            os.dup2(log, 1)
            os.dup2(log, 2)
            sys.dont_write_bytecode = True
            signal.signal(signal.SIGPROF, lambda *_: os._exit(TIMED_OUT))
            try:
                status = int(
                    pytest.main(
                        ["-x", "-q", "-p", "no:cacheprovider", *request["files"]],
                        plugins=[Selector(request["tests"]), TestTimer(request["limits"])],
                    )
                )
            except BaseException as error:  # reported as pytest's internal error
                sys.stderr.write(f"mutation worker: {error!r}\n")
                status = 3
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
        pidfd = os.pidfd_open(child)
        ready, _, _ = select.select([pidfd], [], [], request["timeout"])
        timed_out = not ready
        if timed_out:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child, signal.SIGKILL)
        _, wait_status = os.waitpid(child, 0)
        os.close(pidfd)
        status = os.waitstatus_to_exitcode(wait_status)
        timed_out = timed_out or status == TIMED_OUT
        reply = {"status": status, "timeout": timed_out, "seconds": time.monotonic() - started}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()
    return 0


def main(argv: list[str]) -> int:
    if argv[0] == "map":
        split = argv.index("--")
        return map_tests(Path(argv[1]), argv[2:split], argv[split + 1 :])
    if argv[0] == "serve":
        return serve(Path(argv[1]))
    raise SystemExit(f"unknown mode {argv[0]!r}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
