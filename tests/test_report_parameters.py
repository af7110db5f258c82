"""The parameters table: the paper's values against the gain sets, read from the data files."""

from __future__ import annotations

from pathlib import Path

import pytest

from rafnn_cli._toml import load_toml
from rafnn_cli.config import load_gain_set
from rafnn_cli.errors import InputError
from rafnn_cli.report import parameters
from rafnn_cli.report.pipeline import load_pipeline

SETS = ("paper-literal", "paper", "default", "rig-1khz")


@pytest.fixture(scope="module")
def tables() -> dict:
    return parameters.parameter_tables([load_gain_set("rafnn", name) for name in SETS])


def _row(tables: dict, symbol: str) -> parameters.ParameterRow:
    return next(row for row in tables["controller"] if row.symbol == symbol)


def test_the_report_pipeline_asks_for_the_four_sets() -> None:
    assert [g.name for g in load_pipeline("paper").parameter_sets] == list(SETS)


def test_each_value_is_read_from_its_gain_file(tables: dict) -> None:
    for index, name in enumerate(SETS):
        file = load_toml(Path(load_gain_set("rafnn", name).source))
        assert _row(tables, "k_W").values[index] == parameters.format_value(file["adaptation"]["weight_rate"])
        assert _row(tables, "floor on b̂").values[index] == parameters.format_value(file["robust"]["width_min"])
    assert _row(tables, "k_W").values == ("60 ×5", "60 ×5", "60 ×5", "90 ×5")
    assert _row(tables, "k_W").differs == (False, False, False, True)  # rig-1khz's 1.5 x the paper's
    # a key the file leaves out shows the model's default (paper.toml has no z2_gain_max): a joint
    # vector's default is one number, every joint
    assert _row(tables, "cap on the total z2 gain").values[:3] == ("0",) * 3
    assert _row(tables, "input scales").values[0] == "0.5 ×3, 3.2 ×6, 20 ×3"


def test_stated_and_unstated_values_and_the_plant(tables: dict) -> None:
    assert _row(tables, "α_D").paper == "0.2" and "1/α_D = 5 N m" in _row(tables, "α_D").source
    assert _row(tables, "k_β").differs == (True,) * 4  # the paper prints 5 entries for a 4-vector
    unstated = _row(tables, "Ŵ(0)")
    assert unstated.paper == parameters.NOT_STATED and not any(unstated.differs)
    assert _row(tables, "bound on β̂ᵀΩ0").paper == "none"
    assert _row(tables, "bound on β̂ᵀΩ0").differs == (False, False, True, False)  # default's bound of 10
    plant = {p["row"].symbol: p["row"] for p in tables["plant"]}
    assert plant["masses m1, m2, m3 [kg]"].values == ("5.4 / 4.4 / 2",)
    assert plant["torque limit [N m]"].paper == parameters.NOT_STATED
    assert plant["torque limit [N m]"].values == ("300",)


def test_a_key_that_is_not_there_is_named() -> None:
    with pytest.raises(InputError, match=r"no value at .adaptation\.nothing."):
        parameters.lookup({"adaptation": {}}, "adaptation.nothing", "data/paper-values.toml")
    assert parameters.lookup({"a": [{"b": 3}]}, "a.0.b", "here") == 3
