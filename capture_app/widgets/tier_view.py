"""The tiers ``words`` (top row) and ``phones`` (bottom row) of the segmentation editor.

Boundaries in the visible span are movable lines with a generous grab area (a preview while
dragging, one edit on release); labels sit in the middle of their intervals, all drawn by
one item (a pyqtgraph ``TextItem`` each cost a few milliseconds to make: the first drawing
of a session made dozens); boundaries the aligner was not sure of are red; the selected
interval is shaded. Only what is visible is built, and only up to :data:`MAX_EDITABLE`
boundaries (zoom in to edit more); zoomed out further, a tier shows where its labelled
intervals are.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFontMetricsF, QPen
from PySide6.QtWidgets import QGraphicsRectItem

from capture_app.widgets.spectrogram_view import SelectViewBox

ROWS = {"words": (1.0, 2.0), "phones": (0.0, 1.0)}
"""Each tier's row, in the plot's y units."""
GRAB_PX = 7
"""Half-width in pixels of the area where a boundary can be grabbed."""
MAX_EDITABLE = 600
"""Most boundaries made draggable at once (zoomed out further they are drawn only)."""
PEN = pg.mkPen("#1f4fbf", width=2)
DOUBT_PEN = pg.mkPen("#d62728", width=3)
HOVER_PEN = pg.mkPen("#ff8c00", width=4)


class BoundaryLine(pg.InfiniteLine):
    """A draggable boundary of one tier, easier to grab than a thin line."""

    def __init__(self, tier: str, index: int, time: float, bounds, doubtful: bool):
        lo, hi = ROWS[tier]
        super().__init__(pos=time, angle=90, movable=True, bounds=bounds,
                         pen=DOUBT_PEN if doubtful else PEN, hoverPen=HOVER_PEN,
                         span=(lo / 2.0, hi / 2.0))
        self.tier, self.index, self.doubtful = tier, index, doubtful
        self.setZValue(20)

    def place(self, tier: str, index: int, time: float, bounds, doubtful: bool) -> None:
        """Make this (pooled) line boundary `index` of `tier` at `time`."""
        self.tier, self.index = tier, index
        self.blockSignals(True)   # placed, not moved by the user
        try:
            if doubtful != self.doubtful:
                self.doubtful = doubtful
                self.setPen(DOUBT_PEN if doubtful else PEN)
            lo, hi = ROWS[tier]
            if self.span != (lo / 2.0, hi / 2.0):
                self.setSpan(lo / 2.0, hi / 2.0)
            self.setBounds((None, None))   # the old bounds must not clamp the new place
            self.setValue(time)
            self.setBounds(bounds)
        finally:
            self.blockSignals(False)
        self.show()

    def _computeBoundingRect(self):
        # pyqtgraph widens the grab area by the size of the line's markers: lend it ours
        saved = self._maxMarkerSize
        self._maxMarkerSize = max(saved, GRAB_PX)
        try:
            return super()._computeBoundingRect()
        finally:
            self._maxMarkerSize = saved


class TierLabel:
    """One interval's label as the tiers draw it: `text` centred on data ``(x, y)``."""

    __slots__ = ("text", "x", "y")

    def __init__(self, text: str, x: float, y: float):
        self.text, self.x, self.y = text, float(x), float(y)

    def pos(self) -> QPointF:
        return QPointF(self.x, self.y)

    def setPos(self, x: float, y: float) -> None:
        self.x, self.y = float(x), float(y)


