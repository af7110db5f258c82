"""`rafnn report`: decimation, deterministic SVG and page, the pipeline, bad input, atomic writes."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli import _atomic as atomic
from rafnn_cli.errors import InputError
from rafnn_cli.report import build as report
from rafnn_cli.report import figures
from rafnn_cli.report.pipeline import load_pipeline
from tests.cli_helpers import assert_one_line_error, invoke
from tests.report_helpers import QUICK_PIPELINE, write_quick_pipeline

# --------------------------------------------------------------------------------------------- decimation


def test_minmax_decimation_keeps_a_one_sample_spike() -> None:
    time = np.linspace(0.0, 10.0, 100_001)
    values = np.sin(time)
    values[54_321] = 25.0
    values[12_345] = -30.0
    t, y = figures.minmax_decimate(time, values, 200)
    assert len(t) <= 400
    assert y.max() == 25.0 and y.min() == -30.0
    assert t[np.argmax(y)] == time[54_321]


def test_minmax_decimation_keeps_time_order_and_each_bucket_extremes() -> None:
    rng = np.random.default_rng(3)
    time = np.arange(1000, dtype=float)
    values = rng.normal(size=1000)
    t, y = figures.minmax_decimate(time, values, 10)
    assert np.all(np.diff(t) > 0)
    for bucket in range(10):
        part = values[bucket * 100 : (bucket + 1) * 100]
        inside = y[(t >= bucket * 100) & (t < (bucket + 1) * 100)]
        assert set(inside) == {part.min(), part.max()}


def test_minmax_decimation_returns_short_signals_unchanged() -> None:
    time = np.arange(7, dtype=float)
    t, y = figures.minmax_decimate(time, time**2, 4)
    assert np.array_equal(t, time) and np.array_equal(y, time**2)
    with pytest.raises(ValueError):
        figures.minmax_decimate(time, time[:-1], 4)


# --------------------------------------------------------------------------------------------- SVG


def _trace(controller: str, offset: float) -> figures.ControllerTrace:
    time = np.linspace(0.0, 2.0, 2001)
    reference = np.column_stack([0.5 * np.sin(2 * np.pi * time)] * 3)
    position = reference - offset * np.exp(-time)[:, None]
    return figures.ControllerTrace(
        controller,
        figures.controller_label(controller),
        time,
        reference,
        position,
        reference - position,
        100 * np.cos(2 * np.pi * time)[:, None] * np.ones((1, 3)),
    )


def test_svg_render_is_deterministic_inline_and_ids_are_unique() -> None:
    traces = [_trace("rafnn", 0.1), _trace("pid", 0.2)]
    first = figures.tracking_figure("t1", traces)
    second = figures.tracking_figure("t1", traces)
    assert first == second
    assert first.startswith("<svg ") and "<?xml" not in first and "<metadata" not in first
    assert 'data-figure="t1"' in first
    other = figures.tracking_figure("t2", traces, rows=("error",), window=(0.0, 1.0))
    ids = re.findall(r'\sid="([^"]+)"', first) + re.findall(r'\sid="([^"]+)"', other)
    assert len(ids) == len(set(ids)), "ids repeat across figures of one page"
    assert "figure_1" not in first  # matplotlib's unreferenced group ids are dropped


def test_controller_colours_are_one_palette() -> None:
    assert figures.controller_colour("rafnn") == figures.CONTROLLER_COLOURS["rafnn"]
    assert len(set(figures.CONTROLLER_COLOURS.values())) == len(figures.CONTROLLER_COLOURS)
    assert figures.controller_colour("other", 0) not in figures.CONTROLLER_COLOURS.values()


# --------------------------------------------------------------------------------------------- pipeline


def test_the_paper_pipeline_names_figures_and_the_rate_study() -> None:
    pipeline = load_pipeline("paper")
    assert [f.number for f in pipeline.figures] == [6, 8, 9]
    assert [f.case for f in pipeline.figures] == ["simulation", "payload", "disturbance"]
    assert (0.4, 0.8) in pipeline.figures[2].zooms
    assert list(pipeline.gain_sets) == ["rafnn", "nn", "pid"]
    study = pipeline.rate_study
    assert study is not None and study.rates == (1000.0, 2000.0, 5000.0, 10000.0, math.inf)
    assert [g.name for g in study.gain_sets] == ["default", "rig-1khz", "paper-literal", "paper"]
    assert study.case.name == "simulation"


def test_a_case_file_is_not_a_pipeline() -> None:
    with pytest.raises(InputError, match=r"\[report\]"):
        load_pipeline("simulation")


# --------------------------------------------------------------------------------------------- the report


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("report")
    pipeline = write_quick_pipeline(folder)
    out = folder / "out"
    result = invoke("report", "--pipeline", pipeline, "--out", out, "--format", "json")
    assert result.exit_code == 0, result.stderr
    first = (out / "index.html").read_bytes()
    return {"folder": folder, "pipeline": pipeline, "out": out, "first": first, "summary": json.loads(result.stdout)}


def _without_timestamp(page: bytes) -> list[bytes]:
    return [line for line in page.splitlines() if b'class="timestamp"' not in line]


def test_report_writes_a_small_self_contained_page_and_metrics(built: dict) -> None:
    page = (built["out"] / "index.html").read_text(encoding="utf-8")
    assert len(page.encode()) < report.SIZE_LIMIT
    assert sorted(p.name for p in built["out"].iterdir()) == ["index.html", "metrics.json"]
    for figure_id in (
        "fig6",
        "fig6-zoom1",
        "fig9",
        "fig9-zoom1",
        "fig9-zoom2",
        "fig7-simulation",
        "deadzone",
        "adaptation",
        "rates",
    ):
        assert f'data-figure="{figure_id}"' in page, figure_id
    assert not re.search(r'(?:src|href)="(?:https?:)?//', page), "the page must not fetch anything"
    assert "<script" not in page
    assert "Reading of the paper" in page and "Coriolis matrix C" in page
    assert page.count('class="timestamp"') == 1
    metrics = json.loads((built["out"] / "metrics.json").read_text())
    assert metrics["schema"] == "rafnn.metrics/1"
    assert {(r["case"], r["controller"]) for r in metrics["records"]} == {
        (c, k) for c in ("simulation", "disturbance") for k in ("rafnn", "nn", "pid")
    }
    assert len(metrics["rate_study"]) == 6 and len(metrics["claims"]) == 3
    assert [r["rate"] for r in metrics["rate_study"][:3]] == [1000.0, 2000.0, "inf"]  # the continuous row
    assert all("torque_total_variation" in r and "convergence_time" in r for r in metrics["rate_study"])


def test_the_block_diagram_carries_the_case_values(built: dict) -> None:
    page = (built["out"] / "index.html").read_text(encoding="utf-8")
    diagram = page[page.index('data-figure="fig7-disturbance"') :]
    diagram = diagram[: diagram.index("</svg>")]
    for text in (
        "1000 Hz",
        "d_r = 10, d_l = -10 N m",
        "|u| ≤ 300 N m",
        "d_e = 100 sin(100 t) N m, t ≥ 0.5 s",
        "m = 5.4 / 4.4 / 2 kg",
    ):
        assert text in diagram, text


def test_two_renders_differ_only_in_the_timestamp_line(built: dict) -> None:
    # the first drew its figures in forked processes (the default), this one in-process
    shutil.rmtree(built["folder"] / "runs" / "figures")  # drawn again, not read from the cache
    result = invoke("report", "--pipeline", built["pipeline"], "--out", built["out"], "--format", "json", "--jobs", "1")
    assert result.exit_code == 0, result.stderr
    assert all(run["reused"] for run in json.loads(result.stdout)["runs"])
    second = (built["out"] / "index.html").read_bytes()
    assert _without_timestamp(second) == _without_timestamp(built["first"])
    assert len(second.splitlines()) == len(built["first"].splitlines())


def test_a_failure_while_rendering_leaves_the_old_report_intact(built: dict, monkeypatch, tmp_path: Path) -> None:
    out = tmp_path / "report"
    shutil.copytree(built["out"], out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = {"count": 0}
    original = figures.tracking_figure

    def failing(*args, **kwargs):
        calls["count"] += 1
        if calls["count"] == 3:
            raise RuntimeError("rendering failed midway")
        return original(*args, **kwargs)

    monkeypatch.setattr(figures, "tracking_figure", failing)
    shutil.rmtree(built["folder"] / "runs" / "figures")  # kept figures would not be drawn again
    result = invoke("report", "--pipeline", built["pipeline"], "--out", out, "--jobs", "1")  # counted here
    assert result.exit_code != 0 and calls["count"] == 3
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # same files, same bytes, no temp file


def test_writing_is_all_or_nothing(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "index.html").write_text("old")
    real_replace = report.os.replace
    done = []

    def replace_then_fail(source, target):
        if done:
            raise OSError(28, "No space left on device")
        done.append(target)
        return real_replace(source, target)

    monkeypatch.setattr(atomic.os, "replace", replace_then_fail)
    with pytest.raises(InputError, match="cannot write"):
        atomic.write_files(tmp_path, {"metrics.json": b"{}", "index.html": b"new"}, where="--out")
    assert (tmp_path / "index.html").read_text() == "old"
    assert not list(tmp_path.glob(".*.tmp"))


# --------------------------------------------------------------------------------------------- bad input


def test_unknown_case_in_the_pipeline_is_one_line(tmp_path: Path) -> None:
    path = write_quick_pipeline(tmp_path, QUICK_PIPELINE.replace('case = "disturbance"', 'case = "nosuch"'))
    result = invoke("report", "--pipeline", path, "--out", tmp_path / "out")
    assert_one_line_error(result, "quick.toml", "report.figure[1].case", "nosuch")
    assert not (tmp_path / "out").exists()


def test_unknown_gain_set_in_the_pipeline_is_one_line(tmp_path: Path) -> None:
    path = write_quick_pipeline(tmp_path, QUICK_PIPELINE.replace('pid = "default"', 'pid = "fast"'))
    assert_one_line_error(invoke("report", "--pipeline", path), "report.controllers.pid", "fast")
    path = write_quick_pipeline(tmp_path, QUICK_PIPELINE.replace('"paper-literal"]', '"nope"]'))
    assert_one_line_error(invoke("report", "--pipeline", path), "report.rate_study.gain_sets", "nope")


def test_a_zoom_past_the_end_of_its_run_is_one_line(tmp_path: Path) -> None:
    path = write_quick_pipeline(
        tmp_path, QUICK_PIPELINE.replace("[[0.0, 1.0], [0.4, 0.8]]", "[[0.0, 1.0], [1.2, 1.8]]")
    )
    result = invoke("report", "--pipeline", path, "--out", tmp_path / "out")
    assert_one_line_error(result, "quick.toml", "report.figure[1].zooms[1]", "after the end of the 1.5-s run")
    assert not (tmp_path / "out").exists()


def test_unknown_pipeline_missing_study_and_unwritable_out(tmp_path: Path) -> None:
    assert_one_line_error(invoke("report", "--pipeline", "nosuch"), "--pipeline", "nosuch")
    path = write_quick_pipeline(tmp_path)
    assert_one_line_error(invoke("report", "--pipeline", path, "--tuned", tmp_path / "missing"), "--tuned", "missing")
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert_one_line_error(invoke("report", "--pipeline", path, "--out", blocker / "report"), "--out")


# --------------------------------------------------------------------------------------------- tuning study


def _fake_study(folder: Path) -> Path:
    folder.mkdir()
    (folder / "summary.json").write_text(
        json.dumps(
            {
                "controller": "pid",
                "study": "t",
                "objective": "window.rms_error",
                "direction": ["minimize"],
                "best": {"trial": 3, "objective": 0.01},
                "files": {"best_gains": "elsewhere/best.toml"},
            }
        )
    )
    lines = ["number,state,objective,param.proportional_1,param.integral_1"]
    rng = np.random.default_rng(0)
    for number in range(12):
        kp, ki = rng.uniform(500, 3000), rng.uniform(100, 5000)
        lines.append(f"{number},COMPLETE,{1.0 / kp:.6g},{kp:.6g},{ki:.6g}")
    lines.append("12,PRUNED,,1.0,1.0")
    (folder / "trials.csv").write_text("\n".join(lines) + "\n")
    gains = (Path(__file__).parents[1] / "data" / "gains" / "pid" / "default.toml").read_text()
    (folder / "best.toml").write_text(gains.replace("proportional = [2000.0", "proportional = [2500.0"))
    return folder


def test_a_tuning_study_adds_its_section(built: dict, tmp_path: Path) -> None:
    study = _fake_study(tmp_path / "tune")
    out = tmp_path / "out"
    result = invoke("report", "--pipeline", built["pipeline"], "--out", out, "--tuned", study)
    assert result.exit_code == 0, result.stderr
    page = (out / "index.html").read_text(encoding="utf-8")
    assert 'id="tuning"' in page
    assert 'data-figure="tuning-history"' in page and 'data-figure="tuning-importance"' in page
    assert "Default against tuned" in page and "PID tuned (best)" in page
    assert "complete trials read</th><td>12<" in page


def test_gains_replace_the_pipelines_gain_sets(built: dict, tmp_path: Path) -> None:
    """What `rafnn tune` writes is accepted by `report --gains`, as by simulate and compare."""
    from rafnn_cli.config import load_gain_set

    table = dict(load_gain_set("pid").table)
    table["proportional"] = [7000.0, 5000.0, 2000.0]
    lines = [f"{key} = {json.dumps(value)}" for key, value in table.items()]
    gains = tmp_path / "my-pid.toml"
    gains.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    result = invoke("report", "--pipeline", built["pipeline"], "--out", out, "--gains", gains, "--format", "json")
    assert result.exit_code == 0, result.stderr
    runs = {(r["case"], r["controller"]): r for r in json.loads(result.stdout)["runs"]}
    assert {r["gain_set"] for (_, controller), r in runs.items() if controller == "pid"} == {"my-pid"}
    assert {r["gain_set"] for (_, controller), r in runs.items() if controller == "rafnn"} == {"default"}
    assert "--gains" in (out / "index.html").read_text()
    unknown = invoke("report", "--pipeline", built["pipeline"], "--out", tmp_path / "x", "--gains", "nope")
    assert_one_line_error(unknown, "--gains", "unknown gain set 'nope'")
