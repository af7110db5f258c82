"""The equal budget tuned in each world's own time model: ``python -m rafnn_cli.tuning.worlds``.

Per world (``data/worlds/``): the three cases in the world's time model (the paper's world in
continuous time, the rig at 1 kHz), the budget per case (1.5 × TV(τ*),
:mod:`rafnn_cli.analysis.torque_budget`), and for RAFNN (started from the world's own gain set:
``paper``, ``rig-1khz``), NN and PID (from their ``default``) one ``rafnn tune`` study per seed,
each with the same trials, objective, sampler and limit as ``rafnn tune --controller all``. Each
seed's tuned trio then runs every case in the world (the claims' metrics and verdicts). The
world's results folder (:mod:`rafnn_cli.analysis.tuned_worlds`) gets each seed's gain files and
one ``summary.json``; the studies' journals and the runs stay in ``--work`` (a re-run resumes
them, so an interrupted or smaller run is extended by the same command).

    python -m rafnn_cli.tuning.worlds                        # both worlds, seeds 0-4, 80 trials
    python -m rafnn_cli.tuning.worlds --world rig --jobs 2
    python -m rafnn_cli.tuning.worlds --world paper --seeds 0,1 --trials 20   # a smaller run, recorded as such
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rafnn_cli.analysis.tuned_worlds import SPEC_SEEDS, SPEC_TRIALS
from rafnn_cli.tuning.request import ALL_CASES, TuneRequest

if TYPE_CHECKING:
    from rafnn_cli.analysis.torque_budget import CaseBudget
    from rafnn_cli.analysis.worlds import World

CONTROLLERS = ("rafnn", "nn", "pid")
SEEDS = SPEC_SEEDS
TRIALS = SPEC_TRIALS
RESULTS = Path("benchmarks/results/tuned")
WORK = Path("tune-worlds")
EVALUATION_SEED = 0  # the tuned gains run every case with the seed the tuning's trials use


def world_requests(
    world: World,
    budgets: dict[str, CaseBudget],
    *,
    seeds: Sequence[int],
    trials: int,
    jobs: int,
    work: Path,
) -> dict[str, list[TuneRequest]]:
    """Per controller, one tuning request per seed: the world's cases in its time model, the
    budget's limits, RAFNN's space centred on the world's own RAFNN gain set."""
    from rafnn_cli.analysis.worlds import world_overrides

    overrides = tuple(world_overrides(world))
    limits = tuple((name, budget.limit) for name, budget in budgets.items())
    return {
        controller: [
            TuneRequest(
                controller=controller,
                space=controller,
                space_base=world.subject.name if controller == "rafnn" else None,
                cases=ALL_CASES,
                overrides=overrides,
                torque_limits=limits,
                torque_limit_mode="budget",
                trials=trials,
                seed=seed,
                jobs=jobs,
                out=work / world.name / f"seed-{seed}",
            )
            for seed in seeds
        ]
        for controller in CONTROLLERS
    }


def tune_world(
    world: World,
    *,
    seeds: Sequence[int],
    trials: int,
    jobs: int,
    work: Path,
    results: Path,
    progress: Callable[[str], None],
) -> dict[str, Any]:
    """Tune and evaluate one world; write ``results/<world>/``; return its summary."""
    from rafnn_cli.analysis.torque_budget import torque_budgets
    from rafnn_cli.analysis.tuned_worlds import gain_file, world_document
    from rafnn_cli.analysis.worlds import world_cases
    from rafnn_cli.tuning.objective import Objective
    from rafnn_cli.tuning.run import tune, validate

    started = time.time()
    cases = world_cases(world, ALL_CASES)
    budgets = torque_budgets(cases)
    for budget in budgets.values():
        progress(f"[{world.name}] {budget.text()}")
    requests = world_requests(world, budgets, seeds=seeds, trials=trials, jobs=jobs, work=work)
    staging = results / f".{world.name}.partial"
    shutil.rmtree(staging, ignore_errors=True)
    scorers: dict[str, Objective] = {
        controller: validate(per_seed[0])  # the defaults scored once; seeds differ in the sampler only
        for controller, per_seed in requests.items()
    }
    controllers: dict[str, dict[str, Any]] = {
        controller: {
            "space": scorer.space.source,
            "start": scorer.space.base.name,
            "search_dimension": len(scorer.space.parameters),
            "seeds": {},
        }
        for controller, scorer in scorers.items()
    }
    for index, seed in enumerate(seeds):  # seed by seed: an interrupted run leaves whole trios to resume
        for controller, per_seed in requests.items():
            request = per_seed[index]
            result = tune(request, _with_request(scorers[controller], request))
            summary = result.summary
            target = staging / f"seed-{seed}" / f"{controller}.toml"
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(result.files["best_gains"], target)
            controllers[controller]["seeds"][str(seed)] = {
                "objective": summary["best"]["objective"],
                "default_objective": summary["default"]["objective"],
                "improvement": summary["best"]["improvement"],
                "best_trial": summary["best"]["trial"],
                "complete": summary["counts"]["complete"],
                "diverged": summary["counts"]["diverged"],
                "cpu_time_s": summary["cpu_time_s"],
                "wall_time_s": summary["wall_time_s"],
                "gains": gain_file(world.name, seed, controller),
                "metrics": {},
            }
            progress(
                f"[{world.name}] {controller} seed {seed}: {summary['best']['objective']:.5g} "
                f"({summary['counts']['complete']} trials, {summary['cpu_time_s']:.0f} s CPU)"
            )
    claims = _evaluate(world, controllers, staging, seeds, work, progress)
    document = world_document(
        {"name": world.name, "time_model": world.time_model, "source": world.source},
        [budget.as_json() for budget in budgets.values()],
        controllers,
        claims,
        {
            "command": command_line(world.name, seeds, trials, jobs),
            "trials": trials,
            "seeds": list(seeds),
            "cases": list(ALL_CASES),
            "objective": requests["rafnn"][0].objective,
            "sampler": "CMA-ES from the start set (sigma0 0.25), per-trial seeding",
            "evaluation_seed": EVALUATION_SEED,
            "jobs": jobs,
        },
    )
    (staging / "summary.json").write_text(
        json.dumps(document, indent=1, ensure_ascii=False, allow_nan=False) + "\n", encoding="utf-8"
    )
    final = results / world.name
    shutil.rmtree(final, ignore_errors=True)
    staging.replace(final)
    progress(f"[{world.name}] written {final} in {time.time() - started:.0f} s")
    return document


