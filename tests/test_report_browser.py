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
from tests.report_helpers import write_quick_pipeline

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
