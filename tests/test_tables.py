"""Declared tables: every file a user writes (case, robot, gain set, world, report pipeline, the
reading of the paper) is validated from one declaration per table, and every failure is one
``<file>: <key>: <what>`` message naming the exact key. The messages are compared whole."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import pytest

from rafnn_cli._resources import resource_dir
from rafnn_cli._tables import read_table
from rafnn_cli.analysis.worlds import load_world
from rafnn_cli.config import ReadingFile, load_case, load_robot, parse_case
from rafnn_cli.controllers.nn import NnController
from rafnn_cli.controllers.pid import PidController
from rafnn_cli.controllers.rafnn import RafnnController
from rafnn_cli.errors import InputError
from rafnn_cli.report.pipeline import load_pipeline
from rafnn_cli.sim.specs import SensorModel, SimulationSpec, SineReference, Tolerances
from tests.cli_helpers import assert_one_line_error, invoke


def _message(error: pytest.ExceptionInfo[InputError]) -> str:
    return f"{error.value.where}: {error.value.reason}"


def _shipped(*parts: str) -> dict[str, Any]:
    return tomllib.loads(resource_dir(parts[0]).joinpath(*parts[1:]).read_text())


def _write(tmp_path: Path, name: str, document: dict[str, Any]) -> Path:
    """``document`` as TOML (the small subset these tests need: tables, arrays of tables, values)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines: list[str] = []

    def table(prefix: str, body: dict[str, Any]) -> None:
        subtables = {k: v for k, v in body.items() if isinstance(v, dict)}
        arrays = {k: v for k, v in body.items() if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
        for key, v in body.items():
            if key not in subtables and key not in arrays:
                lines.append(f"{key} = {value(v)}")
        for key, sub in subtables.items():
            lines.append(f"[{prefix}{key}]")
            table(f"{prefix}{key}.", sub)
        for key, items in arrays.items():
            for item in items:
                lines.append(f"[[{prefix}{key}]]")
                table(f"{prefix}{key}.", item)

    table("", document)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    assert tomllib.loads(path.read_text()) == document
    return path


# --------------------------------------------------------------------------------------------- case


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("sensor.position_noise=-1", "sensor.position_noise: must be >= 0 (got -1)"),
        ("integrator.rtol=0.5", "integrator.rtol: must be <= 0.1 (got 0.5)"),
        ("integrator.method='rk4'", "integrator.method: must be one of ros34pw2, rosenbrock23, dopri5 (got 'rk4')"),
        ("case.torque_limit=[300, 300]", "case.torque_limit: must have 3 entries, one per joint of the robot (got 2)"),
        ("case.torque_limit=-1", "case.torque_limit[0]: must be > 0 (got -1)"),
        ("case.plant_substeps=2.5", "case.plant_substeps: must be an integer (got 2.5)"),
        ("case.control_rate=true", "case.control_rate: must be a number or one of continuous (got True)"),
        ("reference.frequency=[1, 1, inf]", "reference.frequency[2]: must be a finite number (got inf)"),
        ("reference.phase=[0, 'x', 0]", "reference.phase[1]: must be a number (got 'x')"),
        ("initial_state=3", "initial_state: must be a table"),
        ("payload.mass=[0, -0.5, 0]", "payload.mass[1]: must be >= 0 (got -0.5)"),
        ("perturbation.mass_scale=[0.9, 1.0, 1.1]", "perturbation.mass_scale: must have 2 entries (got 3)"),
        ("perturbation.payload=[0.5, 0.1]", "perturbation.payload: range is inverted (0.5 > 0.1)"),
        ("metrics.cutoff_frequency=0", "metrics.cutoff_frequency: must be > 0 (got 0)"),
        ("sensor.bias=0.1", "sensor.bias: unknown key"),
    ],
)
def test_a_bad_case_value_names_the_key(override: str, message: str) -> None:
    with pytest.raises(InputError) as error:
        load_case("disturbance", [override])
    assert _message(error) == f"pipelines/disturbance.toml: {message}"


@pytest.mark.parametrize(
    ("index", "key", "value", "message"),
    [
        (1, "onset", -0.5, "disturbance[1].onset: must be >= 0 (got -0.5)"),
        (0, "amplitue", 3.0, "disturbance[0].amplitue: unknown key"),
        (1, "angular_frequency", None, "disturbance[1].angular_frequency: missing"),
        (
            0,
            "amplitude",
            [1.0, 2.0, 3.0, 4.0],
            "disturbance[0].amplitude: must have 3 entries, one per joint of the robot (got 4)",
        ),
    ],
)
def test_a_bad_disturbance_names_its_index(index: int, key: str, value: object, message: str) -> None:
    document = _shipped("pipelines", "disturbance.toml")
    if value is None:
        del document["disturbance"][index][key]
    else:
        document["disturbance"][index][key] = value
    with pytest.raises(InputError) as error:
        parse_case(document, "d.toml")
    assert _message(error) == f"d.toml: {message}"


