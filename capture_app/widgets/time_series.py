"""Curves, boundary lines and shaded runs over one time axis, painted by one plot item.

A long session's plot holds a dozen curves of thousands of samples, hundreds of phone
boundaries and runs of doubtful frames. As pyqtgraph items (a ``PlotDataItem`` per curve
clipped to the view, a ``LinearRegionItem`` per run) each change of the time range made
every item clip, downsample and repaint itself again (about 35 ms a page turn of the
trajectory plots), and every repaint of the cursor's strip asked each item for its bounds.
:class:`SeriesItem` holds the data as arrays, set once, and paints only what is in the
exposed part of the view, at most about two points per pixel column; cached in device
pixels (``DeviceCoordinateCache``), a cursor moving over it repaints nothing of it and a
page turn paints only the newly exposed part.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QLineF, QRectF
from PySide6.QtGui import QBrush, QPen
from PySide6.QtWidgets import QGraphicsItem


def peak_decimate(y: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """The minimum and maximum of each run of `step` samples of `y` (NaN where a run has
    no finite sample), as a curve of two points per run: its shape (every peak) at a
    `step`-th of the points.

    Parameters
    ----------
    y : (n,) ndarray
    step : int
        Samples per run (the last, shorter run included); 1: `y` as it is.

    Returns
    -------
    index, values : (2 * ceil(n / step),) ndarray
        Sample index (fractional: the middle of the run) and value of each point.

    Examples
    --------
    >>> i, v = peak_decimate(np.array([0.0, 3.0, 1.0, 2.0, np.nan, np.nan]), 2)
    >>> v.tolist()[:4], bool(np.isnan(v[4:]).all())
    ([0.0, 3.0, 1.0, 2.0], True)
    """
    y = np.asarray(y, dtype=float)
    if step <= 1 or y.size == 0:
        return np.arange(y.size, dtype=float), y
    runs = -(-y.size // step)
    padded = np.full(runs * step, np.nan)
    padded[:y.size] = y
    blocks = padded.reshape(runs, step)
    finite = np.isfinite(blocks)
    lo = np.where(finite, blocks, np.inf).min(axis=1)
    hi = np.where(finite, blocks, -np.inf).max(axis=1)
    empty = ~finite.any(axis=1)
    lo[empty] = hi[empty] = np.nan
    middle = np.arange(runs) * step + (step - 1) / 2.0
    return np.repeat(middle, 2), np.column_stack([lo, hi]).ravel()


def tick_levels(axis: pg.AxisItem, lo: float, hi: float,
                size_px: float) -> list[tuple[float, list[float]]]:
    """The ticks `axis` would draw over ``lo..hi`` on `size_px` pixels, ``[(spacing,
    values), ...]`` major level first, each value in one level only: what
    ``AxisItem.tickValues`` gives, without its per-value ``numpy.isclose`` (a few ms a call).
    Give them to the axis with :func:`set_axis_ticks` and to the plots' grids."""
    levels, seen = [], set()
    for spacing, offset in axis.tickSpacing(lo, hi, size_px)[:axis.style["maxTickLevel"] + 1]:
        if spacing <= 0:
            continue
        first = np.ceil((lo - offset) / spacing) * spacing + offset
        values = []
        for k in range(int(np.floor((hi - first) / spacing)) + 1):
            v = first + k * spacing
            key = round(v, 9)
            if key not in seen:
                seen.add(key)
                values.append(float(v))
        levels.append((float(spacing), values))
    return levels


def set_axis_ticks(axis: pg.AxisItem, levels: list[tuple[float, list[float]]],
                   show_values: bool = True) -> None:
    """Give `axis` the tick `levels` of :func:`tick_levels`, labelled as it would label
    them (or only the line, no ticks, without `show_values`)."""
    if not show_values:
        axis.setTicks([[], []])
        return
    axis.setTicks([list(zip(values, axis.tickStrings(values, 1.0, spacing)))
                   for spacing, values in levels])


