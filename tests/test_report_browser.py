"""The report in a real browser: headless Chromium over file://, network off.

Every figure must have drawn (non-zero size, plotted paths), the console must stay free of
errors, and nothing but the page itself (file://, data:) may be requested. The full-page
screenshot is kept next to the report (``screenshot.png``) for a human to look at.

Without Chromium the test is skipped with the reason; with ``RAFNN_REQUIRE_SERVICES=1`` (CI)
it fails instead. ``RAFNN_TEST_CHROMIUM`` names the binary.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import pytest

from tests.chromium import FIGURE_CHECK, Browser, find_chromium
from tests.cli_helpers import invoke
from tests.report_helpers import worlds_pipeline, write_quick_pipeline

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def chromium() -> str:
    executable = find_chromium()
    if executable is None:
        reason = "no Chromium found (install it, or set RAFNN_TEST_CHROMIUM)"
        if os.environ.get("RAFNN_REQUIRE_SERVICES") == "1":
            pytest.fail(f"RAFNN_REQUIRE_SERVICES=1: {reason}")
        pytest.skip(reason)
    return executable


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    return struct.unpack(">II", data[16:24])


def test_every_figure_draws_offline_without_console_errors(chromium: str, tmp_path: Path) -> None:
    pipeline = write_quick_pipeline(tmp_path)
    out = tmp_path / "report"
    result = invoke("report", "--pipeline", pipeline, "--out", out)
    assert result.exit_code == 0, result.stderr
    page = out / "index.html"

    with Browser(chromium) as browser:
        visit = browser.visit(page.resolve().as_uri(), FIGURE_CHECK)
    (out / "screenshot.png").write_bytes(visit.screenshot)

    assert visit.console_errors == []
    outside = [url for url in visit.requested + visit.result["resources"] if not url.startswith(("file:", "data:"))]
    assert outside == [], f"the page fetched {outside}"
    shown = visit.result["figures"]
    assert len(shown) >= 10, shown
    for figure in shown:
        assert figure["width"] > 300 and figure["height"] > 100, figure
        assert figure["drawn"] >= 5, figure
    plots = [f for f in shown if f["id"].startswith("fig") and not f["id"].startswith("fig7")]
    assert all(f["paths"] >= 30 for f in plots), plots  # lines of every controller, on every axes
    assert visit.result["width"] <= 1300, "the page is wider than a laptop window"
    width, height = _png_size(visit.screenshot)
    assert width == 1300 and height > 3000
    assert len(visit.screenshot) > 200_000  # not a blank page


LAYOUT_CHECK = """(() => {
  const overlap = (a, b) => a.left < b.right - 0.5 && b.left < a.right - 0.5
    && a.top < b.bottom - 0.5 && b.top < a.bottom - 0.5;
  return [...document.querySelectorAll('figure svg.plot')].map(svg => {
    const id = svg.dataset.figure;
    const title = svg.querySelector(`[id="rafnn-${id}-title"]`);
    const legend = svg.querySelector(`[id="rafnn-${id}-legend"]`);
    const axes = [...svg.querySelectorAll(`[id^="rafnn-${id}-axes"]`)].map(a => a.getBoundingClientRect());
    const box = legend ? legend.getBoundingClientRect() : null;
    const texts = [...svg.querySelectorAll('text')].map(t => t.textContent.trim()).filter(t => t);
    return {
      id, axes: axes.length, title: title ? title.textContent.trim() : '',
      legend: box ? {top: box.top, bottom: box.bottom, left: box.left, right: box.right} : null,
      covered: box ? axes.filter(a => overlap(a, box)).length : 0,
      labels: texts.filter(t => t.includes('[') || t.includes('time')).length,
      caption: (svg.closest('figure').querySelector('figcaption') || {textContent: ''}).textContent.trim(),
    };
  });
})()"""


def test_every_world_figure_is_titled_labelled_and_its_legend_off_the_data(chromium: str, tmp_path: Path) -> None:
    """The report with both worlds: every figure there, with a title, axis labels and a caption,
    and its legend outside every axes' data region (the SVG's ids: rafnn-<figure>-legend, -axes<k>)."""
    pipeline = write_quick_pipeline(tmp_path, worlds_pipeline())
    out = tmp_path / "report"
    result = invoke("report", "--pipeline", pipeline, "--out", out)
    assert result.exit_code == 0, result.stderr
    with Browser(chromium, window=(1400, 900)) as browser:
        visit = browser.visit((out / "index.html").resolve().as_uri(), LAYOUT_CHECK)
    (out / "screenshot-worlds.png").write_bytes(visit.screenshot)
    assert visit.console_errors == []
    shown = {figure["id"]: figure for figure in visit.result}
    expected = [
        f"{world}-{name}"
        for world in ("paper", "rig")
        for name in (
            *(f"fig{n}-{c}" for n in (6, 9) for c in ("linear-part", "tuned")),
            *(f"fig{n}-{c}-zoom1" for n in (6, 9) for c in ("linear-part", "tuned")),
            "proof-short",
            "proof-long",
            "deadzone",
            "ablation",
        )
    ]
    assert [name for name in expected if name not in shown] == []
    for name in expected:
        figure = shown[name]
        assert figure["title"], f"{name}: no title"
        assert figure["caption"], f"{name}: no caption"
        assert figure["axes"] >= 3 and figure["labels"] >= 2, figure
        assert figure["covered"] == 0, f"{name}: the legend covers {figure['covered']} axes"
    for name in expected:
        if "proof" not in name:  # the proof figures need no legend: one run each
            assert shown[name]["legend"] is not None, f"{name}: no legend"