def test_a_case_with_only_its_required_tables_has_the_specs_defaults() -> None:
    """The tables' defaults are the simulation's (one definition: sim/specs.py)."""
    document = {"case": {}, "reference": {"amplitude": 0.5, "frequency": 1.0}}
    spec = parse_case(document, "bare.toml").spec
    defaults = SimulationSpec(
        arm=spec.arm, reference=SineReference((0.5,) * 3, (1.0,) * 3), duration=10.0, control_rate=1000.0
    )
    assert spec == defaults
    assert spec.sensor == SensorModel() and spec.tolerances == Tolerances()
    assert spec.disturbances == () and spec.arm == load_robot("paper-3link")[0]


# --------------------------------------------------------------------------------------------- robot


@pytest.mark.parametrize(
    ("table", "key", "value", "message"),
    [
        ("robot", "masses", [5.4, -1.0, 2.0], "robot.masses[1]: must be > 0 (got -1)"),
        ("robot", "gravity", None, "robot.gravity: missing"),
        ("robot", "joint_names", ["a", "b"], "robot.joint_names: must have 3 entries (got 2)"),
        ("dead_zone", "left", 1.0, "dead_zone.left[0]: must be <= 0 (got 1)"),
        (
            "friction",
            "viscous",
            "5",
            "friction.viscous: must be a number or a list of numbers, one per joint of the robot (got '5')",
        ),
        ("friction", "stiction", 0.1, "friction.stiction: unknown key"),
    ],
)
def test_a_bad_robot_value_names_the_key(tmp_path: Path, table: str, key: str, value: object, message: str) -> None:
    document = _shipped("data", "robots", "paper-3link.toml")
    if value is None:
        del document[table][key]
    else:
        document[table][key] = value
    path = _write(tmp_path, "arm.toml", document)
    with pytest.raises(InputError) as error:
        load_robot(str(path))
    assert _message(error) == f"{path}: {message}"


# --------------------------------------------------------------------------------------------- gain sets


def _rafnn(change: dict[str, Any]) -> dict[str, Any]:
    document = copy.deepcopy(_shipped("data", "gains", "rafnn", "default.toml"))
    for dotted, value in change.items():
        *tables, key = dotted.split(".")
        target = document
        for name in tables:
            target = target[name]
        if value is None:
            del target[key]
        else:
            target[key] = value
    return document


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"fnn.centres": [-1.0, 0.0, 0.5, 1.0]}, "fnn.centres: must have 5 entries (got 4)"),
        ({"fnn.rules": 4}, "fnn.centres: must have 4 entries (got 5)"),
        ({"fnn.rules": 65}, "fnn.rules: must be <= 64 (got 65)"),
        (
            {"fnn.inputs": "errors", "fnn.input_scale": [1.0] * 5},
            "fnn.input_scale: must have 1 entry, 2 (one per group) or a multiple of 2 (got 5)",
        ),
        ({"adaptation.weight_rate": [60.0] * 4}, "adaptation.weight_rate: must have 5 entries (got 4)"),
        ({"adaptation.beta_initial": [1.0, 1.0, 1.0]}, "adaptation.beta_initial: must have 4 entries (got 3)"),
        ({"adaptation.sliding_initial": 0.0}, "adaptation.sliding_initial: must be > 0 (got 0)"),
        ({"robust.z2_gain_max": -1.0}, "robust.z2_gain_max[0]: must be >= 0 (got -1)"),
        ({"robust": None}, "robust: missing"),
        ({"controller": "nn"}, "controller: must be rafnn (got 'nn')"),
        ({"description": 3}, "description: must be a string (got 3)"),
    ],
)
def test_a_bad_rafnn_gain_names_the_key(change: dict[str, Any], message: str) -> None:
    with pytest.raises(InputError) as error:
        RafnnController.from_gains(_rafnn(change), "g.toml")
    assert _message(error) == f"g.toml: {message}"


def test_a_single_number_is_every_entry_of_a_vector_whose_count_another_key_gives() -> None:
    gains = RafnnController.from_gains(_rafnn({"fnn.widths": 2.5, "adaptation.weight_rate": 30}), "g.toml").gains
    assert gains.fnn.widths == (2.5,) * 5 and gains.adaptation.weight_rate == (30.0,) * 5
    assert isinstance(gains.adaptation.weight_rate[0], float)


