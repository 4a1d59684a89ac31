"""One camera image with overlays, in a pyqtgraph ViewBox (locked aspect, y down).

Overlays are named layers of 2D points (``(n, 2)`` pixel positions, NaN =
absent) with optional names drawn beside them and optional line segments
(e.g. observed -> reprojected). Points of editable layers can be dragged;
a click on the image emits its pixel position.

Pixel convention: integer coordinates are pixel centres (OpenCV), so the image
item spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtWidgets import QGraphicsObject

from capture_app.widgets.compositor import (STYLES, Composite, Compositor, Geometry, Layer,
                                            LayerStyle, outer_pixels)

pg.setConfigOptions(imageAxisOrder="row-major", antialias=False)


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
    """A video frame and its overlay layers, covering the whole ViewBox.

    The picture is resampled to the screen pixels it covers and the layers are
    drawn over it in device pixels (see ``compositor``). A composite made ahead
    in another thread can be offered (``offer``): it is blitted as it is while
    its key is ``(token, geometry)`` of the paint, i.e. while neither the
    content nor the item's place on the screen has changed; otherwise the item
    draws straight onto the screen. None of pyqtgraph's ImageItem machinery
    (levels, lookup tables, bounds signals) runs per frame.

    Attributes
    ----------
    geometry : Geometry or None
        Where the last paint put the picture (for composites made ahead).
    painted_direct : int
        Paints drawn straight onto the screen, without a composite made ahead.
    """

    #: The composite fills the whole ViewBox (overlays reach past the picture, and the
    #: window does not paint the background under it); this rectangle covers any box
    #: with room to spare (the item is added with ignoreBounds and clipped by its box).
    BOUNDS = QRectF(-1e5, -1e5, 2e5, 2e5)
    #: Device pixels (x, y) around the points where a layer's symbols and texts may reach
    #: (texts are written beside a point, at most a line above or below it).
    REACH = (72, 28)

    def __init__(self, compositor: Compositor, box: pg.ViewBox):
        super().__init__()
        self._compositor = compositor
        self._box = box
        self._bgra: np.ndarray | None = None
        self._shape: tuple[int, int] | None = None
        self._layers: dict[str, Layer] = {}
        self._token: object = object()
        self._composite: Composite | None = None
        self._offered: Composite | None = None
        self.geometry: Geometry | None = None
        self._extent_shown: QRectF | None = None
        self.painted_direct = 0

    @property
    def image(self) -> np.ndarray | None:
        """The shown picture as ``(h, w, 3)`` RGB (a view of the buffer), or None."""
        return None if self._bgra is None else self._bgra[..., 2::-1]

    @property
    def opaque(self) -> bool:
        """Whether the next paint covers the whole ViewBox (the window need not paint
        the background under it)."""
        return self._shape is not None and self.isVisible()

    @property
    def layers(self) -> dict[str, Layer]:
        """The drawn layers by name."""
        return self._layers

    def set_content(self, bgra: np.ndarray | None, layers: dict[str, Layer] | None = None,
                    token: object = None) -> None:
        """Show an ``(h, w, 4)`` uint8 BGRA picture (kept by reference; None: no picture)
        and replace the named `layers` (others are kept). `token` names this content
        (a composite offered with the same token and geometry is used as is); None
        makes a new one."""
        if bgra is not None:
            if bgra.strides[1:] != (4, 1):
                bgra = np.ascontiguousarray(bgra)
            self._shape = bgra.shape[:2]
        self._bgra = bgra
        if layers:
            self._layers.update(layers)
        self._touch(token)

    def set_bgra(self, bgra: np.ndarray) -> None:
        """Show an ``(h, w, 4)`` uint8 BGRA picture (kept by reference)."""
        self.set_content(bgra)

    def clear(self) -> None:
        if self._bgra is not None:
            self.set_content(None)

    def set_layers(self, layers: dict[str, Layer], token: object = None) -> None:
        """Replace the named layers (others are kept)."""
        self._layers.update(layers)
        self._touch(token)

    def set_visible_layer(self, name: str, visible: bool) -> None:
        layer = self._layers.get(name)
        if layer is not None and layer.visible != visible:
            self._layers[name] = replace(layer, visible=visible)
            self._touch(None)

    def offer(self, composite: Composite | None) -> None:
        """A composite made ahead; painted instead of composing when its key is
        ``(token, geometry)`` of the paint."""
        self._offered = composite

    def _touch(self, token: object) -> None:
        self._token = object() if token is None else token
        # repaint where the picture is and where the layers were or are now (not the
        # whole box: the background around the picture stays as it is)
        box = self._extent()
        if box is None or self._extent_shown is None:
            self.update()
        else:
            self.update(box.united(self._extent_shown))
        self._extent_shown = box

    def _extent(self) -> QRectF | None:
        """Image-pixel rectangle of the picture and every drawn point, grown by
        `REACH` device pixels (None: not known yet)."""
        if self.geometry is None or self._shape is None:
            return None
        h, w = self._shape
        u0, v0, u1, v1 = -0.5, -0.5, w - 0.5, h - 0.5
        for layer in self._layers.values():
            b = layer.bounds if layer.visible else None
            if b is not None:
                u0, v0, u1, v1 = min(u0, b[0]), min(v0, b[1]), max(u1, b[2]), max(v1, b[3])
        rx, ry = (r / max(self.geometry.scale, 1e-6) for r in self.REACH)
        return QRectF(u0 - rx, v0 - ry, u1 - u0 + 2 * rx, v1 - v0 + 2 * ry)

    def boundingRect(self) -> QRectF:
        return self.BOUNDS

    def _geometry(self, t, dpr: float) -> Geometry:
        """Where a paint with item -> device transform `t` puts the picture."""
        box = self._box
        exact = t.mapRect(self.mapRectFromItem(box, box.boundingRect()))
        return Geometry.from_transform(t, outer_pixels(exact), dpr, exact.getRect())

    def _composite_for(self, geometry: Geometry) -> Composite | None:
        key = (self._token, geometry)
        composite = self._composite
        if composite is None or composite.key != key:
            offered, self._offered = self._offered, None
            composite = self._composite = offered if offered is not None and offered.key == key \
                else None
        return composite

    def ready(self, view_transform, dpr: float = 1.0) -> Composite | None:
        """The composite a paint through a view with `view_transform` (onto a device of
        pixel ratio `dpr`) would blit as it is (None: there is none, the item must be
        painted by the scene)."""
        if self._shape is None or not self.isVisible():
            return None
        geometry = self._geometry(self.deviceTransform(view_transform), dpr)
        if geometry.rect[2] <= 0 or geometry.rect[3] <= 0:
            return None
        composite = self._composite_for(geometry)
        if composite is not None:
            self.geometry = geometry
        return composite

    def paint(self, painter, *args) -> None:
        if self._shape is None:
            return
        self.geometry = geometry = self._geometry(painter.transform(),
                                                  painter.device().devicePixelRatioF())
        rect = geometry.rect
        if rect[2] <= 0 or rect[3] <= 0:
            return
        composite = self._composite_for(geometry)
        if composite is None:  # drawn straight onto the screen (no composite to blit)
            self._compositor.paint(painter, self._bgra, self._layers, geometry)
            self.painted_direct += 1
            return
        painter.save()
        painter.resetTransform()
        painter.drawImage(rect[0], rect[1], composite.qimage)
        painter.restore()


@dataclass(frozen=True)
class Points:
    """The input of one overlay layer.

    Attributes
    ----------
    uv : (n, 2) ndarray
        Pixel positions; NaN rows are hidden.
    names : tuple of str
        Identity of each point (used for dragging, and drawn when the style has
        a text colour and `texts` is None).
    texts : tuple of str, optional
        Text drawn beside each point instead of its name.
    targets : (n, 2) ndarray, optional
        Other end of a line segment drawn from each point.
    """

    uv: np.ndarray
    names: tuple[str, ...] = ()
    texts: tuple[str, ...] | None = None
    targets: np.ndarray | None = None


_NO_POINTS = Points(np.zeros((0, 2)))


@functools.lru_cache(maxsize=64)
def _empty_layer(style: LayerStyle, visible: bool) -> Layer:
    """A layer of no points (one for each style, shared: a layer is never changed)."""
    return Layer(style, np.zeros((0, 2)), (), None, visible)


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
    title : Caption, optional
        Where the view's caption is written.
    compositor : Compositor, optional
        Draws the picture and its overlays (shared by the panes of a window).
    """

    #: The smallest region of interest a drag may leave, in image pixels a side.
    MIN_ROI = 8

    def __init__(self, layout: pg.GraphicsLayout, view: str, row: int, col: int, signals,
                 title=None, compositor: Compositor | None = None):
        self.view = view
        self.clicked = signals.clicked
        self.pointMoved = signals.pointMoved
        # a widget outside the scene: its text changes every frame without a scene re-layout
        self.title = title
        self.box = _EditBox(self)
        layout.addItem(self.box, row=row, col=col)
        self.compositor = compositor or Compositor()
        self.image = FrameItem(self.compositor, self.box)
        self.box.addItem(self.image, ignoreBounds=True)
        self._shape: tuple[int, int] | None = None
        self._points: dict[str, Points] = {}
        self._hidden: set[str] = set()
        self._roi = None
        self._missing = pg.TextItem("", color="#ffffff", anchor=(0.5, 0.5))
        self._missing.setZValue(100)
        self._missing.hide()  # shown only while there is no image (not painted per frame)
        self.box.addItem(self._missing, ignoreBounds=True)

    # -- image ---------------------------------------------------------------
    def set_image(self, image: np.ndarray | None, note: str = "") -> None:
        """Show `image` ((h, w) grey, (h, w, 3) RGB or (h, w, 4) BGRA uint8), or a note
        where there is none."""
        self.show(image, None, note=note)

    def show(self, image: np.ndarray | None, layers: dict[str, Points | None] | None,
             token: object = None, note: str = "", drawn: dict[str, Layer] | None = None) -> None:
        """Show `image` (or `note` where there is none) and replace the named `layers`,
        as one content named `token` (see ``FrameItem.set_content``); `drawn`, when
        given, is ``drawn_layers(layers)`` made already."""
        drawn = self._store_layers(layers, drawn) if layers else None
        if image is None:
            self.image.set_content(None, drawn, token)
            self._missing.setText(note or "no image")
            self._missing.show()
            if self._shape is not None:
                self._missing.setPos(self._shape[1] / 2, self._shape[0] / 2)
            return
        if self._missing.isVisible():
            self._missing.hide()
            self._missing.setText("")
        self.image.set_content(to_bgra(image), drawn, token)
        shape = image.shape[:2]
        if shape != self._shape:
            self._shape = shape
            self.box.setLimits(xMin=-0.5 - shape[1], xMax=1.5 * shape[1],
                               yMin=-0.5 - shape[0], yMax=1.5 * shape[0])
            self.fit()

    def only_picture(self) -> bool:
        """Whether the pane shows nothing but its picture and overlays (no note, region
        of interest or zoom rectangle over them)."""
        return (self._roi is None and not self._missing.isVisible()
                and not self.box.rbScaleBox.isVisible())

    def fit(self) -> None:
        """Show the whole image."""
        if self._shape is not None:
            h, w = self._shape
            self.box.setRange(QRectF(-0.5, -0.5, w, h), padding=0)

    # -- overlays ------------------------------------------------------------
    def set_layer(self, layer: str, uv: np.ndarray | None, names=(), *,
                  texts=None, targets: np.ndarray | None = None) -> None:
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
        points = None if uv is None else Points(
            np.asarray(uv, dtype=float).reshape(-1, 2), tuple(names),
            None if texts is None else tuple(texts), targets)
        self.image.set_layers(self._store_layers({layer: points}))

    def drawn_layers(self, layers: dict[str, Points | None]) -> dict[str, Layer]:
        """What `layers` would draw in this pane (hidden layers included, not visible)."""
        return {name: self._drawn(name, points or _NO_POINTS) for name, points in layers.items()}

    def _drawn(self, name: str, points: Points) -> Layer:
        style = STYLES.get(name, LayerStyle())
        if points is _NO_POINTS:  # (most layers of most frames: made once)
            return _empty_layer(style, name not in self._hidden)
        uv = np.asarray(points.uv, dtype=float).reshape(-1, 2)
        ok = np.isfinite(uv).all(axis=1)
        texts = points.names if points.texts is None else points.texts
        if style.text_color is None:
            texts = ()
        # one text a finite point ("" where none is given), without a Python step a point
        # where every point is finite (each frame draws a few dozen, in seven layers a view)
        named = list(map(str, texts[:len(uv)]))
        named += [""] * (len(uv) - len(named))
        shown = tuple(named) if ok.all() else tuple(t for t, k in zip(named, ok.tolist()) if k)
        targets = points.targets
        if targets is not None:
            targets = np.asarray(targets, dtype=float).reshape(-1, 2)[ok]
        return Layer(style, uv[ok], shown, targets, name not in self._hidden)

    def _store_layers(self, layers: dict[str, Points | None],
                      drawn: dict[str, Layer] | None = None) -> dict[str, Layer]:
        for name, points in layers.items():
            self._points[name] = points or _NO_POINTS
        return self.drawn_layers(layers) if drawn is None else drawn

    def clear_layers(self) -> None:
        """Remove every overlay point."""
        self.image.set_layers(self._store_layers({layer: None for layer in self._points}))

    def layer_points(self, layer: str) -> tuple[np.ndarray, tuple[str, ...]]:
        """``(uv (n, 2), names)`` drawn in `layer` (NaN rows are hidden)."""
        points = self._points.get(layer, _NO_POINTS)
        return points.uv, points.names

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        """Show or hide a whole layer (its points cannot be dragged while hidden)."""
        (self._hidden.discard if visible else self._hidden.add)(layer)
        self.image.set_visible_layer(layer, visible)

    # -- region of interest ----------------------------------------------------
    def show_roi(self, roi: tuple[int, int, int, int] | None, on_change) -> None:
        """Show a draggable, resizable rectangle (x, y, width, height), or hide it (None).

        `on_change(view, (x, y, width, height))` receives the whole-pixel rectangle
        when a drag ends and changed it: moved past the image's edge, it slides back
        in with its size; resized past it, the edge is cut at the image's; shrunk
        below `MIN_ROI` pixels a side, it goes back to where it was.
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

        shown = [tuple(int(v) for v in roi)]  # the rectangle as last reported

        def finished(r):
            (px, py), (sw, sh) = r.pos(), r.size()
            dragged = (int(round(px + 0.5)), int(round(py + 0.5)),
                       max(1, int(round(sw))), max(1, int(round(sh))))
            x, y, rw, rh = dragged
            if self._shape is not None:  # kept inside the image
                h, w = self._shape
                if (rw, rh) == shown[0][2:]:  # moved whole: slid back in, its size kept
                    rw, rh = min(rw, w), min(rh, h)
                    x, y = min(max(x, 0), w - rw), min(max(y, 0), h - rh)
                else:  # resized by a handle: the edge dragged out is cut at the image's
                    x1, y1 = min(x + rw, w), min(y + rh, h)
                    x, y = min(max(x, 0), w - 1), min(max(y, 0), h - 1)
                    rw, rh = max(1, x1 - x), max(1, y1 - y)
            if min(rw, rh) < self.MIN_ROI:  # collapsed (or turned inside out): put back
                x, y, rw, rh = shown[0]
            if (x, y, rw, rh) != dragged:
                r.setPos((x - 0.5, y - 0.5), finish=False)
                r.setSize((rw, rh), finish=False)
            if (x, y, rw, rh) == shown[0]:
                return  # back where it was: no edit
            shown[0] = (x, y, rw, rh)
            on_change(self.view, shown[0])

        item.sigRegionChangeFinished.connect(finished)
        self.box.addItem(item, ignoreBounds=True)
        self._roi = item

    # -- editing -------------------------------------------------------------
    def pick(self, pos: QPointF, radius_px: float = 9.0) -> tuple[str, str, int] | None:
        """The editable point nearest to `pos` within `radius_px` screen pixels."""
        px = self.box.viewPixelSize()
        scale = np.array([px[0], px[1]], dtype=float)
        best = None
        for layer, points in self._points.items():
            style = STYLES.get(layer, LayerStyle())
            if not style.editable or not points.names or layer in self._hidden:
                continue
            d = np.hypot(*((points.uv - (pos.x(), pos.y())) / scale).T)
            d[~np.isfinite(d)] = np.inf
            i = int(np.argmin(d)) if len(d) else -1
            if i >= 0 and d[i] <= radius_px and (best is None or d[i] < best[0]):
                best = (d[i], layer, points.names[i], i)
        return None if best is None else best[1:]

    def move_point(self, layer: str, index: int, u: float, v: float) -> None:
        """Move one drawn point (drag preview; the model is written on release)."""
        points = self._points[layer]
        uv = points.uv.copy()
        uv[index] = (u, v)
        self.image.set_layers(self._store_layers({layer: replace(points, uv=uv)}))
