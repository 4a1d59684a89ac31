"""The shared timeline: scrub, play, step, and each camera's frame offset."""

from __future__ import annotations

from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QAbstractSpinBox, QHBoxLayout, QLabel, QMainWindow, QSizePolicy,
                               QSlider, QSpinBox, QStyle, QToolButton, QVBoxLayout, QWidget)

from capture_app.models.messages import MessageLog
from capture_app.models.session import SessionModel
from capture_app.models.timeline import FrameModel


def _nth(n: int) -> str:
    """``2nd``, ``3rd``, ``4th``, ``11th``, ``21st``."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


class OffsetSpinBox(QSpinBox):
    """A camera offset: the mouse wheel changes it only once the box has the keyboard focus
    (clicked or tabbed into), so that scrolling past the timeline never moves a camera."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)  # the wheel does not give it the focus

    def wheelEvent(self, event) -> None:
        if self.hasFocus():
            super().wheelEvent(event)
        else:
            event.ignore()  # to whatever lies beneath, as if the box were not there


class TimelineWidget(QWidget):
    """Slider and buttons over a :class:`FrameModel`; offsets over a :class:`SessionModel`."""

    def __init__(self, frames: FrameModel, session: SessionModel, messages: MessageLog,
                 parent: QWidget | None = None, undo=None):
        super().__init__(parent)
        self.undo = undo
        self.frames = frames
        self.session = session
        self.messages = messages
        style = self.style()
        rows = QVBoxLayout(self)
        rows.setContentsMargins(4, 2, 4, 2)
        rows.setSpacing(2)
        lay = QHBoxLayout()
        lay.setContentsMargins(0, 0, 0, 0)
        rows.addLayout(lay)
        self._row1 = lay
        self._row2 = QHBoxLayout()
        self._row2.setContentsMargins(0, 0, 0, 0)
        rows.addLayout(self._row2)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)
        # opaque: the per-frame repaint of the slider and counters stops here instead
        # of repainting the dock and the window beneath
        self.setAutoFillBackground(True)

        def button(icon, tip, slot):
            b = QToolButton(self)
            b.setIcon(style.standardIcon(icon))
            b.setToolTip(tip)
            b.clicked.connect(slot)
            lay.addWidget(b)
            return b

        button(QStyle.StandardPixmap.SP_MediaSkipBackward, "First frame (Home)",
               lambda: frames.set_frame(0))
        button(QStyle.StandardPixmap.SP_MediaSeekBackward, "Previous frame (Left)",
               lambda: frames.step(-1))
        self.play = button(QStyle.StandardPixmap.SP_MediaPlay, "Play / pause (Space)",
                           frames.toggle_playing)
        button(QStyle.StandardPixmap.SP_MediaSeekForward, "Next frame (Right)",
               lambda: frames.step(1))
        button(QStyle.StandardPixmap.SP_MediaSkipForward, "Last frame (End)",
               lambda: frames.set_frame(frames.n_frames - 1))
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.setToolTip("Scrub through the session frames")
        lay.addWidget(self.slider, 1)
        self.spin = QSpinBox(self)
        self.spin.setToolTip("Session frame")
        self.spin.setKeyboardTracking(False)
        lay.addWidget(self.spin)
        self.time = QLabel(self)
        # its text changes every frame: a fixed size and plain text keep that from
        # re-laying out the window
        self.time.setTextFormat(Qt.TextFormat.PlainText)
        self.time.setFixedSize(self.time.fontMetrics().horizontalAdvance(
            "00000.000 s / 000000 fr") + 8, self.time.sizeHint().height())
        self.time.setToolTip("Time of the shown frame / the session's frames")
        lay.addWidget(self.time)
        self.offset_box = QWidget(self)
        self.offset_lay = QHBoxLayout(self.offset_box)
        self.offset_lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.offset_box)
        self._two_rows = False
        self.offsets: dict[str, QSpinBox] = {}

        self._follow = QTimer(self)
        self._follow.setSingleShot(True)
        self._follow.setInterval(0)
        self._follow.timeout.connect(self._show_frame)
        self.slider.valueChanged.connect(frames.set_frame)
        self.slider.sliderPressed.connect(lambda: frames.set_scrubbing(True))
        self.slider.sliderReleased.connect(lambda: frames.set_scrubbing(False))
        self.spin.valueChanged.connect(frames.set_frame)
        self.spin.editingFinished.connect(lambda: self._focus_views(self.spin))
        frames.frameChanged.connect(self._frame_changed)
        frames.rangeChanged.connect(self._range_changed)
        frames.playingChanged.connect(self._playing_changed)
        frames.strideChanged.connect(self._stride_changed)
        self._said_stride = 1  # the longest stride said in the messages in this playback
        #: ``later(task, key)``: where the offsets of a session just opened are made (the
        #: window's GUI queue: a pass of the event loop of their own); None: at once.
        self.later = None
        session.opened.connect(self._opened)
        session.closed.connect(self._build_offsets)
        session.offsetsChanged.connect(self._offsets_changed)
        self._range_changed(frames.n_frames)
        self._build_offsets()

    SLIDER_PX = 160
    """The slider's least width, px, with the offsets beside it; narrower, the offsets
    take a second row (the slider was 15 px wide at 1024 px, and the timeline's row set
    the window's least width)."""

    def _one_row_px(self) -> int:
        """The least width with everything in one row (the slider SLIDER_PX wide)."""
        lay = self._row1
        widgets = [lay.itemAt(i).widget() for i in range(lay.count())]
        rest = sum(w.sizeHint().width() for w in widgets
                   if w is not None and w is not self.slider and w is not self.offset_box)
        gaps = lay.spacing() * (len(widgets) + 1)
        margins = self.layout().contentsMargins()
        box = 0 if self.offset_box.isHidden() else self.offset_box.sizeHint().width()
        return (rest + box + self.SLIDER_PX + gaps
                + margins.left() + margins.right())

    def _reflow(self) -> None:
        """The offsets beside the slider when there is room, on a row of their own if not."""
        two = self.width() < self._one_row_px()
        if two == self._two_rows:
            return
        self._two_rows = two
        (self._row1 if two else self._row2).removeWidget(self.offset_box)
        if two:
            self._row2.addWidget(self.offset_box)
            self._row2.addStretch(0)
        else:
            while self._row2.count():
                self._row2.takeAt(0)
            self._row1.addWidget(self.offset_box)
        self.updateGeometry()

    def minimumSizeHint(self):
        """As narrow as the first row without the offsets (they wrap below)."""
        hint = super().minimumSizeHint()
        if not self._two_rows and not self.offset_box.isHidden():
            hint.setWidth(hint.width() - self.offset_box.minimumSizeHint().width())
        return hint

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if event.size().width() != event.oldSize().width():
            self._reflow()

    def _frame_changed(self, frame: int) -> None:
        # the views are drawn first: the slider and counters follow in the next pass of
        # the event loop (a fraction of a millisecond later), coalescing quick steps
        if not self._follow.isActive():
            self._follow.start()

    def _show_frame(self) -> None:
        frame = self.frames.frame
        # told by the model: no need to hear our own valueChanged back
        for w in (self.slider, self.spin):
            w.blockSignals(True)
            w.setValue(frame)
            w.blockSignals(False)
        self.time.setText(f"{self.frames.time_s:.3f} s / {self.frames.n_frames} fr")

    def _focus_views(self, box: QAbstractSpinBox) -> None:
        """After Enter in `box`, give the keyboard back to the window's views (Space, Left/Right).

        editingFinished also comes when the focus leaves the box by a click or Tab:
        the focus then stays where it went.
        """
        if not box.hasFocus():
            return
        window = self.parentWidget()
        while window is not None and not isinstance(window, QMainWindow):
            window = window.parentWidget()
        views = window.centralWidget() if window is not None else None
        if views is not None:
            window.activateWindow()  # the timeline's dock may float in a window of its own
            views.setFocus(Qt.FocusReason.OtherFocusReason)

    def _range_changed(self, n: int) -> None:
        top = max(n - 1, 0)
        self.slider.setRange(0, top)
        self.spin.setRange(0, top)
        self.slider.setPageStep(max(1, int(round(self.frames.fps))))
        self._show_frame()

    def _stride_changed(self, stride: int) -> None:
        """Say that playback drops frames (evenly), and how many: in the button's tooltip
        each time, in the messages when it drops more than it said before in this playback."""
        if stride > 1:
            shown = self.frames.fps / stride
            self.play.setToolTip(f"Play / pause (Space): playing every {_nth(stride)} frame "
                                 f"({shown:.0f} of {self.frames.fps:g} frames a second)")
            if stride <= self._said_stride:
                return
            self._said_stride = stride
            self.messages.info(f"playback shows every {_nth(stride)} frame, evenly ({shown:.0f} of "
                               f"{self.frames.fps:g} a second): drawing a frame with the panels "
                               f"open takes longer than a frame period (close panels to see more)")
        else:
            self.play.setToolTip("Play / pause (Space)")

    def _playing_changed(self, playing: bool) -> None:
        if playing:
            self._said_stride = 1
        icon = QStyle.StandardPixmap.SP_MediaPause if playing else QStyle.StandardPixmap.SP_MediaPlay
        self.play.setIcon(self.style().standardIcon(icon))

    # -- offsets -------------------------------------------------------------
    def _opened(self, *_) -> None:
        if self.later is None:
            self._build_offsets()
        else:
            self.later(self._offset_steps, key=("timeline offsets", id(self)))

    def _build_offsets(self, *_) -> None:
        for _ in self._offset_steps():
            pass

    def _offset_steps(self):
        """The camera offsets of the session open (hidden without one), a generator: a piece
        per camera. The boxes of the cameras shown before are kept (only their values
        change): a new widget costs its first polish, show and layout."""
        s = self.session
        views = list(s.session.cameras) if s.is_open else []
        if not views:
            self.offset_box.hide()  # kept for the next session's cameras
            return
        if views == list(self.offsets):
            self._offsets_changed()
            self.offset_box.show()
            self._reflow()
            return
        while self.offset_lay.count():
            item = self.offset_lay.takeAt(0)
            if item.widget():
                item.widget().deleteLater()
        self.offsets.clear()
        self.offset_box.hide()  # shown once complete (one layout of the timeline)
        self.offset_lay.addWidget(QLabel("start", self.offset_box))
        folder = s.session.folder
        for view in views:
            yield
            if not s.is_open or s.session.folder != folder or view not in s.session.cameras:
                return  # closed, or another session since (it builds its own)
            label = QLabel(view, self.offset_box)
            spin = OffsetSpinBox(self.offset_box)
            spin.setRange(-99999, 99999)
            spin.setKeyboardTracking(False)
            spin.setValue(s.session.cameras[view].start_frame)
            spin.setToolTip(f"Session frame shown by frame 0 of the {view} video "
                            "(written to session.json at once; click into the box before "
                            "the mouse wheel changes it)")
            spin.valueChanged.connect(lambda value, v=view: self._set_offset(v, value))
            spin.editingFinished.connect(lambda s=spin: self._focus_views(s))
            self.offset_lay.addWidget(label)
            self.offset_lay.addWidget(spin)
            for w in (label, spin):
                w.ensurePolished()  # here, in this piece (not all at the box's show)
            self.offsets[view] = spin
        self.offset_box.show()
        self._reflow()  # beside the slider or below it, as the width allows now

    def _set_offset(self, view: str, value: int) -> None:
        from capture_app.models.edits import SetStartFrame

        tracked = [v for v in self.session.session.cameras if self.session.tracks(v) is not None]
        if tracked and not self.ask_offset_change(view, value, tracked):
            self.messages.info(f"{view} camera: start_frame left at "
                               f"{self.session.session.cameras[view].start_frame} (not changed)")
            self._offsets_changed()
            return
        command = SetStartFrame(self.session, view, value, self.messages)
        try:
            self.session.set_start_frame(view, value)
        except (ValueError, OSError) as exc:
            self.messages.exception(exc, f"cannot change the {view} offset")
            self._offsets_changed()
            return
        if self.undo is not None:
            self.undo.push(command)  # already applied: its first redo changes nothing
        self.messages.info(f"{view} camera: start_frame = {value} (saved to session.json)")

    def ask_offset_change(self, view: str, value: int, tracked: list[str]) -> bool:
        """Whether to change a camera's offset while tracks exist (they were made with the
        old one). No dialog where none can be shown (offscreen): changed, and the window
        warns about the tracks that no longer fit."""
        from PySide6.QtGui import QGuiApplication
        from PySide6.QtWidgets import QMessageBox

        if not self.isVisible() or QGuiApplication.platformName() in ("offscreen", "minimal"):
            return True
        old = self.session.session.cameras[view].start_frame
        answer = QMessageBox.question(
            self, "Change the camera offset?",
            f"Set the {view} camera's start frame from {old} to {value}?\n\n"
            f"The tracks of {', '.join(tracked)} were made with the current offsets: after "
            "the change they no longer sit on the dots until tracked again. session.json is "
            "written at once (Undo sets it back).",
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.Cancel,
            QMessageBox.StandardButton.Cancel)
        return answer == QMessageBox.StandardButton.Yes

    def _offsets_changed(self) -> None:
        if not self.session.is_open:
            return
        for view, spin in self.offsets.items():
            spin.blockSignals(True)
            spin.setValue(self.session.session.cameras[view].start_frame)
            spin.blockSignals(False)
