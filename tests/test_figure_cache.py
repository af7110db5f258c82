"""Figures kept by the hash of what they draw: a report of the same runs redraws nothing, and a
changed or damaged figure is never shown."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli.report import figure_cache, figures
from rafnn_cli.report.build import FigureQueue
from tests.cli_helpers import invoke
from tests.report_helpers import write_quick_pipeline


def _trace(error: float = 0.0) -> figures.ControllerTrace:
    time = np.linspace(0.0, 1.0, 50)
    values = np.column_stack([np.sin(time)] * 3)
    return figures.ControllerTrace(
        controller="rafnn",
        label="RAFNN",
        time=time,
        reference=values,
        position=values,
        error=values + error,
        torque=values,
    )


def test_the_key_is_the_drawn_content_not_the_objects() -> None:
    first = figure_cache.figure_key("tracking_figure", ("fig6", [_trace()]), {"window": None})
    assert figure_cache.figure_key("tracking_figure", ("fig6", [_trace()]), {"window": None}) == first  # equal copies
    changed = _trace()
    changed.error[17, 2] += 1e-12  # one sample of one joint
    assert figure_cache.figure_key("tracking_figure", ("fig6", [changed]), {"window": None}) != first
    assert figure_cache.figure_key("tracking_figure", ("fig8", [_trace()]), {"window": None}) != first
    assert figure_cache.figure_key("tracking_figure", ("fig6", [_trace()]), {"window": (0.0, 1.0)}) != first


def test_a_kept_figure_is_used_only_when_it_verifies(tmp_path: Path) -> None:
    key = figure_cache.figure_key("tracking_figure", ("fig6", [_trace()]), {})
    figure_cache.write_figure(tmp_path, key, "<svg>one</svg>\n")
    assert figure_cache.read_figure(tmp_path, key) == "<svg>one</svg>\n"
    path = figure_cache.cache_file(tmp_path, key)
    document = json.loads(path.read_text())
    path.write_text(json.dumps({**document, "svg": "<svg>two</svg>\n"}))  # edited, sha256 left as it was
    assert figure_cache.read_figure(tmp_path, key) is None
    other = figure_cache.figure_key("tracking_figure", ("fig9", [_trace()]), {})
    figure_cache.cache_file(tmp_path, other).write_text(json.dumps(document))  # another figure's file
    assert figure_cache.read_figure(tmp_path, other) is None
    path.write_text("{not json")
    assert figure_cache.read_figure(tmp_path, key) is None


def test_the_queue_draws_only_what_is_not_kept(tmp_path: Path) -> None:
    queue = FigureQueue(cache=tmp_path)
    page = queue.add("tracking_figure", "fig6", [_trace()]) + queue.add("tracking_figure", "fig8", [_trace(0.5)])
    first = queue.fill(page)
    assert queue.drawn == 2 and first.count("<svg") == 2
    again = FigureQueue(cache=tmp_path)
    page = again.add("tracking_figure", "fig6", [_trace()]) + again.add("tracking_figure", "fig8", [_trace(0.25)])
    second = again.fill(page)
    assert again.drawn == 1  # fig8 draws another error: drawn again
    assert second.split("</svg>")[0] == first.split("</svg>")[0]
    assert second != first


def test_the_same_figure_added_twice_is_drawn_once(tmp_path: Path) -> None:
    """The report hands out a section's figures when its runs are measured, then builds the page,
    which adds them again: one drawing, one placeholder, the figure in both places."""
    for cache in (None, tmp_path):  # None: --force (nothing read or kept)
        queue = FigureQueue(cache=cache)
        early = queue.add("tracking_figure", "fig6", [_trace()])
        page = queue.add("tracking_figure", "fig6", [_trace()]) + queue.add("tracking_figure", "fig8", [_trace(0.5)])
        assert page.startswith(early)
        filled = queue.fill(early + page)
        assert queue.drawn == 2 and len(queue.pending) == 2
        first, again, other = filled.split("</svg>")[:3]
        assert first == again.lstrip() and other != first


@pytest.fixture(scope="module")
def twice(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    folder = tmp_path_factory.mktemp("kept")
    pipeline = write_quick_pipeline(folder)
    out = folder / "out"
    result = invoke("report", "--pipeline", pipeline, "--out", out)
    assert result.exit_code == 0, result.stderr
    return {"folder": folder, "pipeline": pipeline, "out": out, "first": (out / "index.html").read_bytes()}


def _without_timestamp(page: bytes) -> list[bytes]:
    return [line for line in page.splitlines() if b'class="timestamp"' not in line]


def _forbid_drawing(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("a kept figure was drawn again")

    for name in ("tracking_figure", "deadzone_figure", "signals_figure", "rate_study_figure"):
        monkeypatch.setattr(figures, name, refuse)


def test_a_report_of_the_same_runs_draws_no_figure(twice: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    _forbid_drawing(monkeypatch)
    result = invoke("report", "--pipeline", twice["pipeline"], "--out", twice["out"], "--jobs", "1")
    assert result.exit_code == 0, result.stderr
    assert _without_timestamp((twice["out"] / "index.html").read_bytes()) == _without_timestamp(twice["first"])


def test_a_damaged_kept_figure_is_drawn_again(twice: dict) -> None:
    kept = sorted((twice["folder"] / "runs" / "figures").glob("*.json"))
    assert kept
    document = json.loads(kept[0].read_text())
    kept[0].write_text(json.dumps({**document, "svg": document["svg"].replace("<svg", "<svg data-x", 1)}))
    result = invoke("report", "--pipeline", twice["pipeline"], "--out", twice["out"], "--jobs", "1")
    assert result.exit_code == 0, result.stderr
    assert _without_timestamp((twice["out"] / "index.html").read_bytes()) == _without_timestamp(twice["first"])
    assert json.loads(kept[0].read_text()) == document  # rewritten as drawn
