"""The equal budget from the case (1.5 × TV(τ*)), tuned per world in its own time model over
seeds: the budget's arithmetic, the seeds' spread and interval, the world's tuning requests, the
committed results, and the report's per-world section."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from rafnn_cli.analysis.metrics import MetricsSettings
from rafnn_cli.analysis.seed_spread import seed_spread, spread_text
from rafnn_cli.analysis.torque_budget import CaseBudget, budget_from_ideal_torque
from rafnn_cli.analysis.tuned_worlds import gain_file, read_results, spreads, world_document
from rafnn_cli.cli import app

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()


# --------------------------------------------------------------------------- the budget


def test_the_budget_is_one_and_a_half_times_the_ideal_torques_variation() -> None:
    """τ* on 0, 0.5, …, 2.5 s; the window is t ≥ 1 s: samples 1.0, 1.5, 2.0, 2.5 s.
    Joint 1: 0, 3, 0, 3 (steps 3, 3, 3); joint 2: 4, 4, 0, 0 (steps 0, 4, 0); joint 3: 0.
    Vector steps √(9 + 0) = 3, √(9 + 16) = 5, √9 = 3: Σ = 11 over 1.5 s → TV(τ*) = 7.333… N m/s,
    budget 1.5 × 7.333… = 11 N m/s (the samples before the window do not count)."""
    time = np.arange(6) * 0.5
    ideal = np.zeros((6, 3))
    ideal[:, 0] = [100.0, -50.0, 0.0, 3.0, 0.0, 3.0]
    ideal[:, 1] = [7.0, 9.0, 4.0, 4.0, 0.0, 0.0]
    budget = budget_from_ideal_torque("hand", time, ideal, MetricsSettings(window_start=1.0))
    assert budget.ideal_variation == pytest.approx(11.0 / 1.5, rel=1e-12)
    assert budget.limit == pytest.approx(11.0, rel=1e-12)
    assert budget.text() == "budget 1.5 × TV(τ*) = 11 N m/s on hand"
    assert CaseBudget("simulation", 822.6, 1.5).text() == "budget 1.5 × TV(τ*) = 1 234 N m/s on simulation"


def test_the_tuning_limit_of_a_case_is_its_budget() -> None:
    """``--torque-limit budget`` gives every controller the case's own 1.5 × TV(τ*)."""
    from rafnn_cli.analysis.torque_budget import case_budget, nominal_ideal_torque
    from rafnn_cli.config import load_case
    from rafnn_cli.tuning import case_budgets

    case = load_case("simulation", ["case.duration=2"])
    time, ideal = nominal_ideal_torque(case)
    assert time.shape[0] == ideal.shape[0] == case.spec.n_samples
    budgets = case_budgets(("simulation",), ("case.duration=2",))
    assert budgets["simulation"].limit == pytest.approx(1.5 * case_budget(case).ideal_variation, rel=1e-12)


def test_tune_controller_all_is_held_to_the_budget_and_says_where_it_comes_from(tmp_path: Path) -> None:
    from rafnn_cli.tuning import case_budgets

    quick = "case.duration=2"
    result = runner.invoke(
        app, ["tune", "--controller", "all", "--trials", "2", "--set", quick, "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    budgets = case_budgets(("simulation", "payload", "disturbance"), (quick,))
    for budget in budgets.values():
        assert budget.text() in result.output  # e.g. "budget 1.5 × TV(τ*) = 1 115 N m/s on simulation"
    combined = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))["equal_budget"]
    assert combined["torque_limit_mode"] == "budget"
    assert combined["torque_limits"] == {name: budget.limit for name, budget in budgets.items()}
    assert [row["limit"] for row in combined["torque_budget"]] == [b.limit for b in budgets.values()]


# --------------------------------------------------------------------------- the spread over seeds


def test_the_spread_of_five_seeds_is_the_median_and_its_extremes() -> None:
    """Five distinct values: the bootstrap median is the smallest value with probability
    P(≥ 3 of 5 draws are it) = 10·0.2³·0.8² + 5·0.2⁴·0.8 + 0.2⁵ = 0.0579 > 0.025, so the 95 %
    percentile interval of the median is exactly [min, max]."""
    spread = seed_spread([0.3, 0.1, 0.2, 0.5, 0.4])
    assert spread is not None
    assert (spread.median, spread.low, spread.high, spread.seeds) == (0.3, 0.1, 0.5, 5)
    assert spread.interval == (0.1, 0.5)
    assert seed_spread([0.3, 0.1, 0.2, 0.5, 0.4]) == spread  # seeded: the same interval again
    assert spread_text(spread) == "0.3 [0.1, 0.5] CI [0.1, 0.5]"


