"""Both camera views side by side, in sync with the shared timeline, with overlays.

Overlays per view (each can be switched off):

- ``dots``: dots the detector finds in the shown frame (current detection settings);
- ``tracks``: tracked markers with their names (colour by flag: green automatic,
  cyan manual, orange uncertain); drag one to correct it;
- ``labels``: hand-placed labels (magenta), in the labelled frame;
- ``reproj``: the triangulated 3D points projected back through the
  calibration (red x), a line to the observed point and the residual in px
  (written where it is at least ``residual_min_px``);
- ``helmet``: the helmet model R1..R15 placed by the frame's head pose and
  projected (blue squares): where the rigid helmet should appear.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QPainter, QPalette
from PySide6.QtWidgets import (QGraphicsScene, QGraphicsView, QHBoxLayout, QSizePolicy, QVBoxLayout,
                               QWidget)

from analysis.session.store import TRACK_FLAGS
from capture_app import backend
from capture_app.models.session import SessionModel
from capture_app.models.timeline import FrameModel
from capture_app.widgets.image_pane import ImagePane, bgra_to_gray


@dataclass(frozen=True)
class OverlayOptions:
    """Which overlays the views draw."""

    dots: bool = False
    tracks: bool = True
    labels: bool = True
    reproj: bool = True
    helmet: bool = True
    names: bool = True
    residuals: bool = True
    residual_min_px: float = 1.0


class _PaneSignals(QObject):
    clicked = Signal(str, float, float)
    pointMoved = Signal(str, str, str, float, float)


class _Graphics(pg.GraphicsLayoutWidget):
    """The views' canvas; `painted_at` is the ``time.perf_counter()`` when its last
    paint ended (to measure how soon a step is on screen)."""

    painted_at = 0.0

    def paintEvent(self, event) -> None:
        super().paintEvent(event)
        self.painted_at = time.perf_counter()


class Caption(QWidget):
    """One line of plain text, centred; changing it repaints the line and nothing else.

    (A QLabel asks its parent's layout to recompute on every text change,
    which re-lays out the window once per frame.)
    """

    def __init__(self, text: str = "", parent: QWidget | None = None):
        super().__init__(parent)
        self._text = text
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.setFixedHeight(self.fontMetrics().height() + 4)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)  # paints all of itself

    def text(self) -> str:
        return self._text

    def setText(self, text: str) -> None:
        if text != self._text:
            self._text = text
            self.update()

    def paintEvent(self, event) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), self.palette().color(QPalette.ColorRole.Window))
        p.setPen(self.palette().color(QPalette.ColorRole.WindowText))
        p.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, self._text)
        p.end()


class StereoView(QWidget):
    """The views of a session at the timeline's current frame.

    Signals
    -------
    clicked(view, u, v)
        A left click on an image, in pixels.
    pointMoved(view, layer, marker, u, v)
        An editable point (``tracks``/``manual``/``uncertain``/``labels``)
        was dragged to (u, v) and released.
    """

    clicked = Signal(str, float, float)
    pointMoved = Signal(str, str, str, float, float)
    repainted = Signal(int)
    roiChanged = Signal(str, object)

    def __init__(self, session: SessionModel, frames: FrameModel, detection=None,
                 parent: QWidget | None = None):
        super().__init__(parent)
        self.session = session
        self.frames = frames
        self.detection = detection
        self.options = OverlayOptions()
        self.graphics = _Graphics()
        self.graphics.setBackground("#202020")
        # the overlays move every frame: a spatial index of the items costs more than it saves
        self.graphics.scene().setItemIndexMethod(QGraphicsScene.ItemIndexMethod.NoIndex)
        # every item paints its own state; nearest-pixel scaling of the frames (no smooth hint)
        self.graphics.setOptimizationFlags(
            QGraphicsView.OptimizationFlag.DontSavePainterState
            | QGraphicsView.OptimizationFlag.DontAdjustForAntialiasing)
        self.graphics.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform, False)
        # a plain colour: filling it costs less than blitting a cached background
        self.graphics.setCacheMode(QGraphicsView.CacheModeFlag.CacheNone)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        self.titles = QWidget(self)
        # an opaque, palette-filled strip: a caption's change repaints only the strip
        self.titles.setAutoFillBackground(True)
        palette = self.titles.palette()
        palette.setColor(QPalette.ColorRole.Window, QColor("#202020"))
        palette.setColor(QPalette.ColorRole.WindowText, QColor("#d0d0d0"))
        self.titles.setPalette(palette)
        self.titles_lay = QHBoxLayout(self.titles)
        self.titles_lay.setContentsMargins(4, 2, 4, 2)
        lay.addWidget(self.titles)
        lay.addWidget(self.graphics, 1)
        self._signals = _PaneSignals(self)
        self._signals.clicked.connect(self.clicked)
        self._signals.pointMoved.connect(self.pointMoved)
        self.panes: dict[str, ImagePane] = {}
        self._cameras = None
        self._projected: dict | None = None
        self._cols_cache: dict = {}
        self._dots_cache: dict[tuple[str, int], np.ndarray] = {}
        self.images: dict[str, np.ndarray | None] = {}
        self.prefetch = True
        self._last_frame = -1
        session.opened.connect(self._rebuild)
        session.closed.connect(self._rebuild)
        session.offsetsChanged.connect(self.refresh)
        for sig in (session.tracksChanged, session.labelsChanged):
            sig.connect(self.refresh_overlays)
        for sig in (session.calibrationChanged, session.trajectoriesChanged):
            sig.connect(self._calibration_changed)
        frames.frameChanged.connect(self.show_frame)
        if detection is not None:
            detection.settingsChanged.connect(self._detection_changed)
        self._rebuild()

    # -- structure -------------------------------------------------------------
    def _rebuild(self, *_) -> None:
        self.graphics.clear()
        self.panes.clear()
        self._cameras = None
        self._projected = None
        self._cols_cache.clear()
        self._dots_cache.clear()
        while self.titles_lay.count():
            item = self.titles_lay.takeAt(0)
            if item.widget():
                item.widget().deleteLater()
        for col, view in enumerate(self.session.views):
            title = Caption(view, self.titles)
            self.titles_lay.addWidget(title, 1)
            self.panes[view] = ImagePane(self.graphics.ci, view, 0, col, self._signals, title)
        views = list(self.panes.values())
        for a, b in zip(views, views[1:]):
            b.box.setXLink(None)
        self.refresh()

    def show_rois(self, rois: dict | None) -> None:
        """Editable regions of interest per view (``{view: (x, y, w, h)}``; the whole
        image where a view has none), or none shown (None). Edits come out as
        ``roiChanged(view, (x, y, w, h))``."""
        for view, pane in self.panes.items():
            if rois is None:
                pane.show_roi(None, None)
                continue
            image = self.images.get(view)
            h, w = image.shape[:2] if image is not None else (576, 720)
            pane.show_roi(tuple(rois.get(view, (0, 0, w, h))),
                          lambda v, r: self.roiChanged.emit(v, r))

    def fit(self) -> None:
        """Show each whole image."""
        for pane in self.panes.values():
            pane.fit()

    def set_options(self, **changes) -> None:
        """Switch overlays on or off, e.g. ``set_options(dots=True)``."""
        new = replace(self.options, **changes)
        if new == self.options:
            return
        self.options = new
        self.refresh_overlays()

    def _calibration_changed(self, *_) -> None:
        self._cameras = None
        self._projected = None
        self.refresh_overlays()

    def _detection_changed(self, *_) -> None:
        self._dots_cache.clear()
        if self.options.dots:
            self.refresh_overlays()

    # -- drawing -----------------------------------------------------------------
    def refresh(self, *_) -> None:
        """Draw the current frame again (images and overlays)."""
        self.show_frame(self.frames.frame)

    def show_frame(self, frame: int) -> None:
        """Show session frame `frame` in every view, with overlays."""
        if not self.session.is_open:
            return
        try:
            self.images = self.session.display_frames(frame)
        except ValueError as exc:
            self.images = {v: None for v in self.panes}
            for pane in self.panes.values():
                pane.set_image(None, str(exc))
        media = self.session.media
        for view, pane in self.panes.items():
            image = self.images.get(view)
            start = self.session.session.cameras[view].start_frame
            index = frame - start
            if image is None:
                pane.set_image(None, f"{view}: camera did not record session frame {frame}")
                pane.title.setText(f"{view}: frame {frame} not recorded (start {start})")
            else:
                pane.set_image(image)
                pane.title.setText(f"{view}: frame {frame} = video {index} (start {start})")
        self.refresh_overlays()
        step = frame - self._last_frame
        self._last_frame = frame
        if step in (1, -1) and self.prefetch:
            # started once this frame is painted: decoding threads running during the
            # paint would make it wait for the interpreter lock
            QTimer.singleShot(0, lambda: self._prefetch(frame, step))

    def _prefetch(self, frame: int, step: int) -> None:
        if self.session.is_open and self.frames.frame == frame:
            self.session.prefetch(frame + step)

    def refresh_overlays(self, *_) -> None:
        """Draw the overlays of the current frame again from the models."""
        if not self.session.is_open:
            return
        frame = self.frames.frame
        opts = self.options
        labels = self.session.labels() if opts.labels else None
        reproj = self._reprojection(frame) if opts.reproj else {}
        helmet = self._helmet(frame) if opts.helmet else {}
        for view, pane in self.panes.items():
            pane.set_layer("dots", self._dots(view, frame) if opts.dots else None)
            self._draw_tracks(view, pane, frame, opts)
            if labels is not None and labels.frame.get(view) == frame and labels.points.get(view):
                names = tuple(labels.points[view])
                pane.set_layer("labels", np.array([labels.points[view][m] for m in names]),
                               names, texts=names if opts.names else ())
            else:
                pane.set_layer("labels", None)
            pane.set_layer("helmet", helmet.get(view))
            got = reproj.get(view)
            if got is None:
                pane.set_layer("reproj", None)
            else:
                proj, observed, residual, names = got
                texts = [f"{r:.1f}px" if np.isfinite(r) and r >= opts.residual_min_px else ""
                         for r in residual] if opts.residuals else ()
                pane.set_layer("reproj", proj, names, texts=texts, targets=observed)
        self.repainted.emit(frame)

    def _draw_tracks(self, view: str, pane: ImagePane, frame: int, opts: OverlayOptions) -> None:
        tracks = self.session.tracks(view) if opts.tracks else None
        at = tracks.at(frame) if tracks is not None else None
        if at is None:
            for layer in ("tracks", "manual", "uncertain"):
                pane.set_layer(layer, None)
            return
        uv, flags = at
        names = np.array(tracks.markers, dtype=object)
        manual = (flags & TRACK_FLAGS["manual"]) != 0
        uncertain = ~manual & ((flags & (TRACK_FLAGS["uncertain"] | TRACK_FLAGS["filled"])) != 0)
        auto = ~manual & ~uncertain
        for layer, sel in (("tracks", auto), ("manual", manual), ("uncertain", uncertain)):
            pane.set_layer(layer, uv[sel], tuple(names[sel]),
                           texts=None if opts.names else ())

    def _dots(self, view: str, frame: int) -> np.ndarray | None:
        key = (view, frame)
        if key not in self._dots_cache:
            if self.detection is None or self.session.media is None:
                return None
            # the shown picture is decoded (and cached) already; a grey decode would reseek
            image = self.session.display_frames(frame).get(view)
            self._dots_cache[key] = None if image is None else \
                backend.detect_centroids(bgra_to_gray(image), self.detection.settings, view)
            if len(self._dots_cache) > 256:
                self._dots_cache.pop(next(iter(self._dots_cache)))
        return self._dots_cache[key]

    def _group(self):
        if self._cameras is None:
            self._cameras = backend.camera_group(self.session) or False
        return self._cameras or None

    def _projections(self) -> dict:
        """Every frame's projections, computed once per calibration and trajectories:
        ``{"world": (n_views, n_frames, n_markers, 2), "helmet": (n_views, n_frames, 15, 2),
        "markers": names}`` (keys absent when there is nothing to project)."""
        if self._projected is not None:
            return self._projected
        self._projected = {}
        traj = self.session.trajectories()
        group = self._group() if traj is not None else None
        if group is None:
            return self._projected
        arrays, meta = traj
        world = arrays.get("world")
        if world is not None:
            self._projected["world"] = group.project(world)
            self._projected["markers"] = tuple(meta.get("markers", ()))
        R, t = arrays.get("head_R"), arrays.get("head_t")
        if R is not None and t is not None:
            helmet = self.session.session.helmet_array()
            placed = backend.helmets_in_world(helmet, R, t)
            self._projected["helmet"] = self._hide_unseen(group.project(placed), group.names)
            self._projected["head_ok"] = np.isfinite(R).all(axis=(1, 2))
        self._projected["names"] = tuple(group.names)
        return self._projected

    def _hide_unseen(self, projected: np.ndarray, views) -> np.ndarray:
        """NaN for the helmet points a view never saw (hidden behind the head from that camera),
        so the model does not draw them through the face."""
        from analysis.session.manifest import REFERENCE_POINTS

        projected = np.array(projected, dtype=float)
        for i, view in enumerate(views):
            tracks = self.session.tracks(view)
            if tracks is None:
                continue
            cols = [tracks.markers.index(m) if m in tracks.markers else -1 for m in REFERENCE_POINTS]
            seen = np.array([c >= 0 and bool(np.isfinite(tracks.uv[:, c, 0]).any()) for c in cols])
            projected[i][:, ~seen] = np.nan
        return projected

    def _helmet(self, frame: int) -> dict[str, np.ndarray]:
        """Per view: the helmet model R1..R15 placed by this frame's head pose, projected."""
        got = self._projections()
        projected = got.get("helmet")
        if projected is None or not 0 <= frame < projected.shape[1] or not got["head_ok"][frame]:
            return {}
        return {view: projected[i, frame] for i, view in enumerate(got["names"])}

    def _reprojection(self, frame: int) -> dict[str, tuple]:
        """Per view: projected 3D points, observed 2D, residual px, marker names."""
        got = self._projections()
        projected = got.get("world")
        if projected is None or not 0 <= frame < projected.shape[1]:
            return {}
        markers = got["markers"]
        projected = projected[:, frame]
        observed = np.full(projected.shape, np.nan)
        for i, view in enumerate(got["names"]):
            tracks = self.session.tracks(view)
            at = tracks.at(frame) if tracks is not None else None
            if at is None:
                continue
            cols = self._columns(tracks, markers)
            have = cols >= 0
            observed[i, have] = at[0][cols[have]]
        residual = np.linalg.norm(projected - observed, axis=-1)
        return {view: (projected[i], observed[i], residual[i], markers)
                for i, view in enumerate(got["names"])}

    def _columns(self, tracks, markers: tuple[str, ...]) -> np.ndarray:
        """Column of each of `markers` in `tracks` (-1: not tracked), cached per tracks."""
        key = (id(tracks), markers)
        cols = self._cols_cache.get(key)
        if cols is None or cols[0] is not tracks:
            index = {m: j for j, m in enumerate(tracks.markers)}
            cols = (tracks, np.array([index.get(m, -1) for m in markers], dtype=int))
            if len(self._cols_cache) > 16:
                self._cols_cache.clear()
            self._cols_cache[key] = cols
        return cols[1]
