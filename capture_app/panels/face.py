"""The face preview (Section 4): the 3D face deformed by the synthesis module for the
session's own segmentation or for typed text spoken by eSpeak NG, frame-stepped with the
window's timeline (the session's animation) or its own slider (typed text), with the
markers, the TMJ axis and the spheroid regions on demand, and the synthesis exports.

Where the machine has an OpenGL context the face is drawn in 3D by
``capture_app.widgets.face_gl`` (only the deformed vertices uploaded per frame; the view
turns with the mouse); elsewhere (Qt's offscreen platform, no Mesa) by the software
rasteriser of ``analysis.animation.render`` into a picture (``backend.FacePicture``). The
"OpenGL" box switches between the two where both work.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, Qt, QTimer
from PySide6.QtGui import QColor, QImage, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QHBoxLayout, QLabel,
                               QLineEdit, QMenu, QProgressBar, QPushButton, QSizePolicy, QSlider,
                               QToolButton, QVBoxLayout, QWidget)

from capture_app import backend
from capture_app.context import AppContext

MARKER_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd")


NOTHING_SHOWN = ("No animation yet: type a text above and press Animate text, or press "
                 "Animate the session (its own segmentation and viseme database)")


class FacePanel(QWidget):
    """Animate, look frame by frame, play and export the face."""

    def sizeHint(self):
        """A size that leaves the window its size: the dock scrolls what does not fit."""
        from PySide6.QtCore import QSize
        return QSize(*(560, 320))

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.animation = None
        self.picture = None
        self.follows_session = False
        self.frame = 0
        self.worker = None
        self._audio = None
        self._clock = (0.0, 0)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        row = QHBoxLayout()
        self.text = QLineEdit(self)
        self.text.setPlaceholderText("text to speak (eSpeak NG)")
        self.text.returnPressed.connect(self.animate_text)
        row.addWidget(self.text, 1)
        self.voice = QComboBox(self)
        self.voice.setEditable(True)
        self.voice.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.voice.setMinimumContentsLength(8)
        try:
            voices = backend.voices()
        except Exception:   # no eSpeak NG: the voice is typed
            voices = []
        self.voice.addItems(["pt-br"] + [v for v in voices if v != "pt-br"][:200])
        row.addWidget(self.voice)
        self.text_button = QPushButton("Animate text", self)
        self.text_button.clicked.connect(self.animate_text)
        row.addWidget(self.text_button)
        self.session_button = QPushButton("Animate the session", self)
        self.session_button.setToolTip("The session's own segmentation with its audio, stepped "
                                       "with the timeline")
        self.session_button.clicked.connect(self.animate_session)
        row.addWidget(self.session_button)
        self.export_button = QToolButton(self)
        self.export_button.setText("Export")
        self.export_button.setPopupMode(QToolButton.ToolButtonPopupMode.InstantPopup)
        self.export_menu = QMenu(self.export_button)
        try:
            formats = backend.animation_formats()
        except Exception:
            formats = []
        for suffix, description in formats:
            a = self.export_menu.addAction(f"{suffix}  {description}")
            a.triggered.connect(lambda _=False, s=suffix: self.export(None, s))
        self.export_button.setMenu(self.export_menu)
        row.addWidget(self.export_button)
        self.progress = QProgressBar(self)
        self.progress.setMaximumWidth(100)
        self.progress.setVisible(False)
        row.addWidget(self.progress)
        lay.addLayout(row)
        shows = QHBoxLayout()
        self.show_markers = QCheckBox("markers", self)
        self.show_tmj = QCheckBox("TMJ axis", self)
        self.show_regions = QCheckBox("spheroid regions", self)
        for c in (self.show_markers, self.show_tmj, self.show_regions):
            c.toggled.connect(lambda _=False: self.draw())
            shows.addWidget(c)
        self.play_button = QPushButton("Play", self)
        self.play_button.setCheckable(True)
        self.play_button.toggled.connect(self.play)
        shows.addWidget(self.play_button)
        self.use_gl = QCheckBox("OpenGL", self)
        self.use_gl.toggled.connect(self._gl_toggled)
        shows.addWidget(self.use_gl)
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.valueChanged.connect(self._slider_moved)
        shows.addWidget(self.slider, 1)
        self.info = QLabel("", self)
        lay.addLayout(shows)
        self.view = QLabel(self)
        self.view.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.view.setMinimumSize(320, 240)
        self.view.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.view.setStyleSheet("background: #3a4047; color: #e8e8e8")
        self.view.setWordWrap(True)
        self.view.setText(NOTHING_SHOWN)
        lay.addWidget(self.view, 1)
        self.gl_view = None
        self._add_gl_view(lay)
        lay.addWidget(self.info)
        self.timer = QTimer(self)
        self.timer.timeout.connect(self._tick)
        ctx.frames.frameChanged.connect(self._timeline_moved)
        ctx.session.closed.connect(self.clear)

    def _add_gl_view(self, lay) -> None:
        """The OpenGL view where a context can be had (checked on), else the software one."""
        from capture_app.widgets.face_gl import face_gl_view, gl_available
        ok, why = gl_available()
        self.use_gl.setEnabled(ok)
        self.use_gl.setToolTip(f"Draw the face with OpenGL ({why})" if ok else
                               f"The software picture is drawn: {why}")
        if not ok:
            return
        self.gl_view = face_gl_view(self)
        self.gl_view.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        lay.addWidget(self.gl_view, 1)
        self.gl_view.hide()
        self.use_gl.setChecked(True)

    @property
    def gl_shown(self) -> bool:
        """Whether the face is drawn by the OpenGL view now."""
        return self.gl_view is not None and self.use_gl.isChecked()

    def _gl_toggled(self, on: bool) -> None:
        if self.gl_view is None:
            return
        self.gl_view.setVisible(on)
        self.view.setVisible(not on)
        if on and self.picture is not None and self.gl_view.picture is not self.picture:
            self.gl_view.set_picture(self.picture)
        self.draw()

    # -- making an animation ------------------------------------------------------------
    def _database(self):
        store = self.ctx.session.store if self.ctx.session.is_open else None
        return backend.preview_database(store)

    def animate_text(self) -> None:
        """Speak the text with eSpeak NG and animate it (off the GUI thread)."""
        text = self.text.text()
        if self.worker is not None:
            return
        try:
            db, where = self._database()
        except ValueError as exc:
            self.ctx.messages.exception(exc, "no viseme database")
            return
        self._start("face animation of the text", backend.text_animation, text, db,
                    voice=self.voice.currentText().strip() or "pt-br",
                    then=lambda anim: self._show(anim, False, where))

    def animate_session(self) -> None:
        """Animate the session's own segmentation (stepped with the window's timeline)."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        try:
            db, where = self._database()
        except ValueError as exc:
            self.ctx.messages.exception(exc, "no viseme database")
            return
        self._start("face animation of the session", backend.session_animation, s.session,
                    s.store, db, fps=float(s.session.fps), with_progress=False,
                    then=lambda anim: self._show(anim, True, where))

    def _start(self, name, fn, *args, then, with_progress=True, **kwargs) -> None:
        def result(value):
            then(value)

        self.progress.setVisible(True)
        self.progress.setValue(0)
        self.worker = self.ctx.run_job(name, fn, *args, on_result=result,
                                       on_progress=self._progress, on_finished=self._finished,
                                       with_progress=with_progress, **kwargs)

    def _progress(self, done: int, total: int) -> None:
        self.progress.setMaximum(max(total, 1))
        self.progress.setValue(done)

    def _finished(self) -> None:
        self.worker = None
        self.progress.setVisible(False)

    def _show(self, animation, follows_session: bool, where: str) -> None:
        self.set_animation(animation, follows_session=follows_session)
        subs = len(animation.substitutions)
        self.ctx.messages.info(f"face: {animation.n_frames} frames at {animation.fps:g} frames/s "
                               f"({animation.duration:.2f} s) from {where}"
                               + (f"; {subs} phones substituted" if subs else ""))

    def set_animation(self, animation, *, follows_session: bool = False) -> None:
        """Show `animation` (its face prepared once, then one deformation per frame)."""
        self.play_button.setChecked(False)
        self.animation = animation
        self.picture = backend.FacePicture(animation)
        if self.gl_shown:
            self.gl_view.set_picture(self.picture)
        self.follows_session = follows_session
        self._audio = None
        self.slider.blockSignals(True)
        self.slider.setRange(0, animation.n_frames - 1)
        self.slider.setValue(0)
        self.slider.blockSignals(False)
        self.step_to(self.ctx.frames.frame if follows_session else 0)

    def clear(self) -> None:
        self.play_button.setChecked(False)
        self.animation = self.picture = None
        self.view.clear()
        self.view.setText(NOTHING_SHOWN)
        if self.gl_view is not None:
            self.gl_view.clear_picture()
        self.info.setText("")

    # -- stepping and playing -----------------------------------------------------------------
    def _timeline_moved(self, frame: int) -> None:
        if self.follows_session and self.animation is not None and not self.timer.isActive():
            self.step_to(int(round(frame / self.ctx.frames.fps * self.animation.fps)))

    def _slider_moved(self, value: int) -> None:
        if self.animation is None:
            return
        self.step_to(value)
        if self.follows_session:
            self.ctx.frames.set_frame(self.ctx.frames.frame_at(value / self.animation.fps))

    def step_to(self, frame: int) -> None:
        """Show animation frame `frame` (clipped to the animation)."""
        if self.animation is None:
            return
        self.frame = int(np.clip(frame, 0, self.animation.n_frames - 1))
        if self.slider.value() != self.frame:
            self.slider.blockSignals(True)
            self.slider.setValue(self.frame)
            self.slider.blockSignals(False)
        self.draw()

    def play(self, on: bool) -> None:
        """Play from the current frame at the animation's rate, with its sound where the
        machine has sound output."""
        if not on or self.animation is None:
            self.timer.stop()
            self.play_button.setChecked(False) if on else None
            self._stop_sound()
            return
        if self.frame >= self.animation.n_frames - 1:
            self.step_to(0)
        self._play_sound()
        self._clock = (time.perf_counter(), self.frame)
        self.timer.start(int(1000 / self.animation.fps))

    def _tick(self) -> None:
        # on the audio's clock: a frame that takes longer to draw than it lasts is skipped
        t0, first = self._clock
        frame = first + int((time.perf_counter() - t0) * self.animation.fps)
        if frame >= self.animation.n_frames - 1:
            self.step_to(self.animation.n_frames - 1)
            self.play_button.setChecked(False)
            return
        self.step_to(frame)

    def _play_sound(self) -> None:
        try:
            from capture_app.widgets.audio_out import AudioOut
        except ImportError:
            return
        if self._audio is None:
            self._audio = AudioOut(self)
        if not self._audio.available:
            return
        sound = backend.animation_audio(self.animation)
        if sound is not None:
            t0 = self.frame / self.animation.fps
            self._audio.play(sound[0], sound[1], t0, self.animation.duration)

    def _stop_sound(self) -> None:
        if self._audio is not None:
            self._audio.stop()

    # -- drawing ---------------------------------------------------------------------------
    def image(self) -> QImage:
        """The picture of the current frame with the overlays asked for."""
        rgb = np.ascontiguousarray(self.picture.image(self.frame,
                                                      regions=self.show_regions.isChecked()))
        h, w, _ = rgb.shape
        img = QImage(rgb.data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()
        if self.show_markers.isChecked() or self.show_tmj.isChecked():
            p = QPainter(img)
            p.setRenderHint(QPainter.RenderHint.Antialiasing)
            if self.show_tmj.isChecked():
                a, b = self.picture.tmj_axis(self.frame)
                p.setPen(QPen(QColor("#ffcc00"), 2, Qt.PenStyle.DashLine))
                p.drawLine(QPointF(*a), QPointF(*b))
            if self.show_markers.isChecked():
                for (u, v), c in zip(self.picture.markers(self.frame), MARKER_COLOURS):
                    p.setPen(QPen(QColor("#ffffff"), 1))
                    p.setBrush(QColor(c))
                    p.drawEllipse(QPointF(u, v), 4.5, 4.5)
            p.end()
        return img

    def draw(self) -> None:
        if self.picture is None:
            return
        if self.gl_shown:
            if self.gl_view.picture is not self.picture:
                self.gl_view.set_picture(self.picture)
            self.gl_view.show_frame(self.frame, regions=self.show_regions.isChecked(),
                                    markers=self.show_markers.isChecked(),
                                    tmj=self.show_tmj.isChecked())
        else:
            pix = QPixmap.fromImage(self.image())
            size = self.view.size()
            if size.width() > 10 and size.height() > 10:
                pix = pix.scaled(size, Qt.AspectRatioMode.KeepAspectRatio,
                                 Qt.TransformationMode.SmoothTransformation)
            self.view.setPixmap(pix)
        a = self.animation
        phone = next((ph for ph in a.phones
                      if ph.start_s <= self.frame / a.fps < ph.end_s and not ph.is_pause), None)
        self.info.setText(f"frame {self.frame + 1}/{a.n_frames}  {self.frame / a.fps:.2f} s"
                          + (f"  [{phone.phone}]" if phone is not None else ""))

    # -- exports ------------------------------------------------------------------------------
    def export(self, path: str | Path | None, suffix: str = ".glb"):
        """Write the animation (glTF, MP4, C3D, CSV, Rhubarb cues by `suffix`) off the GUI
        thread with progress; `path` asked when None."""
        if self.animation is None:
            self.ctx.messages.warning("nothing to export: press Animate text or Animate the "
                                      "session first")
            return None
        if path is None:
            folder = (self.ctx.session.session.folder if self.ctx.session.is_open
                      else Path.cwd())
            path, _ = QFileDialog.getSaveFileName(self, "Export the animation",
                                                  str(Path(folder) / f"face{suffix}"),
                                                  f"*{suffix}")
            if not path:
                return None
        self.progress.setVisible(True)
        self.worker = self.ctx.run_job(f"export {Path(path).name}", backend.export_animation,
                                       self.animation, path, on_progress=self._progress,
                                       on_result=lambda p: self.ctx.messages.info(f"wrote {p}"),
                                       on_finished=self._finished)
        return self.worker
