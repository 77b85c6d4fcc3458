"""The report's figures, drawn with matplotlib (the optional extra ``handpin[plot]``) on the Agg canvas.

Each :data:`SECTIONS` entry draws one figure of a :class:`~handpin.report.series.ReportSeries`:
the joint angles per digit over their Table 1 limits, the markers measured per frame, the
marker residuals, the per-stage times and latency, and the right camera's delay.
:func:`section_pngs` renders each as its own PNG (for the HTML page), :func:`report_png` all of
them as one tall PNG. matplotlib is imported only here and only when drawing, without pyplot's
global state; its absence is an :class:`~handpin.exceptions.InputError` naming the extra.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from handpin.exceptions import InputError
from handpin.report.series import ReportSeries
from handpin.types import FloatArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure, SubFigure
    from matplotlib.gridspec import GridSpec

WIDTH_IN = 12.0  # [in] every figure's width
DPI = 100  # [px / in]
# Marker colours as drawn (DESIGN.md's marker colours; white and yellow darkened to show on white).
MARKER_COLORS = {
    "wrist": "0.45",
    "thumb": "tab:blue",
    "index": "tab:red",
    "middle": "tab:green",
    "ring": "c",
    "little": "goldenrod",
}
STATE_STYLE = {  # state -> (legend label, colour)
    "seen": ("seen: in both cameras' images", "tab:green"),
    "one": ("one: in one camera's image", "tab:orange"),
    "predicted": ("predicted: one camera's centroid filled in", "gold"),
    "unknown": ("measured (no marker_state in the record)", "tab:blue"),
    "none": ("not measured", "0.85"),
}
NONE_TEXT = "none in this file"
# Fixed margins of every figure [in]: above (title and legend), below (time axis), left (axis label), right.
TOP_IN, BOTTOM_IN, LEFT_IN, RIGHT_IN = 0.45, 0.5, 0.9, 0.2
TITLE_IN, SECTION_TITLE_IN = 0.5, 0.35  # [in] the one-image report's heading, and each section's


@dataclass(frozen=True)
class Section:
    """One figure of the report: its name (the HTML id), title, height and drawing function."""

    name: str
    title: Callable[[ReportSeries], str]
    height_in: float
    draw: Callable[[Figure | SubFigure, ReportSeries], None]


def require_matplotlib() -> Any:
    """The matplotlib module (imported here, lazily), or an InputError naming the extra that brings it."""
    try:
        import matplotlib
        import matplotlib.figure  # noqa: F401  (the Figure class the sections draw on)
    except ImportError as exc:
        raise InputError(
            f"drawing the report needs the optional package matplotlib ({exc}): pip install 'handpin[plot]'"
        ) from None
    return matplotlib


def _new_figure(height_in: float) -> Figure:
    """A figure on its own Agg canvas (no pyplot, no global backend)."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(WIDTH_IN, height_in), dpi=DPI)
    FigureCanvasAgg(figure)
    return figure


def _png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})  # no URL in the file
    return buffer.getvalue()


def section_pngs(series: ReportSeries) -> list[tuple[Section, bytes]]:
    """Each section drawn as its own PNG image, in order."""
    images = []
    for section in SECTIONS:
        figure = _new_figure(section.height_in)
        section.draw(figure, series)
        images.append((section, _png(figure)))
    return images


def report_png(series: ReportSeries, title: str) -> bytes:
    """Every section in one tall PNG, each under its title, with ``title`` at the top."""
    heights = [TITLE_IN, *(SECTION_TITLE_IN + s.height_in for s in SECTIONS)]
    figure = _new_figure(sum(heights))
    head, *parts = figure.subfigures(len(heights), 1, squeeze=False, height_ratios=heights)[:, 0].tolist()
    head.suptitle(title, fontsize="x-large", y=0.5, va="center")
    for section, part in zip(SECTIONS, parts, strict=True):
        ratios = [SECTION_TITLE_IN, section.height_in]
        strip, body = part.subfigures(2, 1, squeeze=False, height_ratios=ratios)[:, 0].tolist()
        strip.suptitle(section.title(series), fontsize="large", y=0.5, va="center")
        section.draw(body, series)
    return _png(figure)


