"""The segmentation editor, in the manner of Praat's TextGrid editor.

Waveform and spectrogram of the visible span, the tiers ``words`` and ``phones`` under them.
Drag a boundary to move it (snapped to the nearest zero crossing when asked), double-click an
interval to edit its label, split at the cursor, merge with the next, insert over the
selection (drag in the waveform, spectrogram or tiers to select), delete. Every edit is one
command of the window's undo stack (``capture_app.models.segmentation``: the segmentation
model's own history is not used) and is saved to the project at once.

The video cursor shows as an orange line, and the view follows it; a click moves it (a click
on a phone to the phone's start), so the trajectory plots and the views follow too. Playing a
selection, a phone or a word moves a green play-head across the waveform, the spectrogram
and the tiers, and the video cursor with it (with or without sound output); Escape stops it
and the cursor goes back to where the play started. The
automatic alignment runs off the GUI thread for the word chosen or for the whole session;
boundaries the aligner doubts are red, and "Next doubtful" goes from one to the next.

Keys (with the panel focused): ``+``/``-`` zoom in/out, ``0`` whole recording, ``N`` zoom to
the selection, Page Up/Down scroll, Tab play the selection (or the view), Return split at the
cursor, ``M`` merge with the next, Delete delete the interval, F2 edit its label, ``D`` next
doubtful boundary, ``A`` accept the boundary at the cursor as right (it is no longer doubtful).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QEvent, Qt, QTimer
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog,
                               QHBoxLayout, QLabel, QLineEdit, QMenu, QProgressBar, QScrollBar,
                               QSizePolicy, QToolButton, QVBoxLayout, QWidget)

from capture_app import backend
from capture_app.context import AppContext
from capture_app.models.segmentation import (SegmentationDoc, SpectrogramView,
                                             load_view_settings, save_view_settings)
from capture_app.models.settings import SettingsModel
from capture_app.widgets.audio_out import AudioOut
from capture_app.widgets.shown import dock_of, shown
from capture_app.widgets.spectrogram_view import SpectrogramPlot, WaveformPlot
from capture_app.widgets.tier_view import TierPlot

CURSOR_PEN = pg.mkPen("#ff8c00", width=2)
PLAYHEAD_PEN = pg.mkPen("#10a030", width=2)
PLAYHEAD_MS = 25   # how often the play-head moves
SCROLL_UNITS = 1000  # scroll bar steps per second
POOL_LINES, POOL_STEP = 64, 8   # boundary lines made ahead, a few per pass


class _LabelEditor(QLineEdit):
    """The in-place label editor: Return (or leaving it) saves, Escape cancels."""

    def __init__(self, parent, on_done):
        super().__init__(parent)
        self._on_done = on_done
        self._done = False
        self.editingFinished.connect(lambda: self.finish(True))

    def event(self, event) -> bool:
        if event.type() == QEvent.Type.ShortcutOverride:
            event.accept()  # every key is typed here, not taken by the panel's shortcuts
            return True
        return super().event(event)

    def keyPressEvent(self, event) -> None:
        if event.key() == Qt.Key.Key_Escape:
            self.finish(False)
            return
        super().keyPressEvent(event)

    def finish(self, save: bool) -> None:
        if self._done:
            return
        self._done = True
        self._on_done(self.text() if save else None)
        self.hide()
        self.deleteLater()


class SegmentationPanel(QWidget):
    """The segmentation editor of the open session."""

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.doc = SegmentationDoc(ctx.session, ctx.undo, self,
                                   workers=getattr(ctx, "workers", None),
                                   later=getattr(ctx, "later", None))
        self.view_settings = SettingsModel(SpectrogramView, load_view_settings,
                                           save_view_settings, self)
        self.audio = AudioOut(self)
        self._no_sound_told = False
        self.worker = None
        self.selection: tuple[float, float] | None = None
        self._visited: float | None = None       # the boundary 'Next doubtful' went to
        self.last_played: tuple[float, float] | None = None
        self._play_start = 0.0
        self.label_editor: _LabelEditor | None = None
        self._build()
        self._redraw_timer = QTimer(self)
        self._redraw_timer.setSingleShot(True)
        self._redraw_timer.setInterval(30)
        self._redraw_timer.timeout.connect(self.redraw_view)
        self._playhead_timer = QTimer(self)
        self._playhead_timer.setInterval(PLAYHEAD_MS)
        self._playhead_timer.timeout.connect(self._move_playhead)
        self._stale = False   # a redraw was left for when the panel is shown (or read)
        self._cursor_pending = False  # the cursor and the view follow it once shown
        self._dock = None
        # the tiers' boundary lines are made a few at a time while the window is idle,
        # not all at once in the first drawing of a session
        self._pool_timer = QTimer(self)
        self._pool_timer.setInterval(2)
        self._pool_timer.timeout.connect(
            lambda: self.tiers.prepare(POOL_LINES, POOL_STEP)
            or self._pool_timer.stop())
        self._pool_timer.start()
        self.tiers.vb.sigXRangeChanged.connect(lambda *_: self._redraw_timer.start())
        self.doc.audioChanged.connect(self._audio_changed)
        self.doc.changed.connect(self._segmentation_changed)
        self.doc.loaded.connect(self._show_session)
        self.view_settings.settingsChanged.connect(self._apply_view_settings)
        ctx.session.opened.connect(self._opened)
        ctx.session.closed.connect(self._enable)
        ctx.session.closed.connect(lambda: self._stop_playhead(restore=False))
        ctx.frames.frameChanged.connect(self._frame_changed)
        ctx.frames.playingChanged.connect(self._playing_changed)
        self._apply_view_settings(self.view_settings.settings)
        self._enable()

    # -- building ----------------------------------------------------------------------------
    def _build(self) -> None:
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.setSpacing(2)
        row = QHBoxLayout()
        self.band = QComboBox(self)
        self.band.addItems(["wide band", "narrow band"])
        self.band.setToolTip("Wide band (5 ms window): formants and boundaries; narrow band "
                             "(30 ms): harmonics")
        self.band.currentIndexChanged.connect(
            lambda i: self._set_view("band", "narrow" if i else "wide"))
        row.addWidget(self.band)
        row.addWidget(QLabel("range"))
        self.dyn_range = QDoubleSpinBox(self)
        self.dyn_range.setRange(10, 120)
        self.dyn_range.setSuffix(" dB")
        self.dyn_range.setDecimals(0)
        self.dyn_range.setToolTip("Dynamic range: levels this far below the loudest are white")
        self.dyn_range.valueChanged.connect(lambda v: self._set_view("dynamic_range_db", v))
        row.addWidget(self.dyn_range)
        self.max_freq = QDoubleSpinBox(self)
        self.max_freq.setRange(500, 24000)
        self.max_freq.setSingleStep(500)
        self.max_freq.setDecimals(0)
        self.max_freq.setSuffix(" Hz")
        self.max_freq.setToolTip("Highest frequency shown")
        self.max_freq.valueChanged.connect(lambda v: self._set_view("max_freq", v))
        row.addWidget(self.max_freq)
        self.snap = QCheckBox("snap to zero", self)
        self.snap.setToolTip("A dropped boundary moves to the nearest zero crossing (5 ms)")
        self.snap.toggled.connect(lambda on: self._set_view("snap", on))
        row.addWidget(self.snap)
        row.addSpacing(8)
        for text, slot, tip in (("+", lambda: self.zoom(0.5), "Zoom in (+)"),
                                ("-", lambda: self.zoom(2.0), "Zoom out (-)"),
                                ("all", self.zoom_all, "The whole recording (0)"),
                                ("sel", self.zoom_selection, "Zoom to the selection (N)")):
            b = QToolButton(self)
            b.setText(text)
            b.setToolTip(tip)
            b.clicked.connect(slot)
            row.addWidget(b)
        row.addStretch(1)
        lay.addLayout(row)
        row = QHBoxLayout()
        self.play_sel = self._button(row, "Play sel.", self.play_selection,
                                     "Play the selection, or the visible span (Tab)")
        self.play_phone = self._button(row, "Play phone", lambda: self.play_interval("phones"),
                                       "Play the phone chosen (or at the cursor)")
        self.play_word = self._button(row, "Play word", lambda: self.play_interval("words"),
                                      "Play the word chosen (or at the cursor)")
        self.with_video = QCheckBox("sound with video", self)
        self.with_video.setToolTip("Play the audio while the video plays (Space)")
        self.with_video.setChecked(True)
        row.addWidget(self.with_video)
        row.addSpacing(8)
        self.split_button = self._button(row, "Split", self.split_at_cursor,
                                         "Split the interval of the chosen tier at the cursor "
                                         "(Return)")
        self.merge_button = self._button(row, "Merge", self.merge_selected,
                                         "Merge the chosen interval with the next one (M)")
        row.addStretch(1)
        lay.addLayout(row)
        row = QHBoxLayout()
        self.insert_button = self._button(row, "Insert", self.insert_selection,
                                          "A new interval over the selection, in the chosen "
                                          "tier")
        self.delete_button = self._button(row, "Delete", self.delete_selected,
                                          "The chosen interval becomes silence (Delete)")
        self.label_button = self._button(row, "Label...", self.edit_selected_label,
                                         "Edit the chosen interval's label (F2, or double-click)")
        row.addSpacing(8)
        self.align_word_button = self._button(row, "Align word", self.align_word,
                                              "Align the phones of the word chosen again "
                                              "(eSpeak NG and DTW)")
        self.align_all_button = self._button(row, "Align all", self.align_all,
                                             "Segment the whole session: words from the prompts, "
                                             "then their phones (replaces the segmentation; "
                                             "Ctrl+Z brings it back)")
        self.progress = QProgressBar(self)
        self.progress.setMaximumWidth(120)
        self.progress.setTextVisible(False)
        self.progress.hide()
        row.addWidget(self.progress)
        self.cancel_button = self._button(row, "Cancel", self.cancel, "Stop the alignment")
        self.cancel_button.hide()
        self.doubt_button = self._button(row, "Next doubtful", self.next_doubtful,
                                         "The next boundary the aligner was not sure of (D); drag "
                                         "it where it belongs, or press A if it is right")
        self.file_button = QToolButton(self)
        self.file_button.setText("Import / export")
        self.file_button.setPopupMode(QToolButton.ToolButtonPopupMode.InstantPopup)
        menu = QMenu(self.file_button)
        menu.addAction("Import TextGrid or Audacity labels...", self._ask_import)
        menu.addAction("Export TextGrid...", self._ask_export_textgrid)
        menu.addAction("Export phones as Audacity labels...",
                       lambda: self._ask_export_labels("phones"))
        menu.addAction("Export words as Audacity labels...",
                       lambda: self._ask_export_labels("words"))
        self.file_button.setMenu(menu)
        row.addWidget(self.file_button)
        self.info = QLabel("", self)
        self.info.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        row.addWidget(self.info, 1)
        lay.addLayout(row)

        self.graphics = pg.GraphicsLayoutWidget(self)
        self.graphics.setBackground("w")
        self.graphics.ci.layout.setSpacing(0)
        self.waveform = WaveformPlot()
        self.spectrogram = SpectrogramPlot()
        self.tiers = TierPlot()
        self.graphics.addItem(self.waveform, row=0, col=0)
        self.graphics.addItem(self.spectrogram, row=1, col=0)
        self.graphics.addItem(self.tiers, row=2, col=0)
        lay_ = self.graphics.ci.layout
        lay_.setRowStretchFactor(0, 2)
        lay_.setRowStretchFactor(1, 5)
        lay_.setRowStretchFactor(2, 2)
        self.graphics.setMinimumHeight(260)
        for plot in (self.waveform, self.spectrogram):
            plot.setXLink(self.tiers)
        self.plots = (self.waveform, self.spectrogram, self.tiers)
        self.cursors = []
        self.playheads = []
        self.regions = []
        for plot in self.plots:
            line = pg.InfiniteLine(pos=0, angle=90, movable=False, pen=CURSOR_PEN)
            line.setZValue(50)
            plot.addItem(line, ignoreBounds=True)
            self.cursors.append(line)
            head = pg.InfiniteLine(pos=0, angle=90, movable=False, pen=PLAYHEAD_PEN)
            head.setZValue(55)
            head.hide()
            plot.addItem(head, ignoreBounds=True)
            self.playheads.append(head)
            region = pg.LinearRegionItem((0, 0), movable=False,
                                         brush=pg.mkBrush(120, 170, 255, 60),
                                         pen=pg.mkPen(None))
            region.setZValue(-10)
            region.hide()
            plot.addItem(region, ignoreBounds=True)
            self.regions.append(region)
            plot.vb.sigClicked.connect(lambda x, y, p=plot: self._clicked(p, x, y))
            plot.vb.sigSelecting.connect(self._selecting)
        self.tiers.boundaryMoving.connect(self._boundary_moving)
        self.tiers.boundaryMoved.connect(self.move_boundary)
        self.tiers.intervalClicked.connect(self._interval_clicked)
        self.tiers.intervalDoubleClicked.connect(self.edit_label)
        lay.addWidget(self.graphics, 1)
        self.scroll = QScrollBar(Qt.Orientation.Horizontal, self)
        self.scroll.valueChanged.connect(self._scrolled)
        lay.addWidget(self.scroll)

        for key, slot in (("+", lambda: self.zoom(0.5)), ("=", lambda: self.zoom(0.5)),
                          ("-", lambda: self.zoom(2.0)), ("0", self.zoom_all),
                          ("N", self.zoom_selection), ("PgDown", lambda: self.page(1)),
                          ("PgUp", lambda: self.page(-1)), ("Tab", self.play_selection),
                          ("Return", self.split_at_cursor), ("M", self.merge_selected),
                          ("Delete", self.delete_selected), ("F2", self.edit_selected_label),
                          ("D", self.next_doubtful), ("A", self.accept_boundary),
                          ("Escape", self.stop_playing)):
            s = QShortcut(QKeySequence(key), self)
            s.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            s.activated.connect(slot)

    def _button(self, row, text, slot, tip) -> QToolButton:
        b = QToolButton(self)
        b.setText(text)
        b.setToolTip(tip)
        b.clicked.connect(slot)
        row.addWidget(b)
        return b

    def _say(self, text: str) -> None:
        self.info.setText(text)
        self.info.setToolTip(text)

    def _enable(self) -> None:
        is_open = self.ctx.session.is_open
        busy = self.worker is not None
        for w in (self.split_button, self.merge_button, self.insert_button, self.delete_button,
                  self.label_button, self.doubt_button, self.file_button):
            w.setEnabled(is_open)
        for w in (self.align_word_button, self.align_all_button):
            w.setEnabled(is_open and not busy)
        self.progress.setVisible(busy)
        self.cancel_button.setVisible(busy)

    # -- session, settings -------------------------------------------------------------------
    def _opened(self, _session) -> None:
        try:
            self.view_settings.attach(self.ctx.session.store)
        except ValueError as exc:
            self.ctx.messages.exception(exc, "spectrogram settings: using the defaults")
        self._enable()
        if self.doc.is_loading:
            self._say("reading the audio and the segmentation ...")
        else:
            self._show_session()

    def _show_session(self) -> None:
        """The session's audio and segmentation are read: say what failed, draw the view."""
        if not self.ctx.session.is_open:
            return
        if self.doc.audio_error:
            self.ctx.messages.warning(f"segmentation editor: no audio ({self.doc.audio_error})")
        if self.doc.load_error:
            self.ctx.messages.warning(f"the stored segmentation cannot be read: "
                                      f"{self.doc.load_error}")
        self._segmentation_changed()
        # placed now, drawn in a pass of the event loop of its own (the redraw timer)
        span = min(5.0, self.doc.duration or 1.0)
        self._place_view(self.ctx.frames.time_s - span / 2, span)
        self._redraw_timer.start()

    def _set_view(self, name: str, value) -> None:
        try:
            self.view_settings.set_value(name, value)
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, "spectrogram settings not saved")

    def _apply_view_settings(self, s: SpectrogramView) -> None:
        for w, value in ((self.band, 1 if s.band == "narrow" else 0),
                         (self.dyn_range, s.dynamic_range_db), (self.max_freq, s.max_freq),
                         (self.snap, s.snap)):
            w.blockSignals(True)
            if isinstance(w, QComboBox):
                w.setCurrentIndex(value)
            elif isinstance(w, QCheckBox):
                w.setChecked(value)
            else:
                w.setValue(value)
            w.blockSignals(False)
        self.spectrogram.set_view(narrow=s.band == "narrow", dynamic_range_db=s.dynamic_range_db,
                                  max_freq=s.max_freq)
        self.redraw_view()

    def _audio_changed(self) -> None:
        self.waveform.set_audio(self.doc.samples, self.doc.sample_rate)
        self.spectrogram.set_audio(self.doc.samples, self.doc.sample_rate)
        self.spectrogram.set_view(**self._spec_args())
        self._set_limits()

    def _spec_args(self) -> dict:
        s = self.view_settings.settings
        return dict(narrow=s.band == "narrow", dynamic_range_db=s.dynamic_range_db,
                    max_freq=s.max_freq)

    def _set_limits(self) -> None:
        d = max(self.doc.duration, 0.01)
        for plot in self.plots:
            plot.vb.setLimits(xMin=0.0, xMax=d, minXRange=0.005)

    def _segmentation_changed(self) -> None:
        # a moved boundary: only it and the labels beside it are drawn again; the waveform
        # and spectrogram (the audio's, not the segmentation's) never are
        moved = self.doc.moved
        if moved is None or not self.tiers.boundary_moved(self.doc.segmentation, *moved):
            self._set_limits()
            # drawn now when shown; while a session is installed, by the view's one redraw
            draw = self._on_screen() and not self.doc.installing
            self._stale = self._stale or not draw
            self.tiers.set_segmentation(self.doc.segmentation, backend.doubtful_level(),
                                        redraw=draw)
        seg = self.doc.segmentation
        n_words = sum(1 for w in seg.labels("words") if w)
        n_phones = sum(1 for p in seg.labels("phones") if p)
        n_doubt = len(seg.doubtful(backend.doubtful_level()))
        text = (f"{n_words} words, {n_phones} phones"
                + (f", {n_doubt} doubtful" if n_doubt else ""))
        # the aligner's name in the tooltip: the line stays short enough to be read whole
        self.info.setText(text)
        self.info.setToolTip(text + (f" boundaries (aligned by {seg.aligner})" if n_doubt
                                     and seg.aligner else
                                     f" (aligned by {seg.aligner})" if seg.aligner else ""))

    # -- view range --------------------------------------------------------------------------
    def view_range(self) -> tuple[float, float]:
        (x0, x1), _ = self.tiers.vb.viewRange()
        return float(x0), float(x1)

    def set_view_range(self, t0: float, t1: float) -> None:
        self._place_view(t0, t1 - t0)
        self.redraw_view()

    def _place_view(self, t0: float, span: float) -> None:
        d = max(self.doc.duration, 0.01)
        span = min(max(span, 0.005), d)
        t0 = min(max(t0, 0.0), d - span)
        self.tiers.setXRange(t0, t0 + span, padding=0)

    def zoom_around(self, t: float, span: float) -> None:
        self.set_view_range(t - span / 2, t + span / 2)

    def zoom(self, factor: float) -> None:
        """Zoom in (`factor` < 1) or out around the cursor if visible, else the middle."""
        x0, x1 = self.view_range()
        t = self.ctx.frames.time_s
        if not x0 <= t <= x1:
            t = (x0 + x1) / 2
        self.set_view_range(t - (t - x0) * factor, t + (x1 - t) * factor)

    def zoom_all(self) -> None:
        self.set_view_range(0.0, self.doc.duration)

    def zoom_selection(self) -> None:
        if self.selection is not None and self.selection[1] > self.selection[0]:
            self.set_view_range(*self.selection)

    def page(self, direction: int) -> None:
        x0, x1 = self.view_range()
        step = 0.9 * (x1 - x0) * direction
        self.set_view_range(x0 + step, x1 + step)

    def _scrolled(self, value: int) -> None:
        x0, x1 = self.view_range()
        t0 = value / SCROLL_UNITS
        if abs(t0 - x0) > 0.5 / SCROLL_UNITS:
            self.set_view_range(t0, t0 + (x1 - x0))

    def redraw_view(self) -> None:
        """Draw the waveform, the spectrogram and the tiers of the visible span (when the
        panel is shown and the session's audio read: else when it is)."""
        self._redraw_timer.stop()
        if self.doc.is_loading or not self._on_screen():
            self._stale = True
            return
        self._stale = False
        x0, x1 = self.view_range()
        self.waveform.redraw(x0, x1)
        self.spectrogram.redraw(x0, x1)
        self.tiers.redraw(x0, x1)
        d = self.doc.duration
        self.scroll.blockSignals(True)
        self.scroll.setRange(0, max(int((d - (x1 - x0)) * SCROLL_UNITS), 0))
        self.scroll.setPageStep(max(int((x1 - x0) * SCROLL_UNITS), 1))
        self.scroll.setSingleStep(max(int((x1 - x0) * SCROLL_UNITS / 10), 1))
        self.scroll.setValue(int(round(x0 * SCROLL_UNITS)))
        self.scroll.blockSignals(False)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        self._redraw_timer.start()

    def _on_screen(self) -> bool:
        """Whether the panel can be seen: Qt keeps a dock behind another's tab visible
        (``isVisible()``), moved out of the window; drawn there, it drew a spectrogram and
        moved three cursors while playback showed the trajectories."""
        return shown(self)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self._watch_dock()
        self._caught_up()

    def _watch_dock(self) -> None:
        """Be told when the dock's tab is chosen (no show event comes then)."""
        if self._dock is not None:
            return
        dock = dock_of(self)
        if dock is not None:
            self._dock = dock
            dock.visibilityChanged.connect(lambda on: on and self.dock_shown())

    def dock_shown(self) -> None:
        """The panel's dock was shown (its tab chosen): what was left while it could not be
        seen is drawn, once it is in its place (the next pass of the event loop)."""
        QTimer.singleShot(0, self, self._caught_up)

    def _caught_up(self) -> None:
        if not self._on_screen():
            return
        if self._cursor_pending:
            self._frame_changed(self.ctx.frames.frame)
        if self._stale:
            self.redraw_view()

    @property
    def drawing_pending(self) -> bool:
        """Whether the panel has yet to draw what it shows (the session's audio being read,
        a redraw scheduled): a screenshot waits for it."""
        return self.doc.is_loading or self._redraw_timer.isActive() or (
            self._stale and self._on_screen())

    # -- the video cursor --------------------------------------------------------------------
    def _frame_changed(self, frame: int) -> None:
        if not self._on_screen() and not self._playhead_timer.isActive():
            self._cursor_pending = True  # placed when the panel can be seen
            return
        self._cursor_pending = False
        t = frame / self.ctx.frames.fps
        for line in self.cursors:
            line.setValue(t)
        if self.doc.is_loading:
            return    # the view is placed around the cursor once the audio is read
        x0, x1 = self.view_range()
        if not x0 <= t <= x1 and x1 > x0:
            span = x1 - x0
            # playing: the next page starts at the cursor; a jump: the cursor in the middle
            ahead = self.ctx.frames.playing or self._playhead_timer.isActive()
            start = t - 0.05 * span if ahead else t - span / 2
            self.set_view_range(start, start + span)

    def _set_cursor(self, t: float) -> None:
        frames = self.ctx.frames
        frames.set_frame(frames.frame_at(t))
        self._frame_changed(frames.frame)

    def _interrupt(self) -> None:
        """A click while a span plays stops it (the click says where the cursor goes)."""
        if self._playhead_timer.isActive():
            self.audio.stop()
            self._stop_playhead(restore=False)

    def _clicked(self, plot, x: float, y: float) -> None:
        if plot is self.tiers:
            return  # the tier plot says which interval (intervalClicked)
        self._interrupt()
        self.set_selection(None)
        self._set_cursor(x)

    def _interval_clicked(self, tier: str, index: int, _t: float) -> None:
        self._interrupt()
        self.tiers.select(tier, index)
        iv = self.doc.segmentation.intervals(tier)[index]
        self.set_selection((iv.start, iv.end))
        self._set_cursor(iv.start)

    def _selecting(self, t0: float, t1: float, finished: bool) -> None:
        self.set_selection((max(t0, 0.0), min(t1, self.doc.duration)))
        if finished:
            self._say(f"selection {t0:.3f}-{t1:.3f} s ({(t1 - t0) * 1000:.0f} ms)")

    def set_selection(self, span: tuple[float, float] | None) -> None:
        """Select the time span `span` (None: nothing)."""
        self.selection = span
        for region in self.regions:
            if span is None or span[1] <= span[0]:
                region.hide()
            else:
                region.setRegion(span)
                region.show()

    # -- editing -----------------------------------------------------------------------------
    @property
    def tier(self) -> str:
        """The tier edited: the one of the chosen interval (phones by default)."""
        return self.tiers.selected[0] if self.tiers.selected else "phones"

    def _edit(self, text: str, change, moved: tuple[str, int] | None = None) -> bool:
        try:
            self.doc.edit(text, change, moved=moved)
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, f"{text}: not done")
            self.tiers.redraw(*self.view_range())  # a refused drag goes back
            return False
        self.ctx.messages.info(f"{text} (saved)")
        return True

    def _boundary_moving(self, tier: str, index: int, t: float) -> None:
        self._say(f"{tier} boundary at {t:.4f} s (drop to save)")

    def move_boundary(self, tier: str, index: int, t: float) -> bool:
        """Move boundary `index` of `tier` to `t` s (to the nearest zero crossing when
        snapping): one undoable edit, saved."""
        if self.view_settings.settings.snap and len(self.doc.samples):
            t = backend.nearest_zero_crossing(self.doc.samples, self.doc.sample_rate, t)
        return self._edit(f"move {tier} boundary to {t:.3f} s",
                          lambda s: s.move_boundary(tier, index, t), moved=(tier, index))

    def _chosen(self, tier: str | None = None) -> int | None:
        """Index of the interval chosen in `tier` (the tier edited), else the one at the
        cursor."""
        tier = tier or self.tier
        if self.tiers.selected and self.tiers.selected[0] == tier:
            return self.tiers.selected[1]
        if not self.ctx.session.is_open:
            return None
        return self.doc.segmentation.index_at(tier, self.ctx.frames.time_s)

    def split_at_cursor(self) -> bool:
        """Split the interval of the chosen tier at the cursor (or the selection's start)."""
        tier = self.tier
        t = self.selection[0] if self.selection else self.ctx.frames.time_s
        i = self.doc.segmentation.index_at(tier, t)
        ok = self._edit(f"split {tier} interval at {t:.3f} s", lambda s: s.split(tier, i, t))
        if ok:
            self.tiers.select(tier, i)
        return ok

    def merge_selected(self) -> bool:
        """Merge the chosen interval with the next one."""
        tier, i = self.tier, self._chosen()
        if i is None:
            return False
        return self._edit(f"merge {tier} intervals {i} and {i + 1}", lambda s: s.merge(tier, i))

    def insert_selection(self, label: str = "?") -> bool:
        """Insert an interval labelled `label` over the selection, in the chosen tier."""
        if not self.selection:
            self.ctx.messages.warning("insert: select a span first (drag over the waveform, "
                                      "the spectrogram or the tiers)")
            return False
        tier, (a, b) = self.tier, self.selection
        got: list[int] = []
        ok = self._edit(f"insert {tier} interval {a:.3f}-{b:.3f} s",
                        lambda s: got.append(s.insert(tier, a, b, label)))
        if ok:
            self.tiers.select(tier, got[0])
        return ok

    def delete_selected(self) -> bool:
        """The chosen interval becomes silence (joined with silent neighbours)."""
        tier, i = self.tier, self._chosen()
        if i is None:
            return False
        ok = self._edit(f"delete {tier} interval {i}", lambda s: s.delete(tier, i))
        if ok:
            self.tiers.select(None)
        return ok

    def relabel(self, tier: str, index: int, label: str) -> bool:
        """Give interval `index` of `tier` the label `label` (nothing when unchanged)."""
        if self.doc.segmentation.labels(tier)[index] == label:
            return True
        return self._edit(f"label {tier} interval {index} '{label}'",
                          lambda s: s.relabel(tier, index, label))

    def edit_selected_label(self) -> None:
        i = self._chosen()
        if i is not None:
            self.edit_label(self.tier, i)

    def edit_label(self, tier: str, index: int) -> _LabelEditor | None:
        """Edit the label of interval `index` of `tier` in place (Return saves)."""
        if not self.ctx.session.is_open:
            return None
        if self.label_editor is not None:
            self.label_editor.finish(True)
        self.tiers.select(tier, index)
        rect = self.tiers.interval_rect(tier, index)
        box = self.graphics.mapFromScene(rect).boundingRect()
        editor = _LabelEditor(self.graphics, lambda text: self._label_done(tier, index, text))
        editor.setText(self.doc.segmentation.labels(tier)[index])
        editor.selectAll()
        width = max(box.width(), 80)
        editor.setGeometry(int(box.center().x() - width / 2), box.top() + 2, int(width),
                           max(box.height() - 4, 20))
        editor.show()
        editor.setFocus()
        self.label_editor = editor
        return editor

    def _label_done(self, tier: str, index: int, text: str | None) -> None:
        self.label_editor = None
        if text is not None and index < len(self.doc.segmentation.labels(tier)):
            self.relabel(tier, index, text.strip())
        self.graphics.setFocus()

    # -- doubtful boundaries -----------------------------------------------------------------
    def next_doubtful(self) -> float | None:
        """Go to the next boundary the aligner doubted after the cursor (round to the first);
        returns its time, None when there is none."""
        seg = self.doc.segmentation
        idx = np.sort(seg.doubtful(backend.doubtful_level()))
        if idx.size == 0:
            self._say("no doubtful boundaries")
            return None
        times = seg.boundaries("phones")[idx]
        now = self.ctx.frames.time_s
        later = np.flatnonzero(times > now + 0.5 / self.ctx.frames.fps)
        k = int(idx[later[0]] if later.size else idx[0])
        t = float(seg.boundaries("phones")[k])
        x0, x1 = self.view_range()
        if not x0 <= t <= x1:
            self.zoom_around(t, x1 - x0)
        self.tiers.select("phones", min(k, len(seg.labels("phones")) - 1))
        self._set_cursor(t)
        conf = seg.confidence()[k]
        self._visited = t
        self._say(f"doubtful boundary at {t:.3f} s (confidence {conf:.2f}): drag it where it "
                  "belongs, or press A if it is right")
        return t

    def accept_boundary(self) -> bool:
        """Accept the phone boundary at the cursor as right (A): its confidence becomes 1
        and it no longer counts as doubtful; one undoable edit, saved."""
        if not self.ctx.session.is_open:
            return False
        seg, t = self.doc.segmentation, self.ctx.frames.time_s
        k = seg.boundary_near("phones", t, 1.0 / self.ctx.frames.fps)  # the cursor is on frames
        if k is None and self._visited is not None:
            k = seg.boundary_near("phones", self._visited, 1e-6)
        if k is None:
            self._say(f"no phone boundary at the cursor ({t:.3f} s) to accept: 'Next "
                      "doubtful' (D) goes to one")
            return False
        at = float(seg.boundaries("phones")[k])
        return self._edit(f"accept phone boundary at {at:.3f} s",
                          lambda s: s.accept_boundary(k))

    # -- sound -------------------------------------------------------------------------------
    def play(self, t0: float, t1: float, *, follow: bool = True) -> bool:
        """Play `t0`..`t1` s with a moving play-head that the video cursor follows (`follow`;
        not when the video's own playback drives the cursor); says once when the machine has
        no sound output (the play-head moves all the same). False without sound."""
        self.last_played = (t0, t1)
        self._stop_playhead(restore=False)
        heard = self.audio.play(self.doc.samples, self.doc.sample_rate, t0, t1)
        if follow and t1 > t0:
            self._play_start = t0
            self._set_playhead(t0)
            self._playhead_timer.start()
        if heard:
            return True
        if not self._no_sound_told:
            self._no_sound_told = True
            self.ctx.messages.warning(f"{self.audio.reason}: nothing is heard; everything "
                                      "else works the same")
        return False

    def play_selection(self) -> bool:
        span = self.selection if self.selection else self.view_range()
        return self.play(*span)

    def play_interval(self, tier: str) -> bool:
        i = self._chosen(tier) if self.tiers.selected and self.tiers.selected[0] == tier \
            else self.doc.segmentation.index_at(tier, self.selection[0] if self.selection
                                                else self.ctx.frames.time_s)
        if i is None:
            return False
        iv = self.doc.segmentation.intervals(tier)[i]
        return self.play(iv.start, iv.end)

    @property
    def playhead(self) -> float | None:
        """Where the play-head is (seconds), None when nothing is being played."""
        return self.playheads[0].value() if self.playheads[0].isVisible() else None

    def _set_playhead(self, t: float) -> None:
        for head in self.playheads:
            head.setValue(t)
            head.show()
        frames = self.ctx.frames
        if self.ctx.session.is_open:
            frames.set_frame(frames.frame_at(t))   # the video and the other views follow

    def _move_playhead(self) -> None:
        t = self.audio.position()
        if t is None:
            self._stop_playhead(restore=True)
        else:
            self._set_playhead(t)

    def _stop_playhead(self, *, restore: bool) -> None:
        was = self._playhead_timer.isActive()
        self._playhead_timer.stop()
        for head in self.playheads:
            head.hide()
        if was and restore and self.ctx.session.is_open:
            self._set_cursor(self._play_start)

    def stop_playing(self) -> None:
        """Stop the sound and the play-head; the cursor goes back to where the play began."""
        self.audio.stop()
        self._stop_playhead(restore=True)

    def _playing_changed(self, playing: bool) -> None:
        if not playing:
            self.audio.stop()
        elif self.with_video.isChecked() and self.ctx.session.is_open:
            self.play(self.ctx.frames.time_s, self.doc.duration, follow=False)

    # -- automatic alignment -----------------------------------------------------------------
    def _voice(self) -> str:
        s = self.ctx.session.session
        return (s.language if s is not None and s.language else "pt-br")

    def align_all(self) -> None:
        """Segment the whole session off the GUI thread (one undoable edit when done)."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        before = self.doc.data()

        def done(seg):
            edit = self._job_edit(seg, "automatic segmentation", before)
            if edit:
                n = sum(1 for w in seg.labels("words") if w)
                self.ctx.messages.info(f"{n} words aligned ({seg.aligner}); Ctrl+Z brings the "
                                       "previous segmentation back")

        self._start_job("automatic segmentation", backend.segment_all, s.session, s.store,
                        on_result=done)

    def align_word(self) -> None:
        """Align the phones of the chosen word (or the word at the cursor) again."""
        if not self.ctx.session.is_open or self.worker is not None:
            return
        i = self._chosen("words")
        seg = self.doc.segmentation
        if i is None or not seg.labels("words")[i].strip():
            self.ctx.messages.warning("align word: choose a word (click it in the words tier)")
            return
        label = seg.labels("words")[i]
        before = self.doc.data()
        self._start_job(f"aligning '{label}'", backend.align_word, self.doc.samples,
                        self.doc.sample_rate, seg.copy(), i, voice=self._voice(),
                        on_result=lambda new: self._job_edit(new, f"align word '{label}'",
                                                             before))

    def _job_edit(self, seg, text: str, before) -> bool:
        from capture_app.models.segmentation import SegmentationEdit, store_form

        edit = SegmentationEdit(self.doc, store_form(seg, before), text)
        edit.before = before
        try:
            self.ctx.undo.push(edit)
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, f"{text}: not saved")
            return False
        return True

    def _start_job(self, name: str, fn, *args, on_result, **kwargs) -> None:
        self.progress.setRange(0, 0)
        self.worker = self.ctx.run_job(name, fn, *args, on_result=on_result,
                                       on_progress=self._progress,
                                       on_finished=self._job_finished, **kwargs)
        self._enable()

    def _progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, max(total, 1))
        self.progress.setValue(done)

    def _job_finished(self) -> None:
        self.worker = None
        self._enable()

    def cancel(self) -> None:
        if self.worker is not None:
            self.worker.cancel()

    # -- import and export -------------------------------------------------------------------
    def import_file(self, path: str | Path) -> bool:
        """Replace the segmentation by a TextGrid's (tiers words and phones), or one tier by
        Audacity labels (``*words.txt``: the words; other ``.txt``: the phones)."""
        path = Path(path)
        try:
            got = backend.import_segmentation(path, self.doc.duration)
            if path.suffix.lower() == ".textgrid":
                self.doc.replace(got, f"import {path.name}")
            else:
                tier = "words" if path.stem.lower().endswith("words") else "phones"
                self.doc.edit(f"import {tier} from {path.name}",
                              lambda s: s.replace(tier, got.intervals(tier),
                                                  description="import"))
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, f"{path.name} not imported")
            return False
        self.ctx.messages.info(f"imported {path} (saved; Ctrl+Z undoes it)")
        return True

    def export_textgrid(self, path: str | Path) -> bool:
        return self._export(path, lambda p: backend.export_textgrid(p, self.doc.segmentation))

    def export_labels(self, path: str | Path, tier: str = "phones") -> bool:
        return self._export(path, lambda p: backend.export_audacity_labels(
            p, self.doc.segmentation, tier))

    def _export(self, path, write) -> bool:
        try:
            write(Path(path))
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, f"{Path(path).name} not written")
            return False
        self.ctx.messages.info(f"wrote {path}")
        return True

    def _folder(self) -> str:
        s = self.ctx.session.session
        return str(s.folder) if s is not None else ""

    def _ask_import(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Import segmentation", self._folder(),
                                              "TextGrid or labels (*.TextGrid *.txt)")
        if path:
            self.import_file(path)

    def _ask_export_textgrid(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export TextGrid",
                                              str(Path(self._folder()) / "segmentation.TextGrid"),
                                              "TextGrid (*.TextGrid)")
        if path:
            self.export_textgrid(path)

    def _ask_export_labels(self, tier: str) -> None:
        path, _ = QFileDialog.getSaveFileName(self, f"Export {tier} as Audacity labels",
                                              str(Path(self._folder()) / f"{tier}.txt"),
                                              "Labels (*.txt)")
        if path:
            self.export_labels(path, tier)