def test_the_interval_of_the_median_of_many_values_is_the_binomial_one() -> None:
    """1 … 21: the bootstrap median of 21 draws is ≤ k iff ≥ 11 draws are ≤ k (p = k/21); the
    2.5 % and 97.5 % points of that distribution bound the interval (up to resampling noise)."""
    from scipy.stats import binom

    values = [float(v) for v in range(1, 22)]
    spread = seed_spread(values)
    assert spread is not None and spread.median == 11.0
    cdf = [binom.sf(10, 21, k / 21) for k in range(1, 22)]  # P(median ≤ k)
    lower = next(k for k, p in enumerate(cdf, start=1) if p >= 0.025)
    upper = next(k for k, p in enumerate(cdf, start=1) if p >= 0.975)
    assert lower - 1 <= spread.interval[0] <= lower
    assert upper - 1 <= spread.interval[1] <= upper


def test_a_constant_or_missing_number_has_no_spread() -> None:
    constant = seed_spread([2.0, 2.0, 2.0])
    assert constant is not None and constant.interval == (2.0, 2.0)
    assert seed_spread([float("nan"), float("inf")]) is None
    partial = seed_spread([1.0, float("nan"), 3.0])
    assert partial is not None and partial.seeds == 2 and partial.median == 2.0


def _document(numbers: dict[str, list[float]]) -> dict[str, Any]:
    """A world's summary from per-seed objectives, as the tuning writes it."""
    controllers = {
        name: {
            "space": f"data/search-spaces/{name}.toml",
            "start": "default",
            "search_dimension": {"rafnn": 10, "nn": 5, "pid": 9}[name],
            "seeds": {
                str(seed): {
                    "objective": value,
                    "default_objective": 0.04,
                    "improvement": value / 0.04 - 1.0,
                    "best_trial": 1,
                    "complete": 80,
                    "diverged": 0,
                    "cpu_time_s": 1.0,
                    "wall_time_s": 1.0,
                    "gains": gain_file("rig", seed, name),
                    "metrics": {"simulation": {"window.rms_error": value, "convergence_time": None}},
                }
                for seed, value in enumerate(values)
            },
        }
        for name, values in numbers.items()
    }
    claims = {
        str(seed): {"faster_convergence": seed < 2, "smoother_torque": False, "disturbance_rejection": None}
        for seed in range(len(next(iter(numbers.values()))))
    }
    budgets = [CaseBudget("simulation", 822.6).as_json()]
    run = {"command": "python -m rafnn_cli.tuning.worlds --world rig", "trials": 80, "seeds": [0, 1, 2, 3, 4]}
    run["objective"] = "window.rms_error"
    return world_document({"name": "rig", "time_model": "1000 Hz", "source": "x"}, budgets, controllers, claims, run)


def test_the_summary_spreads_every_tuned_number_over_the_seeds() -> None:
    document = _document({"rafnn": [0.03, 0.01, 0.02, 0.05, 0.04], "nn": [0.02] * 5, "pid": [0.1, 0.3, 0.2, 0.4, 0.5]})
    rafnn = document["controllers"]["rafnn"]["spread"]
    assert rafnn["objective"] == {"median": 0.03, "min": 0.01, "max": 0.05, "interval": [0.01, 0.05], "seeds": 5}
    assert rafnn["improvement"]["median"] == pytest.approx(0.03 / 0.04 - 1.0)
    assert rafnn["metrics"]["simulation"]["window.rms_error"]["median"] == 0.03
    assert rafnn["metrics"]["simulation"]["convergence_time"] is None  # never converged at any seed
    assert document["claim_counts"]["faster_convergence"] == {"holds": 2, "fails": 3, "not evaluated": 0}
    assert document["claim_counts"]["disturbance_rejection"]["not evaluated"] == 5


# --------------------------------------------------------------------------- each world in its time model


