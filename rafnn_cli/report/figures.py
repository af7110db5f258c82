"""The report's figures: numpy arrays → deterministic inline SVG strings (matplotlib object API, no pyplot).

Every function takes plain arrays (what :mod:`rafnn_cli.report.build` extracts from run frames) and
returns the text of one ``<svg>`` element, ready to be placed in HTML: no XML prologue, no
fixed pixel size (``width="100%"`` and a ``viewBox``), ids unique to the figure, coordinates
rounded to 0.1 pt. The same arrays give the same bytes: the SVG hash salt is fixed per figure,
the date metadata is off, text stays text (``svg.fonttype = none``), and nothing reads a clock.

Long signals are reduced by :func:`minmax_decimate` before they are drawn, so that a spike of
one sample is still in the picture. Colours come from :data:`CONTROLLER_COLOURS` everywhere.
No printing, no files: callers decide what to do with the strings.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

CONTROLLER_COLOURS: Mapping[str, str] = {
    "rafnn": "#0072B2",  # blue (Okabe–Ito palette: distinguishable with colour-blindness)
    "nn": "#E69F00",  # orange
    "pid": "#009E73",  # green
}
CONTROLLER_LABELS: Mapping[str, str] = {"rafnn": "RAFNN", "nn": "NN", "pid": "PID"}
REFERENCE_COLOUR = "#222222"
EXTRA_COLOURS = ("#CC79A7", "#D55E00", "#56B4E9", "#8C564B", "#7F7F7F")
"""For lines that are not one of the built-in controllers (gain-set variants, tuned gains)."""
BETA_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7")
"""For the lines of one panel that draws several fields (β̂1..β̂4): one colour each."""
GAIN_SET_COLOURS: Mapping[str, str] = {"default": CONTROLLER_COLOURS["rafnn"], "paper-literal": "#CC79A7"}
CASE_LINESTYLES = ("-", "--", ":", "-.")
DEFAULT_BUCKETS = 400
"""Min–max buckets per drawn line: about one per screen pixel of a third of the page width."""
PANEL_BUCKETS = 250
"""Per line of a joint's panel in the figures drawn per comparator set (two points per bucket,
more than one per pixel of a third of the page); twice as many across the page's width."""
FIGURE_WIDTH = 12.8  # [in] 921.6 pt of viewBox, shown at the page width (~1250 px)
GID_PREFIX = "rafnn-"
"""Ids kept in the SVG: ``rafnn-<figure>-title``, ``-legend``, ``-axes<k>`` (each axes' data
region), so a browser can check that a legend stays off the data."""
ONSET_COLOUR = "#555555"

STYLE: Mapping[RcKeyType, object] = {
    "svg.fonttype": "none",
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "axes.grid": True,
    "grid.color": "#cccccc",
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.1,
    "legend.frameon": False,
    "legend.fontsize": 9.0,
    "path.simplify": True,
    "path.simplify_threshold": 0.1,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
}


def controller_colour(name: str, index: int = 0) -> str:
    """The colour of controller ``name`` (a fixed extra colour for an unknown one)."""
    return CONTROLLER_COLOURS.get(name, EXTRA_COLOURS[index % len(EXTRA_COLOURS)])


def controller_label(name: str) -> str:
    return CONTROLLER_LABELS.get(name, name)


def gain_set_colour(name: str, index: int = 0) -> str:
    return GAIN_SET_COLOURS.get(name, EXTRA_COLOURS[index % len(EXTRA_COLOURS)])


# --------------------------------------------------------------------------------------------- data


