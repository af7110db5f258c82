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
def shared_axes(monkeypatch: pytest.MonkeyPatch):
    """Draw with ``figure.subplots(..., sharex=True)``, the plain way the grids were drawn before."""

    def draw(function, *args, **kwargs) -> str:
        with monkeypatch.context() as patch:
            patch.setattr(
                figures,
                "_column_grid",
                lambda figure, rows, columns: figure.subplots(rows, columns, sharex=True, squeeze=False),
            )
            return function(*args, **kwargs)

    return draw


def test_tracking_figures_are_the_same_bytes_as_with_shared_axes(shared_axes) -> None:
    traces = [_trace("rafnn", 0.1), _trace("pid", 0.2), _trace("nn", 0.3, duration=1.5)]
    markers = [(1.0, "d_e starts (1 s)")]
    for kwargs in ({}, {"rows": ("error", "torque"), "window": (0.5, 1.2), "height_per_row": 2.1}):
        fast = figures.tracking_figure("t", traces, markers=markers, **kwargs)
        assert fast == shared_axes(figures.tracking_figure, "t", traces, markers=markers, **kwargs)


def test_the_deadzone_figure_is_the_same_bytes_as_with_shared_axes(shared_axes) -> None:
    traces = [_deadzone("simulation", 10.0), _deadzone("payload", 6.0)]  # different durations: one time axis
    assert figures.deadzone_figure("dz", traces) == shared_axes(figures.deadzone_figure, "dz", traces)