def _with_request(scorer: Any, request: TuneRequest) -> Any:
    """``scorer`` (an :class:`~rafnn_cli.tuning.objective.Objective`) for another seed's request:
    the same cases, space, defaults and limits; only the request (its seed and output) differs."""
    import copy

    objective = copy.copy(scorer)
    objective.request = request
    return objective


def _evaluate(
    world: World,
    controllers: dict[str, dict[str, Any]],
    staging: Path,
    seeds: Sequence[int],
    work: Path,
    progress: Callable[[str], None],
) -> dict[str, dict[str, bool | None]]:
    """Each seed's tuned trio on every case in the world: the claim metrics into ``controllers``,
    the claims' verdicts returned (seed → claim → holds)."""
    from rafnn_cli.analysis.tuned_worlds import CLAIM_METRICS
    from rafnn_cli.analysis.worlds import run_equal_budget
    from rafnn_cli.config import load_gain_set

    claims: dict[str, dict[str, bool | None]] = {}
    for seed in seeds:
        gain_sets = {name: load_gain_set(name, str(staging / f"seed-{seed}" / f"{name}.toml")) for name in controllers}
        records, verdict = run_equal_budget(
            world, gain_sets, ALL_CASES, seed=EVALUATION_SEED, out=work / "runs" / f"seed-{seed}", progress=progress
        )
        for record in records:
            row = controllers[record.controller]["seeds"][str(seed)]
            row["metrics"][record.case] = {name: _scalar(record.metrics.get(name)) for name in CLAIM_METRICS}
            row.setdefault("status", {})[record.case] = record.status
        claims[str(seed)] = {claim.name: claim.holds for claim in verdict.claims}
    return claims


def _scalar(value: Any) -> float | None:
    import math

    if isinstance(value, int | float) and math.isfinite(value):
        return float(value)
    return None


def command_line(world: str, seeds: Sequence[int], trials: int, jobs: int) -> str:
    """The command that makes this world's results (recorded in its summary)."""
    return (
        f"python -m rafnn_cli.tuning.worlds --world {world} --seeds {','.join(str(s) for s in seeds)} "
        f"--trials {trials} --jobs {jobs}"
    )


def _seeds(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of seeds: {text!r}") from None
    if not values or any(v < 0 for v in values) or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"seeds must be distinct integers >= 0: {text!r}")
    return values


def main(argv: Sequence[str] | None = None) -> int:
    from rafnn_cli.analysis.worlds import known_worlds, load_world
    from rafnn_cli.errors import InputError
    from rafnn_cli.tuning.request import check_budget

    parser = argparse.ArgumentParser(prog="python -m rafnn_cli.tuning.worlds", description=__doc__.splitlines()[0])
    parser.add_argument("--world", action="append", help="a world of data/worlds/ (repeatable; default all)")
    parser.add_argument("--seeds", type=_seeds, default=list(SEEDS), help="comma-separated seeds (default 0,1,2,3,4)")
    parser.add_argument("--trials", type=int, default=TRIALS, help=f"complete trials per study (default {TRIALS})")
    parser.add_argument("--jobs", type=int, default=1, help="trials evaluated at a time (as rafnn tune --jobs)")
    parser.add_argument("--work", type=Path, default=WORK, help=f"journals and runs (default {WORK})")
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"results folder (default {RESULTS})")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    options = parser.parse_args(argv)
    try:
        check_budget(options.trials, options.jobs, None)
        worlds = [load_world(name) for name in (options.world or known_worlds())]
        for world in worlds:
            tune_world(
                world,
                seeds=options.seeds,
                trials=options.trials,
                jobs=options.jobs,
                work=options.work,
                results=options.out,
                progress=(lambda _line: None) if options.quiet else (lambda line: print(line, file=sys.stderr)),
            )
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
