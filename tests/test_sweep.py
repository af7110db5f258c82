"""The comparator-stiffness sweep: the derived gains at a known factor (hand-computed), one
configuration per factor, and claim 1's "holds up to k×" on constructed numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from rafnn_cli import runner
from rafnn_cli.analysis.sweep import (
    SweepRun,
    claim_holds_at,
    claim_statement,
    convergence_outcome,
    finish_sweep,
    holds_up_to,
    run_key,
    start_sweep,
    sweep_gain_sets,
    sweep_json,
)
from rafnn_cli.analysis.worlds import load_world, world_cases
from rafnn_cli.config import load_gain_set
from rafnn_cli.report.pipeline import load_pipeline
from tests.cli_helpers import assert_one_line_error, invoke
from tests.report_helpers import QUICK_PIPELINE, worlds_pipeline, write_quick_pipeline

NAMES = ("convergence_time", "window.rms_error", "window.torque_total_variation")


def test_the_derived_gains_at_k_3_of_rig_1khz() -> None:
    """λ = 6, K = (100, 110, 100), k_W = 90: PID_3 K_p = 3 (λK + 1) = 1803 / 1983 / 1803,
    K_d = 300 / 330 / 300, K_i = K_p / 0.25 s = 7212 / 7932 / 7212; NN_3 K = 300 / 330 / 300,
    λ = 6, Γ = 90; everything else as pid/default and nn/default."""
    derived = sweep_gain_sets(load_gain_set("rafnn", "rig-1khz"), 3.0)
    pid, nn = derived["pid"].table, derived["nn"].table
    assert pid["proportional"] == [1803.0, 1983.0, 1803.0]
    assert pid["derivative"] == [300.0, 330.0, 300.0]
    assert pid["integral"] == [7212.0, 7932.0, 7212.0]
    assert (pid["output_limit"], pid["integral_limit"]) == (300.0, 1.0)
    assert nn["backstepping"] == {"lambda1": [6.0, 6.0, 6.0], "lambda2": [300.0, 330.0, 300.0]}
    assert nn["adaptation"] == {"rate": 90.0, "leakage": 0.01}
    assert nn["network"] == load_gain_set("nn", "default").table["network"]
    for gain_set in derived.values():
        runner.build_controller(gain_set)  # a valid table
    assert sweep_gain_sets(load_gain_set("rafnn", "paper"), 1.0)["nn"].table["adaptation"]["rate"] == 60.0


def test_each_factor_is_its_own_configuration() -> None:
    world = load_world("rig")
    (case,) = world_cases(world, ["simulation"])
    keys = {
        (controller, factor): run_key(runner.RunRequest(case, gain_set, 0), NAMES)
        for factor in (1.0, 1.5, 2.0)
        for controller, gain_set in sweep_gain_sets(world.subject, factor).items()
    }
    assert len(set(keys.values())) == len(keys)
    again = run_key(runner.RunRequest(case, sweep_gain_sets(world.subject, 1.5)["pid"], 0), NAMES)
    assert again == keys[("pid", 1.5)]  # the same factor: the same configuration


@pytest.mark.parametrize(
    ("subject", "rival", "outcome"),
    [
        (1.0, 1.06, "win"),
        (1.0, 1.04, "tie"),  # within 0.05 s
        (1.06, 1.0, "loss"),
        (1.0, math.nan, "win"),  # never is slower than any time
        (math.nan, 1.0, "loss"),
        (math.nan, math.nan, "tie"),
    ],
)
def test_convergence_outcome(subject: float, rival: float, outcome: str) -> None:
    assert convergence_outcome(subject, rival) == outcome


def _runs(subject: dict[str, float], rivals: dict[float, dict[str, dict[str, float]]]) -> list[SweepRun]:
    runs = [SweepRun(case, "rafnn", "x", None, "completed", None, {NAMES[0]: t}, "") for case, t in subject.items()]
    for factor, by_rival in rivals.items():
        for rival, times in by_rival.items():
            runs += [SweepRun(c, rival, "s", factor, "completed", None, {NAMES[0]: t}, "") for c, t in times.items()]
    return runs


FACTORS = (1.0, 2.0, 4.0, 8.0)
CASES = ("simulation", "payload")


def _sweep(rival_times: dict[float, tuple[float, float]]):
    """RAFNN converges at 1.5 s on both cases; at factor k NN and PID at rival_times[k]."""
    rivals = {
        k: {"nn": dict(zip(CASES, (nn, nn), strict=True)), "pid": dict(zip(CASES, (pid, pid), strict=True))}
        for k, (nn, pid) in rival_times.items()
    }
    return finish_sweep("w", "1000 Hz", FACTORS, CASES, NAMES, _runs(dict.fromkeys(CASES, 1.5), rivals))


def test_holds_up_to_a_point() -> None:
    sweep = _sweep({1.0: (math.nan, math.nan), 2.0: (1.8, 3.0), 4.0: (1.52, 2.0), 8.0: (0.9, 1.0)})
    assert sweep.holds == (True, True, False, False)  # at 4× NN's 1.52 s ties with RAFNN's 1.5 s
    assert sweep.up_to == 2.0
    assert sweep.statement == "holds against comparators up to 2× RAFNN's linear part"


def test_holds_nowhere_and_everywhere() -> None:
    never = _sweep({k: (1.0, math.nan) for k in FACTORS})  # NN faster at every factor
    assert never.holds == (False,) * 4 and never.up_to is None
    assert never.statement.startswith("does not hold, not even against comparators at 1×")
    everywhere = _sweep({k: (math.nan, 1.6) for k in FACTORS})
    assert everywhere.up_to == 8.0
    assert everywhere.statement.endswith("up to 8× RAFNN's linear part (every factor of the sweep)")


def test_a_hold_after_a_failure_is_named_but_does_not_extend_the_range() -> None:
    assert holds_up_to(FACTORS, (True, False, True, True)) == 1.0
    assert claim_statement(FACTORS, (True, False, True, True)).endswith(
        "up to 1× RAFNN's linear part (and again at 4×, 8×)"
    )
    assert not claim_holds_at({"a": 1.0}, {"nn": {"a": 2.0}, "pid": {"a": 1.02}})  # one rival ties


def test_the_pipelines_sweep_table() -> None:
    sweep = load_pipeline("paper").sweep
    assert sweep is not None and sweep.factors == (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0)


@pytest.mark.parametrize(
    ("table", "fragments"),
    [
        ("factors = [1.0, 3.0, 2.0]", ("report.sweep.factors", "must increase")),
        ("factors = [1.0, 1.0]", ("report.sweep.factors", "must increase")),
        ("factors = [0.0, 1.0]", ("report.sweep.factors",)),
        ('smoothness = "window.torque_total_variation_joints"', ("report.sweep.smoothness", "not a headline metric")),
    ],
)
def test_a_bad_sweep_table_is_one_line(tmp_path: Path, table: str, fragments: tuple[str, ...]) -> None:
    pipeline = write_quick_pipeline(tmp_path, worlds_pipeline(("rig",)) + f"\n[report.sweep]\n{table}\n")
    result = invoke("report", "--pipeline", pipeline, "--out", tmp_path / "out")
    assert_one_line_error(result, *fragments)
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


def test_a_second_sweep_runs_nothing_and_a_damaged_record_is_run_again(tmp_path: Path) -> None:
    world = load_world("rig")
    cases = world_cases(world, ["simulation"], ["case.duration=1.2"])
    cache = tmp_path / "sweep"
    first = start_sweep(world, cases, factors=(1.0, 2.0), cache=cache)
    assert first.to_run == 5  # RAFNN, NN_1, PID_1, NN_2, PID_2
    made = first.result()
    files = sorted(cache.iterdir())
    assert len(files) == 5 and len({run.config_hash for run in made.runs}) == 5
    again = start_sweep(world, cases, factors=(1.0, 2.0), cache=cache)
    assert again.to_run == 0
    assert sweep_json(again.result()) == sweep_json(made)  # NaN as null: never converged alike
    damaged = next(f for f in files if f.name.startswith("pid-stiffness-2x"))
    damaged.write_text(damaged.read_text().replace('"completed"', '"diverged"'))
    third = start_sweep(world, cases, factors=(1.0, 2.0), cache=cache)
    assert third.to_run == 1 and sweep_json(third.result()) == sweep_json(made)
    assert start_sweep(world, cases, factors=(1.0, 2.0), cache=cache, reuse=False).to_run == 5


def test_compare_sweep_prints_the_table_and_its_json(tmp_path: Path) -> None:
    args = (
        "compare", "--world", "rig", "--case", "simulation", "--controller", "rafnn", "--sweep",
        "--set", "case.duration=1.2", "--runs", tmp_path / "runs",
    )  # fmt: skip
    document = json.loads(invoke(*args, "--format", "json").stdout)
    (sweep,) = document["sweep"]
    assert sweep["world"] == "rig" and sweep["factors"] == [1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0]
    assert len(sweep["runs"]) == 1 + 2 * 9
    assert sweep["claim"]["statement"].startswith(("holds", "does not hold"))
    assert len(sweep["claim"]["holds"]) == 9
    pid = {run["factor"]: run for run in sweep["runs"] if run["controller"] == "pid"}
    assert pid[3.0]["gain_set"] == "stiffness-3x"
    text = invoke(*args).stdout
    assert "Stiffness sweep, rig world (1000 Hz zero-order hold), nominal plant: claim 1 " in text
    assert "12×" in text
    result = invoke("compare", "--world", "none", "--sweep", "--runs", tmp_path / "none")
    assert_one_line_error(result, "--sweep", "needs a world")


SWEEP_PIPELINE = QUICK_PIPELINE.replace("duration = 1.5\n", 'duration = 1.5\nworlds = ["rig"]\n', 1) + (
    "\n[report.sweep]\nfactors = [1.0, 4.0]\n"
)


def test_the_report_draws_the_sweep_per_world_and_a_second_report_runs_none_of_it(tmp_path: Path) -> None:
    pipeline = write_quick_pipeline(tmp_path, SWEEP_PIPELINE)
    out = tmp_path / "out"
    assert invoke("report", "--pipeline", pipeline, "--out", out).exit_code == 0
    page = (out / "index.html").read_text(encoding="utf-8")
    section = page[page.index('<section id="sweep-rig">') :]
    section = section[: section.index("</section>")]
    assert "<svg" in section and 'id="sweep-rig-figure"' in section
    assert "Claim 1 " in section and "<th>4×</th>" in section
    (sweep,) = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["sweep"]
    assert sweep["factors"] == [1.0, 4.0] and len(sweep["runs"]) == 2 * (1 + 2 * 2)  # 2 cases
    kept = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs" / "sweep" / "rig").iterdir()}
    assert len(kept) == 10
    assert invoke("report", "--pipeline", pipeline, "--out", out).exit_code == 0
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "runs" / "sweep" / "rig").iterdir()} == kept
    assert json.loads((out / "metrics.json").read_text(encoding="utf-8"))["sweep"] == [sweep]
