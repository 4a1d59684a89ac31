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

import html
import re
import time
from dataclasses import dataclass, fields, replace

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QEvent, QObject, QPointF, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QFontMetricsF, QImage, QPainter, QPalette, QRegion
from PySide6.QtWidgets import (QGraphicsScene, QGraphicsView, QHBoxLayout, QLabel, QSizePolicy,
                               QVBoxLayout, QWidget)

from analysis.markers import TRACK_FLAGS
from capture_app import backend
from capture_app.models.session import SessionModel
from capture_app.models.timeline import FrameModel
from capture_app.widgets.compositor import Compositor, inner_pixels
from capture_app.widgets.image_pane import ImagePane, Points, bgra_to_gray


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


#: Added to a view's caption while the reprojected 3D points are older than the tracks.
_STALE_3D = "  ·  3D from before the last edits: triangulate again"


@dataclass
class _Ahead:
    """A frame decoded and composed in the background for the next step."""

    frame: int
    generation: int
    layers: dict      # view -> {layer: Points}
    drawn: dict       # view -> {layer: Layer}
    composites: dict  # view -> Future of a Composite


def _points(uv: np.ndarray | None) -> Points | None:
    return None if uv is None else Points(np.asarray(uv, dtype=float).reshape(-1, 2))


class _PaneSignals(QObject):
    clicked = Signal(str, float, float)
    pointMoved = Signal(str, str, str, float, float)


class _Graphics(pg.GraphicsLayoutWidget):
    """The views' canvas; `painted_at` is the ``time.perf_counter()`` when its last
    paint ended (to measure how soon a step is on screen)."""

    painted_at = 0.0

    panes: dict = {}
    #: Visible items in the scene when it shows the panes and nothing else (set by the view).
    plain_items = -1

    def visible_items(self) -> int:
        return sum(1 for item in self.scene().items() if item.isVisible())

    def paintEvent(self, event) -> None:
        if not self._blit(event):
            super().paintEvent(event)
        self.painted_at = time.perf_counter()

    def _blit(self, event) -> bool:
        """Paint by blitting each pane's composite straight onto the viewport, without a
        pass over the scene, when the composites are all there is to draw and are
        current; False (nothing painted) otherwise."""
        if not self.panes:
            return False
        scene = self.scene()
        scene.prepareForPaint()  # pyqtgraph's pending range changes, as its paintEvent does
        if self.visible_items() != self.plain_items or \
                not all(pane.only_picture() for pane in self.panes.values()):
            return False
        transform, dpr = self.viewportTransform(), self.viewport().devicePixelRatioF()
        composites = [pane.image.ready(transform, dpr) for pane in self.panes.values()]
        if any(c is None for c in composites):
            return False
        painter = QPainter(self.viewport())
        rest = QRegion(event.region())
        for c in composites:
            x, y, w, h = c.geometry.rect
            painter.drawImage(x, y, c.qimage)
            rest -= QRegion(x, y, w, h)
        brush = self.backgroundBrush()
        for r in rest:
            painter.fillRect(r, brush)
        painter.end()
        return True

    def drawBackground(self, painter, rect) -> None:
        """The background colour where no picture is drawn over it (the composites
        cover their whole ViewBoxes: filling under them would be wasted)."""
        region = QRegion(rect.toAlignedRect())
        for pane in self.panes.values():
            if pane.image.opaque:
                x, y, w, h = inner_pixels(pane.box.sceneBoundingRect())
                region -= QRegion(x, y, w, h)
        brush = self.backgroundBrush()
        for r in region:
            painter.fillRect(r, brush)


