"""Cases, robots and gain sets: what the files say, and errors that name file, key and reason."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rafnn_cli.config import known_cases, load_case, load_gain_set, parse_override
from rafnn_cli.errors import InputError


def test_shipped_cases() -> None:
    assert {"simulation", "payload", "disturbance"} <= set(known_cases())


def test_simulation_case_is_the_papers() -> None:
    case = load_case("simulation")
    spec = case.spec
    assert spec.duration == 10.0 and spec.control_rate == 1000.0 and spec.n_steps == 10_000
    assert spec.reference.amplitude == (0.5, 0.5, 0.5) and spec.reference.frequency == (1.0, 1.0, 1.0)
    assert [d.name for d in spec.disturbances] == ["tau0"]
    assert spec.disturbances[0].amplitude == (3.0, 3.0, 3.0)
    assert spec.disturbances[0].angular_frequency == pytest.approx(math.pi)
    assert spec.arm.masses == (5.4, 4.4, 2.0)
    assert case.disturbance_onset is None


def test_payload_case_adds_half_a_kilogram_per_link() -> None:
    case = load_case("payload")
    assert case.payload == (0.5, 0.5, 0.5)
    assert case.spec.arm.masses == pytest.approx((5.9, 4.9, 2.5))


def test_disturbance_case_injects_d_e_at_half_a_second() -> None:
    case = load_case("disturbance")
    injected = next(d for d in case.spec.disturbances if d.name == "d_e")
    assert injected.amplitude == (100.0, 100.0, 100.0)
    assert injected.angular_frequency == 100.0 and injected.onset == 0.5
    assert case.disturbance_onset == 0.5


def test_overrides_and_options() -> None:
    case = load_case("simulation", ["reference.amplitude=[0.1, 0.2, 0.3]", "case.plant_substeps=4"], duration=2.0)
    assert case.spec.reference.amplitude == (0.1, 0.2, 0.3)
    assert case.spec.plant_substeps == 4
    assert case.spec.duration == 2.0


def test_parse_override_values() -> None:
    assert parse_override("case.duration=20") == (["case", "duration"], 20)
    assert parse_override("sensor.position_noise=1e-4") == (["sensor", "position_noise"], 1e-4)
    with pytest.raises(InputError, match="--set"):
        parse_override("no-equals-sign")


@pytest.mark.parametrize(
    ("kwargs", "where"),
    [
        ({"duration": -1.0}, "--duration"),
        ({"duration": float("nan")}, "--duration"),
        ({"control_rate": 0.0}, "--rate"),
    ],
)
def test_bad_options(kwargs: dict, where: str) -> None:
    with pytest.raises(InputError) as raised:
        load_case("simulation", **kwargs)
    assert raised.value.where == where


def test_unknown_case_lists_known_ones() -> None:
    with pytest.raises(InputError, match=r"unknown case 'nope'.*simulation"):
        load_case("nope")


def write(tmp_path: Path, text: str, name: str = "case.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_malformed_toml(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="malformed TOML"):
        load_case(write(tmp_path, "[case\nduration = 1"))


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("[case]\nduration = -1\n[reference]\namplitude = 0.5\nfrequency = 1", "case.duration: must be > 0"),
        ("[case]\ndurration = 1\n[reference]\namplitude = 0.5\nfrequency = 1", "case.durration: unknown key"),
        ("[case]\n[reference]\namplitude = [0.5, 0.5]\nfrequency = 1", "reference.amplitude: must have 3 entries"),
        ("[case]\n[reference]\namplitude = 'big'\nfrequency = 1", "reference.amplitude: must be a number"),
        ("[case]\nrobot = 'r2d2'\n[reference]\namplitude = 0.5\nfrequency = 1", "case.robot: unknown robot 'r2d2'"),
        ("[case]\n", "reference: missing"),
        ("[case]\n[reference]\namplitude = 0.5\nfrequency = 1\n[perturbation]\nmass_scale = [1.2, 0.8]", "inverted"),
    ],
)
def test_case_errors_name_file_and_key(tmp_path: Path, body: str, message: str) -> None:
    path = write(tmp_path, body)
    with pytest.raises(InputError) as raised:
        load_case(path)
    assert message in str(raised.value)
    assert "case.toml" in str(raised.value)


def test_gain_sets_by_name_and_file(tmp_path: Path) -> None:
    gain_set = load_gain_set("pid", "default")
    assert gain_set.controller == "pid" and gain_set.name == "default"
    with pytest.raises(InputError, match="unknown gain set 'fast' for controller pid"):
        load_gain_set("pid", "fast")
    other = write(tmp_path, 'controller = "nn"\n', "g.toml")
    with pytest.raises(InputError, match="for 'nn', not 'pid'"):
        load_gain_set("pid", other)


def test_a_pipeline_is_not_a_case() -> None:
    """pipelines/ holds the report pipeline beside the cases: `--case paper` is refused, and the
    list of known cases does not offer it."""
    with pytest.raises(
        InputError,
        match=r"unknown case 'paper' \(known: disturbance, minimum-jerk, multisine, panda-disturbance, panda-nominal, "
        r"panda-payload, payload, simulation, trajectory, ur5-disturbance, ur5-nominal, ur5-payload\)",
    ):
        load_case("paper")