@pytest.mark.parametrize(("world", "continuous", "start"), [("paper", True, "paper"), ("rig", False, "rig-1khz")])
def test_each_world_is_tuned_in_its_own_time_model_from_its_own_gain_set(
    world: str, continuous: bool, start: str, tmp_path: Path
) -> None:
    from rafnn_cli.analysis.worlds import load_world
    from rafnn_cli.config import load_case, load_gain_set
    from rafnn_cli.tuning.space import load_search_space
    from rafnn_cli.tuning.worlds import world_requests

    budgets = {name: CaseBudget(name, 100.0) for name in ("simulation", "payload", "disturbance")}
    requests = world_requests(load_world(world), budgets, seeds=[0, 1, 2, 3, 4], trials=80, jobs=1, work=tmp_path)
    assert set(requests) == {"rafnn", "nn", "pid"}
    for controller, per_seed in requests.items():
        assert [r.seed for r in per_seed] == [0, 1, 2, 3, 4] and {r.trials for r in per_seed} == {80}
        assert len({r.out for r in per_seed}) == 5  # one study per seed
        for request in per_seed:
            assert dict(request.torque_limits) == {name: 150.0 for name in budgets}
            assert request.torque_limit_mode == "budget"
            for name in request.cases:  # the cases as the trial loads them (tuning.run.validate)
                spec = load_case(name, request.overrides).spec
                assert spec.continuous is continuous
                assert continuous or spec.control_rate == 1000.0
        space = load_search_space(per_seed[0].space, per_seed[0].space_base)
        expected = start if controller == "rafnn" else "default"
        assert space.base.name == expected
        assert space.base.table == load_gain_set(controller, expected).table


# --------------------------------------------------------------------------- the committed results


def _committed() -> list[dict[str, Any]]:
    folder = ROOT / "benchmarks" / "results" / "tuned"
    if not folder.is_dir():
        pytest.skip("no committed tuned results")
    return read_results(folder)


def test_the_committed_results_spread_what_their_seeds_hold() -> None:
    """Every spread in a committed summary is recomputed from its own per-seed values; every gain
    file is a valid gain set of its controller."""
    from rafnn_cli.config import load_gain_set
    from rafnn_cli.runner import build_controller

    for document in _committed():
        for name, row in document["controllers"].items():
            assert row["spread"] == json.loads(json.dumps(spreads(row))), f"{document['world']['name']}/{name}"
            for seed in row["seeds"].values():
                build_controller(load_gain_set(name, str(ROOT / "benchmarks" / "results" / "tuned" / seed["gains"])))


def test_the_committed_budget_is_what_the_code_computes() -> None:
    from rafnn_cli.analysis.torque_budget import torque_budgets
    from rafnn_cli.analysis.worlds import load_world, world_cases

    for document in _committed():
        world = load_world(document["world"]["name"])
        computed = torque_budgets(world_cases(world, document["run"]["cases"]))
        for row in document["budget"]:
            assert row["limit"] == pytest.approx(computed[row["case"]].limit, rel=1e-9), row["case"]
            assert math.isfinite(row["ideal_torque_total_variation"])


# --------------------------------------------------------------------------- the report


def test_report_tuned_shows_each_worlds_budget_seeds_and_claims(tmp_path: Path) -> None:
    from tests.report_helpers import write_quick_pipeline

    results = tmp_path / "tuned"
    document = _document({"rafnn": [0.03, 0.01, 0.02, 0.05, 0.04], "nn": [0.02] * 5, "pid": [0.1, 0.3, 0.2, 0.4, 0.5]})
    for name, row in document["controllers"].items():
        for seed in row["seeds"].values():
            target = results / seed["gains"]
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ROOT / "data" / "gains" / name / "default.toml", target)
    (results / "rig" / "summary.json").write_text(json.dumps(document), encoding="utf-8")
    out = tmp_path / "report"
    pipeline = write_quick_pipeline(tmp_path / "p")
    result = runner.invoke(app, ["report", "--pipeline", str(pipeline), "--out", str(out), "--tuned", str(results)])
    assert result.exit_code == 0, result.output
    page = (out / "index.html").read_text(encoding="utf-8")
    section = page[page.index('<section id="equal-budget">') :]
    section = section[: section.index("</section>")]
    assert "rig world (1000 Hz): 5 seeds (0, 1, 2, 3, 4) × 80 trials per controller" in section
    assert "budget 1.5 × TV(τ*) = 1 234 N m/s on simulation" in section
    tuned = section[section.index('id="equal-budget-rig-tuned"') :]
    rows = tuned[: tuned.index("</table>")].split("<tr>")[2:]
    assert rows[0].startswith(
        "<th>RAFNN</th><td>default</td><td>10</td><td>80</td><td>0.03 [0.01, 0.05] CI [0.01, 0.05]"
    )
    assert rows[1].startswith("<th>NN</th><td>default</td><td>5</td>")
    assert "<th>faster convergence</th><td>2 of 5 seeds</td><td>3 of 5</td>" in section


def test_report_tuned_refuses_a_results_folder_with_a_missing_gain_file(tmp_path: Path) -> None:
    results = tmp_path / "tuned"
    (results / "rig").mkdir(parents=True)
    (results / "rig" / "summary.json").write_text(json.dumps(_document({"rafnn": [0.03]})), encoding="utf-8")
    from rafnn_cli.errors import InputError

    with pytest.raises(InputError, match=re.escape("seed-0/rafnn.toml is missing")):
        read_results(results)