class Caption(QWidget):
    """One line of plain text, centred; changing it repaints the line and nothing else.

    (A QLabel asks its parent's layout to recompute on every text change,
    which re-lays out the window once per frame.) The text is drawn from
    cached images of its pieces (each digit, each run of other characters):
    a caption that changes every frame ("frame 123 = video 120") costs a few
    blits instead of laying the text out again.
    """

    _PIECES = re.compile(r"\d|\D+")

    def __init__(self, text: str = "", parent: QWidget | None = None):
        super().__init__(parent)
        self._text = text
        self._sprites: dict[str, tuple[QImage, float]] = {}
        self._later = QTimer(self)
        self._later.setSingleShot(True)
        self._later.setInterval(0)
        self._later.timeout.connect(self.update)
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.setFixedHeight(self.fontMetrics().height() + 4)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)  # paints all of itself

    def text(self) -> str:
        return self._text

    def setText(self, text: str) -> None:
        """Show `text`; repainted in the next pass of the event loop (the views it
        names are drawn first)."""
        if text != self._text:
            self._text = text
            if not self._later.isActive():
                self._later.start()

    def _sprite(self, piece: str) -> tuple[QImage, float]:
        """`piece` drawn into an image, and how far it advances the pen."""
        got = self._sprites.get(piece)
        if got is None:
            metrics = QFontMetricsF(self.font())
            advance = metrics.horizontalAdvance(piece)
            dpr = self.devicePixelRatioF()
            image = QImage(int(np.ceil((advance + 2) * dpr)),
                           int(np.ceil((metrics.height() + 1) * dpr)),
                           QImage.Format.Format_ARGB32_Premultiplied)
            image.setDevicePixelRatio(dpr)
            image.fill(0)
            p = QPainter(image)
            p.setFont(self.font())
            p.setPen(self.palette().color(QPalette.ColorRole.WindowText))
            p.drawText(QPointF(0, metrics.ascent()), piece)
            p.end()
            if len(self._sprites) > 256:
                self._sprites.clear()
            got = self._sprites[piece] = (image, advance)
        return got

    def changeEvent(self, event) -> None:
        if event.type() in (QEvent.Type.FontChange, QEvent.Type.PaletteChange,
                            QEvent.Type.DevicePixelRatioChange):
            self._sprites.clear()
        super().changeEvent(event)

    def paintEvent(self, event) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), self.palette().color(QPalette.ColorRole.Window))
        pieces = [self._sprite(piece) for piece in self._PIECES.findall(self._text)]
        x = (self.width() - sum(advance for _, advance in pieces)) / 2
        y = (self.height() - QFontMetricsF(self.font()).height()) / 2
        for image, advance in pieces:
            p.drawImage(int(round(x)), int(round(y)), image)
            x += advance
        p.end()


NO_SESSION_HINT = (
    "<p><b>No session open</b></p>"
    "<p><b>File &gt; Open session...</b> (Ctrl+O): a folder with its session.json"
    "<br><b>File &gt; New session...</b> (Ctrl+N): make one from two videos and an audio file"
    "<br><b>File &gt; Open recent</b>: a session opened before</p>"
    "<p>Then label the markers of the first frame (Tracking panel), track, calibrate and "
    "triangulate.</p>")
"""What the views' place shows while no session is open."""


