"""Many short text labels in a plot, drawn by one item.

A pyqtgraph ``TextItem`` per label costs a few milliseconds to make and is hit-tested and
bounded on every repaint; a session's few hundred phone labels made opening the window
take seconds and every repaint of the plots slower. :class:`LabelsItem` holds the labels
as arrays and paints only those in the visible range, skipping any that would overlap the
label drawn before it.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QFontMetricsF


class LabelsItem(pg.GraphicsObject):
    """Text labels at data positions ``(x[i], y)``, each centred on its x, hanging below y
    (the top of the text at y), at a fixed size on the screen.

    Parameters
    ----------
    x : (n,) array_like
        Data x of each label's centre.
    texts : sequence of str
        The labels, in the order of `x`.
    y : float
        Data y of the labels' top edge.
    color : str
        Text colour.
    """

    def __init__(self, x, texts, y: float, color: str = "#000000"):
        super().__init__()
        order = np.argsort(np.asarray(x, dtype=float), kind="stable")
        self.x = np.asarray(x, dtype=float)[order]
        self.texts = tuple(str(t) for t in np.asarray(list(texts), dtype=object)[order])
        self.y = float(y)
        self.color = QColor(color)
        self._metrics: QFontMetricsF | None = None
        self._widths: np.ndarray | None = None
        #: Indices (into the sorted labels) of those the last paint drew.
        self.drawn: list[int] = []

    def _measure(self, font) -> None:
        if self._metrics is None or self._metrics.height() != QFontMetricsF(font).height():
            self._metrics = QFontMetricsF(font)
            self._widths = np.array([self._metrics.horizontalAdvance(t) for t in self.texts])

    def viewTransformChanged(self) -> None:
        super().viewTransformChanged()
        self.prepareGeometryChange()  # the text's extent in data units follows the zoom

    def boundingRect(self) -> QRectF:
        if not self.texts:
            return QRectF()
        px, py = self.pixelWidth() or 0.0, self.pixelHeight() or 0.0
        height = 20.0 * py
        pad = 60.0 * px
        lo, hi = float(self.x[0]) - pad, float(self.x[-1]) + pad
        return QRectF(lo, self.y - height, hi - lo, height)

    def visible(self, lo: float, hi: float) -> np.ndarray:
        """Indices of the labels whose centre lies in ``[lo, hi]``."""
        return np.arange(np.searchsorted(self.x, lo, side="left"),
                         np.searchsorted(self.x, hi, side="right"))

    def paint(self, painter, option, widget=None) -> None:
        if not self.texts:
            return
        self._measure(painter.font())
        rect = self.viewRect() or self.boundingRect()
        pad = 60.0 * (self.pixelWidth() or 0.0)
        shown = self.visible(rect.left() - pad, rect.right() + pad)
        self.drawn = []
        if not shown.size:
            return
        transform = painter.transform()
        painter.save()
        painter.resetTransform()
        painter.setPen(self.color)
        height = self._metrics.height()
        right_of_last = -np.inf
        for i in shown:
            at = transform.map(QPointF(float(self.x[i]), self.y))
            w = float(self._widths[i])
            left = at.x() - w / 2
            if left < right_of_last + 2:  # would overlap the label before it
                continue
            painter.drawText(QRectF(left, at.y(), w + 1, height),
                             int(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop),
                             self.texts[i])
            right_of_last = left + w
            self.drawn.append(int(i))
        painter.restore()