class SeriesItem(pg.GraphicsObject):
    """Curves sampled at the times `t`, vertical boundary lines and shaded time spans,
    painted for the part in view only.

    The vertical extent of the lines and spans is set with :meth:`set_extent` (the plot's
    y range); none of the content changes the plot's automatic range (add the item with
    ``ignoreBounds=True``).
    """

    #: Most points per pixel column a curve is drawn with (more: decimated to its peaks).
    POINTS_PER_PIXEL = 2

    def __init__(self):
        super().__init__()
        self.t = np.zeros(0)
        self.curves: list[tuple[np.ndarray, QPen]] = []
        self.marks = np.zeros(0)
        self.mark_pen = QPen()
        self.spans = np.zeros((0, 2))
        self.span_brush = QBrush()
        self.extent = (0.0, 1.0)
        self._rect = QRectF()
        self._levels: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._grid_levels: list[tuple[float, list[float]]] = []
        self._grid_pens: list[QPen] = []
        self._grid_alpha = 0.0
        #: Points of each curve the last paint drew, and the time span it painted (for the
        #: tests: only what is in view, only what a translation exposed).
        self.drawn_points: list[int] = []
        self.painted_span = (0.0, 0.0)
        self.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)

    # -- content -------------------------------------------------------------------------------
    def set_curves(self, t: np.ndarray, curves: list[tuple[np.ndarray, QPen]]) -> None:
        """Curves ``(y, pen)``, each ``y`` of the shape of `t` (s, increasing); NaN: a gap."""
        t = np.asarray(t, dtype=float)
        for y, _ in curves:
            if np.shape(y) != t.shape:
                raise ValueError(f"a curve of {np.shape(y)} values for {t.shape} times")
        self.t = t
        self.curves = [(np.asarray(y, dtype=float), QPen(pen)) for y, pen in curves]
        self._levels = {}
        self._changed()

    def set_marks(self, x: np.ndarray, pen: QPen) -> None:
        """Vertical lines at the times `x` (s) across the extent."""
        self.marks = np.unique(np.asarray(x, dtype=float))
        self.mark_pen = QPen(pen)
        self._changed()

    def set_spans(self, spans: np.ndarray, brush: QBrush) -> None:
        """Shaded time spans, ``(n, 2)`` start and end (s), in increasing order."""
        spans = np.asarray(spans, dtype=float).reshape(-1, 2)
        self.spans = spans[np.argsort(spans[:, 0], kind="stable")]
        self.span_brush = QBrush(brush)
        self._changed()

    def set_extent(self, lo: float, hi: float) -> None:
        """The vertical extent of the lines and spans (the plot's y range)."""
        self.extent = (float(lo), float(hi))
        self._changed()

    def set_grid(self, levels: list[tuple[float, list[float]]], alpha: float = 0.2) -> None:
        """Vertical grid lines at the tick `levels` (``[(spacing, values), ...]``, major
        first, see :func:`tick_levels`), as ``PlotItem.showGrid(x=True, alpha=alpha)`` draws
        them. Part of this item, so that a page turn lays out no grid of an axis. Set them
        before a new time range is painted (from ``sigXRangeChanged``): levels of the same
        spacings are painted only where the item is painted again (what a translation
        exposes), new spacings repaint it whole."""
        spacings = [spacing for spacing, _ in levels]
        if spacings != [spacing for spacing, _ in self._grid_levels]:
            self.update()  # (a translation keeps the lines painted where they are)
        self._grid_levels = list(levels)
        if len(self._grid_pens) != 3 or self._grid_alpha != alpha:
            self._grid_alpha = alpha
            color = pg.mkColor(pg.getConfigOption("foreground"))
            self._grid_pens = []
            for level in range(3):
                c = pg.mkColor(color)
                c.setAlpha(int(255 * alpha / (level + 1)))
                self._grid_pens.append(pg.mkPen(c, width=1))

    def _changed(self) -> None:
        xs = [a for a in (self.t, self.marks, self.spans.ravel()) if a.size]
        lo, hi = self.extent
        for y, _ in self.curves:
            finite = y[np.isfinite(y)]
            if finite.size:
                lo, hi = min(lo, float(finite.min())), max(hi, float(finite.max()))
        if xs:
            x0 = min(float(np.min(a)) for a in xs)
            x1 = max(float(np.max(a)) for a in xs)
            rect = QRectF(x0, lo, max(x1 - x0, 1e-9), max(hi - lo, 1e-9))
        else:
            rect = QRectF()
        if rect != self._rect:
            self.prepareGeometryChange()
            self._rect = rect
        self.update()

    def boundingRect(self) -> QRectF:
        return QRectF(self._rect)

    # -- painting ------------------------------------------------------------------------------
    def _decimated(self, k: int, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Curve `k` at `step` samples a run (kept per step: paints at one zoom reuse it)."""
        key = (k, step)
        got = self._levels.get(key)
        if got is None:
            if len(self._levels) > 8 * max(len(self.curves), 1):
                self._levels = {}
            index, values = peak_decimate(self.curves[k][0], step)
            got = self._levels[key] = (index, values)
        return got

    def paint(self, painter, option, widget=None) -> None:
        if self._rect.isNull():
            return
        # what is to be painted: the painter's clip (Qt's item cache clips to what a scroll
        # exposed; its exposedRect is grown by one item unit, here a second each way, and
        # is the whole item when all of it is painted again), in the part in view
        view = QRectF(self._rect)
        if painter.hasClipping():
            view &= painter.clipBoundingRect()
        shown = self.viewRect()
        if shown is not None:
            view &= shown
        if view.isEmpty():
            return
        px = abs(painter.transform().m11()) or 1.0  # device pixels per second
        pad = 2.0 / px
        x0, x1 = view.left() - pad, view.right() + pad
        self.painted_span = (float(view.left()), float(view.right()))
        lo, hi = self.extent
        if self._grid_levels:
            top, bottom = view.top(), view.bottom()
            for (_, values), pen in zip(self._grid_levels, self._grid_pens):
                shown = [x for x in values if x0 <= x <= x1]
                if shown:
                    painter.setPen(pen)
                    painter.drawLines([QLineF(x, top, x, bottom) for x in shown])
        if self.spans.size:
            first = int(np.searchsorted(self.spans[:, 1], x0, side="left"))
            last = int(np.searchsorted(self.spans[:, 0], x1, side="right"))
            painter.setPen(pg.mkPen(None))
            painter.setBrush(self.span_brush)
            for a, b in self.spans[first:last]:
                painter.drawRect(QRectF(a, lo, b - a, hi - lo))
        if self.marks.size:
            shown = self.marks[np.searchsorted(self.marks, x0):np.searchsorted(self.marks, x1)]
            if shown.size:
                painter.setPen(self.mark_pen)
                painter.drawLines([QLineF(x, lo, x, hi) for x in shown.tolist()])
        self.drawn_points = []
        if not self.curves or self.t.size == 0:
            return
        i0 = max(int(np.searchsorted(self.t, x0, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(self.t, x1, side="left")) + 1, self.t.size)
        if i1 - i0 < 2:
            return
        dt = (self.t[-1] - self.t[0]) / max(self.t.size - 1, 1) or 1.0
        per_px = 1.0 / (dt * px)  # samples a pixel column
        step = int(per_px * 2 / self.POINTS_PER_PIXEL) if per_px > self.POINTS_PER_PIXEL else 1
        for k, (y, pen) in enumerate(self.curves):
            if step == 1:
                x, v = self.t[i0:i1], y[i0:i1]
            else:
                index, values = self._decimated(k, step)
                r0, r1 = (i0 // step) * 2, min(-(-i1 // step) * 2, index.size)
                index, v = index[r0:r1], values[r0:r1]
                x = np.interp(index, np.arange(self.t.size), self.t)
            painter.setPen(pen)
            painter.drawPath(pg.arrayToQPath(x, v, connect="finite"))
            self.drawn_points.append(int(x.size))