def _grid(figure: Figure | SubFigure, rows: int, cols: int, gap_in: float) -> GridSpec:
    """A grid of ``rows`` x ``cols`` panels with fixed margins [in] and ``gap_in`` between rows.

    No layout engine: it costs seconds on a grid of 27 panels. Above the panels is room for a
    legend (or the joints' names), below them for the time axis.
    """
    height = figure.bbox.height / figure.dpi
    width = figure.bbox.width / figure.dpi
    rows_in = (height - TOP_IN - BOTTOM_IN - gap_in * (rows - 1)) / rows
    return figure.add_gridspec(
        rows,
        cols,
        left=LEFT_IN / width,
        right=1 - RIGHT_IN / width,
        top=1 - TOP_IN / height,
        bottom=BOTTOM_IN / height,
        hspace=gap_in / rows_in,
        wspace=0.3,
    )


def _time_axes(figure: Figure | SubFigure, series: ReportSeries, rows: int) -> list[Axes]:
    """A column of axes sharing the time axis, labelled at the bottom."""
    axes: list[Axes] = list(_grid(figure, rows, 1, 0.45).subplots(sharex=True, squeeze=False)[:, 0])
    for ax in axes:
        _time_style(ax, series)
    axes[-1].set_xlabel("t [s]")
    return axes


def _time_style(ax: Axes, series: ReportSeries) -> None:
    """The file's time span on the x axis, and a light grid."""
    finite = series.t[np.isfinite(series.t)]
    if finite.size and finite.max() > finite.min():
        ax.set_xlim(finite.min(), finite.max())
    ax.grid(True, alpha=0.3)


def _say_none(ax: Axes, text: str = NONE_TEXT, y: float = 0.5) -> None:
    ax.text(0.5, y, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def _legend(ax: Axes, ncols: int) -> None:
    """The axes' legend in one row above them (so it hides no data)."""
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=ncols, fontsize="small", frameon=False)


def _has_values(values: FloatArray) -> bool:
    return bool(np.isfinite(values).any())


def _draw_joints(figure: Figure | SubFigure, series: ReportSeries) -> None:
    """A row of small panels per digit (the arm first), one per joint, its Table 1 range shaded."""
    groups = series.joint_groups
    grid = _grid(figure, len(groups), max(len(joints) for _, joints in groups), 0.35)
    first: Axes | None = None
    lowest = {col: row for row, (_, joints) in enumerate(groups) for col in range(len(joints))}
    for row, (group, joints) in enumerate(groups):
        for col, joint in enumerate(joints):
            ax = figure.add_subplot(grid[row, col], sharex=first)
            first = first or ax
            _time_style(ax, series)
            _draw_joint(ax, series, joint)
            if col == 0:
                ax.set_ylabel(f"{group}\n[deg]", fontsize="small")
            if lowest[col] == row:  # the time axis labelled under the lowest panel of each column
                ax.set_xlabel("t [s]", fontsize="small")
            else:
                ax.tick_params(labelbottom=False)


def _draw_joint(ax: Axes, series: ReportSeries, joint: str) -> None:
    j = series.joint_names.index(joint)
    values, lower, upper = series.q_deg[:, j], series.lower_deg[j], series.upper_deg[j]
    # The name as text, not a title: a title is placed clear of the tick labels, which measures every tick.
    ax.text(0.5, 1.02, joint, transform=ax.transAxes, ha="center", va="bottom", fontsize="small")
    ax.tick_params(labelsize="x-small")
    if np.isfinite(lower) and np.isfinite(upper):
        ax.axhspan(lower, upper, color="tab:blue", alpha=0.12, lw=0)
        margin = 0.08 * (upper - lower)
        finite = values[np.isfinite(values)]
        low = min(lower, finite.min()) if finite.size else lower
        high = max(upper, finite.max()) if finite.size else upper
        ax.set_ylim(low - margin, high + margin)
    for t in series.registration_t:
        ax.axvline(t, color="0.3", lw=0.8, ls=":")
    ax.plot(series.t, values, color="k", lw=0.9)
    if not _has_values(values):
        _say_none(ax, "not registered")