class TierLabels(pg.GraphicsObject):
    """The labels of both tiers, painted by one item at a fixed size on the screen."""

    def __init__(self):
        super().__init__()
        self.labels: list[TierLabel] = []
        self._widths: dict[str, float] = {}
        self._metrics: QFontMetricsF | None = None

    def set_labels(self, labels: list[TierLabel]) -> None:
        self.labels = labels
        self.update()

    def viewTransformChanged(self) -> None:
        super().viewTransformChanged()
        self.prepareGeometryChange()

    def boundingRect(self) -> QRectF:
        rect = self.viewRect()
        return QRectF(rect) if rect is not None else QRectF()

    def paint(self, painter, option, widget=None) -> None:
        if not self.labels:
            return
        font = painter.font()
        if self._metrics is None or self._metrics.height() != QFontMetricsF(font).height():
            self._metrics, self._widths = QFontMetricsF(font), {}
        height = self._metrics.height()
        transform = painter.transform()
        painter.save()
        painter.resetTransform()
        painter.setPen(QColor("#000000"))
        for label in self.labels:
            w = self._widths.get(label.text)
            if w is None:
                w = self._widths[label.text] = self._metrics.horizontalAdvance(label.text)
            at = transform.map(QPointF(label.x, label.y))
            painter.drawText(QRectF(at.x() - w / 2, at.y() - height / 2, w + 1, height),
                             int(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop),
                             label.text)
        painter.restore()


