"""Independent jobs spread over forked worker processes; results come back in submission order.

The machine's cores run the closed-loop simulations and log writes of a command side by side
(the compiled kernels hold the GIL, so threads would not). Workers are forked, so they start
with everything the parent has imported and compiled (no start-up), and a job's function and
arguments are pickled by reference.

**A job must not use polars.** Polars' thread pool does not survive a fork: a child that runs
a polars operation after its parent has used polars waits forever (measured). Jobs here
simulate, write logs, verify files and draw figures; frames are built and measured in the
parent. With one job, or where the platform cannot fork, every job runs in this process when
its result is first asked for (as a plain loop would) — the same results, the same bytes.

Right before the fork, the objects the parent holds (its ~10^5 imported modules, functions and
classes) are moved to the cyclic garbage collector's permanent generation (``gc.freeze``, as
the ``gc`` documentation advises for a process that forks without exec): a full collection in
a worker would otherwise walk them all and write to each one's header, copying every page of
the parent's heap into the worker (measured: 5 such collections per worker in a
fresh ``rafnn report``, ~0.5 s of CPU each worker). They were live and stay live: nothing is
leaked that would have been freed — a cycle among them that became garbage later is kept for
the rest of the (short-lived) command.

**Workers die with their parent.** Each worker asks Linux for the parent-death signal
(``prctl(PR_SET_PDEATHSIG, SIGKILL)``, :func:`die_with_parent`) as it starts, then checks that
its parent is still the process that started it (the parent may have died before it asked):
whatever ends the parent — ``kill -9`` or ``kill -TERM`` of its pid alone, a CI runner's
timeout — the kernel kills every worker at once, instead of leaving them blocked on a queue no
one reads. What a killed worker was writing is a temporary file, swept by a later write
(:mod:`rafnn_cli._atomic`). Elsewhere than Linux there is no such signal: a worker may outlive a
parent killed alone (a group kill or Ctrl-C still ends both).
"""

from __future__ import annotations

import ctypes
import gc
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

Result = TypeVar("Result")


def worker_count(jobs: int | None) -> int:
    """``jobs``, or the machine's cores when None (at least 1)."""
    return max(1, jobs if jobs is not None else (os.cpu_count() or 1))


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent(parent: int) -> None:
    """In a worker process started by process ``parent``: be killed (SIGKILL) when the parent
    ends, and end now if it already has (a pool's ``initializer``; a no-op off Linux)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        return  # refused (Linux does not): as off Linux
    if os.getppid() != parent:  # the parent died before the signal was asked for: none will come
        os._exit(1)


class _Deferred(Future[Result]):
    """A job of a one-process pool: run here when its result is first asked for."""

    def __init__(self, function: Callable[..., Result], args: tuple[Any, ...]) -> None:
        super().__init__()
        self._call: tuple[Callable[..., Result], tuple[Any, ...]] | None = (function, args)

    def result(self, timeout: float | None = None) -> Result:
        if self._call is not None:
            function, args = self._call
            self._call = None
            try:
                self.set_result(function(*args))
            except BaseException as error:  # handed to whoever waits, as a pool would
                self.set_exception(error)
        return super().result(timeout)


class Workers:
    """A pool of ``jobs`` forked processes (None: the cores), opened at the first job."""

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = worker_count(jobs)
        self._pool: ProcessPoolExecutor | None = None

    @property
    def parallel(self) -> bool:
        """Whether jobs run in other processes (more than one job and a platform that forks)."""
        return self.jobs > 1 and "fork" in multiprocessing.get_all_start_methods()

    @property
    def started(self) -> bool:
        """Whether a job went to the worker processes (the pool is open)."""
        return self._pool is not None

    def submit(self, function: Callable[..., Result], *args: Any) -> Future[Result]:
        """``function(*args)`` in a worker (or here and now); its result or exception through the future."""
        if not self.parallel:
            return _Deferred(function, args)
        if self._pool is None:
            for stream in (sys.stdout, sys.stderr):  # a child would flush its copy of what is buffered
                stream.flush()
            gc.freeze()  # see the module docstring: the workers' collections leave the parent's objects alone
            self._pool = ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=multiprocessing.get_context("fork"),
                initializer=die_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool.submit(function, *args)

    def map(self, function: Callable[[Any], Result], items: Iterable[Any]) -> list[Result]:
        """``[function(item) for item in items]``, over the workers."""
        futures = [self.submit(function, item) for item in items]
        return [future.result() for future in futures]

    def close(self) -> None:
        """Wait for the jobs still running and end the workers."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
