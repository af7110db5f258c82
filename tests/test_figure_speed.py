"""The figures' faster drawing paths draw the same pictures: the same SVG bytes as the plain way."""

from __future__ import annotations

import numpy as np
import pytest

from rafnn_cli.report import figures


def _trace(controller: str, offset: float, duration: float = 2.0) -> figures.ControllerTrace:
    time = np.linspace(0.0, duration, int(1000 * duration) + 1)
    reference = np.column_stack([0.5 * np.sin(2 * np.pi * time + j) for j in range(3)])
    position = reference - offset * np.exp(-time)[:, None]
    torque = 100 * np.cos(2 * np.pi * time)[:, None] * np.array([[1.0, 0.02, 3e-4]])
    return figures.ControllerTrace(
        controller, figures.controller_label(controller), time, reference, position, reference - position, torque
    )


def _deadzone(title: str, duration: float) -> figures.DeadZoneTrace:
    time = np.linspace(0.0, duration, int(100 * duration) + 1)
    right = np.column_stack([1.0 - np.exp(-time * (j + 1)) for j in range(3)])
    return figures.DeadZoneTrace(title, time, right, -right, (1.0, 2.0, 3.0), (-1.0, -2.0, -3.0))


@pytest.fixture
def plain(monkeypatch: pytest.MonkeyPatch):
    """Draw the plain way the figures were drawn before: ``figure.subplots(..., sharex=True)`` and
    every line measured by the layout."""

    def draw(function, *args, **kwargs) -> str:
        with monkeypatch.context() as patch:
            patch.setattr(
                figures,
                "_column_grid",
                lambda figure, rows, columns: figure.subplots(rows, columns, sharex=True, squeeze=False),
            )
            patch.setattr(figures, "_clipped_lines_out_of_layout", lambda figure: None)
            return function(*args, **kwargs)

    return draw


def test_tracking_figures_are_the_same_bytes_as_drawn_plainly(plain) -> None:
    traces = [_trace("rafnn", 0.1), _trace("pid", 0.2), _trace("nn", 0.3, duration=1.5)]
    markers = [(1.0, "d_e starts (1 s)")]
    for kwargs in ({}, {"rows": ("error", "torque"), "window": (0.5, 1.2), "height_per_row": 2.1}):
        fast = figures.tracking_figure("t", traces, markers=markers, **kwargs)
        assert fast == plain(figures.tracking_figure, "t", traces, markers=markers, **kwargs)


def test_the_deadzone_figure_is_the_same_bytes_as_drawn_plainly(plain) -> None:
    traces = [_deadzone("simulation", 10.0), _deadzone("payload", 10.0)]  # each row sets its own time axis
    assert figures.deadzone_figure("dz", traces) == plain(figures.deadzone_figure, "dz", traces)


def test_the_other_figures_are_the_same_bytes_as_drawn_plainly(plain) -> None:
    time = np.linspace(0.0, 3.0, 3001)
    signals = [
        figures.SignalTrace(name, time, {"a": np.exp(-time) + k, "b": np.sin(time) + 2}) for k, name in enumerate("xy")
    ]
    points = [figures.RatePoint("default", rate, 1e-3 * rate**-0.5, 50.0, None) for rate in (1e3, 2e3, 5e3)]
    points.append(figures.RatePoint("paper", 1e3, 0.2, 900.0, 0.4))
    numbers, values = np.arange(30), np.abs(np.sin(np.arange(30.0))) + 0.1
    calls = [
        (figures.signals_figure, ("s", signals, [("a", "A"), ("b", "B")]), {"log_scale": ["a"]}),
        (figures.rate_study_figure, ("r", points, 10.0), {}),
        (figures.history_figure, ("h", numbers, values), {"minimise": True, "objective": "rms"}),
        (figures.pareto_figure, ("p", np.column_stack([values, values[::-1]]), ["a", "b"], [True, True]), {}),
        (figures.importance_figure, ("i", ["k_p", "k_d"], [0.3, 0.8]), {}),
    ]
    for function, args, kwargs in calls:
        assert function(*args, **kwargs) == plain(function, *args, **kwargs), function.__name__
