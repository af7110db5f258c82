"""A world's population of plants (analysis/population.py): the plants are paired (plant i the same
for every gain set, and when drawn again), kept by configuration, and carried whole into JSON."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from rafnn_cli._workers import Workers
from rafnn_cli.analysis import population as pop
from rafnn_cli.analysis.worlds import load_world, world_cases
from rafnn_cli.config import load_case
from tests.cli_helpers import assert_one_line_error, invoke
from tests.report_helpers import QUICK_PIPELINE, WORLDS_PIPELINE_TAIL, worlds_pipeline, write_quick_pipeline

CASES = ["simulation", "payload", "disturbance"]


def test_a_plant_drawn_twice_is_the_same_plant() -> None:
    case = load_case("payload")
    first = pop.population_plants(case, 5, seed=7)
    again = pop.population_plants(case, 5, seed=7)
    assert [p.spec for p in first] == [p.spec for p in again]
    # plant i does not depend on the population's size, and the plants differ from each other
    assert [p.spec for p in pop.population_plants(case, 3, seed=7)] == [p.spec for p in first[:3]]
    masses = {p.spec.arm.masses for p in first}
    assert len(masses) == 5 and case.spec.arm.masses not in masses
    assert pop.population_plants(case, 1, seed=8)[0].spec != first[0].spec


def _fake_measure(calls: list[tuple[str, str, list]]):
    """A stand-in for the runs: records the plants each gain set got, and gives each plant a number
    from its masses (RAFNN better than every rival by 20 %)."""

    def measure(plants, gain_set, seed, *, jobs):
        calls.append((plants[0].name, gain_set.name, [p.spec for p in plants]))
        factor = 1.0 if gain_set.controller == "rafnn" else 1.2
        metrics = []
        for plant in plants:
            mass = sum(plant.spec.arm.masses)
            metrics.append(
                {
                    "convergence_time": factor * mass / 10,
                    "window.excess_torque_variation": factor * mass * 100,
                    "disturbance.error_amplitude": factor * mass * 1e-4,
                    "window.rms_error": 0.01 * mass * (1.0 if gain_set.controller != "pid" else 4.0),
                }
            )
        statuses = ["completed"] * len(plants)
        return pop.PlantRuns(plants[0].name, gain_set.controller, gain_set.name, statuses, metrics)

    return measure


def test_every_gain_set_runs_the_same_plants_and_the_result_is_kept(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    world = load_world("rig")
    cases = world_cases(world, CASES, ["case.duration=1.5"])
    calls: list[tuple[str, str, list]] = []
    monkeypatch.setattr(pop, "_measure", _fake_measure(calls))
    result = pop.run_population(world, cases, size=12, seed=3, store=tmp_path, workers=Workers(1))
    gain_sets = {name for _, name, _ in calls}
    assert gain_sets == {"rig-1khz", "linear-part-1khz", "linear-part", "default"}
    for case in CASES:
        plants = [specs for name, _, specs in calls if name == case]
        assert len(plants) == 5 and all(p == plants[0] for p in plants)  # paired
    assert not result.reused
    assert [v.comparator_set for v in result.verdicts] == ["linear-part", "tuned"]
    assert [c.verdict for c in result.verdicts[0].claims][:2] == ["holds", "holds"]
    summary = result.summaries[("simulation", "rafnn", "rig-1khz")]["convergence_time"]
    assert summary.count == 12 and summary.mean_low < summary.mean < summary.mean_high

    calls.clear()  # the same configuration again: nothing measured
    again = pop.run_population(world, cases, size=12, seed=3, store=tmp_path, workers=Workers(1))
    assert calls == [] and again.reused
    assert pop.population_json(again) == pop.population_json(result)
    pop.run_population(world, cases, size=12, seed=4, store=tmp_path, workers=Workers(1))  # other plants
    assert len(calls) == 15
    # the key names each run's configuration: its seed (sensor noise, NN centres) too, and the metrics asked
    plants, gain_set, names = pop.population_plants(cases[0], 2, 3), world.subject, ["convergence_time"]
    key = pop.population_key(plants, gain_set, 3, names)
    assert key == pop.population_key(pop.population_plants(cases[0], 2, 3), gain_set, 3, names)
    assert key != pop.population_key(plants, gain_set, 4, names)
    assert key != pop.population_key(plants, gain_set, 3, [*names, "window.rms_error"])


def test_population_json_carries_every_number(monkeypatch: pytest.MonkeyPatch) -> None:
    world = load_world("rig")
    cases = world_cases(world, CASES, ["case.duration=1.5"])
    monkeypatch.setattr(pop, "_measure", _fake_measure([]))
    result = pop.run_population(world, cases, size=4, seed=1, store=None, workers=Workers(1))
    stopped = dataclasses.replace(result.runs[0], statuses=["diverged", *result.runs[0].statuses[1:]])
    stopped.metrics[0].update(dict.fromkeys(stopped.metrics[0], math.nan))
    document = pop.population_json(dataclasses.replace(result, runs=[stopped, *result.runs[1:]]))
    json.dumps(document, allow_nan=False)
    assert (document["size"], document["seed"]) == (4, 1)
    run = document["runs"][0]
    assert run["stopped"] == 1 and run["plants"][0]["convergence_time"] == "nan"
    assert set(run["summary"]["convergence_time"]) == {"mean", "mean_ci", "interval", "count", "stopped"}
    claim = document["verdict"]["linear-part"]["claims"][0]
    assert claim["verdict"] in ("holds", "fails", "tie")
    comparison = claim["comparisons"][0]
    assert set(comparison) == {
        "label", "verdict", "text", "plants", "wins", "ties", "losses", "win_rate", "win_rate_ci",
        "p_value", "p_holm", "resolution",
    }  # fmt: skip
    assert comparison["resolution"] == {"kind": "absolute", "value": 0.05}
    assert [p["label"] for p in document["verdict"]["linear-part"]["claims"][2]["proportions"]] == [
        "rafnn ratio ≤ 1.5",
        "pid ratio ≥ 3",
    ]


def test_compare_samples_gives_each_world_its_population(tmp_path: Path) -> None:
    args = ("compare", "--case", "simulation", "--case", "disturbance", "--set", "case.duration=1.5",
            "--controller", "pid", "--world", "rig", "--runs", tmp_path / "runs", "--samples", "2",
            "--format", "json")  # fmt: skip
    result = invoke(*args)
    assert result.exit_code == 0, result.stderr
    (world,) = json.loads(result.stdout)["worlds"]
    population = world["population"]
    assert population["size"] == 2
    assert {(r["case"], r["gain_set"]) for r in population["runs"]} == {
        (case, name)
        for case in ("simulation", "disturbance")
        for name in ("rig-1khz", "linear-part-1khz", "linear-part", "default")
    }
    assert all(len(r["plants"]) == 2 for r in population["runs"])
    assert set(population["verdict"]) == {"linear-part", "tuned"}
    text = invoke(*args[:-2])
    assert text.exit_code == 0, text.stderr
    assert "rig world over 2 paired plants" in text.stdout
    assert "rig world against the linear-part comparators" in text.stdout
    assert list((tmp_path / "runs" / "worlds" / "population").glob("*.json"))


def _rig_pipeline(tmp_path: Path, population: str) -> Path:
    text = worlds_pipeline(("rig",)).replace(WORLDS_PIPELINE_TAIL, "")
    text = text[: text.index("[report.rate_study]")]  # no rate study: the population is what is tested
    return write_quick_pipeline(tmp_path, text + population)


@pytest.mark.parametrize(
    ("table", "fragments"),
    [
        ("[report.population]\nsize = 1\n", ("report.population.size", ">= 2")),
        ("[report.population]\nsize = 30\nplants = 3\n", ("report.population", "plants")),
    ],
)
def test_report_population_table_is_validated(tmp_path: Path, table: str, fragments: tuple[str, ...]) -> None:
    result = invoke("report", "--pipeline", _rig_pipeline(tmp_path, table), "--out", tmp_path / "out")
    assert_one_line_error(result, *fragments)
    assert not (tmp_path / "out").exists()


def test_report_population_needs_worlds(tmp_path: Path) -> None:
    pipeline = write_quick_pipeline(tmp_path, QUICK_PIPELINE + "\n[report.population]\nsize = 3\n")
    assert_one_line_error(invoke("report", "--pipeline", pipeline, "--out", tmp_path / "out"), "report.population")


def test_report_shows_each_worlds_population_and_reuses_it(tmp_path: Path) -> None:
    pipeline = _rig_pipeline(tmp_path, "[report.population]\nsize = 3\nseed = 2\n")
    out = tmp_path / "out"
    result = invoke("report", "--pipeline", pipeline, "--out", out, "--format", "json")
    assert result.exit_code == 0, result.stderr
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "rig over 3 paired plants" in page and "SeedSequence(2)" in page
    assert "3 plants: " in page  # beside the nominal verdict in the summary table
    (world,) = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["worlds"]
    assert world["population"]["size"] == 3 and world["population"]["seed"] == 2
    summary = json.loads(result.stdout)
    assert all(verdict["population"]["size"] == 3 for verdict in summary["worlds"])
    kept = sorted((tmp_path / "runs" / "worlds" / "population").glob("*.json"))
    assert len(kept) == 2 * 5  # 2 cases x 5 gain sets of the rig world (rafnn, nn and pid x 2)
    stamps = [path.stat().st_mtime_ns for path in kept]
    again = invoke("report", "--pipeline", pipeline, "--out", out, "--format", "json")
    assert again.exit_code == 0, again.stderr
    assert [path.stat().st_mtime_ns for path in kept] == stamps  # reused, not measured again
    assert (
        json.loads((out / "metrics.json").read_text(encoding="utf-8"))["worlds"][0]["population"] == world["population"]
    )
