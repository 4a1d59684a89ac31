"""A view's picture and overlays drawn into one image at screen resolution.

A view shows a frame as the decoded picture resampled to the pixels it covers
on the screen with the overlay layers drawn over it in device pixels (symbols
and texts keep their size at any zoom). ``Compositor.paint`` draws that with
any painter; ``Compositor.compose`` draws it into a new image, a *composite*,
which can be made in any thread (``QPainter`` on a ``QImage`` is reentrant):
the next frame's is made ahead, beside its decoding, while the window waits
for the next key press, and painting the step then costs one unscaled blit.

Pixel convention: integer image coordinates are pixel centres (OpenCV), so
pixel ``(row i, column j)`` covers ``[j - 0.5, j + 0.5] x [i - 0.5, i + 0.5]``.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from PySide6.QtCore import QLineF, QPointF, QRectF, Qt
from PySide6.QtGui import (QBrush, QColor, QFont, QFontMetricsF, QImage, QPainter, QPen, QRegion,
                           QTransform)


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
    #: Other places for a text (anchors tried in turn) where it would cover a text of a
    #: layer without them (the residuals give way to the marker names).
    alternates: tuple[tuple[float, float], ...] = ()


STYLES: dict[str, LayerStyle] = {
    "dots": LayerStyle("o", 11, "#ffd400", z=10),
    "tracks": LayerStyle("+", 15, "#35e035", text_color="#35e035", editable=True, z=30),
    "manual": LayerStyle("+", 15, "#2ad4ff", text_color="#2ad4ff", editable=True, z=31),
    "uncertain": LayerStyle("+", 15, "#ff9a1f", text_color="#ff9a1f", editable=True, z=31),
    "labels": LayerStyle("o", 13, "#ff4dff", text_color="#ff4dff", editable=True, z=40),
    "helmet": LayerStyle("s", 12, "#4d8cff", z=20),
    "reproj": LayerStyle("x", 9, "#ff3030", text_color="#ff8080", line_color="#ff3030", z=25,
                         anchor=(1.1, 0.0),
                         alternates=((-0.15, 0.0), (1.1, 1.0), (0.5, -0.7), (0.5, 1.9),
                                     (1.15, 0.5), (-0.2, 0.5))),
}


@dataclass(frozen=True)
class Layer:
    """The drawn points of one overlay layer (finite points only)."""

    style: LayerStyle
    uv: np.ndarray                  # (n, 2) image pixels
    texts: tuple[str, ...]          # one per point, "" for none
    targets: np.ndarray | None      # (n, 2) other ends of line segments (NaN: none)
    visible: bool = True

    @functools.cached_property
    def bounds(self) -> tuple[float, float, float, float] | None:
        """``(u_min, v_min, u_max, v_max)`` of the points and line ends (None: empty)."""
        pts = self.uv if self.targets is None else np.vstack([self.uv, self.targets])
        pts = pts[np.isfinite(pts).all(axis=1)]
        if not len(pts):
            return None
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


@dataclass(frozen=True)
class Geometry:
    """Where a picture lands on the screen.

    ``device = (m11 * u + m21 * v + dx, m12 * u + m22 * v + dy)`` maps image
    pixels to device pixels (a ``QTransform``'s terms); `rect` is the device
    rectangle ``(x, y, width, height)`` the composite covers. Device pixels are
    Qt's device-independent ones: the screen has `dpr` physical pixels to each
    (2 on a "HiDPI" screen), and a composite has the screen's resolution.
    `clip`, when given, is the device rectangle ``(x, y, width, height)`` (not
    whole device pixels: a ViewBox edge on half a device pixel is a physical
    pixel's edge at `dpr` 2) outside which nothing is drawn, as the ViewBox
    clips its items; the rest of `rect` is background.
    """

    m11: float
    m12: float
    m21: float
    m22: float
    dx: float
    dy: float
    rect: tuple[int, int, int, int]
    dpr: float = 1.0
    clip: tuple[float, float, float, float] | None = None

    @classmethod
    def from_transform(cls, t, rect: tuple[int, int, int, int], dpr: float = 1.0,
                       clip: tuple[float, float, float, float] | None = None) -> "Geometry":
        """From a ``QTransform`` (image -> device), a device rectangle, the device's
        pixel ratio and the clip rectangle."""
        return cls(t.m11(), t.m12(), t.m21(), t.m22(), t.dx(), t.dy(),
                   tuple(int(r) for r in rect), float(dpr),
                   None if clip is None else tuple(float(c) for c in clip))

    @property
    def scale(self) -> float:
        """Device pixels per image pixel (the larger axis)."""
        return max(math.hypot(self.m11, self.m12), math.hypot(self.m21, self.m22))

    def to_device(self, uv: np.ndarray, origin: tuple[float, float] = (0, 0)) -> np.ndarray:
        """Image pixels ``(n, 2)`` -> device pixels, counted from device `origin`."""
        return np.stack([self.m11 * uv[:, 0] + self.m21 * uv[:, 1] + self.dx - origin[0],
                         self.m12 * uv[:, 0] + self.m22 * uv[:, 1] + self.dy - origin[1]], axis=1)

    def transform(self, origin: tuple[float, float] = (0, 0)) -> QTransform:
        """The image -> device ``QTransform``, device pixels counted from `origin`."""
        return QTransform(self.m11, self.m12, self.m21, self.m22,
                          self.dx - origin[0], self.dy - origin[1])


def outer_pixels(r: QRectF) -> tuple[int, int, int, int]:
    """The whole device pixels a rectangle touches: ``(x, y, width, height)``
    (edges within 1e-6 of a pixel boundary count as on it)."""
    x0, y0 = int(np.floor(r.left() + 1e-6)), int(np.floor(r.top() + 1e-6))
    x1, y1 = int(np.ceil(r.right() - 1e-6)), int(np.ceil(r.bottom() - 1e-6))
    return (x0, y0, max(0, x1 - x0), max(0, y1 - y0))


def inner_pixels(r: QRectF) -> tuple[int, int, int, int]:
    """The whole device pixels inside a rectangle: ``(x, y, width, height)``."""
    x0, y0 = int(np.ceil(r.left() - 1e-6)), int(np.ceil(r.top() - 1e-6))
    x1, y1 = int(np.floor(r.right() + 1e-6)), int(np.floor(r.bottom() + 1e-6))
    return (x0, y0, max(0, x1 - x0), max(0, y1 - y0))


@dataclass
class Composite:
    """A composed picture: the BGRA pixels and the QImage wrapping them."""

    key: Any
    geometry: Geometry
    pixels: np.ndarray
    qimage: QImage


class Compositor:
    """Draws pictures with overlays into composites (any thread).

    Parameters
    ----------
    background : str
        Colour of the composite outside the picture.
    point_size : float
        Size of the overlay texts.
    """

    def __init__(self, background: str = "#202020", point_size: float = 8.5):
        c = QColor(background)
        self.background = (c.blue(), c.green(), c.red(), 255)
        self._brush = QBrush(c)
        self._background32 = int(np.array(self.background, np.uint8).view(np.uint32)[0])
        self._point_size = point_size
        self._local = threading.local()  # a font of each thread's own (QFont caches per thread)
        self._sprites: dict[tuple[str, str], QImage] = {}
        self._pens: dict[tuple[str, float], QPen] = {}
        self._lock = threading.Lock()

    def compose(self, bgra: np.ndarray | None, layers: dict[str, Layer], geometry: Geometry,
                key: Any = None) -> Composite:
        """The picture `bgra` ((h, w, 4) uint8, or None: background only) and `layers`
        drawn into a new image covering `geometry`'s device rectangle (see ``paint``)."""
        x0, y0, w, h = geometry.rect
        dpr = geometry.dpr
        fill = np.empty((max(int(np.ceil(h * dpr)), 1), max(int(np.ceil(w * dpr)), 1)), np.uint32)
        fill.fill(self._background32)  # one word a pixel: memset speed
        canvas = fill.view(np.uint8).reshape(fill.shape + (4,))
        qimage = QImage(canvas.data, canvas.shape[1], canvas.shape[0], canvas.strides[0],
                        QImage.Format.Format_RGB32)
        qimage.setDevicePixelRatio(dpr)  # painted in device-independent pixels
        if bgra is not None or any(la.visible and len(la.uv) for la in layers.values()):
            painter = QPainter(qimage)
            try:
                self.paint(painter, bgra, layers, geometry, origin=(x0, y0), background=False)
            finally:
                painter.end()
        return Composite(key, geometry, canvas, qimage)

    def paint(self, painter: QPainter, bgra: np.ndarray | None, layers: dict[str, Layer],
              geometry: Geometry, origin: tuple[int, int] = (0, 0), background: bool = True) -> None:
        """Draw the picture `bgra` and `layers` with `painter`, whose device pixels are
        counted from device `origin`; with `background`, the rest of `geometry`'s
        rectangle is filled with the background colour.

        Nearest-pixel resampling from one screen pixel per image pixel up (the
        pixels a marker sits on stay visible), bilinear below it; the image's
        pixel centres land where `geometry` puts integer coordinates. Overlays may
        reach past the rectangle (clip the painter to keep them in); the
        painter's state is left as it was.
        """
        x0, y0, w, h = geometry.rect
        box = QRectF(x0 - origin[0], y0 - origin[1], w, h)
        painter.save()
        try:
            self._paint(painter, bgra, layers, geometry, origin, background, box)
        finally:
            painter.restore()

    def _paint(self, painter, bgra, layers, geometry, origin, background, box) -> None:
        painter.resetTransform()
        if geometry.clip is not None:  # where the ViewBox clips (the edges' physical pixels)
            cx, cy, cw, ch = geometry.clip
            painter.setClipRect(QRectF(cx - origin[0], cy - origin[1], cw, ch),
                                Qt.ClipOperation.IntersectClip)
        if bgra is not None:
            if bgra.strides[1:] != (4, 1):
                bgra = np.ascontiguousarray(bgra)
            bh, bw = bgra.shape[:2]
            picture = QRectF(-0.5, -0.5, bw, bh)
            t = geometry.transform(origin)
            if background:  # around the picture (its edge pixels too: drawn only where
                # their centres are inside it)
                rest = QRegion(box.toAlignedRect()) - QRegion(*inner_pixels(t.mapRect(picture)))
                for r in rest:
                    painter.fillRect(r, self._brush)
            source = QImage(bgra.data, bw, bh, bgra.strides[0], QImage.Format.Format_RGB32)
            painter.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform, geometry.scale < 1)
            painter.setTransform(t)
            painter.drawImage(picture, source)
            painter.resetTransform()
        elif background:
            painter.fillRect(box, self._brush)
        if any(la.visible and len(la.uv) for la in layers.values()):
            self._draw_layers(painter, layers, geometry, origin)

    # -- overlays --------------------------------------------------------------------
    def _pen(self, color: str, width: float) -> QPen:
        pen = self._pens.get((color, width))
        if pen is None:
            pen = QPen(QColor(color))
            pen.setWidthF(width)
            pen.setCosmetic(True)
            with self._lock:
                self._pens[(color, width)] = pen
        return pen

    def _thread_font(self) -> tuple[QFont, QFontMetricsF]:
        got = getattr(self._local, "font", None)
        if got is None:
            font = QFont()
            font.setPointSizeF(self._point_size)
            got = self._local.font = (font, QFontMetricsF(font))
        return got

    def sprite(self, text: str, color: str, dpr: float = 1.0) -> QImage:
        """`text` rendered once into a transparent image at `dpr` physical pixels to a
        device pixel (blitting it is much cheaper than drawText)."""
        sprite = self._sprites.get((text, color, dpr))
        if sprite is None:
            font, metrics = self._thread_font()
            width = int(np.ceil(metrics.horizontalAdvance(text))) + 2
            height = int(np.ceil(metrics.height())) + 1
            sprite = QImage(int(np.ceil(width * dpr)), int(np.ceil(height * dpr)),
                            QImage.Format.Format_ARGB32_Premultiplied)
            sprite.setDevicePixelRatio(dpr)
            sprite.fill(0)
            p = QPainter(sprite)
            p.setFont(font)
            p.setPen(self._pen(color, 1.0))
            p.drawText(QPointF(1, metrics.ascent()), text)
            p.end()
            with self._lock:
                if len(self._sprites) > 1024:
                    self._sprites.clear()
                self._sprites[(text, color, dpr)] = sprite
        return sprite

    def place_texts(self, layers: dict[str, Layer], geometry: Geometry,
                    origin: tuple[int, int] = (0, 0)) -> dict[str, list[tuple[int, int, QImage]]]:
        """Where each visible layer's texts are drawn: ``{layer: [(x, y, sprite), ...]}``
        in device pixels from `origin` (the sprite's top left corner).

        Texts of layers without `alternates` (the marker names) go at their anchor;
        then each text of a layer with them (the residuals) at the first of its anchor
        and alternates where it covers none of the texts placed before it, else where
        it covers the least.
        """
        placed: dict[str, list[tuple[int, int, QImage]]] = {}
        taken: list[QRectF] = []
        shown = [(name, la) for name, la in layers.items()
                 if la.visible and len(la.uv) and la.style.text_color is not None
                 and any(la.texts)]
        for name, layer in sorted(shown, key=lambda item: bool(item[1].style.alternates)):
            style = layer.style
            out = placed[name] = []
            for (x, y), text in zip(geometry.to_device(layer.uv, origin).tolist(), layer.texts):
                if not text:
                    continue
                sprite = self.sprite(text, style.text_color, geometry.dpr)
                size = sprite.deviceIndependentSize()
                w, h = size.width(), size.height()
                best = None
                for ax, ay in (style.anchor,) + style.alternates:
                    at = (int(round(x - ax * w)), int(round(y - ay * h)))
                    rect = QRectF(at[0], at[1], w, h)
                    cover = sum(_overlap(rect, r) for r in taken) if style.alternates else 0.0
                    if best is None or cover < best[0]:
                        best = (cover, at, rect)
                    if cover == 0.0:
                        break
                out.append((best[1][0], best[1][1], sprite))
                taken.append(best[2])
        return placed

    def _draw_layers(self, painter: QPainter, layers: dict[str, Layer], geometry: Geometry,
                     origin: tuple[int, int]) -> None:
        # Python floats (not numpy scalars) into the Qt calls; cosmetic 1-px pens take the
        # raster engine's fast path; sprites are blitted at whole pixels
        painter.setBrush(Qt.BrushStyle.NoBrush)
        texts = self.place_texts(layers, geometry, origin)
        for name, layer in sorted(layers.items(), key=lambda item: item[1].style.z):
            if not layer.visible or not len(layer.uv):
                continue
            style = layer.style
            xy = geometry.to_device(layer.uv, origin)
            if layer.targets is not None and style.line_color is not None:
                other = geometry.to_device(layer.targets, origin)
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
            for x, y, sprite in texts.get(name, ()):
                painter.drawImage(x, y, sprite)


def _overlap(a: QRectF, b: QRectF) -> float:
    """The area two rectangles share (0 when they do not meet)."""
    both = a.intersected(b)
    return 0.0 if both.isEmpty() else both.width() * both.height()