@pytest.mark.parametrize(
    ("controller", "change", "message"),
    [
        (NnController, ("network", "nodes", 0), "network.nodes: must be >= 1 (got 0)"),
        (NnController, ("network", "nodes", 4097), "network.nodes: must be <= 4096 (got 4097)"),
        (
            NnController,
            ("network", "input_scale", [1.0] * 11),
            "network.input_scale: must have 1 entry, 4 (one per group) or a multiple of 4 (got 11)",
        ),
        (NnController, ("backstepping", "lambda1", [6.0, 0.0, 6.0]), "backstepping.lambda1[1]: must be > 0 (got 0)"),
        (PidController, (None, "output_limit", 0.0), "output_limit[0]: must be > 0 (got 0)"),
        (PidController, (None, "integral", []), "integral: must not be empty"),
        (PidController, (None, "derivative", None), "derivative: missing"),
    ],
)
def test_a_bad_nn_or_pid_gain_names_the_key(controller: Any, change: tuple[Any, str, object], message: str) -> None:
    document = _shipped("data", "gains", controller.name, "default.toml")
    table, key, value = change
    target = document if table is None else document[table]
    if value is None:
        del target[key]
    else:
        target[key] = value
    with pytest.raises(InputError) as error:
        controller.from_gains(document, "g.toml")
    assert _message(error) == f"g.toml: {message}"


def test_the_nn_node_count_may_be_its_bound() -> None:
    """4096 nodes, the largest the gain table allows, is accepted (the bound is inclusive)."""
    document = _shipped("data", "gains", "nn", "default.toml")
    document["network"]["nodes"] = 4096
    assert NnController.from_gains(document, "g.toml").gains.network.nodes == 4096


# --------------------------------------------------------------------------------------------- worlds


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("comparators", "tuned", "pid", None), "world.comparators.tuned.pid: missing"),
        (("comparators", "tuned", "nn", 3), "world.comparators.tuned.nn: must be a string (got 3)"),
        (("subject", None, "rafnn", "nope"), "world.subject.rafnn: unknown gain set 'nope' for controller rafnn"),
        ((None, None, "colour", "red"), "world.colour: unknown key"),
    ],
)
def test_a_bad_world_names_the_key(tmp_path: Path, change: tuple[Any, Any, str, object], message: str) -> None:
    document = _shipped("data", "worlds", "rig.toml")
    table, sub, key, value = change
    target = document["world"] if table is None else document["world"][table]
    target = target if sub is None else target[sub]
    if value is None:
        del target[key]
    else:
        target[key] = value
    path = _write(tmp_path, "w.toml", document)
    with pytest.raises(InputError) as error:
        load_world(str(path))
    assert _message(error).startswith(f"{path}: {message}")


def test_a_world_without_comparator_sets_is_refused(tmp_path: Path) -> None:
    document = _shipped("data", "worlds", "rig.toml")
    document["world"]["comparators"] = {}
    path = _write(tmp_path, "w.toml", document)
    assert_one_line_error(invoke("compare", "--world", path, "--runs", tmp_path / "runs"), "world.comparators")


# --------------------------------------------------------------------------------------------- pipeline


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            ("figure", 0, "zooms", [[1.0, 0.5]]),
            "report.figure[0].zooms[0]: must satisfy 0 <= start < stop (got [1, 0.5])",
        ),
        (("figure", 2, "zooms", [[0.5]]), "report.figure[2].zooms[0]: must have 2 entries (got 1)"),
        (("figure", 1, "number", 0), "report.figure[1].number: must be >= 1 (got 0)"),
        (("rate_study", None, "rates", []), "report.rate_study.rates: must not be empty"),
        (("rate_study", None, "rates", [1000.0, -5.0]), "report.rate_study.rates[1]: must be > 0 (got -5)"),
        (("controllers", None, "pid", 3), "report.controllers.pid: must be a string (got 3)"),
        ((None, None, "seed", -1), "report.seed: must be >= 0 (got -1)"),
        ((None, None, "colour", "red"), "report.colour: unknown key"),
    ],
)
def test_a_bad_pipeline_value_names_the_key(tmp_path: Path, change: tuple[Any, Any, str, object], message: str) -> None:
    document = _shipped("pipelines", "paper.toml")
    table, index, key, value = change
    target = document["report"] if table is None else document["report"][table]
    target = target if index is None else target[index]
    target[key] = value
    path = _write(tmp_path, "p.toml", document)
    with pytest.raises(InputError) as error:
        load_pipeline(str(path))
    assert _message(error) == f"{path}: {message}"


# --------------------------------------------------------------------------------------------- the reading


def test_the_reading_of_the_paper_is_validated() -> None:
    entry = {"topic": "t", "kind": "guess", "paper": "p", "reading": "r", "reason": "why", "where": "here"}
    with pytest.raises(InputError) as error:
        read_table({"reading": [entry, entry]}, ReadingFile, "r.toml")
    kinds = "correction, interpretation, modification, choice, finding"
    assert _message(error) == f"r.toml: reading[0].kind: must be one of {kinds} (got 'guess')"
    entries = read_table({"reading": [{**entry, "kind": "choice"}]}, ReadingFile, "r.toml").reading
    assert entries[0].where == "here"
