"""The engine behind ``rafnn compare``: case × controller runs → metrics, claims, robustness.

:func:`run_comparison` makes (or reuses) one MCAP log per case × controller, reads each log
back into its frame and computes its metrics there — so the numbers are those of the log, the
same as for a log this tool did not write. :func:`run_robustness` repeats each case with the
plant perturbed within the case's ``[perturbation]`` ranges (in memory, over the machine's
cores) and summarises each headline metric by its mean and a 95 % interval.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rafnn_cli import runner
from rafnn_cli._workers import Workers
from rafnn_cli.analysis.baseline import SCHEMA, BaselineRecord, GateResult, save_baseline
from rafnn_cli.analysis.claims import ClaimResult, ClaimSettings, check_claims
from rafnn_cli.analysis.metrics import MetricsSettings, compute_available, headline_names, with_ideal_torque
from rafnn_cli.case_tables import CLAIMS_DEFAULTS
from rafnn_cli.config import Case, GainSet, Perturbation, with_spec
from rafnn_cli.errors import InputError, print_warning
from rafnn_cli.sim.specs import ArmParameters, ChainArm, SensorModel, triple

Progress = Callable[[str], None]


def metrics_settings(case: Case) -> MetricsSettings:
    """How the runs of ``case`` are measured (its ``[metrics]`` table, the injected disturbance's
    onset and angular frequency)."""
    onset = case.disturbance_onset
    injected = [d.angular_frequency for d in case.spec.disturbances if onset is not None and d.onset == onset]
    return MetricsSettings(
        window_start=float(case.metrics["window_start"]),
        convergence_threshold=float(case.metrics["convergence_threshold"]),
        cutoff_frequency=float(case.metrics["cutoff_frequency"]),
        disturbance_onset=onset,
        disturbance_frequency=float(injected[0]) if injected and injected[0] > 0 else None,
    )


def claim_settings(cases: Sequence[Case]) -> ClaimSettings:
    """The claims over ``cases``; the ratios come from the case with an injected disturbance."""
    disturbed = [case for case in cases if case.disturbance_onset is not None]
    source = disturbed[0] if disturbed else (cases[0] if cases else None)
    ratios = dict(source.claims) if source else {}
    return ClaimSettings(
        slightly_affected_max_ratio=float(
            ratios.get("slightly_affected_max_ratio", CLAIMS_DEFAULTS.slightly_affected_max_ratio)
        ),
        seriously_affected_min_ratio=float(
            ratios.get("seriously_affected_min_ratio", CLAIMS_DEFAULTS.seriously_affected_min_ratio)
        ),
        cases=tuple(case.name for case in cases),
        disturbance_case=disturbed[0].name if disturbed else "disturbance",
        disturbance_reference_case=ratios.get("reference_case") if disturbed else None,
    )


@dataclass(frozen=True)
class ComparisonRecord:
    """One case × controller: its log, status and metrics (headline: the table's columns)."""

    case: str
    controller: str
    gain_set: str
    log: Path
    status: str
    failure: str | None
    failure_time: float | None
    reused: bool
    config_hash: str
    metrics: dict[str, float | list[float]]
    headline: dict[str, float]
    frame: Any = field(default=None, repr=False, compare=False)  # the log's polars frame, for figures


@dataclass(frozen=True)
class Comparison:
    records: list[ComparisonRecord]
    claims: list[ClaimResult]
    cases: dict[str, Case]
    headline_columns: tuple[str, ...]

    def baseline_records(self) -> list[BaselineRecord]:
        return [BaselineRecord(r.case, r.controller, str(r.log), r.metrics) for r in self.records]


def _record(outcome: runner.RunOutcome, metric_names: Sequence[str] | None = None, log: Any = None) -> ComparisonRecord:
    """The record of ``outcome``'s log: read back (verified) here, or ``log`` when it was just read."""
    from rafnn_cli.logs.runlog import read_run_log

    log = log if log is not None else read_run_log(outcome.path)
    held = log.metadata.get("config_hash")
    if held != outcome.config_hash:  # the store found it by this hash: anything else is a bug or a race
        raise InputError(str(outcome.path), f"holds configuration {held!r}, not {outcome.config_hash!r}")
    settings = metrics_settings(outcome.request.case)
    names = headline_names(settings)
    wanted = None if metric_names is None else [*names, *metric_names]
    if not outcome.request.case.spec.n_steps or log.frame.height < 2:
        computed: dict[str, float | list[float]] = {}
    else:
        frame = with_ideal_torque(log.frame, outcome.request.case.spec)  # the run's true plant
        computed = log_metrics(outcome.path, frame, settings, wanted)
    return ComparisonRecord(
        case=outcome.request.case.name,
        controller=outcome.request.controller_name,
        gain_set=outcome.request.gain_set.name,
        log=outcome.path,
        status=log.metadata.get("status", outcome.status),
        failure=log.metadata.get("failure", outcome.failure),
        failure_time=log.metadata.get("failure_time", outcome.failure_time),
        reused=outcome.reused,
        config_hash=held,  # the hash of the file read, which the figures and tables name
        metrics=computed,
        headline=headline_values(computed, names),
        frame=log.frame,
    )


def log_metrics(
    path: Path, frame: Any, settings: MetricsSettings, wanted: Sequence[str] | None
) -> dict[str, float | list[float]]:
    """The metrics ``wanted`` of the stored log ``path`` (its ``frame``): kept from an earlier
    measurement of the same bytes, settings and names (``analysis/metric_cache.py``, under the
    store's root), or measured now and kept."""
    from rafnn_cli.analysis import metric_cache

    cache = path.parents[2] / metric_cache.FOLDER  # the store's root: <root>/<case>/<controller>/<log>
    key = metric_cache.metrics_key(metric_cache.file_sha256(path), settings, wanted)
    kept = metric_cache.read_metrics(cache, key)
    if kept is not None:
        return kept
    computed = compute_available(frame, settings, wanted)
    metric_cache.write_metrics(cache, key, computed)
    return computed


def headline_values(computed: Mapping[str, float | list[float]], names: Sequence[str]) -> dict[str, float]:
    """The scalar metrics ``names`` of ``computed`` (NaN for one the run does not have)."""
    values = {}
    for name in names:
        value = computed.get(name, math.nan)
        if isinstance(value, list):
            raise TypeError(f"{name!r} is a per-joint list, not a headline number")
        values[name] = float(value)
    return values


def scalar_names(computed: Mapping[str, float | list[float]]) -> list[str]:
    """The names of the joint-vector (not per-joint) metrics in ``computed``."""
    return [name for name, value in computed.items() if not isinstance(value, list)]


@dataclass(frozen=True)
class MadeLog:
    """What a worker made of one request: the outcome (without the in-memory run) and the warnings
    it met (damaged logs passed over), for the parent to show."""

    outcome: runner.RunOutcome
    warnings: tuple[str, ...]
    log: Any = field(default=None, repr=False, compare=False)  # the RunLog when read here already


def make_log(request: runner.RunRequest, out: Path, reuse: bool) -> MadeLog:
    """Make (or find) the log of ``request`` in the run store ``out`` (a worker job: no polars)."""
    warnings: list[str] = []
    outcome = runner.run_to_log(request, out, reuse=reuse, warn=warnings.append)
    return MadeLog(outcome, tuple(warnings))  # no frame kept (none asked): small to send back


def reuse_or_make_log(request: runner.RunRequest, out: Path, digest: str | None = None) -> MadeLog:
    """The stored log of ``request`` (configuration hash ``digest``, None: computed) verified and
    read once, here (polars: never a worker job); when its file is missing or does not verify,
    :func:`make_log` (which reports and runs)."""
    found = runner.read_stored_log(request, out, digest)
    if found is None:
        return make_log(request, out, True)
    outcome, log = found
    return MadeLog(outcome, (), log)


@dataclass
class PendingRuns:
    """Logs being made or found by the workers, in request order; :meth:`records` measures them here."""

    requests: list[runner.RunRequest]
    futures: list[Future[MadeLog]]
    elsewhere: int = 0  # requests left to the other shards (``start_runs(shard=...)``)

    def reused(self) -> int:
        """How many of the logs were reused (waits for every one: a shard's tally)."""
        return sum(future.result().outcome.reused for future in self.futures)

    def records(
        self,
        *,
        progress: Progress | None = None,
        describe: Callable[[int, runner.RunRequest], str] | None = None,
        metric_names: Sequence[str] | None = None,
        keep_frames: bool = True,
    ) -> list[ComparisonRecord]:
        """Each log read back (verified) and measured, in order; progress names each run as it arrives."""
        label = describe or (lambda index, request: f"[{index}/{len(self.requests)}] {_run_name(request)}")
        records = []
        for index, (request, future) in enumerate(zip(self.requests, self.futures, strict=True), 1):
            made = future.result()
            for message in made.warnings:  # output, not progress: shown off a terminal and when quiet
                print_warning(message)
            if progress:
                outcome = made.outcome
                state = "reused" if outcome.reused else f"{outcome.status} in {outcome.seconds:.2f} s"
                progress(f"{label(index, request)}: {state}")
            record = _record(made.outcome, metric_names, made.log)
            records.append(record if keep_frames else dataclasses.replace(record, frame=None))
        return records


def _run_name(request: runner.RunRequest) -> str:
    return f"{request.case.name}/{request.controller_name}"


def start_runs(
    requests: Sequence[runner.RunRequest],
    out: Path | Sequence[Path],
    *,
    reuse: bool,
    workers: Workers,
    shard: runner.Shard | None = None,
) -> PendingRuns:
    """Hand every request to ``workers`` (``out``: the run store, or one per request); with
    ``shard``, only that shard's requests (the others counted in ``elsewhere``)."""
    roots = [out] * len(requests) if isinstance(out, Path) else list(out)
    total = len(requests)
    if shard is not None:
        owned = [shard.owns(runner.config_digest(request)) for request in requests]
        requests = [request for request, mine in zip(requests, owned, strict=True) if mine]
        roots = [root for root, mine in zip(roots, owned, strict=True) if mine]
    here = Workers(1)  # a log that is there is only verified and read: not worth a worker
    stored = [
        runner.stored_digest(request, root) if reuse else None for request, root in zip(requests, roots, strict=True)
    ]
    for request, root, digest in zip(requests, roots, stored, strict=True):
        if digest is None:  # a log to make (a store whose logs are all reused may be read-only)
            runner.check_log_folder(request, root)
    if workers.parallel and None in stored:
        from rafnn_cli.provenance import git_commit, package_versions

        git_commit(), package_versions()  # asked once here (cached), not once per worker
    futures = [
        here.submit(reuse_or_make_log, request, root, digest)
        if digest is not None
        else workers.submit(make_log, request, root, reuse)
        for request, root, digest in zip(requests, roots, stored, strict=True)
    ]
    return PendingRuns(list(requests), futures, total - len(requests))


def comparison_requests(
    cases: Sequence[Case], gain_sets: Mapping[str, GainSet], *, seed: int, out: Path
) -> list[runner.RunRequest]:
    """Every case × controller, after checking that the run store ``out`` has room for their logs."""
    requests = runner.requests_for(cases, gain_sets, seed)
    runner.check_resources(requests, out)
    return requests


def finish_comparison(
    cases: Sequence[Case],
    pending: PendingRuns,
    *,
    progress: Progress | None = None,
    metric_names: Sequence[str] | None = None,
    keep_frames: bool = True,
) -> Comparison:
    """The comparison of ``cases`` from the logs of :func:`start_runs`: metrics, claims, columns."""
    records = pending.records(progress=progress, metric_names=metric_names, keep_frames=keep_frames)
    results = {(r.case, r.controller): headline_values(r.metrics, scalar_names(r.metrics)) for r in records}
    claims = check_claims(results, claim_settings(cases))
    return Comparison(records, claims, {case.name: case for case in cases}, headline_columns(cases))


def headline_columns(cases: Sequence[Case]) -> tuple[str, ...]:
    """The table's columns: each case's headline metrics, first appearance first."""
    columns: list[str] = []
    for case in cases:
        for name in headline_names(metrics_settings(case)):
            if name not in columns:
                columns.append(name)
    return tuple(columns)


def run_comparison(
    cases: Sequence[Case],
    gain_sets: Mapping[str, GainSet],
    *,
    seed: int,
    out: Path,
    reuse: bool = True,
    progress: Progress | None = None,
    metric_names: Sequence[str] | None = None,
    workers: Workers | None = None,
    keep_frames: bool = True,
) -> Comparison:
    """Every case × controller: make or reuse its log in the run store ``out``, measure it, check the claims.

    ``metric_names`` None: every metric (what ``metrics.json`` and a baseline hold); otherwise
    only these and each case's headline set (the table's columns and the claims' metrics).
    The logs are made by ``workers`` (None: one after the other, here); every log is read back
    and measured in this process. ``keep_frames`` False drops each record's frame once measured.
    """
    requests = comparison_requests(cases, gain_sets, seed=seed, out=out)
    pending = start_runs(requests, out, reuse=reuse, workers=workers or Workers(1))
    return finish_comparison(cases, pending, progress=progress, metric_names=metric_names, keep_frames=keep_frames)


def comparison_json(comparison: Comparison) -> dict[str, Any]:
    """The documented ``metrics.json`` shape (schema ``rafnn.metrics/1``, plus claims and runs)."""
    document = save_baseline(comparison.baseline_records())
    for entry, record in zip(document["records"], comparison.records, strict=True):
        entry["gain_set"] = record.gain_set
        entry["status"] = record.status
        entry["failure"] = record.failure
        entry["failure_time"] = record.failure_time
        entry["config_hash"] = record.config_hash
        entry["headline"] = {name: _json_number(value) for name, value in record.headline.items()}
    document["claims"] = [claim_json(claim) for claim in comparison.claims]
    document["headline_columns"] = list(comparison.headline_columns)
    assert document["schema"] == SCHEMA
    return document


def claim_json(claim: ClaimResult) -> dict[str, Any]:
    return {
        "name": claim.name,
        "statement": claim.statement,
        "status": claim.status,
        "holds": claim.holds,
        "detail": claim.detail,
        "evidence": [
            {"case": e.case, "metric": e.metric, "values": {k: _json_number(v) for k, v in e.values.items()}}
            for e in claim.evidence
        ],
    }


def gate_json(result: GateResult) -> dict[str, Any]:
    """The regression gate's outcome as JSON (non-finite numbers as strings)."""
    return {
        "passed": result.passed,
        "allow_missing": result.allow_missing,
        "tolerance": result.tolerance,
        "compared": result.compared,
        "regressions": [
            {
                "case": r.case,
                "controller": r.controller,
                "metric": r.metric,
                "baseline": _json_number(r.baseline),
                "current": _json_number(r.current),
                "relative_change": _json_number(r.relative_change),
            }
            for r in result.regressions
        ],
        "missing": [vars(m) for m in result.missing],
        "new_records": [list(key) for key in result.new_records],
    }


def robustness_json(records: Sequence[RobustnessRecord]) -> list[dict[str, Any]]:
    """The Monte-Carlo summary as JSON-ready records (non-finite numbers as strings)."""
    return [
        {
            "case": r.case,
            "controller": r.controller,
            "samples": r.samples,
            "diverged": r.diverged,
            "metrics": {
                name: {
                    "mean": _json_number(s.mean),
                    "low": _json_number(s.low),
                    "high": _json_number(s.high),
                    "count": s.count,
                }
                for name, s in r.metrics.items()
            },
        }
        for r in records
    ]


def _json_number(value: float) -> float | str | None:
    if value is None:
        return None
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


# --------------------------------------------------------------------------- robustness


@dataclass(frozen=True)
class SampleSpread:
    """One metric over the Monte-Carlo samples: mean and the 2.5–97.5 % percentile interval."""

    mean: float
    low: float
    high: float
    count: int


@dataclass(frozen=True)
class RobustnessRecord:
    case: str
    controller: str
    samples: int
    diverged: int
    metrics: dict[str, SampleSpread]


def perturbed_case(case: Case, perturbation: Perturbation, rng: np.random.Generator) -> Case:
    """``case`` with the plant drawn from ``perturbation`` (uniform within each range): the
    robot's masses (a chain's link masses and rotational inertias) scaled, the payload kept or
    drawn, friction and dead zone scaled on every joint."""

    def draw(bounds: tuple[float, float]) -> float:
        return float(rng.uniform(bounds[0], bounds[1]))

    payload = draw(perturbation.payload) if perturbation.payload is not None else None  # the draws in this order
    mass_scale = draw(perturbation.mass_scale)
    viscous, coulomb, dead = (
        draw(perturbation.viscous_scale),
        draw(perturbation.coulomb_scale),
        draw(perturbation.deadzone_scale),
    )
    arm = case.spec.arm
    if isinstance(arm, ChainArm):
        new_arm: ArmParameters | ChainArm = _perturbed_chain(case, mass_scale, payload, viscous, coulomb, dead)
    else:
        base_masses = np.asarray(arm.masses) - np.asarray(case.payload)
        masses = base_masses * mass_scale + (payload if payload is not None else np.asarray(case.payload))
        new_arm = dataclasses.replace(
            arm,
            masses=triple(masses),
            viscous_friction=triple(v * viscous for v in arm.viscous_friction),
            coulomb_friction=triple(c * coulomb for c in arm.coulomb_friction),
            deadzone_right=triple(d * dead for d in arm.deadzone_right),
            deadzone_left=triple(d * dead for d in arm.deadzone_left),
        )
    sensor = case.spec.sensor
    if perturbation.position_noise is not None:
        sensor = SensorModel(draw(perturbation.position_noise), sensor.velocity_noise, sensor.encoder_resolution)
    return with_spec(case, arm=new_arm, sensor=sensor)


def _perturbed_chain(
    case: Case, mass_scale: float, payload: float | None, viscous: float, coulomb: float, dead: float
) -> ChainArm:
    """The case's chain without its payload, each link's mass and inertia about its centre of
    mass times ``mass_scale``, friction and dead zone scaled; then the payload's point mass (of
    ``payload`` kg when drawn) back on its link."""
    robot = case.unloaded_arm
    assert isinstance(robot, ChainArm)
    chain = robot.chain
    scaled = dataclasses.replace(chain, mass=chain.mass * mass_scale, inertia=chain.inertia * mass_scale)
    arm = ChainArm(
        scaled,
        tuple(v * viscous for v in robot.viscous_friction),
        tuple(c * coulomb for c in robot.coulomb_friction),
        tuple(d * dead for d in robot.deadzone_right),
        tuple(d * dead for d in robot.deadzone_left),
        robot.urdf,
    )
    point = case.point_mass
    mass = payload if payload is not None else (point.mass if point is not None else 0.0)
    if mass == 0.0:
        return arm
    link, at = (point.link, point.point) if point is not None else (chain.n_joints - 1, (0.0, 0.0, 0.0))
    return arm.with_point_mass(link, mass, at)


def plant_seeds(seed: int, size: int) -> list[int]:
    """The seed of plant i's generator: child i of ``SeedSequence(seed)`` (the same plant i for every
    controller, gain set and population size ≥ i + 1)."""
    return [int(child.generate_state(1)[0]) for child in np.random.SeedSequence(seed).spawn(size)]


def _spread(values: Sequence[float]) -> SampleSpread:
    finite = np.asarray([v for v in values if math.isfinite(v)])
    if finite.size == 0:
        return SampleSpread(math.nan, math.nan, math.nan, 0)
    low, high = np.percentile(finite, [2.5, 97.5])
    return SampleSpread(float(finite.mean()), float(low), float(high), int(finite.size))


def run_robustness(
    cases: Sequence[Case],
    gain_sets: Mapping[str, GainSet],
    *,
    samples: int,
    seed: int,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> list[RobustnessRecord]:
    """``samples`` perturbed runs per case × controller, in compiled batches over ``jobs`` threads.

    Sample i of a case draws its plant from ``SeedSequence(seed).spawn`` child i (the same
    plants for every controller: a paired comparison) and runs with seed ``seed + i``, so the
    result is deterministic for a seed whatever the number of jobs. The headline metrics come
    from :func:`rafnn_cli.analysis.batch_metrics.batch_headline` (no logs, no frames).
    """
    from rafnn_cli.analysis.batch_metrics import batch_headline
    from rafnn_cli.sim.batch import BatchConfig

    records = []
    for case in cases:
        plants = [perturbed_case(case, case.perturbation, np.random.default_rng(s)) for s in plant_seeds(seed, samples)]
        settings = metrics_settings(case)
        names = headline_names(settings)
        for name, gain_set in gain_sets.items():
            controller = runner.build_controller(gain_set)
            configs = [
                BatchConfig(
                    plant.spec,
                    controller.kernel(len(plant.spec.joint_names), plant.spec.control_period, seed + i),
                    seed + i,
                )
                for i, plant in enumerate(plants)
            ]
            runs = batch_headline(configs, [settings] * len(configs), jobs=jobs)
            if progress:
                progress(f"robustness: {case.name}/{name}: {len(runs)} runs")
            spreads = {metric: _spread([run.metrics[metric] for run in runs]) for metric in names}
            diverged = sum(run.status != "completed" for run in runs)
            records.append(RobustnessRecord(case.name, name, len(runs), diverged, spreads))
    return records
