"""Trajectory plots (the paper's Fig. 4): x, y, z of P1..P4 in the head frame vs time.

Phone boundaries are dashed vertical lines with the phone (IPA) between them,
articulatory targets are black dots (large on the fiducial and coordinate
that decided the target, hollow where that coordinate has no stationary point
in the interval; small grey on the others), and a movable vertical line is
the video cursor, linked both ways to the shared timeline. "Find targets" runs
``backend.find_targets`` (``targets_session``) off the GUI thread.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QCheckBox, QDoubleSpinBox, QGraphicsItem, QHBoxLayout,
                               QLabel, QPushButton, QSizePolicy, QVBoxLayout, QWidget)

from analysis.markers import AXES, FIDUCIALS, TARGET_SIZE, TRACK_FLAGS, target_index
from capture_app import backend
from capture_app.context import AppContext
from capture_app.widgets.plot_labels import LabelsItem
from capture_app.widgets.shown import dock_of, shown
from capture_app.widgets.time_series import SeriesItem, set_axis_ticks, tick_levels
from capture_app.widgets.wrapped_label import WrappedLabel

COLORS = {"P1": "#d62728", "P2": "#1f77b4", "P3": "#2ca02c", "P4": "#9467bd", "P2b": "#8c564b"}
SHOWN = FIDUCIALS


def _target_value(target: dict, marker: str, axis: int) -> float:
    """The head-frame coordinate `axis` of `marker` in a target record (its 12-value
    ``target``: x, y, z of P1..P4); NaN if absent."""
    vec = target.get("target")
    if vec is None or marker not in FIDUCIALS or len(vec) != TARGET_SIZE:
        return float("nan")
    value = vec[target_index(marker, axis)]
    return float("nan") if value is None else float(value)


TARGET_LEGEND = ("targets: \u25cf the deciding coordinate stops (stationary point)   "
                 "\u25cb it only slows down   \u2022 the other coordinates at that instant")
"""What the filled, hollow and small target symbols mean."""


def _padded(span: tuple[float, float]) -> tuple[float, float]:
    """A y range grown by 5 % of itself each way (where the boundary lines end)."""
    lo, hi = span
    pad = 0.05 * (hi - lo + 1e-9)
    return lo - pad, hi + pad


def _cache_pixels(item) -> None:
    """Paint `item` once into a pixmap of the screen's pixels (again when it or the view's
    scale changes): the moving cursor then repaints its strip of the plots from pixmaps
    instead of drawing every curve, boundary, label and grid line again (about 10 ms per
    cursor move on a long session)."""
    parts = (item.curve, item.scatter) if isinstance(item, pg.PlotDataItem) else (item,)
    for part in parts:
        part.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)


class TrajectoryPanel(QWidget):
    """Three linked plots over the session's trajectories, segmentation and targets."""

    MIN_PLOTS_HEIGHT = 210
    """The three plots' least height, px (less and their labels overlap)."""

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.worker = None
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
        self.relative = QCheckBox("displacement", self)
        self.relative.setToolTip("Each marker's coordinates minus their median over the "
                                 "session (as the paper's Fig. 4), so that the motions of "
                                 "P1..P4 share one scale")
        self.relative.setChecked(True)
        self.relative.toggled.connect(self.redraw)
        row.addWidget(self.relative)
        row.addSpacing(8)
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
        # its text may be cut rather than widen the window; the whole of it is the tooltip
        self.info.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        row.addWidget(self.info, 1)
        self.targets_button = QPushButton("Find targets", self)
        self.targets_button.setToolTip(
            "Articulatory target of every phone (Section 3.4): the first stationary point of "
            "the coordinate of greatest displacement in the phone, extended by two frames")
        self.targets_button.clicked.connect(self.find_targets)
        self.targets_button.setEnabled(False)  # until a session is open
        row.addWidget(self.targets_button)
        lay.addLayout(row)
        self.graphics = pg.GraphicsLayoutWidget(self)
        self.graphics.setBackground("w")
        # three plots whose tick labels and axis titles do not run into each other
        self.graphics.setMinimumHeight(self.MIN_PLOTS_HEIGHT)
        lay.addWidget(self.graphics, 1)
        self.legend = WrappedLabel(TARGET_LEGEND, self)  # on two lines rather than widen the window
        self.legend.setTextFormat(Qt.TextFormat.PlainText)
        self.legend.setToolTip("The target's symbols in the plots (Section 3.4)")
        lay.addWidget(self.legend)
        self.plots: list[pg.PlotItem] = []
        self.cursors: list[pg.InfiniteLine] = []
        for i, axis in enumerate(AXES):
            plot = self.graphics.addPlot(row=i, col=0)
            plot.setLabel("left", f"{axis} (mm)")
            # the x grid is drawn by the plots' SeriesItems (at the time axis's ticks): a page
            # turn then lays out one axis, not three axes and their grids
            plot.showGrid(x=False, y=True, alpha=0.2)
            plot.setMenuEnabled(False)
            if i:
                plot.setXLink(self.plots[0])
            for side in ("left", "bottom"):
                plot.getAxis(side).enableAutoSIPrefix(False)  # (else retitled at each move)
            _cache_pixels(plot.getAxis("left"))  # the y grid lines are the left axis's drawing
            if i < len(AXES) - 1:
                # the line only; its ticks' length (there are none) gives the axis the height
                # its cached picture needs to hold the line
                plot.getAxis("bottom").setStyle(showValues=False, tickLength=5)
                set_axis_ticks(plot.getAxis("bottom"), [], show_values=False)
            else:
                plot.setLabel("bottom", "time (s)")
            _cache_pixels(plot.getAxis("bottom"))
            line = pg.InfiniteLine(pos=0, angle=90, movable=True,
                                   pen=pg.mkPen("#ff8c00", width=2),
                                   hoverPen=pg.mkPen("#ff4000", width=3))
            line.setZValue(100)
            plot.addItem(line, ignoreBounds=True)
            line.sigPositionChanged.connect(self._cursor_moved)
            self.plots.append(plot)
            self.cursors.append(line)
        self.graphics.scene().sigMouseClicked.connect(self._plot_clicked)
        self._grid: list = []
        self.plots[-1].vb.sigXRangeChanged.connect(self._ticks)
        self.plots[-1].vb.sigResized.connect(self._ticks)
        self._items: list = []
        self._series: list[SeriesItem] = []
        self._dock = None
        self._offsets: dict[tuple[str, int], float] = {}
        self._t_end = 0.0
        # the cursor follows the timeline at most 25 times a second (the views come first)
        self._cursor_timer = QTimer(self)
        self._cursor_timer.setSingleShot(True)
        self._cursor_timer.setInterval(40)
        self._cursor_timer.timeout.connect(lambda: self._frame_changed(self.ctx.frames.frame))
        ctx.frames.frameChanged.connect(self._schedule_cursor)
        for sig in (ctx.session.trajectoriesChanged, ctx.session.segmentationChanged,
                    ctx.session.targetsChanged, ctx.session.closed):
            sig.connect(self.redraw)
        ctx.session.opened.connect(self._opened)
        self.redraw()

    def _opened(self, *_) -> None:
        # drawn a piece at a time in later passes of the event loop (the views and the
        # other panels first: opening holds the event loop for a few ms at a time)
        if self.worker is None:
            self.targets_button.setEnabled(True)
        self._say("drawing the trajectories ...")
        self.ctx.later(self._drawing, key=self._redraw_key)

    @property
    def _redraw_key(self):
        return ("trajectories", id(self))

    # -- the targets job -------------------------------------------------------------
    def _say(self, text: str) -> None:
        self.info.setText(text)
        self.info.setToolTip(text)

    def find_targets(self) -> None:
        """Find the articulatory targets from the stored trajectories and segmentation
        (off the GUI thread); problems arrive as messages."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        if s.trajectories_out_of_date():
            self.ctx.messages.warning("the 3D trajectories are older than the last edits of the "
                                      "tracks or the calibration: the targets come from them as "
                                      "they are (triangulate again first for targets that match)")
        self.worker = self.ctx.run_job("articulatory targets", backend.find_targets, s.session,
                                       s.store, on_result=self._targets_found,
                                       on_finished=self._job_finished)
        self.targets_button.setEnabled(False)

    def _targets_found(self, search) -> None:
        self.ctx.session.results_changed("targets")
        slowed = sum(not t.stationary for t in search.targets)
        self.ctx.messages.info(f"{len(search.targets)} targets ({slowed} where the deciding "
                               f"coordinate only slows down), {search.n_silence} pauses skipped")
        for u in search.unresolved:
            self.ctx.messages.warning(f"no target for [{u.phone}] of '{u.word}' at "
                                      f"{u.start_s:.3f} s: {u.reason}")

    def _job_finished(self) -> None:
        self.worker = None
        self.targets_button.setEnabled(self.ctx.session.is_open)

    #: Each plot's least height (px) for its axis title with the units ("Δx (mm)"); a
    #: lower plot's title is the coordinate's name alone ("Δx"), so that the three titles
    #: do not run into each other (the units are said in the tooltip).
    LONG_TITLE_PX = 75

    def _axis_title(self, a: int) -> None:
        name = f"{'Δ' if self.relative.isChecked() else ''}{AXES[a]}"
        axis = self.plots[a].getAxis("left")
        tall = axis.geometry().height() >= self.LONG_TITLE_PX
        text = f"{name} (mm)" if tall else name
        if axis.labelText != text or not axis.label.isVisible():
            self.plots[a].setLabel("left", text)
        axis.setToolTip(f"{name} in mm, in the head frame")

    def _axis_titles(self) -> None:
        for a in range(len(self.plots)):
            self._axis_title(a)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        QTimer.singleShot(0, self, self._axis_titles)  # once the plots have their new heights

    # -- cursor ------------------------------------------------------------------
    def showEvent(self, event) -> None:
        super().showEvent(event)
        if self._dock is None:  # told when the dock's tab is chosen (no show event then)
            dock = dock_of(self)
            if dock is not None:
                self._dock = dock
                dock.visibilityChanged.connect(lambda on: on and self.dock_shown())
        self._frame_changed(self.ctx.frames.frame)

    def dock_shown(self) -> None:
        """The panel's dock was shown (its tab chosen): the cursor and span catch up once
        the panel is in its place (the next pass of the event loop)."""
        QTimer.singleShot(0, self, lambda: self._frame_changed(self.ctx.frames.frame))

    def _on_screen(self) -> bool:
        """Whether the plots can be seen: Qt keeps a dock behind another's tab visible
        (``isVisible()``), moved out of the window."""
        return shown(self)

    def _schedule_cursor(self, *_) -> None:
        if not self._cursor_timer.isActive():
            self._cursor_timer.start()

    def _frame_changed(self, frame: int) -> None:
        if not self._on_screen():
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
        """Keep the cursor in the time span shown.

        Window 0 shows the whole session. Otherwise the span turns a page only when
        the cursor leaves its middle 80 % (or the span's length changed): between pages
        only the cursor line moves, so that playback does not re-plot every curve each
        frame.
        """
        span = self.window.value()
        (lo0, hi0), _ = self.plots[0].vb.viewRange()
        if span <= 0:
            if (lo0, hi0) != (0.0, self._t_end) and self._t_end > 0:
                self.plots[0].setXRange(0.0, self._t_end, padding=0)
            return
        t = self.ctx.frames.time_s
        if abs((hi0 - lo0) - span) < 1e-9 and lo0 + 0.1 * span <= t <= hi0 - 0.1 * span:
            return
        lo = max(0.0, min(t - span / 2, self._t_end - span))
        if abs(lo - lo0) > 1e-9 or abs((hi0 - lo0) - span) > 1e-9:
            self.plots[0].setXRange(lo, lo + span, padding=0)

    def _ticks(self, *_) -> None:
        """The time axis's ticks and the plots' grid lines for the span in view, worked out
        once for the three plots (before the new span is painted)."""
        vb = self.plots[-1].vb
        (lo, hi), _ = vb.viewRange()
        axis = self.plots[-1].getAxis("bottom")
        self._grid = tick_levels(axis, lo, hi, max(vb.width(), 1.0))
        set_axis_ticks(axis, self._grid)
        for series in self._series:
            series.set_grid(self._grid, alpha=0.2)

    # -- drawing -------------------------------------------------------------------
    def redraw(self, *_) -> None:
        """Draw the curves, phone boundaries and targets again from the project."""
        if self.ctx.gui is not None:
            self.ctx.gui.cancel(self._redraw_key)  # (drawn in pieces since the opening)
        for _ in self._drawing():
            pass

    def _drawing(self):
        """:meth:`redraw`, a generator: each step a piece of a few ms (a curve, a plot's
        boundaries, ...). Each item is painted into its cache in the pass after it is
        added (the y range is set first: a change of it would paint every item again)."""
        for plot in self.plots:
            plot.disableAutoRange()  # the y range set from the data, not at every item added
            for item in self._items:
                if item.scene() is not None and item in plot.items:
                    plot.removeItem(item)
        self._items = []
        self._series = []
        s = self.ctx.session
        if self.worker is None:
            self.targets_button.setEnabled(s.is_open)
        traj = s.trajectories() if s.is_open else None
        if traj is None:
            self._say("no trajectories yet: calibrate and triangulate"
                              if s.is_open else "")
            return
        arrays, meta = traj
        head = arrays.get("head")
        markers = tuple(meta.get("markers", ()))
        if head is None:
            self._say("the stored trajectories hold no head-frame coordinates")
            return
        fps = float(meta.get("fps", s.session.fps))
        t = np.arange(head.shape[0]) / fps
        self._t_end = float(t[-1]) if t.size else 0.0
        shown = [m for m in SHOWN if m in markers and self.checks[m].isChecked()]
        ranges = []
        self._offsets = {}
        for a, plot in enumerate(self.plots):
            vals = []
            for m in shown:
                y = head[:, markers.index(m), a]
                finite = y[np.isfinite(y)]
                off = float(np.median(finite)) if self.relative.isChecked() and finite.size else 0.0
                self._offsets[(m, a)] = off
                vals.append(finite - off)
            finite = np.concatenate(vals) if vals else np.zeros(0)
            ranges.append((float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
            # the y range fitted to the data once, here: left automatic, pyqtgraph fits it
            # again at every move of the cursor line and every item added
            plot.setYRange(*ranges[-1])
        for a, plot in enumerate(self.plots):
            self._axis_title(a)
            # one item draws the plot's curves, boundaries and doubtful runs: only what is in
            # view, set once (a page turn re-plots nothing, see SeriesItem)
            series = SeriesItem()
            series.set_extent(*_padded(ranges[a]))
            series.set_grid(self._grid, alpha=0.2)
            series.set_curves(t, [(head[:, markers.index(m), a] - self._offsets[(m, a)],
                                   pg.mkPen(COLORS[m], width=1.5)) for m in shown])
            self._add(plot, series, ignore_bounds=True)
            self._series.append(series)
            yield
        yield from self._draw_segmentation(ranges)
        self._draw_doubtful(arrays.get("flags"), markers, shown, fps)
        yield
        yield from self._draw_targets(shown)
        n_phones = sum(1 for p in (s.segmentation() or {}).get("phones", []) if str(p[2]).strip())
        n_targets = len(s.targets() or [])
        self._say(f"{head.shape[0]} frames at {fps:g} fps; {n_phones} phones; "
                          f"{n_targets} targets")
        self._frame_changed(self.ctx.frames.frame)

    def _draw_doubtful(self, flags, markers: tuple, shown: list[str], fps: float) -> None:
        """Shade the runs of frames where a shown marker's position is doubtful."""
        if flags is None or not shown:
            return
        cols = [markers.index(m) for m in shown]
        hit = np.any((np.asarray(flags)[:, cols] & TRACK_FLAGS["doubtful"]) != 0, axis=1)
        edges = np.diff(np.concatenate([[0], hit.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        runs = np.column_stack([starts, ends]) / fps
        for series in self._series:
            series.set_spans(runs, pg.mkBrush(230, 120, 40, 60))

    def _add(self, plot: pg.PlotItem, item, ignore_bounds: bool = False) -> None:
        plot.addItem(item, ignoreBounds=ignore_bounds)
        self._items.append(item)
        _cache_pixels(item)

    def _draw_segmentation(self, ranges) -> None:
        seg = self.ctx.session.segmentation()
        phones = (seg or {}).get("phones") or []
        if not phones:
            return
        yield
        spans = np.array([[p[0], p[1]] for p in phones], dtype=float)
        for series in self._series:
            series.set_marks(spans.ravel(), pg.mkPen("#555555", width=1,
                                                     style=Qt.PenStyle.DashLine))
        lo, hi = ranges[0]
        named = [(a, b, str(p[2])) for (a, b), p in zip(spans, phones) if str(p[2]).strip()]
        # one item paints the labels in view (a TextItem each made opening take seconds)
        labels = LabelsItem([(a + b) / 2 for a, b, _ in named], [t for _, _, t in named],
                            hi + 0.05 * (hi - lo + 1e-9))
        self._add(self.plots[0], labels, ignore_bounds=True)

    def _draw_targets(self, shown: list[str]) -> None:
        targets = self.ctx.session.targets() or []
        if not targets:
            return
        for a, plot in enumerate(self.plots):
            small, big, hollow = ([], []), ([], []), ([], [])
            for tg in targets:
                ts = tg.get("target_s")
                if ts is None:
                    continue
                for m in shown:
                    value = _target_value(tg, m, a) - self._offsets.get((m, a), 0.0)
                    if not np.isfinite(value):
                        continue
                    if tg.get("marker") == m and tg.get("axis") == AXES[a]:
                        xs, ys = big if tg.get("stationary", True) else hollow
                    else:
                        xs, ys = small
                    xs.append(float(ts))
                    ys.append(value)
            if small[0]:
                self._add(plot, pg.ScatterPlotItem(*small, size=4, pen=None,
                                                   brush=pg.mkBrush("#00000070")))
            if big[0]:
                self._add(plot, pg.ScatterPlotItem(*big, size=10, pen=pg.mkPen("w", width=1),
                                                   brush=pg.mkBrush("#000000")))
            if hollow[0]:
                self._add(plot, pg.ScatterPlotItem(*hollow, size=10,
                                                   pen=pg.mkPen("#000000", width=2),
                                                   brush=pg.mkBrush("#ffffff")))
            yield