class StereoView(QWidget):
    """The views of a session at the timeline's current frame.

    Signals
    -------
    clicked(view, u, v)
        A left click on an image, in pixels.
    pointMoved(view, layer, marker, u, v)
        An editable point (``tracks``/``manual``/``uncertain``/``labels``)
        was dragged to (u, v) and released.
    optionsChanged(options)
        Overlays were switched on or off (the new ``OverlayOptions``).
    """

    clicked = Signal(str, float, float)
    pointMoved = Signal(str, str, str, float, float)
    repainted = Signal(int)
    roiChanged = Signal(str, object)
    optionsChanged = Signal(object)

    #: The next frame is composed ahead only when steps come at most this often (a person
    #: stepping, a held key's auto-repeat, playback); steps coming faster (a benchmark's
    #: back-to-back presses) only decode ahead: composing would not finish in time and
    #: would take the cores from the step being drawn.
    COMPOSE_AHEAD_INTERVAL_S = 0.012
    #: Frames decoded ahead of the one shown during playback (at the playback's stride).
    PLAY_AHEAD = 6
    #: Frames decoded ahead beyond the next one when stepping (in the step's direction).
    STEP_AHEAD = 3
    _frameDecoded = Signal(int)
    _stepDecoded = Signal(int)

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
        # the view paints every pixel itself (drawBackground + the opaque composites): no
        # palette fill of the viewport before each paint
        viewport = self.graphics.viewport()
        viewport.setAutoFillBackground(False)
        viewport.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        viewport.setAttribute(Qt.WidgetAttribute.WA_NoSystemBackground)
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
        self.hint = QLabel(NO_SESSION_HINT, self)
        self.hint.setObjectName("no_session_hint")
        self.hint.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.hint.setWordWrap(True)
        self.hint.setTextFormat(Qt.TextFormat.RichText)
        self.hint.setStyleSheet("QLabel { background: #202020; color: #d0d0d0; font-size: 12pt; }")
        lay.addWidget(self.hint, 1)
        self._signals = _PaneSignals(self)
        self._signals.clicked.connect(self.clicked)
        self._signals.pointMoved.connect(self.pointMoved)
        self.graphics.scene().sigMouseClicked.connect(self._click_beside)
        self.panes: dict[str, ImagePane] = {}
        self.graphics.panes = self.panes
        self._cameras = None
        self._projected: dict | None = None
        self._cols_cache: dict = {}
        self._dots_cache: dict[tuple[str, int], np.ndarray] = {}
        self.images: dict[str, np.ndarray | None] = {}
        self.prefetch = True
        self._last_frame = -1
        self._last_step_at = 0.0
        self.compositor = Compositor(background="#202020")
        self._generation = 0  # bumped when anything drawn may have changed
        self._ahead: _Ahead | None = None
        #: ``later(task)``: where the panes of a session just opened are made (the window's
        #: GUI queue: in a pass of the event loop of their own); None: at once.
        self.later = None
        session.opened.connect(self._opened)
        session.closed.connect(self._rebuild)
        session.offsetsChanged.connect(self.refresh)
        for sig in (session.tracksChanged, session.labelsChanged):
            sig.connect(self.refresh_overlays)
        for sig in (session.calibrationChanged, session.trajectoriesChanged):
            sig.connect(self._calibration_changed)
        frames.frameChanged.connect(self.show_frame)
        self._waiting: int | None = None  # the frame playback waits for (being decoded)
        self._frameDecoded.connect(self._frame_decoded)  # queued: emitted by decoding threads
        self._stepDecoded.connect(self._step_decoded)
        #: A step to a frame not decoded yet does not wait: the timeline (and the other
        #: panels) move at once, the pictures are drawn when decoded (False: decode while
        #: the step waits, as before).
        self.never_wait = True
        # the first drawing after the panes are made (unless a frame is shown before)
        self._draw_soon = QTimer(self)
        self._draw_soon.setSingleShot(True)
        self._draw_soon.setInterval(0)
        self._draw_soon.timeout.connect(self.refresh)
        frames.playingChanged.connect(self._playing_changed)
        frames.scrubbingChanged.connect(self._playing_changed)
        if detection is not None:
            detection.settingsChanged.connect(self._detection_changed)
        self._rebuild()

    # -- structure -------------------------------------------------------------
    def _opened(self, session) -> None:
        self.images = {}
        if self.later is None:
            self._rebuild()
            return
        # the hint's place says "opening" until the panes are there
        self.later(lambda: self._build_and_draw(session))

    def _build_and_draw(self, session):
        """The panes of `session` (unless another is open by now), a piece of the window's
        GUI queue each, then its frame drawn, in a piece of its own."""
        if self.session.session is not session:
            return
        for _ in self._rebuild_steps():
            yield
            if self.session.session is not session:
                return  # (the new session's opening makes its own)
        self._draw_soon.stop()  # drawn by the next piece
        yield
        if self.session.session is session:
            self.refresh()

    def _rebuild(self, *_) -> None:
        for _ in self._rebuild_steps():
            pass

    def _rebuild_steps(self):
        """:meth:`_rebuild`, a generator: a piece per pane after the first."""
        self._ahead = None
        # the empty window says what to do; the views take its place once a session is open
        self.hint.setVisible(not self.session.is_open)
        self.graphics.setVisible(self.session.is_open)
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
            if col:
                yield  # (until every pane is made, show_frame draws nothing)
            title = Caption(view, self.titles)
            self.titles_lay.addWidget(title, 1)
            self.panes[view] = ImagePane(self.graphics.ci, view, 0, col, self._signals, title,
                                         self.compositor)
        views = list(self.panes.values())
        for a, b in zip(views, views[1:]):
            b.box.setXLink(None)
        self.graphics.plain_items = self.graphics.visible_items()
        self._waiting = None
        self._last_frame = -1
        if self.session.is_open:
            # drawn in the next pass, unless the window shows its opening frame first
            self._draw_soon.start()

    def show_opening(self, folder: str | None) -> None:
        """Say that `folder` is being opened (in the views' place while none is shown);
        None: it is done (the views, or what to do without a session)."""
        if folder is None:
            self.hint.setText(NO_SESSION_HINT)
            self.hint.setVisible(not self.session.is_open)
            self.graphics.setVisible(self.session.is_open)
        elif not self.session.is_open:
            self.hint.setText(f"<p><b>Opening {html.escape(folder)} ...</b></p><p>checking the "
                              "project file, indexing the videos, reading the results</p>")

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

    def picture_at(self, view: str, u: float, v: float) -> str | None:
        """Why image point (u, v) of `view` in the shown frame cannot take a marker
        (no picture there, or outside the image), or None when it can."""
        if self._waiting is not None or set(self.panes) != set(self.session.views):
            return f"the picture of session frame {self.frames.frame} is not shown yet"
        image = self.images.get(view)
        if image is None:
            return f"the {view} camera did not record session frame {self.frames.frame}"
        h, w = image.shape[:2]
        if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
            return f"({u:.1f}, {v:.1f}) is outside the {view} image ({w}x{h})"
        return None

    def _click_beside(self, ev) -> None:
        """A left click no pane took (in the margins around and between the pictures) is
        a click of the nearest pane, outside its picture: the window says so."""
        if ev.isAccepted() or ev.button() != Qt.MouseButton.LeftButton or not self.panes:
            return
        pos = ev.scenePos()

        def distance(pane) -> float:
            r = pane.box.sceneBoundingRect()
            return float(np.hypot(max(r.left() - pos.x(), 0.0, pos.x() - r.right()),
                                  max(r.top() - pos.y(), 0.0, pos.y() - r.bottom())))

        pane = min(self.panes.values(), key=distance)
        at = pane.box.mapSceneToView(pos)
        ev.accept()
        self._signals.clicked.emit(pane.view, float(at.x()), float(at.y()))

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
        self.optionsChanged.emit(new)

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
        self._generation += 1
        self.show_frame(self.frames.frame)

    def show_frame(self, frame: int) -> None:
        """Show session frame `frame` in every view, with overlays.

        When the previous step made this frame ahead (decoded and composed in
        the background, see ``_prefetch``) and nothing has changed since, its
        composites are painted as they are.
        """
        if not self.session.is_open or set(self.panes) != set(self.session.views):
            return  # (the panes of a session just opened are being made: drawn then)
        self._draw_soon.stop()
        ready = None
        if not (self.frames.playing or self.frames.scrubbing) and self.never_wait \
                and not self._arrived(frame):
            ready = self.session.ready_frames(frame)
            if ready is None:
                # not decoded yet: decoded off the GUI thread (the latest step asked wins),
                # drawn when it arrives (_step_decoded); the old pictures stay meanwhile
                self._waiting = frame
                self.session.decode_latest(frame, self._stepDecoded.emit)
                return
        if self.frames.playing or self.frames.scrubbing:
            # playback and a held slider never wait for a decode: the frames are decoded in
            # the readers' threads (playback's ahead, a drag's latest only); a frame not
            # there yet is drawn when it arrives (the one before it stays meanwhile)
            ready = self.session.ready_frames(frame)
            stride = max(1, self.frames.stride)
            base = max(frame, self.frames.frame)  # (a late frame drawn: ahead of the clock)
            ahead = self.PLAY_AHEAD if self.frames.playing else 0
            self.session.decode_ahead(range(base, base + (ahead + 1) * stride, stride),
                                      ready=self._decoded)
            if ready is None:
                if self._waiting is None or self._waiting > frame:
                    self._waiting = frame  # the first frame not drawn since the last one was
                return
        # a frame drawn late in playback (the timeline has moved past it): the timeline's
        # frame is still waited for, drawn when it arrives or when playback stops
        self._waiting = self.frames.frame if self.frames.playing and frame < self.frames.frame \
            else None
        ahead, self._ahead = self._ahead, None
        if ahead is not None and (ahead.frame != frame or ahead.generation != self._generation):
            ahead = None
        try:
            self.images = ready if ready is not None else self.session.display_frames(frame)
        except ValueError as exc:
            self.images = {v: None for v in self.panes}
            for pane in self.panes.values():
                pane.set_image(None, str(exc))
        layers = ahead.layers if ahead is not None else self._frame_layers(frame)
        token = (frame, self._generation)
        stale = _STALE_3D if self.options.reproj and self.session.trajectories_out_of_date() \
            else ""
        for view, pane in self.panes.items():
            image = self.images.get(view)
            start = self.session.session.cameras[view].start_frame
            if image is None:
                note = f"{view}: camera did not record session frame {frame}"
                pane.title.setText(f"{view}: frame {frame} not recorded (start {start})")
            else:
                note = ""
                pane.title.setText(f"{view}: frame {frame} = video {frame - start} (start {start})"
                                   + self._tracks_note(view, start) + stale)
            if ahead is not None:
                pane.show(image, layers.get(view, {}), token, note, ahead.drawn[view])
                pane.image.offer(self._ahead_result(ahead.composites[view]))
            else:
                pane.show(image, layers.get(view, {}), token, note)
        self.repainted.emit(frame)
        if self.frames.playing:
            self.frames.frame_drawn(frame)  # playback's stride follows what drawing costs
        step = frame - self._last_frame
        self._last_frame = frame
        now = time.perf_counter()
        interval, self._last_step_at = now - self._last_step_at, now
        if 0 < abs(step) <= 10 and self.prefetch:
            # (a step of more than one: held-key steps that came while a frame was decoded,
            # or a jump of ten: the next in that direction is made ready; playback's next
            # frame is a stride on, when it drops frames evenly)
            step = max(1, self.frames.stride) if self.frames.playing else 1 if step > 0 else -1
            # started once this frame is painted: decoding threads running during the
            # paint would make it wait for the interpreter lock
            compose = interval >= self.COMPOSE_AHEAD_INTERVAL_S
            QTimer.singleShot(0, lambda: self._prefetch(frame, step, compose))

    def _arrived(self, frame: int) -> bool:
        return getattr(self, "_arrived_frame", None) == frame

    @property
    def shown_frame(self) -> int:
        """The session frame whose pictures the views show (-1: none yet)."""
        return self._last_frame

    @property
    def waiting(self) -> int | None:
        """The frame the views wait for (being decoded; the pictures shown are older), or
        None when they show the timeline's frame."""
        return self._waiting

    def _step_decoded(self, frame: int) -> None:
        """The pictures of a step are decoded (or failed to be): drawn if the timeline is
        still at that frame (a later step has its own request)."""
        if self._waiting is None or not self.session.is_open or frame != self.frames.frame \
                or self.frames.playing or self.frames.scrubbing:
            return
        self._arrived_frame = frame  # drawn from what is decoded now (or its error said)
        try:
            self.show_frame(frame)
        finally:
            self._arrived_frame = None

    def _decoded(self, view: str, frame: int) -> None:  # in a decoding thread
        if self._waiting is not None:
            self._frameDecoded.emit(frame)

    def _playing_changed(self, *_) -> None:
        """Playback stopped or the slider let go: the frame it stopped at, drawn."""
        if not (self.frames.playing or self.frames.scrubbing) and self._waiting is not None:
            self._waiting = None
            self.show_frame(self.frames.frame)

    def _frame_decoded(self, frame: int) -> None:
        """A frame playback waited for (or one after it) is decoded: drawn, if it is not
        older than the one on the screen and not past the timeline's frame."""
        waiting = self._waiting
        if waiting is None or not self.session.is_open:
            return
        if self.frames.scrubbing and not self.frames.playing:  # the slider's latest frame
            if frame == self.frames.frame and self.session.ready_frames(frame) is not None:
                self.show_frame(frame)
            return
        if not self.frames.playing:
            return
        if waiting <= frame <= self.frames.frame and frame != self._last_frame \
                and self.session.ready_frames(frame) is not None:
            self.show_frame(frame)

    @staticmethod
    def _ahead_result(future):
        try:
            return future.result()
        except Exception:  # composed again at paint time (and any error shown then)
            return None

    def _prefetch(self, frame: int, step: int, compose: bool = True) -> None:
        """Decode the next frame in the background and (with `compose`) compose it there
        too, with the overlays it will show and where the panes were last painted."""
        if not self.session.is_open or self.frames.frame != frame \
                or set(self.panes) != set(self.session.views):
            return
        target = frame + step
        self._ahead = None
        layers = self._frame_layers(target, ahead=True) if compose else None
        geometry = {view: pane.image.geometry for view, pane in self.panes.items()}
        # and the frames after it, in the readers' threads: a held key finds them decoded
        # (playback has asked for its own frames ahead, and says when they arrive: a new
        # request would replace that one)
        later = [] if self.frames.playing else \
            [target + step * k for k in range(1, self.STEP_AHEAD + 1)]
        if layers is None or any(g is None for g in geometry.values()):
            self.session.prefetch(target)
            self.session.decode_ahead(later)
            return
        token = (target, self._generation)
        drawn = {view: pane.drawn_layers(layers.get(view, {})) for view, pane in self.panes.items()}
        shown = {view: {**pane.image.layers, **drawn[view]} for view, pane in self.panes.items()}
        compositor = self.compositor

        def make(view: str, bgra: np.ndarray | None):  # in a prefetch thread
            for layer in drawn[view].values():
                layer.bounds  # noqa: B018 -- worked out here, not while the step waits
            g = geometry[view]
            return None if bgra is None else compositor.compose(bgra, shown[view], g, key=(token, g))

        futures = self.session.prefetch(target, then=make)
        self.session.decode_ahead(later)
        if futures:
            self._ahead = _Ahead(target, self._generation, layers, drawn, futures)

    def refresh_overlays(self, *_) -> None:
        """Draw the overlays of the current frame again from the models."""
        if not self.session.is_open:
            return
        self._generation += 1
        self._ahead = None
        frame = self.frames.frame
        token = (frame, self._generation)
        for view, layers in self._frame_layers(frame).items():
            pane = self.panes[view]
            pane.image.set_layers(pane._store_layers(layers), token)
        self._retitle()
        self.repainted.emit(frame)

    def _tracks_note(self, view: str, start: int) -> str:
        """Caption note when the view's tracks were made with another offset."""
        tracks = self.session.tracks(view) if self.options.tracks else None
        made = None if tracks is None else tracks.meta.get("start_frame")
        return "" if made is None or made == start else \
            f"  ·  tracks made with start {made}: track again"

    def _retitle(self) -> None:
        """The captions say whether the 3D points drawn are out of date."""
        stale = self.options.reproj and self.session.trajectories_out_of_date()
        for pane in self.panes.values():
            text = pane.title.text().split(_STALE_3D)[0]
            pane.title.setText(text + _STALE_3D if stale and "video" in text else text)

    def _frame_layers(self, frame: int, ahead: bool = False) -> dict[str, dict] | None:
        """``{view: {layer: Points or None}}`` of every overlay of `frame` (None where
        `ahead` and a layer would need work the GUI must not wait for: dots not yet
        detected in a frame not yet decoded)."""
        opts = self.options
        labels = self.session.labels() if opts.labels else None
        reproj = self._reprojection(frame) if opts.reproj else {}
        helmet = self._helmet(frame) if opts.helmet else {}
        out: dict[str, dict] = {}
        for view in self.panes:
            layers: dict = {}
            if opts.dots and ahead and (view, frame) not in self._dots_cache:
                return None
            layers["dots"] = _points(self._dots(view, frame)) if opts.dots else None
            layers.update(self._track_layers(view, frame, opts))
            if labels is not None and labels.frame.get(view) == frame and labels.points.get(view):
                names = tuple(labels.points[view])
                layers["labels"] = Points(np.array([labels.points[view][m] for m in names]),
                                          names, names if opts.names else ())
            else:
                layers["labels"] = None
            layers["helmet"] = _points(helmet.get(view))
            got = reproj.get(view)
            if got is None:
                layers["reproj"] = None
            else:
                proj, observed, residual, names = got
                texts = tuple(f"{r:.1f}px" if np.isfinite(r) and r >= opts.residual_min_px else ""
                              for r in residual) if opts.residuals else ()
                layers["reproj"] = Points(proj, tuple(names), texts, observed)
            out[view] = layers
        return out

    def _track_layers(self, view: str, frame: int, opts: OverlayOptions) -> dict:
        tracks = self.session.tracks(view) if opts.tracks else None
        at = tracks.at(frame) if tracks is not None else None
        if at is None:
            return {"tracks": None, "manual": None, "uncertain": None}
        uv, flags = at
        names = np.array(tracks.markers, dtype=object)
        manual = (flags & TRACK_FLAGS["manual"]) != 0
        uncertain = ~manual & ((flags & (TRACK_FLAGS["uncertain"] | TRACK_FLAGS["filled"])) != 0)
        auto = ~manual & ~uncertain
        return {layer: Points(uv[sel], tuple(names[sel]), None if opts.names else ())
                for layer, sel in (("tracks", auto), ("manual", manual), ("uncertain", uncertain))}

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
        """What the frames' projections are made from, gathered once per calibration and
        trajectories: ``{"group", "names", "world": (n_frames, n_markers, 3), "markers",
        "head_R", "head_t", "helmet": (15, 3), "unseen": (n_views, 15) bool}`` (keys
        absent when there is nothing to project). Each frame is projected when it is
        drawn (:meth:`_projected_at`): projecting every frame at once took a third of a
        second of the GUI thread on a long session."""
        if self._projected is not None:
            return self._projected
        self._projected = {"frames": {}}
        traj = self.session.trajectories()
        group = self._group() if traj is not None else None
        if group is None:
            return self._projected
        arrays, meta = traj
        self._projected.update(group=group, names=tuple(group.names))
        world = arrays.get("world")
        if world is not None:
            self._projected["world"] = np.asarray(world, dtype=float)
            self._projected["markers"] = tuple(meta.get("markers", ()))
        R, t = arrays.get("head_R"), arrays.get("head_t")
        if R is not None and t is not None:
            self._projected.update(head_R=np.asarray(R, dtype=float),
                                   head_t=np.asarray(t, dtype=float),
                                   helmet=self.session.session.helmet_array(),
                                   unseen=self._unseen(group.names))
        return self._projected

    #: Frames projected at once (:meth:`_projected_at`): one call for a block costs about
    #: what one for a frame did (numpy's overhead), and playback and steps go through them.
    PROJECT_BLOCK = 32

    def _projected_at(self, frame: int) -> dict:
        """``{"world": (n_views, n_markers, 2), "helmet": (n_views, 15, 2)}`` of `frame`
        (keys absent where there is nothing to project), projected with the frames of its
        block (:data:`PROJECT_BLOCK`), kept for the last blocks."""
        got = self._projections()
        cache = got["frames"]
        block = frame - frame % self.PROJECT_BLOCK
        if block not in cache:
            if len(cache) >= 4:
                cache.pop(next(iter(cache)))
            cache[block] = self._project_block(got, block, block + self.PROJECT_BLOCK)
        out = {}
        for key, values in cache[block].items():
            i = frame - block
            if i < len(values) and values[i] is not None:
                out[key] = values[i]
        return out

    @staticmethod
    def _project_block(got: dict, first: int, stop: int) -> dict[str, list]:
        """Per key, the projections of frames `first`..`stop` - 1 (None for a frame that
        has none: outside the trajectories, no head pose)."""
        out: dict[str, list] = {}
        group = got.get("group")
        world = got.get("world")
        if world is not None and first < world.shape[0]:
            projected = np.asarray(group.project(world[first:stop]), dtype=float)
            out["world"] = [projected[:, i] for i in range(projected.shape[1])]
        R = got.get("head_R")
        if R is not None and first < R.shape[0]:
            R_block, t_block = R[first:stop], got["head_t"][first:stop]
            posed = np.isfinite(R_block).reshape(len(R_block), -1).all(axis=1)
            helmets: list = [None] * len(R_block)
            if posed.any():
                placed = backend.helmets_in_world(got["helmet"], R_block[posed], t_block[posed])
                projected = np.array(group.project(placed), dtype=float)  # (views, n, 15, 2)
                for k, i in enumerate(np.flatnonzero(posed)):
                    helmet = projected[:, k].copy()
                    helmet[got["unseen"]] = np.nan
                    helmets[i] = helmet
            out["helmet"] = helmets
        return out

    def _unseen(self, views) -> np.ndarray:
        """``(n_views, 15)``: the helmet points a view never saw (hidden behind the head from
        that camera), drawn as NaN so the model does not show them through the face."""
        from analysis.markers import REFERENCE_POINTS

        unseen = np.zeros((len(views), len(REFERENCE_POINTS)), dtype=bool)
        for i, view in enumerate(views):
            tracks = self.session.tracks(view)
            if tracks is None:
                continue
            cols = [tracks.markers.index(m) if m in tracks.markers else -1 for m in REFERENCE_POINTS]
            unseen[i] = [not (c >= 0 and bool(np.isfinite(tracks.uv[:, c, 0]).any())) for c in cols]
        return unseen

    def _helmet(self, frame: int) -> dict[str, np.ndarray]:
        """Per view: the helmet model R1..R15 placed by this frame's head pose, projected."""
        projected = self._projected_at(frame).get("helmet")
        if projected is None:
            return {}
        return {view: projected[i] for i, view in enumerate(self._projections()["names"])}

    def _reprojection(self, frame: int) -> dict[str, tuple]:
        """Per view: projected 3D points, observed 2D, residual px, marker names."""
        projected = self._projected_at(frame).get("world")
        if projected is None:
            return {}
        got = self._projections()
        markers = got["markers"]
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