def minmax_decimate(time: np.ndarray, values: np.ndarray, buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``2 * buckets`` points of (time, values) that keep every bucket's extremes.

    The samples are cut into ``buckets`` consecutive runs of equal length (the last may be
    shorter); each run keeps its minimum and its maximum sample, in time order (one sample when
    they coincide). Inputs with at most ``2 * buckets`` samples are returned as copies. NaN
    values are ignored when looking for the extremes.
    """
    time = np.asarray(time, dtype=float)
    values = np.asarray(values, dtype=float)
    if time.shape != values.shape or time.ndim != 1:
        raise ValueError(f"time and values must be 1-D of the same length, got {time.shape} and {values.shape}")
    if buckets < 1:
        raise ValueError(f"buckets must be >= 1, got {buckets}")
    count = len(values)
    if count <= 2 * buckets:
        return time.copy(), values.copy()
    size = math.ceil(count / buckets)
    rows = math.ceil(count / size)
    padded_low = np.full(rows * size, np.inf)
    padded_high = np.full(rows * size, -np.inf)
    finite = np.where(np.isnan(values), np.inf, values)
    padded_low[:count] = finite
    padded_high[:count] = np.where(np.isnan(values), -np.inf, values)
    offsets = np.arange(rows) * size
    lows = offsets + np.argmin(padded_low.reshape(rows, size), axis=1)
    highs = offsets + np.argmax(padded_high.reshape(rows, size), axis=1)
    keep = np.unique(np.minimum(np.concatenate([lows, highs]), count - 1))  # sorted: time order
    return time[keep], values[keep]


def crop(time: np.ndarray, window: tuple[float, float] | None) -> slice:
    """The index range of ``time`` inside ``window`` = (start, stop) (all of it for None)."""
    if window is None:
        return slice(0, len(time))
    start = int(np.searchsorted(time, window[0] - 1e-12, side="left"))
    stop = int(np.searchsorted(time, window[1] + 1e-12, side="right"))
    return slice(start, stop)


@dataclass(frozen=True)
class ControllerTrace:
    """One controller's run as the tracking figures draw it; arrays are (samples, joints)."""

    controller: str
    label: str
    time: np.ndarray  # [s]
    reference: np.ndarray  # q_d [rad]
    position: np.ndarray  # q [rad]
    error: np.ndarray  # q_d − q [rad]
    torque: np.ndarray  # applied τ [N m]
    failure_time: float | None = None  # [s] when the run was stopped, None if it completed
    linestyle: str = "-"  # e.g. dashed for a second gain set of the same controller


@dataclass(frozen=True)
class DeadZoneTrace:
    """The dead-zone estimates of one case's RAFNN run against the true dead zone."""

    title: str
    time: np.ndarray  # [s]
    right: np.ndarray  # d̂_r (samples, joints) [N m]
    left: np.ndarray  # d̂_l (samples, joints) [N m]
    true_right: tuple[float, ...]  # d_r per joint [N m]
    true_left: tuple[float, ...]  # d_l per joint [N m]
    bound: float = math.inf  # [N m] |D̂| where the estimates' law rests (1/α_D), drawn when finite


@dataclass(frozen=True)
class SignalTrace:
    """Named internal signals of one run (``signals`` name → (samples,))."""

    title: str
    time: np.ndarray
    signals: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class RatePoint:
    """One run of the sample-rate study."""

    gain_set: str
    rate: float  # [Hz]
    rms_error: float  # [rad]
    peak_torque: float  # [N m]
    failure_time: float | None  # [s], None if the run completed
    total_variation: float = math.nan  # TV(τ) [N m/s]
    convergence_time: float = math.nan  # [s] (NaN: never converged)


# --------------------------------------------------------------------------------------------- SVG


@contextmanager
def _style(figure_id: str) -> Iterator[None]:
    import matplotlib

    rc: dict[RcKeyType, object] = {**STYLE, "svg.hashsalt": f"rafnn-{figure_id}"}
    with matplotlib.rc_context(rc):
        yield


def _new_figure(height: float, width: float = FIGURE_WIDTH):  # -> matplotlib.figure.Figure
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


_NUMBER = re.compile(r"-?\d+\.\d+")
_PATH_DATA = re.compile(r'(\sd=")([^"]*)(")')


def _round_path(match: re.Match[str]) -> str:
    data = _NUMBER.sub(lambda number: f"{float(number.group()):.1f}".removesuffix(".0"), match.group(2))
    return match.group(1) + data + match.group(3)


_ID = re.compile(r'\sid="([^"]*)"')
_REFERENCE = re.compile(r'(?:url\(#|href="#)([^")]+)')


def _drop_unreferenced_ids(text: str) -> str:
    """Remove the ids nothing points at (matplotlib's ``figure_1``, ``axes_1`` … would repeat
    across the figures of one page); the referenced ones are salted per figure, so unique."""
    referenced = set(_REFERENCE.findall(text))
    return _ID.sub(
        lambda match: match.group(0) if match.group(1) in referenced or match.group(1).startswith(GID_PREFIX) else "",
        text,
    )


def svg_text(figure, figure_id: str) -> str:  # figure: matplotlib.figure.Figure
    """The figure as an inline ``<svg>`` element (deterministic; see the module docstring)."""
    from matplotlib.backends.backend_svg import FigureCanvasSVG

    buffer = io.StringIO()
    with _style(figure_id):
        FigureCanvasSVG(figure).print_svg(buffer, metadata={"Date": None, "Creator": None})
    text = buffer.getvalue()
    text = text[text.index("<svg") :]
    text = re.sub(r"<metadata>.*?</metadata>\s*", "", text, count=1, flags=re.S)
    share = min(100.0, 100.0 * figure.get_figwidth() / FIGURE_WIDTH)
    text = re.sub(r'\swidth="[^"]*pt"\sheight="[^"]*pt"', f' width="{share:.0f}%"', text, count=1)
    text = _drop_unreferenced_ids(text)
    text = text.replace("<svg ", f'<svg class="plot" data-figure="{figure_id}" role="img" ', 1)
    text = _PATH_DATA.sub(_round_path, text)
    return text.strip() + "\n"


def _clipped_lines_out_of_layout(figure) -> None:  # figure: matplotlib.figure.Figure
    """Leave the data lines out of the layout's measurements: a line clipped to its axes never
    reaches past them, so the layout is the same; measuring hundreds of points per line at every
    layout step is about a twelfth of a figure's time."""
    for ax in figure.axes:
        for line in ax.lines:
            if line.get_clip_on():
                line.set_in_layout(False)


def render(figure_id: str, draw, *args, **kwargs) -> str:
    """Build a figure with ``draw(figure, *args, **kwargs)`` under the report style → SVG text."""
    with _style(figure_id):
        figure = draw(*args, **kwargs)
        _clipped_lines_out_of_layout(figure)
        return svg_text(figure, figure_id)


# --------------------------------------------------------------------------------------------- plots


def _column_grid(figure, rows: int, columns: int):  # -> 2-D array of matplotlib Axes
    """``figure.subplots(rows, columns, sharex=True)`` as it is drawn here, without sharing: every
    axes gets its x limits set by the caller, so only the hidden tick labels of the upper rows are
    left to do. The same SVG bytes; sharing made each axis measure its siblings' tick labels at
    every layout step (about a tenth of a figure's time)."""
    axes = figure.subplots(rows, columns, squeeze=False)
    for row in axes[:-1]:
        for ax in row:
            ax.tick_params(labelbottom=False)
    return axes


_ROWS = {
    "position": ("q_j [rad]", "position q and desired q_d"),
    "error": ("e_j = q_d − q [rad]", "tracking error"),
    "torque": ("τ_j [N m]", "applied torque τ (after the dead zone)"),
}


def _trace_zorder(trace: ControllerTrace, index: int) -> float:
    """RAFNN above every comparator (never hidden); the others in legend order below it."""
    return 6.0 if trace.controller == "rafnn" else 4.0 - 0.1 * index


def _trace_style(trace: ControllerTrace, index: int) -> dict[str, object]:
    """Colour, style and width of a trace: RAFNN thin on top, the comparators wider beneath it,
    so a comparator's line shows on both sides of RAFNN's where they overlap."""
    rafnn = trace.controller == "rafnn"
    return {
        "color": controller_colour(trace.controller, index),
        "linestyle": trace.linestyle,
        "linewidth": 1.0 if rafnn else 1.7,
        "alpha": 1.0 if rafnn else 0.85,
        "zorder": _trace_zorder(trace, index),
    }


def _onset_lines(ax, markers: Sequence[tuple[float, str]], window: tuple[float, float] | None, handles: dict) -> None:
    """A dotted vertical line per marker inside ``window``; its text goes to the legend (not onto the data)."""
    for when, text in markers:
        if window is None or window[0] <= when <= window[1]:
            line = ax.axvline(when, color=ONSET_COLOUR, linewidth=1.0, linestyle=(0, (1, 1.5)), zorder=2)
            handles.setdefault(text, line)


def _finish(figure, figure_id: str, title: str, handles: Mapping[str, object], columns: int | None = None) -> None:
    """Title, the legend below the axes (never over the data) and the ids of the parts a browser checks."""
    if title:
        figure.suptitle(title, fontsize=11.0, fontweight="bold", gid=f"{GID_PREFIX}{figure_id}-title")
    if handles:
        legend = figure.legend(
            list(handles.values()), list(handles), loc="outside lower center", ncol=columns or len(handles)
        )
        legend.set_gid(f"{GID_PREFIX}{figure_id}-legend")
    for index, ax in enumerate(figure.axes):
        ax.patch.set_gid(f"{GID_PREFIX}{figure_id}-axes{index}")


def _draw_tracking(
    traces: Sequence[ControllerTrace],
    rows: Sequence[str],
    window: tuple[float, float] | None,
    markers: Sequence[tuple[float, str]],
    buckets: int,
    height_per_row: float,
    figure_id: str = "",
    title: str = "",
):
    joints = traces[0].error.shape[1]
    figure = _new_figure(height_per_row * len(rows) + (0.8 if title else 0.5))
    axes = _column_grid(figure, len(rows), joints)
    handles: dict[str, object] = {}
    for column in range(joints):
        for row_index, row in enumerate(rows):
            ax = axes[row_index][column]
            if row == "position":
                first = traces[0]
                part = crop(first.time, window)
                t, y = minmax_decimate(first.time[part], first.reference[part, column], buckets)
                (line,) = ax.plot(t, y, color=REFERENCE_COLOUR, linestyle=(0, (4, 2)), linewidth=1.3, zorder=7)
                handles.setdefault("desired q_d", line)
            for index, trace in enumerate(traces):
                values = {"position": trace.position, "error": trace.error, "torque": trace.torque}[row]
                part = crop(trace.time, window)
                if part.stop - part.start < 1:
                    continue
                t, y = minmax_decimate(trace.time[part], values[part, column], buckets)
                (line,) = ax.plot(t, y, label=trace.label, **_trace_style(trace, index))
                handles.setdefault(trace.label, line)
                if trace.failure_time is not None and (window is None or window[0] <= trace.failure_time <= window[1]):
                    ax.plot([trace.failure_time], [y[-1]], marker="x", color=line.get_color(), markersize=7)
            _onset_lines(ax, markers, window, handles)
            if row == "error":
                ax.axhline(0.0, color="#999999", linewidth=0.5)
            if column == 0:
                ax.set_ylabel(_ROWS[row][0].replace("_j", ""))
            if row_index == 0:
                ax.set_title(f"joint {column + 1}")
            if row_index == len(rows) - 1:
                ax.set_xlabel("time t [s]")
            if window is not None:
                ax.set_xlim(*window)
            else:
                ax.set_xlim(traces[0].time[0], max(trace.time[-1] for trace in traces))
    _finish(figure, figure_id, title, handles)
    return figure


def tracking_figure(
    figure_id: str,
    traces: Sequence[ControllerTrace],
    *,
    rows: Sequence[str] = ("position", "error", "torque"),
    window: tuple[float, float] | None = None,
    markers: Sequence[tuple[float, str]] = (),
    buckets: int = DEFAULT_BUCKETS,
    height_per_row: float = 2.3,
    title: str = "",
) -> str:
    """Rows = quantity (q with q_d, e, τ), columns = joints, every controller on shared axes.

    ``window`` (start, stop) [s] zooms in; ``markers`` are (time, label) vertical lines (e.g.
    the disturbance onset), named in the legend. A diverged run ends with an ×. RAFNN is drawn
    above the comparators.
    """
    if not traces:
        raise ValueError("tracking_figure needs at least one trace")
    return render(figure_id, _draw_tracking, traces, rows, window, markers, buckets, height_per_row, figure_id, title)


def _steady_limit(arrays: Sequence[np.ndarray], margin: float = 1.15) -> float:
    """``margin`` × the largest finite |value| of ``arrays`` (1 when there is none)."""
    peaks = [float(np.nanmax(np.abs(a))) for a in arrays if a.size and np.isfinite(a).any()]
    peaks = [p for p in peaks if math.isfinite(p)]
    return margin * max(peaks) if peaks and max(peaks) > 0 else 1.0


def _range_limits(arrays: Sequence[np.ndarray], margin: float = 0.08) -> tuple[float, float]:
    """The finite range of ``arrays`` padded by ``margin`` of its span on each side."""
    finite = [a[np.isfinite(a)] for a in arrays]
    finite = [a for a in finite if a.size]
    if not finite:
        return -1.0, 1.0
    low, high = min(float(a.min()) for a in finite), max(float(a.max()) for a in finite)
    pad = margin * (high - low or max(abs(high), 1.0))
    return low - pad, high + pad


def error_norm(error: np.ndarray) -> np.ndarray:
    """‖e‖ per sample of (samples, joints) errors [rad]."""
    return np.sqrt(np.sum(np.square(error), axis=1))


def _draw_paper(
    traces: Sequence[ControllerTrace],
    title: str,
    markers: Sequence[tuple[float, str]],
    steady_start: float,
    torque_window: tuple[float, float],
    buckets: int,
    figure_id: str,
):
    joints = traces[0].error.shape[1]
    figure = _new_figure(8.4)
    grid = figure.add_gridspec(3, joints, height_ratios=(1.15, 1.0, 1.0))
    norm_ax = figure.add_subplot(grid[0, :])
    error_axes = [figure.add_subplot(grid[1, j]) for j in range(joints)]
    torque_axes = [figure.add_subplot(grid[2, j]) for j in range(joints)]
    handles: dict[str, object] = {}
    end = max(trace.time[-1] for trace in traces)
    start = traces[0].time[0]
    steady = [crop(trace.time, (steady_start, math.inf)) for trace in traces]
    for index, trace in enumerate(traces):
        style = _trace_style(trace, index)
        t, y = minmax_decimate(trace.time, error_norm(trace.error), buckets * 2)  # a panel of full width
        positive = np.where(y > 0, y, np.nan)  # log scale: an exact zero is not drawn
        (line,) = norm_ax.plot(t, positive, label=trace.label, **style)
        handles.setdefault(trace.label, line)
        if trace.failure_time is not None:
            norm_ax.plot([trace.failure_time], [y[-1]], marker="x", color=line.get_color(), markersize=7)
    norm_ax.set_yscale("log")
    floors = [
        np.percentile(error_norm(trace.error[part]), 1.0)
        for trace, part in zip(traces, steady, strict=True)
        if part.stop - part.start > 0
    ]
    floors = [f for f in floors if f > 0 and math.isfinite(f)]
    if floors:  # the log axis from a little below the steady error's floor (a zero crossing is no news)
        norm_ax.set_ylim(bottom=0.5 * min(floors))
    norm_ax.set_xlim(start, end)
    norm_ax.set_ylabel("‖e‖ [rad] (log)")
    norm_ax.set_xlabel("time t [s]")
    norm_ax.set_title("tracking-error norm ‖e‖ = ‖q_d − q‖, whole run (log scale)")
    _onset_lines(norm_ax, markers, None, handles)
    shown = [crop(trace.time, torque_window) for trace in traces]
    for column in range(joints):
        ax = error_axes[column]
        for index, trace in enumerate(traces):
            t, y = minmax_decimate(trace.time, trace.error[:, column], buckets)
            ax.plot(t, y, **_trace_style(trace, index))
        ax.axhline(0.0, color="#999999", linewidth=0.5)
        _onset_lines(ax, markers, None, handles)
        limit = _steady_limit([trace.error[part, column] for trace, part in zip(traces, steady, strict=True)])
        ax.set_ylim(-limit, limit)
        ax.set_xlim(start, end)
        ax.set_title(
            f"joint {column + 1}: error e_{column + 1}, scale of t ≥ {steady_start:g} s"
            if joints <= 3
            else f"e_{column + 1}"
        )
        ax.set_xlabel("time t [s]")
        ax = torque_axes[column]
        for index, trace in enumerate(traces):
            part = shown[index]
            if part.stop - part.start < 1:
                continue
            t, y = minmax_decimate(trace.time[part], trace.torque[part, column], buckets)
            ax.plot(t, y, **_trace_style(trace, index))
        _onset_lines(ax, markers, torque_window, handles)
        ax.set_ylim(*_range_limits([trace.torque[part, column] for trace, part in zip(traces, shown, strict=True)]))
        ax.set_xlim(*torque_window)
        ax.set_title(
            f"joint {column + 1}: applied τ_{column + 1}, {torque_window[0]:.3g}–{torque_window[1]:.3g} s"
            if joints <= 3
            else f"τ_{column + 1}, {torque_window[0]:.3g}–{torque_window[1]:.3g} s"
        )
        ax.set_xlabel("time t [s]")
        if column == 0:
            error_axes[0].set_ylabel("e_j = q_d − q [rad]")
            torque_axes[0].set_ylabel("τ_j [N m] (steady state)")
    _finish(figure, figure_id, title, handles)
    return figure


def paper_figure(
    figure_id: str,
    traces: Sequence[ControllerTrace],
    *,
    title: str,
    markers: Sequence[tuple[float, str]] = (),
    steady_start: float = 1.0,
    torque_window: tuple[float, float] | None = None,
    buckets: int = PANEL_BUCKETS,
) -> str:
    """One of the paper's tracking figures as a reader can judge it, for a few controllers.

    Rows: ‖e‖ over the whole run on a log scale (one panel); each joint's error e_j, its axis
    scaled to t ≥ ``steady_start`` (the start-up leaves the axes: it has its own figure); each
    joint's applied torque over ``torque_window`` (default: the last second), scaled to it, where
    chattering shows. RAFNN is drawn above the others; ``markers`` (the disturbance onset) are
    dotted lines named in the legend, which sits above the axes.
    """
    if not traces:
        raise ValueError("paper_figure needs at least one trace")
    end = max(trace.time[-1] for trace in traces)
    window = torque_window if torque_window is not None else (max(traces[0].time[0], end - 1.0), end)
    return render(figure_id, _draw_paper, traces, title, markers, steady_start, window, buckets, figure_id)


def tracking_figure_png(
    figure_id: str,
    traces: Sequence[ControllerTrace],
    *,
    rows: Sequence[str] = ("position", "error", "torque"),
    buckets: int = DEFAULT_BUCKETS,
    height_per_row: float = 2.3,
    dpi: int = 110,
) -> bytes:
    """:func:`tracking_figure` as PNG bytes (the same drawing and style)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not traces:
        raise ValueError("tracking_figure_png needs at least one trace")
    with _style(figure_id):
        figure = _draw_tracking(traces, rows, None, (), buckets, height_per_row)
        _clipped_lines_out_of_layout(figure)
        buffer = io.BytesIO()
        figure.set_dpi(dpi)
        FigureCanvasAgg(figure).print_png(buffer, metadata={"Software": None})
    return buffer.getvalue()


def _draw_deadzone(traces: Sequence[DeadZoneTrace], buckets: int, figure_id: str = "", title: str = ""):
    joints = traces[0].right.shape[1]
    figure = _new_figure(1.9 * len(traces) + (0.9 if title else 0.5))
    axes = _column_grid(figure, len(traces), joints)
    colour = CONTROLLER_COLOURS["rafnn"]
    handles: dict[str, object] = {}
    for row, trace in enumerate(traces):
        for column in range(joints):
            ax = axes[row][column]
            for values, truth, style, name in (
                (trace.right[:, column], trace.true_right[column], "-", "right"),
                (trace.left[:, column], trace.true_left[column], "--", "left"),
            ):
                t, y = minmax_decimate(trace.time, values, buckets)
                (estimate,) = ax.plot(t, y, color=colour, linestyle=style)
                (true,) = ax.plot(
                    [trace.time[0], trace.time[-1]],
                    [truth, truth],
                    color=REFERENCE_COLOUR,
                    linestyle=style,
                    linewidth=1.0,
                )
                handles.setdefault(f"RAFNN estimate d̂_{name[0]} ({name})", estimate)
                handles.setdefault(f"true d_{name[0]} ({name})", true)
            if math.isfinite(trace.bound):
                for sign in (1.0, -1.0):
                    (rest,) = ax.plot(
                        [trace.time[0], trace.time[-1]],
                        [sign * trace.bound, sign * trace.bound],
                        color="#CC79A7",
                        linestyle="-.",
                        linewidth=1.0,
                    )
                handles.setdefault(f"±1/α_D = ±{trace.bound:g} N m (where law (51) rests)", rest)
            if column == 0:
                ax.set_ylabel(f"{trace.title}\nd [N m]")
            if row == 0:
                ax.set_title(f"joint {column + 1}")
            if row == len(traces) - 1:
                ax.set_xlabel("time t [s]")
            low = min(trace.true_left[column], float(np.nanmin(trace.left[:, column])))
            high = max(trace.true_right[column], float(np.nanmax(trace.right[:, column])))
            pad = 0.12 * (high - low or 1.0)
            ax.set_ylim(low - pad, high + pad)
            ax.set_xlim(trace.time[0], trace.time[-1])
    _finish(figure, figure_id, title, handles, columns=3)
    return figure


def deadzone_figure(
    figure_id: str, traces: Sequence[DeadZoneTrace], *, buckets: int = DEFAULT_BUCKETS, title: str = ""
) -> str:
    """Rows = runs, columns = joints: d̂_r, d̂_l over time against the true d_r, d_l (and ±1/α_D,
    where the estimates' law rests, when the trace has it); each row on its own time axis."""
    if not traces:
        raise ValueError("deadzone_figure needs at least one trace")
    return render(figure_id, _draw_deadzone, traces, buckets, figure_id, title)


@dataclass(frozen=True)
class ProofTrace:
    """What the stability argument is about along one RAFNN run (see ``report/proof.py``)."""

    time: np.ndarray  # [s]
    signals: Mapping[str, np.ndarray]  # /adaptation field → (samples,)
    lyapunov: np.ndarray  # V1 per sample
    share_time: np.ndarray  # [s] bin centres
    share_rising: np.ndarray  # share of each bin where dV1/dt > 0
    rising_fraction: float  # over the whole run


def _draw_proof(
    trace: ProofTrace, panels: Sequence[tuple[Sequence[str], str]], title: str, buckets: int, figure_id: str
):
    figure = _new_figure(7.6)
    columns = max(2, -(-len(panels) // 2))  # the panels in two rows, V1 and its rising share below
    grid = figure.add_gridspec(3, columns)
    colour = CONTROLLER_COLOURS["rafnn"]
    start, end = float(trace.time[0]), float(trace.time[-1])
    for index, (fields, label) in enumerate(panels):
        ax = figure.add_subplot(grid[index // columns, index % columns])
        drawn = [(name, trace.signals[name]) for name in fields if name in trace.signals]
        for line, (name, values) in enumerate(drawn):
            t, y = minmax_decimate(trace.time, values, buckets)
            # one field: the controller's colour; several (beta_1..beta_4): one colour each, β̂ and the index
            many = len(fields) > 1
            ax.plot(
                t,
                y,
                color=BETA_COLOURS[line % len(BETA_COLOURS)] if many else colour,
                label=f"β̂{name.rsplit('_', 1)[-1]}" if many else None,
            )
        if len(drawn) == 1:
            values = drawn[0][1]
            finite = values[np.isfinite(values)]
            if finite.size and np.ptp(finite) <= 1e-9 * max(1.0, abs(float(finite[0]))):
                ax.annotate("constant", (0.5, 0.5), xycoords="axes fraction", ha="center", color="#555555")
        if len(drawn) > 1:
            ax.legend(fontsize="small", ncols=2)
        ax.set_title(label)
        ax.set_xlim(start, end)
        lower = index + columns >= len(panels)  # no panel below this one
        ax.tick_params(labelbottom=lower)
        if lower:
            ax.set_xlabel("time t [s]")
    ax = figure.add_subplot(grid[2, : columns - 2])
    t, y = minmax_decimate(trace.time, trace.lyapunov, buckets * 2)
    ax.plot(t, np.where(y > 0, y, np.nan), color=colour)
    ax.set_yscale("log")
    ax.set_xlim(start, end)
    ax.set_title("V1 = ½ z1ᵀz1 + ½ z2ᵀ M(q) z2 (true M of the plant), log scale")
    ax.set_xlabel("time t [s]")
    ax = figure.add_subplot(grid[2, columns - 2 :])
    ax.step(trace.share_time, trace.share_rising, where="mid", color="#D55E00")
    ax.set_ylim(0.0, 1.0)
    ax.set_xlim(start, end)
    ax.set_title(f"share of time dV1/dt > 0 (all: {trace.rising_fraction:.0%})")
    ax.set_xlabel("time t [s]")
    _finish(figure, figure_id, title, {})
    return figure


def proof_figure(
    figure_id: str,
    trace: ProofTrace,
    panels: Sequence[tuple[Sequence[str], str]],
    *,
    title: str,
    buckets: int = DEFAULT_BUCKETS,
) -> str:
    """The adaptation signals in two rows (``panels``: the fields of each, what they are; a panel
    of several fields draws one line each, labelled by the field's index), V1 on a log scale and the share
    of each stretch of time in which V1 rises: one RAFNN run."""
    return render(figure_id, _draw_proof, trace, panels, title, buckets, figure_id)


def _draw_signals(traces: Sequence[SignalTrace], panels: Sequence[tuple[str, str]], buckets: int, log_scale: set[str]):
    figure = _new_figure(2.6)
    axes = figure.subplots(1, len(panels), squeeze=False)[0]
    colour = CONTROLLER_COLOURS["rafnn"]
    for ax, (name, label) in zip(axes, panels, strict=True):
        for index, trace in enumerate(traces):
            if name not in trace.signals:
                continue
            t, y = minmax_decimate(trace.time, trace.signals[name], buckets)
            ax.plot(t, y, color=colour, linestyle=CASE_LINESTYLES[index % len(CASE_LINESTYLES)], label=trace.title)
        if name in log_scale:
            ax.set_yscale("log")
        ax.set_title(label)
        ax.set_xlabel("time t [s]")
        ax.set_xlim(traces[0].time[0], traces[0].time[-1])
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside upper center", ncol=max(1, len(labels)))
    return figure


def signals_figure(
    figure_id: str,
    traces: Sequence[SignalTrace],
    panels: Sequence[tuple[str, str]],
    *,
    log_scale: Sequence[str] = (),
    buckets: int = DEFAULT_BUCKETS,
) -> str:
    """One panel per signal (``panels``: (name, title with unit)), one line style per trace."""
    if not traces or not panels:
        raise ValueError("signals_figure needs traces and panels")
    return render(figure_id, _draw_signals, traces, panels, buckets, set(log_scale))


RATE_PANELS = (
    ("rms_error", "RMS tracking error ‖e‖ [rad]"),
    ("peak_torque", "peak desired torque |τ_d| [N m]"),
    ("total_variation", "torque total variation TV(τ) [N m/s]"),
    ("convergence_time", "convergence time t_conv [s] (none: never)"),
)


def _draw_rates(points: Sequence[RatePoint], duration: float, figure_id: str = "", title: str = ""):
    figure = _new_figure(6.4)
    axes = figure.subplots(2, 2, squeeze=False).ravel()
    gain_sets = list(dict.fromkeys(point.gain_set for point in points))
    finite = sorted({p.rate / 1000 for p in points if math.isfinite(p.rate)}) or [1.0]
    continuous_at = 2.0 * finite[-1]  # the continuous time model, drawn right of the fastest rate
    handles: dict[str, object] = {}

    def position(rate: float) -> float:
        return continuous_at if math.isinf(rate) else rate / 1000

    for index, gain_set in enumerate(gain_sets):
        mine = sorted((p for p in points if p.gain_set == gain_set), key=lambda p: p.rate)
        colour = gain_set_colour(gain_set, index)
        for ax, (attribute, _) in zip(axes, RATE_PANELS, strict=True):
            rates = np.array([position(p.rate) for p in mine])
            values = np.array([getattr(p, attribute) for p in mine], dtype=float)
            (line,) = ax.plot(rates, values, color=colour, marker="o", label=f"RAFNN {gain_set}")
            handles.setdefault(f"RAFNN {gain_set}", line)
            for point, value in zip(mine, values, strict=True):
                if point.failure_time is not None and math.isfinite(value):
                    (cross,) = ax.plot(
                        [position(point.rate)],
                        [value],
                        marker="X",
                        markersize=10,
                        color="#CC3311",
                        zorder=6,
                        linestyle="none",
                    )
                    handles.setdefault("diverged (time in the table)", cross)
    for ax, (attribute, label) in zip(axes, RATE_PANELS, strict=True):
        ax.set_xscale("log")
        positive = [getattr(p, attribute) for p in points if math.isfinite(getattr(p, attribute))]
        if attribute != "convergence_time" and positive and min(positive) > 0:
            ax.set_yscale("log")
        ticks = finite + ([continuous_at] if any(math.isinf(p.rate) for p in points) else [])
        ax.set_xticks(ticks, labels=[f"{t:g}" for t in finite] + (["cont."] if len(ticks) > len(finite) else []))
        ax.minorticks_off()
        ax.set_xlabel("controller sample rate [kHz]")
        ax.set_title(label)
    _finish(figure, figure_id, title, handles)
    return figure


def rate_study_figure(figure_id: str, points: Sequence[RatePoint], duration: float, *, title: str = "") -> str:
    """RMS error, peak desired torque, torque variation and convergence time against the sample
    rate (continuous time right of the fastest), one line per gain set; × = diverged."""
    if not points:
        raise ValueError("rate_study_figure needs points")
    return render(figure_id, _draw_rates, points, duration, figure_id, title)


@dataclass(frozen=True)
class SweepPoint:
    """One run of the comparator-stiffness sweep: a controller at a factor (RAFNN: its own, 1×) on a case."""

    controller: str
    factor: float
    case: str
    values: tuple[float, ...]  # one per panel (NaN: never converged, or the run stopped)
    stopped: bool = False  # the run did not complete


def _draw_sweep(
    points: Sequence[SweepPoint],
    panels: Sequence[str],
    never_at: float,
    figure_id: str = "",
    title: str = "",
):
    figure = _new_figure(3.6)
    axes = figure.subplots(1, len(panels), squeeze=False)[0]
    cases = list(dict.fromkeys(point.case for point in points))
    factors = sorted({p.factor for p in points if p.controller != "rafnn"})
    handles: dict[str, object] = {}
    for ax, (index, label) in zip(axes, enumerate(panels), strict=True):
        convergence = index == 0
        for case_index, case in enumerate(cases):
            style = CASE_LINESTYLES[case_index % len(CASE_LINESTYLES)]
            for controller in ("nn", "pid"):
                mine = sorted(
                    (p for p in points if (p.controller, p.case) == (controller, case)), key=lambda p: p.factor
                )
                if not mine:
                    continue
                x = np.array([p.factor for p in mine])
                y = np.array([p.values[index] for p in mine], dtype=float)
                if convergence:  # never: drawn on the top edge, hollow
                    never = np.isnan(y) & ~np.array([p.stopped for p in mine])
                    y = np.where(never, never_at, y)
                name = f"{controller_label(controller)}, {case}"
                (line,) = ax.plot(x, y, color=controller_colour(controller), linestyle=style, marker="o", markersize=3)
                handles.setdefault(name, line)
                if convergence and never.any():
                    ax.plot(
                        x[never], y[never], linestyle="none", marker="o", markersize=6, markerfacecolor="white",
                        color=controller_colour(controller), zorder=5,
                    )  # fmt: skip
                    if "never converges (top edge)" not in handles:
                        (proxy,) = ax.plot(
                            [], [], linestyle="none", marker="o", markersize=6, markerfacecolor="white", color="#555555"
                        )
                        handles["never converges (top edge)"] = proxy
            for point in (p for p in points if (p.controller, p.case) == ("rafnn", case)):
                value = point.values[index]
                if convergence and math.isnan(value):
                    value = never_at
                (star,) = ax.plot(
                    [point.factor], [value], linestyle="none", marker="*", markersize=13,
                    color=controller_colour("rafnn"), markeredgecolor="white", zorder=7,
                )  # fmt: skip
                handles.setdefault("RAFNN (its own linear part: 1×)", star)
        ax.set_xscale("log")
        ax.set_xticks(factors, labels=[f"{f:g}" for f in factors])
        ax.minorticks_off()
        ax.set_xlabel("stiffness k × RAFNN's linear part")
        values = [p.values[index] for p in points if math.isfinite(p.values[index])]
        if not convergence and values and min(values) > 0:
            ax.set_yscale("log")
        if convergence:
            ax.set_ylim(0.0, never_at * 1.04)
            ticks = [t for t in ax.get_yticks() if 0 <= t < never_at * 0.9]
            ax.set_yticks([*ticks, never_at], labels=[f"{t:g}" for t in ticks] + ["never"])
        ax.set_title(label)
    _finish(figure, figure_id, title, handles, columns=4)
    return figure


def sweep_figure(
    figure_id: str, points: Sequence[SweepPoint], panels: Sequence[str], never_at: float, *, title: str = ""
) -> str:
    """Each panel's metric against the stiffness factor k (log x): NN and PID per case, RAFNN a
    star at 1×; a convergence time of "never" on the panel's top edge (``never_at``, the run's end)."""
    if not points or not panels:
        raise ValueError("sweep_figure needs points and panels")
    return render(figure_id, _draw_sweep, points, panels, never_at, figure_id, title)


def _draw_history(numbers: np.ndarray, values: np.ndarray, minimise: bool, objective: str):
    figure = _new_figure(3.2, width=FIGURE_WIDTH * 0.5)
    ax = figure.subplots()
    ax.plot(numbers, values, linestyle="none", marker="o", markersize=3, color="#7F7F7F", label="trial")
    best = np.minimum.accumulate(values) if minimise else np.maximum.accumulate(values)
    ax.plot(numbers, best, color=CONTROLLER_COLOURS["rafnn"], drawstyle="steps-post", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(objective)
    finite = values[np.isfinite(values)]
    if finite.size and finite.min() > 0 and finite.max() > 10 * finite.min():
        ax.set_yscale("log")  # objectives spanning decades: the best-so-far line stays readable
    ax.set_title("optimisation history")
    ax.legend(loc="best")
    return figure


def history_figure(figure_id: str, numbers: np.ndarray, values: np.ndarray, *, minimise: bool, objective: str) -> str:
    """Objective value per trial and the best so far."""
    return render(figure_id, _draw_history, numbers, values, minimise, objective)


def pareto_mask(values: np.ndarray, minimise: Sequence[bool]) -> np.ndarray:
    """Rows of ``values`` (trials × objectives) that no other row dominates."""
    signed = np.where(np.asarray(minimise), values, -values)
    count = len(signed)
    mask = np.ones(count, dtype=bool)
    for i in range(count):
        dominated = np.all(signed <= signed[i], axis=1) & np.any(signed < signed[i], axis=1)
        mask[i] = not dominated.any()
    return mask


def _draw_pareto(values: np.ndarray, names: Sequence[str], minimise: Sequence[bool]):
    figure = _new_figure(3.2, width=FIGURE_WIDTH * 0.5)
    ax = figure.subplots()
    front = pareto_mask(values, minimise)
    ax.plot(
        values[~front, 0], values[~front, 1], linestyle="none", marker="o", markersize=3, color="#AAAAAA", label="trial"
    )
    order = np.argsort(values[front, 0])
    ax.plot(
        values[front, 0][order],
        values[front, 1][order],
        marker="o",
        markersize=4,
        color=CONTROLLER_COLOURS["rafnn"],
        label="Pareto front",
    )
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_title("objectives of every trial")
    ax.legend(loc="best")
    return figure


def pareto_figure(figure_id: str, values: np.ndarray, names: Sequence[str], minimise: Sequence[bool]) -> str:
    """The first two objectives of every trial, the non-dominated ones joined."""
    return render(figure_id, _draw_pareto, values, names, minimise)


def _draw_importance(names: Sequence[str], scores: Sequence[float]):
    figure = _new_figure(0.35 * len(names) + 0.9, width=FIGURE_WIDTH * 0.5)
    ax = figure.subplots()
    order = np.argsort(scores)
    ax.barh([names[i] for i in order], [scores[i] for i in order], color=CONTROLLER_COLOURS["rafnn"])
    ax.set_xlabel("|Spearman rank correlation| with the objective")
    ax.set_xlim(0, 1)
    ax.set_title("parameter influence (cheap proxy)")
    return figure


def importance_figure(figure_id: str, names: Sequence[str], scores: Sequence[float]) -> str:
    """Horizontal bars of one score per parameter."""
    return render(figure_id, _draw_importance, names, scores)
