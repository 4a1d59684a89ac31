"""Trajectory plots (the paper's Fig. 4): x, y, z of P1..P4 in the head frame vs time.

Phone boundaries are dashed vertical lines with the phone (IPA) between them,
articulatory targets are black dots (large on the fiducial and coordinate
that decided the target, small on the others), and a movable vertical line is
the video cursor, linked both ways to the shared timeline.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QCheckBox, QDoubleSpinBox, QHBoxLayout, QLabel, QVBoxLayout,
                               QWidget)

from analysis.session.manifest import FIDUCIALS
from capture_app.context import AppContext

AXES = ("x", "y", "z")
COLORS = {"P1": "#d62728", "P2": "#1f77b4", "P3": "#2ca02c", "P4": "#9467bd", "P2b": "#8c564b"}
SHOWN = ("P1", "P2", "P3", "P4")


def _target_value(target: dict, markers: tuple[str, ...], marker: str, axis: int) -> float:
    """The head-frame coordinate `axis` of `marker` in a target record (NaN if absent)."""
    key = f"{marker}_{AXES[axis]}"
    if key in target:
        return float(target[key])
    vec = target.get("target")
    if vec is not None and marker in SHOWN and len(vec) == 12:
        return float(vec[3 * SHOWN.index(marker) + axis])
    return float("nan")


class TrajectoryPanel(QWidget):
    """Three linked plots over the session's trajectories, segmentation and targets."""

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        row = QHBoxLayout()
        self.checks: dict[str, QCheckBox] = {}
        for m in SHOWN:
            c = QCheckBox(m, self)
            c.setChecked(True)
            c.setStyleSheet(f"color: {COLORS[m]}; font-weight: bold")
            c.toggled.connect(self.redraw)
            row.addWidget(c)
            self.checks[m] = c
        row.addSpacing(20)
        row.addWidget(QLabel("window"))
        self.window = QDoubleSpinBox(self)
        self.window.setRange(0.0, 3600.0)
        self.window.setValue(2.0)
        self.window.setSuffix(" s")
        self.window.setSpecialValueText("all")
        self.window.setToolTip("Time span shown around the cursor (0: the whole session)")
        self.window.valueChanged.connect(self._follow)
        row.addWidget(self.window)
        self.info = QLabel("", self)
        row.addWidget(self.info, 1)
        lay.addLayout(row)
        self.graphics = pg.GraphicsLayoutWidget(self)
        self.graphics.setBackground("w")
        lay.addWidget(self.graphics, 1)
        self.plots: list[pg.PlotItem] = []
        self.cursors: list[pg.InfiniteLine] = []
        for i, axis in enumerate(AXES):
            plot = self.graphics.addPlot(row=i, col=0)
            plot.setLabel("left", f"{axis} (mm)")
            plot.showGrid(x=True, y=True, alpha=0.2)
            plot.setMenuEnabled(False)
            if i:
                plot.setXLink(self.plots[0])
            if i < len(AXES) - 1:
                plot.getAxis("bottom").setStyle(showValues=False)
            else:
                plot.setLabel("bottom", "time (s)")
            line = pg.InfiniteLine(pos=0, angle=90, movable=True,
                                   pen=pg.mkPen("#ff8c00", width=2),
                                   hoverPen=pg.mkPen("#ff4000", width=3))
            line.setZValue(100)
            plot.addItem(line, ignoreBounds=True)
            line.sigPositionChanged.connect(self._cursor_moved)
            self.plots.append(plot)
            self.cursors.append(line)
        self.graphics.scene().sigMouseClicked.connect(self._plot_clicked)
        self._items: list = []
        self._t_end = 0.0
        # the cursor follows the timeline at most 25 times a second (the views come first)
        self._cursor_timer = QTimer(self)
        self._cursor_timer.setSingleShot(True)
        self._cursor_timer.setInterval(40)
        self._cursor_timer.timeout.connect(lambda: self._frame_changed(self.ctx.frames.frame))
        ctx.frames.frameChanged.connect(self._schedule_cursor)
        for sig in (ctx.session.trajectoriesChanged, ctx.session.segmentationChanged,
                    ctx.session.targetsChanged, ctx.session.opened, ctx.session.closed):
            sig.connect(self.redraw)
        self.redraw()

    # -- cursor ------------------------------------------------------------------
    def showEvent(self, event) -> None:
        super().showEvent(event)
        self._frame_changed(self.ctx.frames.frame)

    def _schedule_cursor(self, *_) -> None:
        if not self._cursor_timer.isActive():
            self._cursor_timer.start()

    def _frame_changed(self, frame: int) -> None:
        if not self.isVisible():
            return
        t = frame / self.ctx.frames.fps
        for line in self.cursors:
            if line.value() != t:
                line.blockSignals(True)
                line.setValue(t)
                line.blockSignals(False)
        self._follow()

    def _cursor_moved(self, line: pg.InfiniteLine) -> None:
        frame = self.ctx.frames.frame_at(line.value())
        self.ctx.frames.set_frame(frame)
        self._frame_changed(self.ctx.frames.frame)

    def _plot_clicked(self, event) -> None:
        """A left click on a plot moves the video to that instant."""
        if event.button() != Qt.MouseButton.LeftButton or event.isAccepted():
            return
        for plot in self.plots:
            if plot.vb.sceneBoundingRect().contains(event.scenePos()):
                t = plot.vb.mapSceneToView(event.scenePos()).x()
                self.ctx.frames.set_frame(self.ctx.frames.frame_at(t))
                self._frame_changed(self.ctx.frames.frame)
                return

    def _follow(self, *_) -> None:
        span = self.window.value()
        if span <= 0:
            return
        t = self.ctx.frames.time_s
        lo = max(0.0, min(t - span / 2, self._t_end - span))
        self.plots[0].setXRange(lo, lo + span, padding=0)

    # -- drawing -------------------------------------------------------------------
    def redraw(self, *_) -> None:
        """Draw the curves, phone boundaries and targets again from the project."""
        for plot in self.plots:
            for item in self._items:
                if item.scene() is not None and item in plot.items:
                    plot.removeItem(item)
        self._items = []
        s = self.ctx.session
        traj = s.trajectories() if s.is_open else None
        if traj is None:
            self.info.setText("no trajectories yet: calibrate and triangulate"
                              if s.is_open else "")
            return
        arrays, meta = traj
        head = arrays.get("head")
        markers = tuple(meta.get("markers", ()))
        if head is None:
            self.info.setText("the stored trajectories hold no head-frame coordinates")
            return
        fps = float(meta.get("fps", s.session.fps))
        t = np.arange(head.shape[0]) / fps
        self._t_end = float(t[-1]) if t.size else 0.0
        shown = [m for m in SHOWN if m in markers and self.checks[m].isChecked()]
        ranges = []
        for a, plot in enumerate(self.plots):
            for m in shown:
                y = head[:, markers.index(m), a]
                curve = pg.PlotDataItem(t, y, pen=pg.mkPen(COLORS[m], width=1.5), connect="finite")
                self._add(plot, curve)
            vals = head[:, [markers.index(m) for m in shown], a] if shown else np.zeros((0, 0))
            finite = vals[np.isfinite(vals)]
            ranges.append((float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
        self._draw_segmentation(ranges)
        self._draw_targets(markers, shown)
        n_phones = sum(1 for p in (s.segmentation() or {}).get("phones", []) if str(p[2]).strip())
        n_targets = len(s.targets() or [])
        self.info.setText(f"{head.shape[0]} frames at {fps:g} fps; {n_phones} phones; "
                          f"{n_targets} targets")
        self._frame_changed(self.ctx.frames.frame)

    def _add(self, plot: pg.PlotItem, item, ignore_bounds: bool = False) -> None:
        plot.addItem(item, ignoreBounds=ignore_bounds)
        self._items.append(item)

    def _draw_segmentation(self, ranges) -> None:
        seg = self.ctx.session.segmentation()
        phones = (seg or {}).get("phones") or []
        if not phones:
            return
        spans = np.array([[p[0], p[1]] for p in phones], dtype=float)
        bounds = np.unique(spans.ravel())
        for plot, (lo, hi) in zip(self.plots, ranges):
            pad = 0.05 * (hi - lo + 1e-9)
            x = np.repeat(bounds, 2)
            y = np.tile([lo - pad, hi + pad], bounds.size)
            lines = pg.PlotCurveItem(x, y, connect="pairs",
                                     pen=pg.mkPen("#555555", width=1, style=Qt.PenStyle.DashLine))
            self._add(plot, lines, ignore_bounds=True)
        lo, hi = ranges[0]
        for (a, b), p in zip(spans, phones):
            if not str(p[2]).strip():
                continue
            text = pg.TextItem(str(p[2]), color="#000000", anchor=(0.5, 0.0))
            text.setPos((a + b) / 2, hi + 0.05 * (hi - lo + 1e-9))
            self._add(self.plots[0], text, ignore_bounds=True)

    def _draw_targets(self, markers: tuple[str, ...], shown: list[str]) -> None:
        targets = self.ctx.session.targets() or []
        if not targets:
            return
        for a, plot in enumerate(self.plots):
            big_x, big_y, small_x, small_y = [], [], [], []
            for tg in targets:
                ts = tg.get("target_s")
                if ts is None:
                    continue
                for m in shown:
                    value = _target_value(tg, markers, m, a)
                    if not np.isfinite(value):
                        continue
                    deciding = tg.get("marker") == m and tg.get("axis") == AXES[a]
                    (big_x if deciding else small_x).append(ts)
                    (big_y if deciding else small_y).append(value)
            if small_x:
                self._add(plot, pg.ScatterPlotItem(small_x, small_y, size=4, pen=None,
                                                   brush=pg.mkBrush("#00000080")))
            if big_x:
                self._add(plot, pg.ScatterPlotItem(big_x, big_y, size=10, pen=None,
                                                   brush=pg.mkBrush("#000000")))
