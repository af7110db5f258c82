"""From configuration to runs and logs: what ``simulate``, ``compare`` and ``report`` share.

A :class:`RunRequest` is one case × controller × gain set × seed. :func:`execute` runs it in
memory (what tuning uses); :func:`run_to_log` streams it from the loop into its MCAP log in the
run store (``logs/store.py``: ``<runs>/<case>/<controller>/<hash16>.mcap``) in bounded memory,
or reuses the verified log of the same configuration hash. A diverged run's log is kept like
any other, under its own hash.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from rafnn_cli import controllers
from rafnn_cli.case_tables import METRICS_METADATA
from rafnn_cli.config import (
    RENAMED_GAIN_SETS,
    Case,
    GainSet,
    gain_file_controller,
    known_gain_sets,
    load_gain_set,
)
from rafnn_cli.controllers.base import Controller, ControllerKernel
from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import Run

if TYPE_CHECKING:
    import polars as pl

    from rafnn_cli.logs.runlog import FrameTap, RunLog

CONTROLLER_ORDER = ("rafnn", "nn", "pid")
MEMORY_PER_SAMPLE = 1200  # [bytes] peak RSS per sample when a run's whole frame is read back (compare, report)
# [bytes] peak RSS per sample of `simulate` (the run streamed into its log, the summary's 4 columns
# kept): 1000 s of payload/RAFNN at 1 kHz peaked at 328 MB, 225 MB of it a 0.05-s run's (103 B/sample)
STREAMED_MEMORY_PER_SAMPLE = 128
LOG_BYTES_PER_SAMPLE = 1000  # [bytes] a log's size per sample, rounded up (measured: 713 B for RAFNN)
MEMORY_LIMIT = 4 * 2**30  # [bytes] a run that would hold more is refused before it starts


def resolve_controllers(value: str) -> list[str]:
    """``rafnn|nn|pid|all`` or a comma-separated list → controller names (validated); ``all`` is
    the built-ins and every installed plug-in."""
    if value == "all":
        names = [*CONTROLLER_ORDER, *controllers.plugins()]
    else:
        names = [v.strip() for v in value.split(",") if v.strip()]
    if not names:
        raise InputError("--controller", "no controller named")
    for name in names:
        controllers.controller_class(name)
    return names


def resolve_gain_sets(
    controller_names: Sequence[str], gains: Sequence[str], cases: Sequence[Case] = ()
) -> dict[str, GainSet]:
    """The gain set of each controller: its default for ``cases`` (:func:`default_gain_set`),
    changed by ``gains`` (see :func:`override_gain_sets`)."""
    return override_gain_sets({c: load_gain_set(c, default_gain_set(c, cases)) for c in controller_names}, gains)


def default_gain_set(controller: str, cases: Sequence[Case] = ()) -> str:
    """The gain set a controller runs without ``--gains``: the one named after the cases' robot
    (``data/gains/<controller>/<robot>.toml``, e.g. ``panda``) when they share one that has such
    a set, else ``default`` (the paper's arm's)."""
    from rafnn_cli.config import known_gain_sets

    robots = {robot_name(case) for case in cases}
    if len(robots) == 1:
        (robot,) = robots
        if robot in known_gain_sets(controller):
            return robot
    return "default"


def override_gain_sets(current: Mapping[str, GainSet], gains: Sequence[str]) -> dict[str, GainSet]:
    """``current`` (controller → gain set) with ``--gains`` values applied, in order.

    One rule for every controller, case and time model: a value names the controllers it is for,
    and each of them must have it. A gain *file* is for the controller it names; ``CONTROLLER=NAME``
    is gain set NAME for that one controller; a bare gain-set *name* is for every controller in
    ``current``. Naming a controller that is not in ``current``, or a set one of them does not
    have, is an :class:`InputError` (nothing falls back to ``default`` silently).
    """
    chosen = dict(current)
    names = list(current)
    for value in gains:
        named = gain_file_controller(value)
        if named is not None:
            if named not in chosen:
                raise InputError("--gains", f"{value} is a gain file for {named!r}, which is not being run")
            chosen[named] = load_gain_set(named, value)
            continue
        target, _, set_name = value.partition("=")
        if set_name:
            if target not in chosen:
                raise InputError(
                    "--gains", f"{value}: controller {target!r} is not being run (run: {', '.join(names)})"
                )
            chosen[target] = load_gain_set(target, set_name)
            continue
        lacking = [c for c in names if value not in known_gain_sets(c)]
        if len(lacking) == len(names):
            renamed = [c for c in names if (c, value) in RENAMED_GAIN_SETS]
            load_gain_set((renamed or names)[0], value)  # the error names the new name or the known sets
        if lacking:
            having = [c for c in names if c not in lacking]
            raise InputError(
                "--gains",
                f"no gain set {value!r} for {', '.join(lacking)} (a name is for every controller run); "
                f"give it to one as CONTROLLER={value}, e.g. {having[0]}={value}",
            )
        for controller in names:
            chosen[controller] = load_gain_set(controller, value)
    return chosen


def build_controller(gain_set: GainSet) -> Controller:
    """Validate the gain table and build the controller it is for."""
    cls = controllers.controller_class(gain_set.controller)
    return cls.from_gains(gain_set.table, gain_set.source)


@dataclass(frozen=True)
class RunRequest:
    """One closed-loop run to make: a case, a controller with its gains, a seed."""

    case: Case
    gain_set: GainSet
    seed: int = 0

    @property
    def controller_name(self) -> str:
        return self.gain_set.controller

    def configuration(self, controller: Controller) -> dict[str, Any]:
        """Everything that determines the run's numbers and its log's bytes (hashed: the log's identity)."""
        from rafnn_cli import __version__
        from rafnn_cli.logs.runlog import LOG_FORMAT

        return {
            "rafnn": __version__,
            "log_format": LOG_FORMAT,
            "case": self.case.name,
            "robot": robot_name(self.case),  # named in the log's URDF
            "spec": dataclasses.asdict(self.case.spec),
            "controller": self.controller_name,
            "gains": controller.gains_table(),
            "seed": self.seed,
        }


def controller_kernel(request: RunRequest, controller: Controller) -> ControllerKernel:
    """The controller packed for ``request``'s case; a continuous case needs its continuous form."""
    spec = request.case.spec
    kernel = controller.kernel(len(spec.joint_names), spec.control_period, request.seed)
    if spec.continuous and not kernel.continuous:
        raise InputError(
            "--rate", f"continuous: controller {request.controller_name!r} has no continuous form (give a rate in Hz)"
        )
    return kernel


def check_time_model(cases: Sequence[Case], gain_sets: Mapping[str, GainSet]) -> None:
    """Fail as bad input, before any run, when a continuous case meets a controller without that form."""
    for case in cases:
        if case.spec.continuous:
            for gain_set in gain_sets.values():
                controller_kernel(RunRequest(case, gain_set), build_controller(gain_set))


def execute(request: RunRequest, controller: Controller | None = None) -> Run:
    """Run ``request`` in memory (no files)."""
    from rafnn_cli.sim.loop import run_closed_loop  # numba: only when a run is made (not to reuse a log)

    controller = controller or build_controller(request.gain_set)
    return run_closed_loop(request.case.spec, controller_kernel(request, controller), seed=request.seed)


def check_writable(out: Path, where: str = "--out") -> None:
    """Fail early, as bad input naming option ``where``, when ``out`` cannot hold files; creates nothing."""
    probe_dir = out
    while not probe_dir.exists() and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise InputError(where, f"{out} is not a directory ({probe_dir} is a file)")
    try:
        with tempfile.TemporaryFile(dir=probe_dir):
            pass
    except OSError as error:
        raise InputError(where, f"{out} is not writable ({error.strerror})") from None


def check_resources(requests: Sequence[RunRequest], runs: Path, memory_per_sample: int = MEMORY_PER_SAMPLE) -> None:
    """Refuse, before anything runs, a run that would not fit :data:`MEMORY_LIMIT` or logs the disk.

    Estimates from measured sizes per sample (``memory_per_sample``: what the caller holds per
    sample; :data:`STREAMED_MEMORY_PER_SAMPLE` for ``simulate``); logs that already exist are
    counted too (an upper bound).
    """
    import shutil

    total = 0
    for request in requests:
        spec = request.case.spec
        samples = spec.n_samples + 1
        need = samples * memory_per_sample
        if need > MEMORY_LIMIT:
            raise InputError(
                "--duration",
                f"{request.case.name}: {spec.duration:g} s logged at {spec.effective_log_rate:g} Hz is "
                f"{samples:.3g} samples, "
                f"~{need / 1e9:.1f} GB of memory (limit {MEMORY_LIMIT / 2**30:g} GiB)",
            )
        total += samples * LOG_BYTES_PER_SAMPLE
    existing = runs
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    free = shutil.disk_usage(existing).free
    if total > free:
        raise InputError(
            "--runs", f"the logs would take up to {total / 1e9:.2f} GB; {existing} has {free / 1e9:.2f} GB free"
        )


@dataclass(frozen=True)
class RunOutcome:
    """What became of a request: its log, whether it was reused, and the frame columns asked for.

    ``frame``: when the run was made now and ``run_to_log`` was given ``frame_columns``, ``time``
    and those columns of the log's frame (the values ``read_run_log`` gives), else None.
    """

    request: RunRequest
    path: Path
    config_hash: str
    reused: bool
    frame: pl.DataFrame | None
    status: str
    failure: str | None
    failure_time: float | None
    seconds: float


def _metadata(request: RunRequest, controller: Controller, config_hash: str) -> dict[str, Any]:
    """The caller's part of the log's ``rafnn.run`` record (the writer adds the run's status,
    failure and integration from its last piece)."""
    from rafnn_cli.provenance import git_commit, package_versions

    return {
        "case": request.case.name,
        "case_source": request.case.source,
        "controller": request.controller_name,
        "gain_set": request.gain_set.name,
        "gains": controller.gains_table(),
        "seed": request.seed,
        "config_hash": config_hash,
        METRICS_METADATA: {**request.case.metrics, "disturbance_onset": request.case.disturbance_onset},
        "versions": package_versions(),
        "git_commit": git_commit(),
    }


SampleProgress = Callable[[int, int], None]
"""``progress(done, total)``: log samples of a run written so far, of the run's total."""


def run_to_log(
    request: RunRequest,
    runs: Path,
    *,
    reuse: bool = True,
    warn: Callable[[str], None] | None = None,
    frame_columns: Sequence[str] = (),
    progress: SampleProgress | None = None,
) -> RunOutcome:
    """Make (or reuse) the log of ``request`` in the run store at ``runs``.

    The run is streamed from the loop into the log chunk by chunk (:data:`STREAM_SAMPLES`
    samples at a time), so memory does not grow with the run; ``frame_columns`` (frame column
    prefixes, e.g. ``effort_``) are kept for :attr:`RunOutcome.frame`. ``reuse`` False runs again
    and replaces the log of this same configuration (never another's). Damaged logs met on the
    way are reported through ``warn`` and kept. ``progress(done, total)`` is called after each
    chunk is written with the log samples written so far and the run's (a run that diverges
    stops short of ``total``); not for a reused log.
    """
    from rafnn_cli.logs import store
    from rafnn_cli.provenance import config_hash as hash_of

    controller = build_controller(request.gain_set)
    digest = hash_of(request.configuration(controller))
    case, name = request.case.name, request.controller_name
    started = time.perf_counter()
    passed_over: tuple[Path, ...] = ()
    if reuse:
        found = store.find_log(runs, case, name, digest, warn)
        passed_over = found.passed_over
        if found.path is not None:
            existing = found.metadata
            store.mark_latest(runs, case, name, found.path, existing)
            status = str(existing.get("status", "completed"))
            return RunOutcome(
                request,
                found.path,
                digest,
                True,
                None,
                status,
                existing.get("failure"),
                existing.get("failure_time"),
                0.0,
            )
    metadata = _metadata(request, controller, digest)
    tap, write = _streamed_log(request, controller, metadata, frame_columns, progress)
    path = store.publish_log(runs, case, name, digest, write, replace=not reuse, warn=warn, passed_over=passed_over)
    last = tap.last
    assert last is not None  # the writer consumed the run
    store.mark_latest(runs, case, name, path, {**metadata, "status": last.status})
    frame = tap.frame() if frame_columns else None
    seconds = time.perf_counter() - started
    return RunOutcome(request, path, digest, False, frame, last.status, last.failure, last.failure_time, seconds)


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` of ``count`` (``--shard k/N``): the runs whose configuration hash, read as
    a number, is ``index - 1`` modulo ``count``. Every configuration is in exactly one shard,
    whichever command, machine or order asks; the shards' run stores are content-addressed, so
    copying them into one folder gives the store one command would have made."""

    index: int
    count: int

    def owns(self, digest: str) -> bool:
        """Whether the run of configuration hash ``digest`` (hex) is this shard's."""
        return int(digest, 16) % self.count == self.index - 1

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"


@dataclass(frozen=True)
class ShardTally:
    """What a shard's command did: of the command's ``runs``, ``in_shard`` are this shard's, of
    which ``reused`` were in its run store ``store`` already (the rest made now)."""

    shard: Shard
    runs: int
    in_shard: int
    reused: int
    store: Path

    def summary(self) -> dict[str, Any]:
        """The ``--format json`` document."""
        return {
            "shard": str(self.shard),
            "runs": self.runs,
            "in_shard": self.in_shard,
            "made": self.in_shard - self.reused,
            "reused": self.reused,
            "store": str(self.store),
        }

    def text(self) -> str:
        """One line, and what to do with the store."""
        return (
            f"shard {self.shard}: ran {self.in_shard} of {self.runs} runs "
            f"({self.in_shard - self.reused} made, {self.reused} reused) into {self.store}\n"
            f"no results from a shard: copy every shard's {self.store} into one folder, then run the "
            "command there without --shard"
        )


def parse_shard(text: str | None) -> Shard | None:
    """``k/N`` (1 <= k <= N) → :class:`Shard`; None → None; anything else is an :class:`InputError`."""
    if text is None:
        return None
    index, slash, count = text.strip().partition("/")
    if not (slash and index.isdigit() and count.isdigit()):
        raise InputError("--shard", f"{text!r} is not k/N (e.g. 2/4: the second of four shards)")
    k, n = int(index), int(count)
    if n < 1 or not 1 <= k <= n:
        raise InputError("--shard", f"{text!r}: k must be 1 to N and N at least 1")
    return Shard(k, n)


def config_digest(request: RunRequest) -> str:
    """The configuration hash of ``request`` (its log's identity in the run store)."""
    from rafnn_cli.provenance import config_hash

    return config_hash(request.configuration(build_controller(request.gain_set)))


def stored_digest(request: RunRequest, runs: Path) -> str | None:
    """The configuration hash of ``request`` when the store at ``runs`` has a file named for it
    (a hint for where to make it: the file is still verified, and run again when it does not)."""
    from rafnn_cli.logs.store import HASH_DIGITS, log_folder

    digest = config_digest(request)
    folder = log_folder(runs, request.case.name, request.controller_name)
    return digest if (folder / f"{digest[:HASH_DIGITS]}.mcap").is_file() else None


def check_log_folder(request: RunRequest, runs: Path) -> None:
    """Bad input naming ``--runs``, before anything runs, when ``request``'s log cannot be written there
    (a store whose logs are all reused may be read-only)."""
    from rafnn_cli.logs.store import log_folder

    folder = log_folder(runs, request.case.name, request.controller_name)
    try:
        check_writable(folder, where="--runs")
    except InputError as error:
        name = f"{request.case.name}/{request.controller_name}"
        raise InputError("--runs", f"the log of {name} must be written: {error.reason}") from None


def read_stored_log(request: RunRequest, runs: Path, digest: str | None = None) -> tuple[RunOutcome, RunLog] | None:
    """The log of ``request`` under its first name in the run store, verified and read in one
    pass — what :func:`run_to_log`'s reuse followed by ``read_run_log`` does with two — or None
    when that file is missing, does not verify or holds another configuration (then
    :func:`run_to_log` decides: it reports a damaged file, looks beside it and makes the run).
    ``digest``: the request's configuration hash when the caller has it (None: computed here)."""
    from rafnn_cli.logs import store
    from rafnn_cli.logs.runlog import read_run_log

    digest = digest if digest is not None else config_digest(request)
    case, name = request.case.name, request.controller_name
    path = store.log_folder(runs, case, name) / f"{digest[: store.HASH_DIGITS]}.mcap"
    if not path.is_file():
        return None
    try:
        log = read_run_log(path)  # verifies the whole file first
    except InputError:
        return None
    metadata = log.metadata
    if metadata.get("config_hash") != digest:
        return None
    store.mark_latest(runs, case, name, path, metadata)
    status = str(metadata.get("status", "completed"))
    failure, failure_time = metadata.get("failure"), metadata.get("failure_time")
    return RunOutcome(request, path, digest, True, None, status, failure, failure_time, 0.0), log


STREAM_SAMPLES = 2_048  # [log samples] per chunk the loop hands to the log writer


def _streamed_log(
    request: RunRequest,
    controller: Controller,
    metadata: Mapping[str, Any],
    frame_columns: Sequence[str],
    progress: SampleProgress | None = None,
) -> tuple[FrameTap, Callable[[IO[bytes]], None]]:
    """The writer of ``request``'s log (it runs the loop as it writes) and the tap on its pieces."""
    from rafnn_cli.logs.robot_model import arm_model
    from rafnn_cli.logs.runlog import FrameTap, encode_run_log_stream
    from rafnn_cli.sim.loop import iter_run_chunks

    kernel = controller_kernel(request, controller)
    arm = arm_model(request.case.spec, robot_name(request.case))
    samples = request.case.spec.n_samples
    tap = FrameTap(frame_columns, rows=samples + 1)

    def write(stream: IO[bytes]) -> None:
        chunks = iter_run_chunks(request.case.spec, kernel, request.seed, chunk_samples=STREAM_SAMPLES)
        if progress is not None:
            chunks = _counted(chunks, samples, progress)
        encode_run_log_stream(stream, tap.pieces(chunks), metadata, arm=arm)

    return tap, write


def _counted(chunks: Iterable[Run], total: int, progress: SampleProgress) -> Iterator[Run]:
    """``chunks`` passed through; ``progress`` after the writer has taken each (samples so far)."""
    done = 0
    for chunk in chunks:
        yield chunk
        done += len(chunk.time)
        progress(done, total)


def robot_name(case: Case) -> str:
    """The robot file's name (``paper-3link``) of ``case``."""
    return Path(str(case.document.get("case", {}).get("robot", "paper-3link"))).stem


def requests_for(cases: Sequence[Case], gain_sets: Mapping[str, GainSet], seed: int) -> list[RunRequest]:
    """Every case × controller, in case order then controller order."""
    return [RunRequest(case, gain_sets[name], seed) for case in cases for name in gain_sets]