class TierPlot(pg.PlotItem):
    """Both tiers of a segmentation on one time axis.

    Signals
    -------
    boundaryMoving(tier, index, time) : a boundary is being dragged (preview).
    boundaryMoved(tier, index, time) : a boundary was dropped.
    intervalClicked(tier, index, time) : a left click in an interval.
    intervalDoubleClicked(tier, index) : a double click in an interval (edit its label).
    """

    boundaryMoving = Signal(str, int, float)
    boundaryMoved = Signal(str, int, float)
    intervalClicked = Signal(str, int, float)
    intervalDoubleClicked = Signal(str, int)

    def __init__(self, **kwargs):
        super().__init__(viewBox=SelectViewBox(), **kwargs)
        self.setYRange(0, 2, padding=0)
        self.vb.setLimits(yMin=0, yMax=2)
        self.vb.enableAutoRange(y=False)
        self.getAxis("left").setWidth(56)
        self.getAxis("left").setTicks([[(1.5, "words"), (0.5, "phones")]])
        self.setLabel("bottom", "time (s)")
        self.showGrid(x=False, y=False)
        sep = pg.InfiniteLine(pos=1.0, angle=0, pen=pg.mkPen("#808080", width=1))
        self.addItem(sep, ignoreBounds=True)
        self.segmentation = None
        self.doubt_level = 0.5
        self.selected: tuple[str, int] | None = None
        self._line_pool: list[BoundaryLine] = []
        self._labels = TierLabels()
        self._labels.setZValue(25)
        self.vb.addItem(self._labels, ignoreBounds=True)
        self._dense = pg.PlotCurveItem(connect="pairs", pen=pg.mkPen("#1f4fbf"))
        self.vb.addItem(self._dense, ignoreBounds=True)
        self._bars = None   # labelled intervals, where too dense to draw their boundaries
        self._shade = QGraphicsRectItem()
        self._shade.setBrush(QBrush(QColor(255, 220, 120, 140)))
        self._shade.setPen(QPen(Qt.PenStyle.NoPen))
        self._shade.setZValue(-5)
        self._shade.hide()
        self.addItem(self._shade, ignoreBounds=True)
        self._span = (0.0, 1.0)
        self.lines: dict[tuple[str, int], BoundaryLine] = {}
        self.texts: dict[tuple[str, int], TierLabel] = {}
        self.redraws = 0     # whole redraws so far (for the benchmark and tests)
        self.vb.sigClicked.connect(self._clicked)
        self.vb.sigDoubleClicked.connect(self._double_clicked)

    # -- model -------------------------------------------------------------------------------
    def set_segmentation(self, segmentation, doubt_level: float, *, redraw: bool = True) -> None:
        """Show `segmentation` (drawn now, or with `redraw` False at the next :meth:`redraw`:
        no line or label is editable till then)."""
        self.segmentation = segmentation
        self.doubt_level = float(doubt_level)
        if self.selected is not None:
            tier, i = self.selected
            if i >= len(segmentation.labels(tier)):
                self.selected = None
        if redraw:
            self.redraw(*self._span)
        else:
            self.lines, self.texts = {}, {}

    def prepare(self, lines: int, step: int) -> bool:
        """Make up to `step` more of the pooled boundary lines, towards `lines` of them (the
        first drawing of a session then makes few); False when there are that many."""
        for _ in range(step):
            if len(self._line_pool) >= lines:
                return False
            self._line(len(self._line_pool)).hide()
        return True

    def tier_at(self, y: float) -> str:
        return "words" if y >= 1.0 else "phones"

    def select(self, tier: str | None, index: int | None = None) -> None:
        self.selected = None if tier is None else (tier, int(index))
        self._draw_shade()

    # -- drawing -----------------------------------------------------------------------------
    def _line(self, n: int) -> BoundaryLine:
        """The `n`-th line of the pool (made once; redraws move and show them)."""
        while len(self._line_pool) <= n:
            line = BoundaryLine("phones", 0, 0.0, (None, None), False)
            line.sigPositionChanged.connect(self._moving)
            line.sigPositionChangeFinished.connect(self._moved)
            self.vb.addItem(line, ignoreBounds=True)
            self._line_pool.append(line)
        return self._line_pool[n]

    def redraw(self, t0: float, t1: float) -> None:
        """Show the boundaries and labels between `t0` and `t1` s."""
        self._span = (t0, t1)
        self.redraws += 1
        self.lines = {}
        self.texts = {}
        n_lines = 0
        seg = self.segmentation
        xs, ys = [], []
        bars_x0, bars_w, bars_y0 = [], [], []
        if seg is not None:
            width_px = max(self.vb.width(), 100.0)
            px_s = (t1 - t0) / width_px if t1 > t0 else 1.0
            conf = seg.confidence()
            for tier in ("words", "phones"):
                times = seg.boundaries(tier)
                labels = seg.labels(tier)
                lo, hi = ROWS[tier]
                first = max(int(np.searchsorted(times, t0, side="right")) - 1, 0)
                last = min(int(np.searchsorted(times, t1, side="left")), len(times) - 1)
                inner = np.arange(max(first, 1), min(last, len(times) - 2) + 1)
                if len(inner) <= MAX_EDITABLE:
                    for k in inner:
                        doubtful = tier == "phones" and bool(conf[k] < self.doubt_level)
                        line = self._line(n_lines)
                        n_lines += 1
                        line.place(tier, int(k), float(times[k]),
                                   (times[k - 1] + 1e-4, times[k + 1] - 1e-4), doubtful)
                        self.lines[(tier, int(k))] = line
                elif len(inner) < width_px / 3:
                    xs.append(np.repeat(times[inner], 2))
                    ys.append(np.tile([lo, hi], len(inner)))
                else:   # too dense to draw apart: where the labelled intervals are
                    spans = np.arange(first, min(last, len(labels) - 1) + 1)
                    spans = spans[np.array([bool(labels[i]) for i in spans], bool)]
                    bars_x0.append(times[spans])
                    bars_w.append(times[spans + 1] - times[spans])
                    bars_y0.append(np.full(len(spans), lo + 0.2))
                for i in range(first, min(last, len(labels) - 1) + 1):
                    a, b = float(times[i]), float(times[i + 1])
                    if not labels[i] or (b - a) / px_s < 6:
                        continue
                    self.texts[(tier, i)] = TierLabel(labels[i], (max(a, t0) + min(b, t1)) / 2,
                                                      (lo + hi) / 2)
        for line in self._line_pool[n_lines:]:
            line.hide()
        self._labels.set_labels(list(self.texts.values()))
        if xs:
            self._dense.setData(np.concatenate(xs), np.concatenate(ys))
            self._dense.show()
        else:
            self._dense.hide()
        if self._bars is not None:
            self.vb.removeItem(self._bars)
            self._bars = None
        if bars_x0:
            self._bars = pg.BarGraphItem(x0=np.concatenate(bars_x0), width=np.concatenate(bars_w),
                                         y0=np.concatenate(bars_y0), height=0.6,
                                         brush=pg.mkBrush("#b9c8ec"), pen=pg.mkPen(None))
            self.vb.addItem(self._bars, ignoreBounds=True)
        self._draw_shade()

    def boundary_moved(self, segmentation, tier: str, index: int) -> bool:
        """Show `segmentation`, which differs from the one shown only by where boundary
        `index` of `tier` is: that line, its neighbours' bounds and the two labels beside it
        are moved, nothing else is drawn. False (nothing done) when more would change (the
        boundary was not editable here, a label appears or goes): redraw then."""
        t0, t1 = self._span
        line = self.lines.get((tier, index))
        if line is None or self.segmentation is None:
            return False
        times = segmentation.boundaries(tier)
        labels = segmentation.labels(tier)
        if len(times) != len(self.segmentation.boundaries(tier)):
            return False
        px_s = (t1 - t0) / max(self.vb.width(), 100.0) if t1 > t0 else 1.0
        lo, hi = ROWS[tier]
        places = []
        for i in (index - 1, index):
            if not 0 <= i < len(labels):
                continue
            a, b = float(times[i]), float(times[i + 1])
            shown = bool(labels[i]) and (b - a) / px_s >= 6 and b > t0 and a < t1
            if shown != ((tier, i) in self.texts):
                return False
            if shown:
                places.append((self.texts[(tier, i)], (max(a, t0) + min(b, t1)) / 2))
        self.segmentation = segmentation
        conf = segmentation.confidence()
        for k in (index - 1, index, index + 1):
            other = self.lines.get((tier, k))
            if other is not None:
                doubtful = tier == "phones" and bool(conf[k] < self.doubt_level)
                other.place(tier, k, float(times[k]), (times[k - 1] + 1e-4, times[k + 1] - 1e-4),
                            doubtful)
        for text, x in places:
            text.setPos(x, (lo + hi) / 2)
        if places:
            self._labels.update()
        self._draw_shade()
        return True

    def _draw_shade(self) -> None:
        if self.selected is None or self.segmentation is None:
            self._shade.hide()
            return
        tier, i = self.selected
        times = self.segmentation.boundaries(tier)
        if i >= len(times) - 1:
            self._shade.hide()
            return
        lo, hi = ROWS[tier]
        self._shade.setRect(QRectF(float(times[i]), lo, float(times[i + 1] - times[i]), hi - lo))
        self._shade.show()

    # -- mouse -------------------------------------------------------------------------------
    def _moving(self, line: BoundaryLine) -> None:
        self.boundaryMoving.emit(line.tier, line.index, float(line.value()))

    def _moved(self, line: BoundaryLine) -> None:
        self.boundaryMoved.emit(line.tier, line.index, float(line.value()))

    def _clicked(self, x: float, y: float) -> None:
        if self.segmentation is None:
            return
        tier = self.tier_at(y)
        self.intervalClicked.emit(tier, self.segmentation.index_at(tier, x), x)

    def _double_clicked(self, x: float, y: float) -> None:
        if self.segmentation is None:
            return
        tier = self.tier_at(y)
        self.intervalDoubleClicked.emit(tier, self.segmentation.index_at(tier, x))

    def interval_rect(self, tier: str, index: int) -> QRectF:
        """Scene rectangle of interval `index` of `tier` (where to edit its label)."""
        times = self.segmentation.boundaries(tier)
        lo, hi = ROWS[tier]
        a = max(float(times[index]), self._span[0])
        b = min(float(times[index + 1]), self._span[1])
        return self.vb.mapViewToScene(QRectF(a, lo, max(b - a, 1e-6), hi - lo)).boundingRect()
