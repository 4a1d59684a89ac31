"""Live preview of the detector: the original image beside one thresholding stage."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF
from PySide6.QtWidgets import QWidget, QVBoxLayout

from capture_app.widgets import image_pane  # noqa: F401  (row-major image axis order)


class PreviewWidget(QWidget):
    """Two linked image boxes: the grey original and a stage, dots drawn on both."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground("#202020")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.graphics)
        self.boxes, self.images, self.dots = [], [], []
        for col, title in enumerate(("original", "stage")):
            self.graphics.addLabel(title, row=0, col=col)
            box = self.graphics.addViewBox(row=1, col=col, lockAspect=True, invertY=True,
                                           enableMenu=False)
            img = pg.ImageItem(axisOrder="row-major")
            box.addItem(img)
            dots = pg.ScatterPlotItem(pxMode=True, symbol="o", size=11,
                                      pen=pg.mkPen("#ffd400", width=1.5), brush=None)
            dots.setZValue(10)
            box.addItem(dots, ignoreBounds=True)
            self.boxes.append(box)
            self.images.append(img)
            self.dots.append(dots)
        self.boxes[1].setXLink(self.boxes[0])
        self.boxes[1].setYLink(self.boxes[0])
        self.titles = [self.graphics.ci.getItem(0, c) for c in range(2)]
        self._shape = None
        self.stage_image: np.ndarray | None = None

    def show(self, original: np.ndarray | None, stage: np.ndarray | None, stage_name: str,
             offset=(0, 0), centroids: np.ndarray | None = None, note: str = "") -> None:
        """Show the full `original` and the ROI `stage` image placed at `offset`."""
        self.stage_image = stage
        for img, data in zip(self.images, (original, stage)):
            if data is None:
                img.clear()
            else:
                img.setImage(data, autoLevels=False, levels=(0, 255))
        if stage is not None:
            h, w = stage.shape[:2]
            self.images[1].setRect(QRectF(offset[0] - 0.5, offset[1] - 0.5, w, h))
        if original is not None:
            h, w = original.shape[:2]
            self.images[0].setRect(QRectF(-0.5, -0.5, w, h))
            if self._shape != (h, w):
                self._shape = (h, w)
                self.boxes[0].autoRange(padding=0)
        c = np.zeros((0, 2)) if centroids is None else centroids
        for dots in self.dots:
            dots.setData(x=c[:, 0], y=c[:, 1])
        self.titles[1].setText(f"{stage_name}  {note}")
