"""The report in both worlds: each world's Figs. 6 and 9 and its verdicts per comparator set,
worlds in metrics.json, and a re-render that reuses every run and changes only the timestamp."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from rafnn_cli.report.build import ReportOptions, build_report
from tests.cli_helpers import invoke
from tests.report_helpers import worlds_pipeline, write_quick_pipeline

WORLDS = ("paper", "rig")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("report-worlds")
    pipeline = write_quick_pipeline(folder, worlds_pipeline(WORLDS))
    out = folder / "out"
    result = invoke("report", "--pipeline", pipeline, "--out", out, "--format", "json")
    assert result.exit_code == 0, result.stderr
    return {
        "pipeline": pipeline,
        "out": out,
        "first": (out / "index.html").read_bytes(),
        "summary": json.loads(result.stdout),
    }


def test_figures_handed_out_early_are_the_pages_own(tmp_path: Path) -> None:
    """A fresh report hands each section's figures to the workers as soon as its runs are
    measured; the page then asks for the very same figures: each is drawn once, none extra."""
    pipeline = write_quick_pipeline(tmp_path, worlds_pipeline(WORLDS))
    said: list[str] = []
    options = ReportOptions(pipeline=str(pipeline), out=tmp_path / "out", jobs=2)
    build_report(options, progress=said.append)
    drawn = (tmp_path / "out" / "index.html").read_text(encoding="utf-8").count('<svg class="plot"')
    assert drawn > 10
    assert f"{drawn} figures, {drawn} drawn, 0 kept" in said


@pytest.mark.slow
def test_each_world_has_its_figures_and_its_verdicts(built: dict) -> None:
    page = built["first"].decode("utf-8")
    for world in WORLDS:
        for comparators in ("linear-part", "tuned"):  # one figure per world and comparator set
            for figure in ("fig6", "fig6-{c}-zoom1", "fig9", "fig9-{c}-zoom2"):
                name = figure.format(c=comparators) if "{c}" in figure else f"{figure}-{comparators}"
                assert f'data-figure="{world}-{name}"' in page, (world, name)
            assert f"{world} against the {comparators} comparators" in page
        assert page.count(f'data-figure="{world}-fig7"') == 1  # one loop diagram per world
    # with worlds, the single set of figures from report.controllers is not drawn
    assert 'data-figure="fig6"' not in page and 'data-figure="fig7-simulation"' not in page
    paper_loop = page[page.index('data-figure="paper-fig7"') :]
    paper_loop = paper_loop[: paper_loop.index("</svg>")]
    assert "continuous (no sampling)" in paper_loop
    assert "ROS34PW2" in paper_loop and "DOPRI5" not in paper_loop  # the integrator the runs used
    assert "d_e = 100 sin(100 t) N m, t ≥ 0.5 s (disturbance)" in paper_loop
    for world in WORLDS:  # the proof's quantities, per world: the figures' run and the long run
        for figure in ("proof-short", "proof-long", "deadzone", "ablation"):
            assert f'data-figure="{world}-{figure}"' in page, (world, figure)
    assert "0–6 s (long run)" in page  # 4 x the pipeline's 1.5 s
    assert "1/α_D = 5 N m" in page
    assert "RAFNN D̂ fixed at the true dead zone (k_D = 0)" in page and "RAFNN α_D = 0.1 (rests at 10 N m)" in page
    assert 'id="parameters"' in page and "rig-1khz" in page
    rig_loop = page[page.index('data-figure="rig-fig7"') :]
    assert "1000 Hz" in rig_loop[: rig_loop.index("</svg>")]
    assert "K_p / (lambda K + 1) = 1 / 1 / 1" in page  # the linear-part PID's gains relative to RAFNN's
    assert len(re.findall(r"<tr><th><a href=\"#world-", page)) == 2 * len(WORLDS)  # summary: world × set
    assert page.count('class="timestamp"') == 1
    metrics = json.loads((built["out"] / "metrics.json").read_text())
    assert [w["name"] for w in metrics["worlds"]] == list(WORLDS)
    for world in metrics["worlds"]:
        assert set(world["verdict"]) == {"linear-part", "tuned"}
        assert all(len(v["claims"]) == 3 for v in world["verdict"].values())
    summary = built["summary"]
    assert {(w["world"], w["comparators"]) for w in summary["worlds"]} == {
        (w, c) for w in WORLDS for c in ("linear-part", "tuned")
    }


def test_a_second_render_reuses_every_world_run_and_is_byte_identical(built: dict) -> None:
    result = invoke("report", "--pipeline", built["pipeline"], "--out", built["out"], "--format", "json")
    assert result.exit_code == 0, result.stderr
    runs = json.loads(result.stdout)["runs"]
    assert any("world" in run for run in runs) and all(run["reused"] for run in runs)
    second = (built["out"] / "index.html").read_bytes()
    strip = lambda page: [line for line in page.splitlines() if b'class="timestamp"' not in line]  # noqa: E731
    assert strip(second) == strip(built["first"])
