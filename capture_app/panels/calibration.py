"""Calibration panel: R1..R15 in a chosen frame of each view, DLT per camera, residuals.

Points are placed by clicking on the views (drag a placed point to move it)
or taken from the tracker's R1..R15 in that frame; "Calibrate" runs
``analysis.capture.session_calibration.calibrate_session`` off the GUI thread and the
table shows each point's reprojection residual (and the held-out residual,
predicted by a calibration without that point), in red above the threshold.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QHBoxLayout, QLabel, QPushButton,
                               QSpinBox, QTableWidget, QTableWidgetItem, QToolButton,
                               QVBoxLayout, QWidget)

from analysis.markers import REFERENCE_POINTS
from capture_app import backend
from capture_app.context import AppContext
from capture_app.widgets.shown import shown
from capture_app.widgets.wrapped_label import WrappedLabel

OWNER = "calibration"
WARN = QColor("#f3b0b0")


class CalibrationPanel(QWidget):
    """Reference points, the calibrate job and the residual table."""

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.worker = None
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)

        # short rows: the panel stays narrow beside the views (a half 1920 screen, a 1024
        # laptop)
        row = QHBoxLayout()
        frame_label = QLabel("Frame", self)
        frame_label.setToolTip("The session frame whose R1..R15 calibrate the cameras")
        row.addWidget(frame_label)
        self.frame_spin = QSpinBox(self)
        self.frame_spin.setRange(0, 10**6 - 1)
        self.frame_spin.setKeyboardTracking(False)
        self.frame_spin.setToolTip(frame_label.toolTip())
        row.addWidget(self.frame_spin)
        here = QToolButton(self)
        here.setText("Current")
        here.setToolTip("Use the frame shown in the views")
        here.clicked.connect(lambda: self.frame_spin.setValue(ctx.frames.frame))
        go = QToolButton(self)
        go.setText("Go to")
        go.setToolTip("Show the calibration frame in the views")
        go.clicked.connect(lambda: ctx.frames.set_frame(self.frame_spin.value()))
        row.addWidget(here)
        row.addWidget(go)
        row.addStretch(1)
        lay.addLayout(row)

        row = QHBoxLayout()
        self.click_button = QPushButton("Click reference points", self)
        self.click_button.setCheckable(True)
        self.click_button.setToolTip("Click R1..R15 in each view of the calibration frame, in turn")
        self.point_combo = QComboBox(self)
        self.point_combo.addItems(list(REFERENCE_POINTS))
        self.auto_button = QPushButton("Use tracked points", self)
        self.auto_button.setToolTip("Take R1..R15 from the tracks in the calibration frame "
                                    "(points placed by hand are kept)")
        self.detect_button = QPushButton("Detect automatically", self)
        self.detect_button.setToolTip("Find R1..R15 among the detected dots of the calibration "
                                      "frame (points placed by hand are kept)")
        for w in (self.click_button, self.point_combo):
            row.addWidget(w)
        row.addStretch(1)
        lay.addLayout(row)
        row = QHBoxLayout()  # a second row keeps the panel narrow beside the views
        for w in (self.auto_button, self.detect_button):
            row.addWidget(w)
        row.addStretch(1)
        lay.addLayout(row)
        self.points_info = WrappedLabel("", self)
        lay.addWidget(self.points_info)

        row = QHBoxLayout()
        self.calibrate_button = QPushButton("Calibrate both cameras", self)
        self.reconstruct_button = QPushButton("Triangulate", self)
        self.reconstruct_button.setToolTip("3D trajectories in the head frame from both views")
        row.addWidget(self.calibrate_button)
        row.addWidget(self.reconstruct_button)
        row.addStretch(1)
        lay.addLayout(row)
        row = QHBoxLayout()
        row.addWidget(QLabel("residuals: warn above"))
        self.threshold = QDoubleSpinBox(self)
        self.threshold.setRange(0.05, 100.0)
        self.threshold.setValue(2.0)
        self.threshold.setSuffix(" px")
        self.threshold.setToolTip("Residuals above this are shown in red in the table")
        row.addWidget(self.threshold)
        row.addStretch(1)
        lay.addLayout(row)

        self.table = QTableWidget(self)
        lay.addWidget(self.table, 1)
        self.summary = WrappedLabel("not calibrated yet", self)
        lay.addWidget(self.summary)

        self.click_button.toggled.connect(self._click_toggled)
        self.point_combo.currentTextChanged.connect(self._point_chosen)
        ctx.label_tool.changed.connect(self._tool_changed)
        self.auto_button.clicked.connect(self.use_tracked_points)
        self.detect_button.clicked.connect(self.detect_points)
        self.calibrate_button.clicked.connect(self.calibrate)
        self.reconstruct_button.clicked.connect(self.reconstruct)
        self.threshold.valueChanged.connect(self.update_table)
        ctx.session.opened.connect(self._session_opened)
        ctx.session.closed.connect(self._session_closed)
        ctx.session.calibrationChanged.connect(self.update_table)
        ctx.session.labelsChanged.connect(self._update_points_info)
        self._fill_pending = False  # the opened session's table, left for when it is shown
        self._set_enabled(False)

    def _set_enabled(self, on: bool) -> None:
        for w in (self.calibrate_button, self.reconstruct_button, self.auto_button,
                  self.click_button, self.detect_button):
            w.setEnabled(on)

    def _session_opened(self, session) -> None:
        # points of the last session are not clicked into this one
        self.ctx.label_tool.disarm(OWNER)
        labels = self.ctx.session.labels()
        frames = list(labels.frame.values())
        cal_frames = [c.get("frame") for v in session.views
                      if (c := self.ctx.session.calibration(v)) and c.get("frame") is not None]
        # else a frame every camera recorded (frame 0 may be before a camera started)
        self.frame_spin.setValue(int((cal_frames or frames or [self.ctx.session.opening_frame()])[0]))
        self._set_enabled(True)
        # in a later pass of the event loop (the views are drawn first); while the panel is
        # hidden (a tab behind another), when it is shown
        self._fill_pending = True
        self.ctx.later(lambda: self.ctx.session.session is session and self._fill_opened())

    def _fill_opened(self) -> None:
        if not self._fill_pending or not self.ctx.session.is_open:
            return
        if not shown(self):
            return  # filled when shown (dock_shown)
        self._fill_pending = False
        self._update_points_info()
        self.update_table()

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self._fill_opened()

    def dock_shown(self) -> None:
        """The panel's dock was shown (its tab chosen): the table left for then is filled."""
        self._fill_opened()

    def _session_closed(self) -> None:
        self.ctx.label_tool.disarm(OWNER)
        self._set_enabled(False)

    # -- reference points -------------------------------------------------------------
    def _click_toggled(self, on: bool) -> None:
        tool = self.ctx.label_tool
        if on:
            self.ctx.frames.set_frame(self.frame_spin.value())
            tool.arm(OWNER, self.point_combo.currentText(), REFERENCE_POINTS)
        else:
            tool.disarm(OWNER)

    def _point_chosen(self, name: str) -> None:
        if self.click_button.isChecked():
            self.ctx.label_tool.arm(OWNER, name, REFERENCE_POINTS)

    def _tool_changed(self) -> None:
        tool = self.ctx.label_tool
        mine = tool.owner == OWNER
        self.click_button.blockSignals(True)
        self.click_button.setChecked(mine)
        self.click_button.blockSignals(False)
        if mine and tool.marker:
            self.point_combo.blockSignals(True)
            self.point_combo.setCurrentText(tool.marker)
            self.point_combo.blockSignals(False)

    def _update_points_info(self, *_) -> None:
        s = self.ctx.session
        if not s.is_open:
            return
        labels = s.labels()
        parts = []
        for view in s.views:
            n = sum(1 for m in labels.points.get(view, {}) if m in REFERENCE_POINTS)
            parts.append(f"{view}: {n}/15 in frame {labels.frame.get(view, '-')}")
        self.points_info.setText("reference points placed - " + "; ".join(parts))

    def use_tracked_points(self) -> None:
        """Copy the tracked R1..R15 of the calibration frame into the labels (one undoable edit)."""
        s = self.ctx.session
        frame = self.frame_spin.value()
        found = {}
        for view in s.views:
            tracks = s.tracks(view)
            at = tracks.at(frame) if tracks is not None else None
            if at is None:
                continue
            cols = [tracks.markers.index(m) if m in tracks.markers else -1 for m in REFERENCE_POINTS]
            found[view] = np.array([at[0][c] if c >= 0 else (np.nan, np.nan) for c in cols])
        if not found:
            self.ctx.messages.warning(f"no tracks in frame {frame}: track first, or click the points")
            return
        self._merge_points(frame, found, "the tracks")

    def detect_points(self) -> None:
        """Identify R1..R15 among the dots of the calibration frame (off the GUI thread)."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        frame = self.frame_spin.value()
        settings = self.ctx.detection.settings if self.ctx.detection is not None else None
        self.worker = self.ctx.run_job(
            "reference point detection", backend.identify_reference_points, s.session, frame,
            settings, with_progress=False,
            on_result=lambda found: self._merge_points(frame, found, "automatic detection"),
            on_finished=self._finished)
        self._set_enabled(False)

    def _merge_points(self, frame: int, found: dict[str, np.ndarray], source: str) -> None:
        """Add `found` ``{view: (15, 2)}`` to the labels of `frame`, keeping hand-placed ones.

        All views change in one edit (Edit > Undo restores their previous labels).
        """
        from capture_app.models.edits import ReplaceLabels

        s = self.ctx.session
        if not s.is_open:
            return
        labels = s.labels()
        after, done = {}, []
        for view, points in found.items():
            positions = dict(labels.points.get(view, {})) if labels.frame.get(view) == frame else {}
            for name, uv in zip(REFERENCE_POINTS, np.asarray(points, dtype=float)):
                if name not in positions and np.isfinite(uv).all():
                    positions[name] = (float(uv[0]), float(uv[1]))
            after[view] = positions
            done.append(f"{view}: {sum(1 for m in positions if m in REFERENCE_POINTS)}")
        try:
            self.ctx.undo.push(ReplaceLabels(s, frame, after,
                                             f"reference points of frame {frame} from {source}"))
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, "labels not saved")
            return
        self.ctx.messages.info(f"reference points of frame {frame} from {source} ("
                               + ", ".join(done) + ")")

    # -- jobs -----------------------------------------------------------------------------
    def calibrate(self) -> None:
        """Calibrate both cameras from the reference points of the chosen frame (off the GUI thread)."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        self.ctx.label_tool.disarm(OWNER)
        self.worker = self.ctx.run_job(
            "calibration", backend.calibrate, s.session, s.store, self.frame_spin.value(),
            on_result=lambda _r: s.results_changed("calibration"), on_finished=self._finished)
        self._set_enabled(False)

    def reconstruct(self) -> None:
        """Triangulate the tracks and remove head motion (off the GUI thread)."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        self.worker = self.ctx.run_job(
            "triangulation", backend.reconstruct, s.session, s.store,
            on_result=lambda _r: s.results_changed("trajectories"), on_finished=self._finished)
        self._set_enabled(False)

    def _finished(self) -> None:
        self.worker = None
        self._set_enabled(self.ctx.session.is_open)

    # -- residuals ----------------------------------------------------------------------------
    def update_table(self, *_) -> None:
        """Show the stored per-point residuals, in red above the threshold."""
        s = self.ctx.session
        views = list(s.views)
        cals = {v: s.calibration(v) for v in views}
        cols = []
        for v in views:
            cols += [(v, "residuals", f"{v} px"), (v, "heldout_residuals", f"{v} held-out px")]
        self.table.clear()
        self.table.setColumnCount(len(cols))
        self.table.setHorizontalHeaderLabels([c[2] for c in cols])
        names = list(REFERENCE_POINTS)
        self.table.setRowCount(len(names) + 1)
        self.table.setVerticalHeaderLabels(names + ["RMS"])
        limit = self.threshold.value()
        warnings, held_warnings = [], []
        for j, (view, key, _) in enumerate(cols):
            cal = cals.get(view) or {}
            values = cal.get(key) or {}
            for i, name in enumerate(names):
                r = values.get(name)
                item = QTableWidgetItem("" if r is None else f"{r:.2f}")
                if r is not None and round(r, 2) > limit:  # above as written, 2 decimals
                    item.setBackground(QBrush(WARN))
                    (warnings if key == "residuals" else held_warnings).append(
                        f"{view} {name} {r:.2f}")
                elif name not in values and cal and key == "residuals":
                    item.setText("not used")
                self.table.setItem(i, j, item)
            rms = cal.get("rms_px" if key == "residuals" else "heldout_rms_px")
            item = QTableWidgetItem("" if rms is None else f"{rms:.2f}")
            if rms is not None and round(rms, 2) > limit:
                item.setBackground(QBrush(WARN))
            self.table.setItem(len(names), j, item)
        self.table.resizeColumnsToContents()
        done = [v for v in views if cals.get(v)]
        if not done:
            self.summary.setText("not calibrated yet")
        else:
            text = "calibrated: " + ", ".join(
                f"{v} (frame {cals[v].get('frame')}, {cals[v].get('method', '')}, "
                f"RMS {cals[v].get('rms_px', float('nan')):.2f} px)" for v in done)
            if warnings:
                text += f". Residual above {limit:.2f} px: " + ", ".join(warnings)
            if held_warnings:
                text += (f". Held-out above {limit:.2f} px (a point the others predict badly: "
                         "check its label): " + ", ".join(held_warnings))
            self.summary.setText(text)
            self.summary.setStyleSheet("color: #b00000" if warnings else "")