def _draw_markers(figure: Figure | SubFigure, series: ReportSeries) -> None:
    (ax,) = _time_axes(figure, series, 1)
    shown = [s for s in STATE_STYLE if s == "none" or np.nansum(series.state_counts[s]) > 0]
    ax.stackplot(
        series.t,
        *(series.state_counts[s] for s in shown),
        labels=[STATE_STYLE[s][0] for s in shown],
        colors=[STATE_STYLE[s][1] for s in shown],
        step="mid",
    )
    ax.set_ylim(0, len(series.marker_names))
    ax.set_ylabel("markers")
    _legend(ax, len(shown))


def _markers_title(series: ReportSeries) -> str:
    title = "Markers per frame, by how each was measured (marker_state; per-camera counts are not recorded)"
    if series.states_missing:
        title += "; records without marker_state: measured or not"
    return title


def _draw_residuals(figure: Figure | SubFigure, series: ReportSeries) -> None:
    (ax,) = _time_axes(figure, series, 1)
    for m, name in enumerate(series.marker_names):
        ax.plot(series.t, series.residual_mm[:, m], color=MARKER_COLORS.get(name, f"C{m}"), lw=1, label=name)
    # log: a marker taken for another (tens of mm) beside the usual fraction of one
    _log_axis_or_none(ax, series.residual_mm, "mm", len(series.marker_names))


def _draw_timing(figure: Figure | SubFigure, series: ReportSeries) -> None:
    stages, totals = _time_axes(figure, series, 2)
    for s, name in enumerate(series.stage_names):
        stages.plot(series.t, series.stage_ms[:, s], lw=1, label=name)
    totals.plot(series.t, series.total_ms, color="k", lw=1, label="total of the stages")
    totals.plot(series.t, series.latency_ms, color="tab:purple", lw=1, label="latency: capture to output")
    # log: a registration's hundreds of ms and a filter's microseconds on one axis
    _log_axis_or_none(stages, series.stage_ms, "ms", 6)
    _log_axis_or_none(totals, np.concatenate([series.total_ms, series.latency_ms]), "ms", 6)


def _log_axis_or_none(ax: Axes, values: FloatArray, unit: str, legend_columns: int) -> None:
    """A log y axis in ``unit`` with the legend when ``values`` has a positive value, else the axis says none."""
    ax.set_ylabel(unit)
    if _has_values(values) and np.nanmax(values) > 0:
        ax.set_yscale("log")
        ax.set_ylabel(f"{unit} (log)")
        _legend(ax, legend_columns)
    else:
        _say_none(ax)


def _draw_delay(figure: Figure | SubFigure, series: ReportSeries) -> None:
    (ax,) = _time_axes(figure, series, 1)
    ax.plot(series.t, series.delay_ms, color="tab:red", lw=1.5, label="estimate (skew_ms)")
    ax.plot(series.t, series.stamp_delay_ms, color="0.4", lw=1, ls="--", label="timestamps: right - left (t_cams)")
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set_ylabel("ms")
    if _has_values(series.delay_ms) or _has_values(series.stamp_delay_ms):
        _legend(ax, 2)
    if not _has_values(series.delay_ms):
        _say_none(ax, "no delay estimate in this file", y=0.75)  # above the timestamps' line at 0


SECTIONS: tuple[Section, ...] = (
    Section(
        "joints",
        lambda s: "Joint angles per digit (shaded: the Table 1 range of each joint; dotted: registration)",
        10.0,
        _draw_joints,
    ),
    Section("markers", _markers_title, 2.8, _draw_markers),
    Section("residual", lambda s: "Marker residual: measured marker to the fitted model's", 2.8, _draw_residuals),
    Section("timing", lambda s: "Time per stage, total and latency", 4.8, _draw_timing),
    Section("delay", lambda s: "The right camera's delay behind the left", 2.6, _draw_delay),
)
