"""Worlds: linear-part comparators derived from RAFNN's gains, verdicts computed from the metrics
(constructed inputs that must pass and must fail), and the per-world verdict of compare's JSON."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest

from rafnn_cli.analysis.claims import check_claims
from rafnn_cli.analysis.comparison import claim_settings
from rafnn_cli.analysis.worlds import (
    World,
    WorldComparison,
    load_world,
    relative_gains,
    verdicts_from_results,
    world_cases,
    world_json,
)
from rafnn_cli.config import load_case, load_gain_set
from tests.cli_helpers import assert_one_line_error, files_under, invoke

GAINS = Path(__file__).resolve().parents[1] / "data" / "gains"
CASES = ("simulation", "payload", "disturbance")


def _table(controller: str, name: str) -> dict:
    with (GAINS / controller / f"{name}.toml").open("rb") as handle:
        return tomllib.load(handle)


@pytest.mark.parametrize(
    ("rafnn_set", "nn_set"),
    [
        ("paper", "linear-part"),
        ("rig-1khz", "linear-part-1khz"),
        ("default", "linear-part"),
        ("paper-literal", "linear-part"),
    ],
)
def test_linear_part_comparators_are_derived_from_rafnns_own_gains(rafnn_set: str, nn_set: str) -> None:
    """pid/linear-part: K_p = λK + 1, K_d = K, K_i = 0; nn/linear-part: Γ = k_W, λ and K RAFNN's — for every
    RAFNN set the worlds use (they share λ and K; rig-1khz's k_W is 90, its NN linear-part-1khz);
    fails if a file drifts from RAFNN's gains."""
    rafnn = _table("rafnn", rafnn_set)
    lam, k = rafnn["backstepping"]["lambda1"], rafnn["backstepping"]["lambda2"]
    k_w = rafnn["adaptation"]["weight_rate"]
    pid = _table("pid", "linear-part")
    assert pid["proportional"] == [a * b + 1.0 for a, b in zip(lam, k, strict=True)]
    assert pid["derivative"] == k
    assert pid["integral"] == [0.0, 0.0, 0.0]
    nn = _table("nn", nn_set)
    assert len(set(k_w)) == 1 and nn["adaptation"]["rate"] == k_w[0]
    assert nn["backstepping"] == {"lambda1": lam, "lambda2": k}
    # everything else as the tuned NN (only the learning rate is RAFNN.s)
    tuned = _table("nn", "default")
    assert nn["network"] == tuned["network"]
    assert nn["adaptation"]["leakage"] == tuned["adaptation"]["leakage"]
    ratios = {
        rival: relative_gains(
            load_gain_set("rafnn", rafnn_set), load_gain_set(rival, nn_set if rival == "nn" else "linear-part")
        )
        for rival in ("pid", "nn")
    }
    assert ratios["pid"] == {"K_p / (lambda K + 1)": [1.0] * 3, "K_d / K": [1.0] * 3, "K_i": [0.0] * 3}
    assert ratios["nn"] == {"Gamma / k_W": 1.0, "K / K": [1.0] * 3, "lambda / lambda": [1.0] * 3}


def test_relative_gains_of_the_tuned_comparators() -> None:
    subject = load_gain_set("rafnn", "rig-1khz")
    pid = relative_gains(subject, load_gain_set("pid", "default"))
    assert pid["K_p / (lambda K + 1)"] == pytest.approx([6000 / 601, 4500 / 661, 1800 / 601])
    assert pid["K_d / K"] == pytest.approx([3.0, 200 / 110, 0.8])
    assert relative_gains(subject, load_gain_set("nn", "default"))["Gamma / k_W"] == pytest.approx(1000 / 90)


def _rig() -> World:
    return load_world("rig")


def _results(subject: dict[str, float], rival: dict[str, float], pid_ratio: float) -> dict:
    """(case, controller, gain set) → metrics for the rig world with the same numbers on every case;
    the disturbance case's RMS error is the simulation's times each controller's ratio."""
    world = _rig()
    results = {}
    for rivals in world.comparators.values():
        for controller, gain_set in [("rafnn", world.subject), *rivals.items()]:
            values = subject if controller == "rafnn" else rival
            for case in CASES:
                metrics = dict(values)
                if case == "disturbance":
                    ratio = pid_ratio if controller == "pid" else 1.2
                    metrics["window.rms_error"] = values["window.rms_error"] * ratio
                results[(case, controller, gain_set.name)] = metrics
    return results


GOOD = {
    "convergence_time": 0.5,
    "window.excess_torque_variation": 100.0,
    "window.rms_error": 0.01,
    "disturbance.error_amplitude": 0.001,
}
BAD = {
    "convergence_time": 3.0,
    "window.excess_torque_variation": 1e4,
    "window.rms_error": 0.02,
    "disturbance.error_amplitude": 0.01,
}


def test_verdicts_come_from_the_metrics_constructed_to_hold_and_to_fail() -> None:
    world = _rig()
    cases = [load_case(name) for name in CASES]
    holding = verdicts_from_results(world, _results(GOOD, BAD, pid_ratio=4.0), cases)
    assert [v.comparator_set for v in holding] == ["linear-part", "tuned"]
    for verdict in holding:
        assert [c.holds for c in verdict.claims] == [True, True, True], [c.detail for c in verdict.claims]
    failing = verdicts_from_results(world, _results(BAD, GOOD, pid_ratio=1.0), cases)
    for verdict in failing:
        assert [c.holds for c in verdict.claims] == [False, False, False]
    # a never-converging subject (NaN) fails claim 1 against rivals that converge
    never = dict(GOOD, convergence_time=math.nan)
    assert verdicts_from_results(world, _results(never, BAD, 4.0), cases)[0].claims[0].holds is False
    # missing runs: not evaluated, not a pass
    partial = {key: value for key, value in _results(GOOD, BAD, 4.0).items() if key[1] != "pid"}
    assert all(c.holds is None for c in verdicts_from_results(world, partial, cases)[0].claims)


def test_world_json_shape_one_verdict_per_world() -> None:
    world = _rig()
    cases = [load_case(name) for name in CASES]
    verdicts = verdicts_from_results(world, _results(GOOD, BAD, pid_ratio=4.0), cases)
    document = world_json(WorldComparison(world, cases, [], verdicts, ()))
    json.dumps(document, allow_nan=False)
    assert document["name"] == "rig" and document["time"] == {"control_rate": 1000.0}
    assert document["subject"] == {"controller": "rafnn", "gain_set": "rig-1khz"}
    assert set(document["verdict"]) == {"linear-part", "tuned"}
    linear = document["verdict"]["linear-part"]
    assert linear["gain_sets"] == {"rafnn": "rig-1khz", "nn": "linear-part-1khz", "pid": "linear-part"}
    assert linear["holds"] == 3
    assert [c["name"] for c in linear["claims"]] == ["faster_convergence", "smoother_torque", "disturbance_rejection"]
    assert linear["relative_gains"]["pid"]["K_d / K"] == [1.0, 1.0, 1.0]


def test_world_time_model_is_set_into_every_case() -> None:
    cases = world_cases(_rig(), ["simulation"], ["case.control_rate=2000.0"])
    assert cases[0].spec.control_rate == 2000.0  # the user's --set comes after the world's
    assert world_cases(_rig(), ["payload"])[0].spec.control_rate == 1000.0


def test_compare_json_has_one_verdict_per_world_from_its_records(tmp_path: Path) -> None:
    args = ("compare", "--set", "case.duration=1.5", "--controller", "pid", "--world", "rig")
    result = invoke(*args, "--runs", tmp_path / "runs", "--format", "json")
    assert result.exit_code == 0, result.stderr
    document = json.loads(result.stdout)
    (world,) = document["worlds"]
    assert world["name"] == "rig"
    keys = {(r["case"], r["controller"], r["gain_set"]) for r in world["records"]}
    assert len(keys) == len(world["records"]) == 3 * 5
    assert all(Path(r["log"]).is_file() and "/worlds/rig/" in r["log"] for r in world["records"])
    # the verdict is check_claims on the records' own numbers
    cases = [load_case(name, ["case.duration=1.5"]) for name in CASES]
    for set_name, verdict in world["verdict"].items():
        chosen = verdict["gain_sets"]
        results = {
            (r["case"], r["controller"]): {k: float(v) for k, v in r["headline"].items()}
            for r in world["records"]
            if chosen[r["controller"]] == r["gain_set"]
        }
        expected = check_claims(results, claim_settings(cases))
        assert [c["status"] for c in verdict["claims"]] == [c.status for c in expected], set_name
    text = invoke(*args, "--runs", tmp_path / "runs")
    assert text.exit_code == 0
    assert "rig world against the linear-part comparators" in text.stdout
    assert "K_p / (lambda K + 1) = 1 / 1 / 1" in text.stdout
    assert_one_line_error(invoke("compare", "--world", "nope", "--runs", tmp_path / "r"), "--world", "nope")


@pytest.mark.parametrize(
    ("args", "old", "new"),
    [
        (("--controller", "pid", "--gains", "matched"), "matched", "linear-part"),
        (("--controller", "nn", "--gains", "nn=matched-1khz"), "matched-1khz", "linear-part-1khz"),
        (("--controller", "rafnn,nn,pid", "--gains", "matched"), "matched", "linear-part"),
    ],
)
def test_the_former_comparator_names_are_refused_naming_the_new_one(
    tmp_path: Path, args: tuple[str, ...], old: str, new: str
) -> None:
    """The ablation of RAFNN's adaptive terms was the gain set ``matched``: asking for it is one
    line naming ``linear-part``, nothing run."""
    out = tmp_path / "runs"
    result = invoke("simulate", "--runs", out, *args)
    assert_one_line_error(result, "--gains", f"gain set {old!r}", f"is now named {new!r}")
    assert files_under(out) == []


def test_a_world_naming_a_former_comparator_name_is_refused_naming_the_new_one(tmp_path: Path) -> None:
    world = tmp_path / "old.toml"
    world.write_text(
        '[world]\n[world.subject]\nrafnn = "paper"\n[world.comparators.matched]\nnn = "matched"\npid = "linear-part"\n'
    )
    result = invoke("compare", "--world", world, "--runs", tmp_path / "runs")
    assert_one_line_error(result, "world.comparators.matched.nn", "is now named 'linear-part'")
