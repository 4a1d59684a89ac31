"""One camera image with overlays, in a pyqtgraph ViewBox (locked aspect, y down).

Overlays are named layers of 2D points (``(n, 2)`` pixel positions, NaN =
absent) with optional names drawn beside them and optional line segments
(e.g. observed -> reprojected). Points of editable layers can be dragged;
a click on the image emits its pixel position.

Pixel convention: integer coordinates are pixel centres (OpenCV), so the image
item spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QLineF, QPointF, QRectF, Qt
from PySide6.QtGui import QFont, QFontMetricsF, QImage, QPainter, QPen
from PySide6.QtWidgets import QGraphicsObject

pg.setConfigOptions(imageAxisOrder="row-major", antialias=False)


@dataclass(frozen=True)
class LayerStyle:
    """How a layer of points is drawn."""

    symbol: str = "o"
    size: float = 10.0
    color: str = "#ffff00"
    fill: bool = False
    text_color: str | None = None
    line_color: str | None = None
    editable: bool = False
    z: float = 10.0
    anchor: tuple[float, float] = (-0.15, 1.0)


STYLES: dict[str, LayerStyle] = {
    "dots": LayerStyle("o", 11, "#ffd400", z=10),
    "tracks": LayerStyle("+", 15, "#35e035", text_color="#35e035", editable=True, z=30),
    "manual": LayerStyle("+", 15, "#2ad4ff", text_color="#2ad4ff", editable=True, z=31),
    "uncertain": LayerStyle("+", 15, "#ff9a1f", text_color="#ff9a1f", editable=True, z=31),
    "labels": LayerStyle("o", 13, "#ff4dff", text_color="#ff4dff", editable=True, z=40),
    "helmet": LayerStyle("s", 12, "#4d8cff", z=20),
    "reproj": LayerStyle("x", 9, "#ff3030", text_color="#ff8080", line_color="#ff3030", z=25,
                         anchor=(1.1, 0.0)),
}


def to_bgra(image: np.ndarray) -> np.ndarray:
    """A picture as ``(h, w, 4)`` uint8 BGRA (what a ``Format_RGB32`` QImage wraps).

    `image` is ``(h, w)`` grey, ``(h, w, 3)`` RGB or ``(h, w, 4)`` BGRA (returned as is).
    """
    import cv2

    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"a picture must be uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        return image
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGRA)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGRA)
    raise ValueError(f"a picture must be (h, w), (h, w, 3) or (h, w, 4), got {image.shape}")


def bgra_to_gray(bgra: np.ndarray) -> np.ndarray:
    """Grey ``(h, w)`` uint8 of an ``(h, w, 4)`` BGRA picture (or a grey one, returned as is)."""
    import cv2

    return bgra if bgra.ndim == 2 else cv2.cvtColor(bgra, cv2.COLOR_BGRA2GRAY)


class FrameItem(QGraphicsObject):
    """A video frame drawn straight from its decoded BGRA buffer.

    The QImage wraps the numpy buffer (no copy, no conversion; the array is
    kept referenced) and is drawn with one ``drawImage``, unscaled pixels
    mapped onto ``[-0.5, w - 0.5] x [-0.5, h - 0.5]`` by the view's transform
    (nearest-pixel scaling: the view's painter has no smooth-pixmap hint).
    None of pyqtgraph's ImageItem machinery (levels, lookup tables, bounds
    signals) runs per frame.
    """

    def __init__(self):
        super().__init__()
        self._bgra: np.ndarray | None = None
        self._qimage: QImage | None = None
        self._rect = QRectF(-0.5, -0.5, 1, 1)

    @property
    def image(self) -> np.ndarray | None:
        """The shown picture as ``(h, w, 3)`` RGB (a view of the buffer), or None."""
        return None if self._bgra is None else self._bgra[..., 2::-1]

    def set_bgra(self, bgra: np.ndarray) -> None:
        """Show an ``(h, w, 4)`` uint8 BGRA picture (kept by reference)."""
        if bgra.strides[1:] != (4, 1):
            bgra = np.ascontiguousarray(bgra)
        h, w = bgra.shape[:2]
        self._bgra = bgra
        self._qimage = QImage(bgra.data, w, h, bgra.strides[0], QImage.Format.Format_RGB32)
        rect = QRectF(-0.5, -0.5, w, h)
        if rect != self._rect:
            self.prepareGeometryChange()
            self._rect = rect
        self.update()

    def clear(self) -> None:
        if self._bgra is not None:
            self._bgra = self._qimage = None
            self.update()

    def boundingRect(self) -> QRectF:
        return self._rect

    def paint(self, painter, *args) -> None:
        if self._qimage is not None:
            painter.drawImage(self._rect, self._qimage)


@dataclass
class _Layer:
    style: LayerStyle
    uv: np.ndarray                  # (n, 2) finite points
    texts: list[str]                # one per point, "" for none
    targets: np.ndarray | None      # (n, 2) other ends of line segments (NaN: none)
    visible: bool = True


class OverlayItem(pg.GraphicsObject):
    """Every overlay layer of one view, drawn in a single paint.

    Symbols, lines and texts are drawn in device pixels (constant size at
    any zoom), all the points of a layer with one ``drawLines`` call; texts
    are rendered once into small images and blitted. One item per view
    instead of one pyqtgraph item per layer keeps the per-frame repaint cheap.
    """

    #: Symbols and texts are sized in screen pixels, so no data rectangle bounds them;
    #: this one covers any image with room to spare (the item is added with ignoreBounds).
    BOUNDS = QRectF(-1e5, -1e5, 2e5, 2e5)

    def __init__(self):
        super().__init__()
        self.layers: dict[str, _Layer] = {}
        self._sprites: dict[tuple[str, str], QImage] = {}
        self._font = QFont()
        self._font.setPointSizeF(8.5)
        self._metrics = QFontMetricsF(self._font)
        self._pens: dict[tuple[str, float], QPen] = {}

    def set_layer(self, name: str, style: LayerStyle, uv: np.ndarray, texts: list[str],
                  targets: np.ndarray | None) -> None:
        old = self.layers.get(name)
        visible = old.visible if old is not None else True
        if (old is not None and old.texts == texts and np.array_equal(old.uv, uv)
                and (targets is None) == (old.targets is None)
                and (targets is None or np.array_equal(old.targets, targets, equal_nan=True))):
            return
        self.layers[name] = _Layer(style, uv, texts, targets, visible)
        self.update()

    def set_visible(self, name: str, visible: bool) -> None:
        layer = self.layers.get(name)
        if layer is not None and layer.visible != visible:
            layer.visible = visible
            self.update()

    def labels(self, name: str) -> tuple[np.ndarray, list[str]]:
        """Positions and texts of the non-empty texts of a layer."""
        layer = self.layers.get(name)
        if layer is None:
            return np.zeros((0, 2)), []
        keep = [i for i, t in enumerate(layer.texts) if t]
        return layer.uv[keep], [layer.texts[i] for i in keep]

    def boundingRect(self) -> QRectF:
        return self.BOUNDS

    def _pen(self, color: str, width: float) -> QPen:
        pen = self._pens.get((color, width))
        if pen is None:
            pen = self._pens[(color, width)] = pg.mkPen(color, width=width)
        return pen

    def _sprite(self, text: str, color: str) -> QImage:
        """The text rendered once into an image (blitting it is much cheaper than drawText)."""
        sprite = self._sprites.get((text, color))
        if sprite is None:
            width = int(np.ceil(self._metrics.horizontalAdvance(text))) + 2
            height = int(np.ceil(self._metrics.height())) + 1
            sprite = QImage(width, height, QImage.Format.Format_ARGB32_Premultiplied)
            sprite.fill(0)
            p = QPainter(sprite)
            p.setFont(self._font)
            p.setPen(self._pen(color, 1.0))
            p.drawText(QPointF(1, self._metrics.ascent()), text)
            p.end()
            if len(self._sprites) > 1024:
                self._sprites.clear()
            self._sprites[(text, color)] = sprite
        return sprite

    def paint(self, painter, *args) -> None:
        t = painter.transform()
        painter.save()
        painter.resetTransform()
        painter.setBrush(Qt.BrushStyle.NoBrush)

        def device(uv: np.ndarray) -> np.ndarray:
            return np.stack([t.m11() * uv[:, 0] + t.m21() * uv[:, 1] + t.dx(),
                             t.m12() * uv[:, 0] + t.m22() * uv[:, 1] + t.dy()], axis=1)

        # Python floats and ints (not numpy scalars) into the Qt calls; 1-px (cosmetic)
        # pens take the raster engine's fast path; sprites are blitted at whole pixels
        for layer in sorted(self.layers.values(), key=lambda la: la.style.z):
            if not layer.visible or not len(layer.uv):
                continue
            style = layer.style
            xy = device(layer.uv)
            if layer.targets is not None and style.line_color is not None:
                other = device(layer.targets)
                ok = np.isfinite(other).all(axis=1)
                painter.setPen(self._pen(style.line_color, 1.0))
                painter.drawLines([QLineF(*a) for a in np.hstack([xy[ok], other[ok]]).tolist()])
            painter.setPen(self._pen(style.color, 1.0))
            h = style.size / 2
            pts = xy.tolist()
            if style.symbol == "+":
                painter.drawLines([QLineF(x - h, y, x + h, y) for x, y in pts]
                                  + [QLineF(x, y - h, x, y + h) for x, y in pts])
            elif style.symbol == "x":
                d = h * 0.75
                painter.drawLines([QLineF(x - d, y - d, x + d, y + d) for x, y in pts]
                                  + [QLineF(x - d, y + d, x + d, y - d) for x, y in pts])
            elif style.symbol == "s":
                painter.drawRects([QRectF(x - h, y - h, 2 * h, 2 * h) for x, y in pts])
            else:
                for x, y in pts:
                    painter.drawEllipse(QPointF(x, y), h, h)
            if style.text_color is not None:
                ax, ay = style.anchor
                for (x, y), text in zip(pts, layer.texts):
                    if text:
                        sprite = self._sprite(text, style.text_color)
                        painter.drawImage(int(round(x - ax * sprite.width())),
                                          int(round(y - ay * sprite.height())), sprite)
        painter.restore()


class _EditBox(pg.ViewBox):
    """A ViewBox that lets its pane grab points for dragging before panning."""

    def __init__(self, pane: "ImagePane"):
        super().__init__(lockAspect=True, invertY=True, enableMenu=False)
        self._pane = pane
        self._drag: tuple[str, str, int] | None = None

    def mouseDragEvent(self, ev, axis=None):
        if ev.button() != Qt.MouseButton.LeftButton:
            return super().mouseDragEvent(ev, axis)
        if ev.isStart():
            self._drag = self._pane.pick(self.mapSceneToView(ev.buttonDownScenePos()))
        if self._drag is None:
            return super().mouseDragEvent(ev, axis)
        ev.accept()
        pos = self.mapSceneToView(ev.scenePos())
        layer, name, index = self._drag
        self._pane.move_point(layer, index, pos.x(), pos.y())
        if ev.isFinish():
            self._drag = None
            self._pane.pointMoved.emit(self._pane.view, layer, name, float(pos.x()), float(pos.y()))

    def mouseClickEvent(self, ev):
        if ev.button() == Qt.MouseButton.LeftButton:
            ev.accept()
            pos = self.mapSceneToView(ev.scenePos())
            self._pane.clicked.emit(self._pane.view, float(pos.x()), float(pos.y()))
        else:
            super().mouseClickEvent(ev)


class ImagePane:
    """The image of one view and its overlay layers, placed in a GraphicsLayout.

    Parameters
    ----------
    layout : pg.GraphicsLayout
        Where the ViewBox goes (at `row`, `col`).
    view : str
        View name, e.g. ``"left"``.
    signals : QObject
        Holds the ``clicked`` and ``pointMoved`` signals the pane emits.
    title : QLabel, optional
        Where the view's caption is written.
    """

    def __init__(self, layout: pg.GraphicsLayout, view: str, row: int, col: int, signals,
                 title=None):
        self.view = view
        self.clicked = signals.clicked
        self.pointMoved = signals.pointMoved
        # a QLabel outside the scene: its text changes every frame without a scene re-layout
        self.title = title
        self.box = _EditBox(self)
        layout.addItem(self.box, row=row, col=col)
        self.image = FrameItem()
        self.box.addItem(self.image, ignoreBounds=True)
        self._shape: tuple[int, int] | None = None
        self.overlay = OverlayItem()
        self.overlay.setZValue(10)
        self.box.addItem(self.overlay, ignoreBounds=True)
        self._points: dict[str, tuple[np.ndarray, tuple[str, ...]]] = {}
        self._hidden: set[str] = set()
        self._shown_texts: dict[str, tuple[str, ...]] = {}
        self._targets: dict[str, np.ndarray | None] = {}
        self._roi = None
        self._missing = pg.TextItem("", color="#ffffff", anchor=(0.5, 0.5))
        self._missing.setZValue(100)
        self._missing.hide()  # shown only while there is no image (not painted per frame)
        self.box.addItem(self._missing, ignoreBounds=True)

    # -- image ---------------------------------------------------------------
    def set_image(self, image: np.ndarray | None, note: str = "") -> None:
        """Show `image` ((h, w) grey, (h, w, 3) RGB or (h, w, 4) BGRA uint8), or a note
        where there is none."""
        if image is None:
            self.image.clear()
            self._missing.setText(note or "no image")
            self._missing.show()
            if self._shape is not None:
                self._missing.setPos(self._shape[1] / 2, self._shape[0] / 2)
            return
        if self._missing.isVisible():
            self._missing.hide()
            self._missing.setText("")
        self.image.set_bgra(to_bgra(image))
        shape = image.shape[:2]
        if shape != self._shape:
            self._shape = shape
            self.box.setLimits(xMin=-0.5 - shape[1], xMax=1.5 * shape[1],
                               yMin=-0.5 - shape[0], yMax=1.5 * shape[0])
            self.fit()

    def fit(self) -> None:
        """Show the whole image."""
        if self._shape is not None:
            h, w = self._shape
            self.box.setRange(QRectF(-0.5, -0.5, w, h), padding=0)

    # -- overlays ------------------------------------------------------------
    def set_layer(self, layer: str, uv: np.ndarray | None, names=(), *,
                  texts=None, targets: np.ndarray | None = None,
                  style: LayerStyle | None = None) -> None:
        """Draw points `uv` (n, 2) of `layer`; NaN rows are hidden.

        Parameters
        ----------
        names : sequence of str
            Identity of each point (used for dragging, and drawn when the
            style has a text colour and `texts` is None).
        texts : sequence of str, optional
            Text drawn beside each point instead of its name.
        targets : (n, 2) ndarray, optional
            Other end of a line segment drawn from each point.
        """
        style = style or STYLES.get(layer, LayerStyle())
        if uv is None or len(uv) == 0:
            if layer in self._points and not len(self._points[layer][0]):
                return  # empty, and empty already (most layers, most frames)
            uv = np.zeros((0, 2))
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        names = tuple(names)
        ok = np.isfinite(uv).all(axis=1)
        self._points[layer] = (uv.copy(), names)
        texts = names if texts is None else tuple(texts)
        if style.text_color is None:
            texts = ()
        self._shown_texts[layer] = texts
        self._targets[layer] = targets
        shown = [str(texts[i]) if i < len(texts) else "" for i in np.flatnonzero(ok)]
        if targets is not None:
            targets = np.asarray(targets, dtype=float).reshape(-1, 2)[ok]
        self.overlay.set_layer(layer, style, uv[ok], shown, targets)
        if layer in self._hidden:
            self.overlay.set_visible(layer, False)

    def clear_layers(self) -> None:
        """Remove every overlay point."""
        for layer in list(self._points):
            self.set_layer(layer, None)

    def layer_points(self, layer: str) -> tuple[np.ndarray, tuple[str, ...]]:
        """``(uv (n, 2), names)`` drawn in `layer` (NaN rows are hidden)."""
        return self._points.get(layer, (np.zeros((0, 2)), ()))

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        """Show or hide a whole layer (its points cannot be dragged while hidden)."""
        (self._hidden.discard if visible else self._hidden.add)(layer)
        self.overlay.set_visible(layer, visible)

    # -- region of interest ----------------------------------------------------
    def show_roi(self, roi: tuple[int, int, int, int] | None, on_change) -> None:
        """Show a draggable, resizable rectangle (x, y, width, height), or hide it (None).

        `on_change(view, (x, y, width, height))` receives the whole-pixel rectangle
        when a drag ends.
        """
        if self._roi is not None:
            self.box.removeItem(self._roi)
            self._roi = None
        if roi is None:
            return
        x, y, w, h = roi
        item = pg.RectROI((x - 0.5, y - 0.5), (w, h), pen=pg.mkPen("#00e0e0", width=2),
                          sideScalers=True)
        item.setZValue(50)

        def finished(r):
            (px, py), (sw, sh) = r.pos(), r.size()
            on_change(self.view, (int(round(px + 0.5)), int(round(py + 0.5)),
                                  max(1, int(round(sw))), max(1, int(round(sh)))))

        item.sigRegionChangeFinished.connect(finished)
        self.box.addItem(item, ignoreBounds=True)
        self._roi = item

    # -- editing -------------------------------------------------------------
    def pick(self, pos: QPointF, radius_px: float = 9.0) -> tuple[str, str, int] | None:
        """The editable point nearest to `pos` within `radius_px` screen pixels."""
        px = self.box.viewPixelSize()
        scale = np.array([px[0], px[1]], dtype=float)
        best = None
        for layer, (uv, names) in self._points.items():
            style = STYLES.get(layer, LayerStyle())
            if not style.editable or not names or layer in self._hidden:
                continue
            d = np.hypot(*((uv - (pos.x(), pos.y())) / scale).T)
            d[~np.isfinite(d)] = np.inf
            i = int(np.argmin(d)) if len(d) else -1
            if i >= 0 and d[i] <= radius_px and (best is None or d[i] < best[0]):
                best = (d[i], layer, names[i], i)
        return None if best is None else best[1:]

    def move_point(self, layer: str, index: int, u: float, v: float) -> None:
        """Move one drawn point (drag preview; the model is written on release)."""
        uv, names = self._points[layer]
        uv[index] = (u, v)
        self.set_layer(layer, uv, names, texts=self._shown_texts.get(layer),
                       targets=self._targets.get(layer))
