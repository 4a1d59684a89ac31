"""The viseme panel (Section 3.5): the paper's Tables 1 and 2, the targets of a phoneme's
realisations in a plane coloured by viseme, the Davies-Bouldin curve against k, the
clustering run again with other settings, and a person's decisions with undo.

Every number comes from ``analysis`` through :mod:`capture_app.backend`; the decisions
are :class:`~capture_app.models.visemes.VisemeDecisions` edits in the window's undo stack.
In the scatter a click selects a realisation (Ctrl: adds it), a drag draws a box that selects
every realisation inside it (Ctrl: adds them), a click on empty ground clears the selection;
"Move selected" and "Exclude selected" apply to the whole selection as one undoable edit.
The right button drags to zoom, the wheel zooms.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QEvent, QRectF, Qt, Signal
from PySide6.QtWidgets import (QBoxLayout, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout,
                               QHBoxLayout,
                               QInputDialog, QLabel, QProgressBar, QPushButton, QSizePolicy, QSpinBox,
                               QSplitter, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from capture_app import backend
from capture_app.context import AppContext
from capture_app.models.visemes import VisemeDecision, VisemeDecisions, visemes_model

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
           "#17becf", "#bcbd22", "#7f7f7f")
TABLE_HEADERS = ("table", "viseme", "phoneme", "contexts", "n", "instant")
ALL = "(all phonemes)"
HINT = "click points to select them (Ctrl: add), or drag a box around them"


class BoxSelectViewBox(pg.ViewBox):
    """A view box whose left drag draws a box and says which rectangle it covers (the
    right button and the wheel zoom as usual); a left click on empty ground is said too.

    Signals
    -------
    sigBoxSelected(QRectF, bool) : the box in view coordinates when the drag ends; whether
        Ctrl was held (add to the selection).
    sigEmptyClicked(bool) : a left click that hit no point; whether Ctrl was held.
    """

    sigBoxSelected = Signal(QRectF, bool)
    sigEmptyClicked = Signal(bool)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.setMenuEnabled(False)

    def mouseDragEvent(self, ev, axis=None) -> None:
        if ev.button() != Qt.MouseButton.LeftButton or axis is not None:
            super().mouseDragEvent(ev, axis)
            return
        ev.accept()
        if not ev.isFinish():
            self.updateScaleBox(ev.buttonDownPos(), ev.pos())
            return
        self.rbScaleBox.hide()
        rect = self.childGroup.mapRectFromParent(QRectF(ev.buttonDownPos(), ev.pos()))
        add = bool(ev.modifiers() & Qt.KeyboardModifier.ControlModifier)
        self.sigBoxSelected.emit(rect.normalized(), add)

    def mouseClickEvent(self, ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            super().mouseClickEvent(ev)
            return
        ev.accept()
        self.sigEmptyClicked.emit(bool(ev.modifiers() & Qt.KeyboardModifier.ControlModifier))


class VisemePanel(QWidget):
    """Tables, scatter, Davies-Bouldin curve, clustering settings and decisions."""

    def sizeHint(self):
        """A size that leaves the window its size: the dock scrolls what does not fit."""
        from PySide6.QtCore import QSize
        return QSize(*(640, 320))

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.model = visemes_model(ctx)
        self.worker = None
        self.state: dict | None = None
        self.rows: list[dict] = []
        self.selected: set[str] = set()
        self._points: list[str] = []          # realisation id of each scatter point
        self.database: dict | None = None
        self._settings_shown = None
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)

        # the clustering's settings and the run
        settings = QHBoxLayout()
        self.k_min, self.k_max = QSpinBox(self), QSpinBox(self)
        for box, value in ((self.k_min, 1), (self.k_max, 6)):
            box.setRange(1, 20)
            box.setValue(value)
        self.runs = QSpinBox(self)
        self.runs.setRange(1, 1000)
        self.runs.setValue(40)
        self.seed = QSpinBox(self)
        self.seed.setRange(0, 10 ** 6)
        self.separation = QDoubleSpinBox(self)
        self.separation.setRange(0.0, 50.0)
        self.separation.setSingleStep(0.5)
        self.separation.setValue(3.5)
        self.separation.setToolTip("A split is kept when its centroids are more than this many "
                                   "times the measured noise apart")
        for text, w in (("k", self.k_min), ("to", self.k_max), ("runs", self.runs),
                        ("seed", self.seed), ("separation x noise", self.separation)):
            settings.addWidget(QLabel(text, self))
            settings.addWidget(w)
        self.cluster_button = QPushButton("Cluster", self)
        self.cluster_button.setToolTip("K-means per phoneme on the 12-D targets, the run with "
                                       "the smallest Davies-Bouldin index (Section 3.5); your "
                                       "decisions are kept")
        self.cluster_button.clicked.connect(self.run_clustering)
        settings.addWidget(self.cluster_button)
        self.cancel_button = QPushButton("Cancel", self)
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        settings.addWidget(self.cancel_button)
        self.progress = QProgressBar(self)
        self.progress.setMaximumWidth(120)
        self.progress.setVisible(False)
        settings.addWidget(self.progress)
        settings.addStretch(1)
        lay.addLayout(settings)
        self.status = QLabel("", self)
        self.status.setWordWrap(True)
        self.status.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        lay.addWidget(self.status)

        split = QSplitter(Qt.Orientation.Horizontal, self)
        left = QWidget(split)
        llay = QVBoxLayout(left)
        llay.setContentsMargins(0, 0, 0, 0)
        row = QHBoxLayout()
        row.addWidget(QLabel("phoneme", left))
        self.phoneme = QComboBox(left)
        self.phoneme.currentTextChanged.connect(self._phoneme_chosen)
        row.addWidget(self.phoneme, 1)
        llay.addLayout(row)
        self.table = QTableWidget(0, len(TABLE_HEADERS), left)
        self.table.setHorizontalHeaderLabels(TABLE_HEADERS)
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QTableWidget.SelectionBehavior.SelectRows)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setStretchLastSection(True)
        llay.addWidget(self.table, 1)
        buttons = QHBoxLayout()
        self.merge_button = QPushButton("Merge", left)
        self.merge_button.setToolTip("Merge the visemes selected in the table (same phoneme)")
        self.merge_button.clicked.connect(self._merge_selected)
        self.split_button = QPushButton("Split", left)
        self.split_button.setToolTip("Split the viseme selected in the table in two (K-means)")
        self.split_button.clicked.connect(self._split_selected)
        self.rename_button = QPushButton("Rename...", left)
        self.rename_button.clicked.connect(self._rename_selected)
        for b in (self.merge_button, self.split_button, self.rename_button):
            buttons.addWidget(b)
        llay.addLayout(buttons)
        out = QHBoxLayout()
        self.database_button = QPushButton("Build database", left)
        self.database_button.setToolTip("The viseme database of the session (the clustering "
                                         "with your decisions), saved in the project")
        self.database_button.clicked.connect(self.build_database)
        self.export_db_button = QPushButton("Export visemes.json...", left)
        self.export_db_button.clicked.connect(lambda: self.export(None))
        self.export_csv_button = QPushButton("Export tables (CSV)...", left)
        self.export_csv_button.clicked.connect(lambda: self.export_tables(None))
        for b in (self.database_button, self.export_db_button, self.export_csv_button):
            out.addWidget(b)
        llay.addLayout(out)

        right = QWidget(split)
        rlay = QVBoxLayout(right)
        rlay.setContentsMargins(0, 0, 0, 0)
        self.graphics = pg.GraphicsLayoutWidget(right)
        self.graphics.setBackground("w")
        self.scatter_box = BoxSelectViewBox()
        self.scatter_plot = self.graphics.addPlot(row=0, col=0, viewBox=self.scatter_box)
        self.scatter_box.sigBoxSelected.connect(self.select_box)
        self.scatter_box.sigEmptyClicked.connect(lambda add: None if add else self.select([]))
        self.scatter_plot.setMenuEnabled(False)
        self.scatter_plot.showGrid(x=True, y=True, alpha=0.2)
        for axis in ("left", "bottom"):   # millimetres as they are, not "(x0.001)"
            self.scatter_plot.getAxis(axis).enableAutoSIPrefix(False)
        self.scatter = pg.ScatterPlotItem(size=11, pxMode=True)
        self.scatter.sigClicked.connect(self._points_clicked)
        self.scatter_plot.addItem(self.scatter)
        self.db_graphics = pg.GraphicsLayoutWidget(right)
        self.db_graphics.setBackground("w")
        self.db_plot = self.db_graphics.addPlot(row=0, col=0)
        self.db_plot.setMenuEnabled(False)
        self.db_plot.setLabel("bottom", "k (clusters)")
        self.db_plot.setLabel("left", "DB index")
        self.db_plot.getAxis("left").setToolTip("Davies-Bouldin index (lower: better "
                                                "separated clusters)")
        self.db_plot.showGrid(x=True, y=True, alpha=0.2)
        self._side_by_side: bool | None = None
        self._plots_place = right
        right.installEventFilter(self)
        self.legend = QLabel("", right)
        self.legend.setTextFormat(Qt.TextFormat.RichText)
        self.legend.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        rlay.addWidget(self.legend)
        self.plots = QBoxLayout(QBoxLayout.Direction.TopToBottom)
        self.plots.setSpacing(0)
        self.plots.addWidget(self.graphics, 3)
        self.plots.addWidget(self.db_graphics, 1)
        rlay.addLayout(self.plots, 1)
        moves = QFormLayout()
        row = QHBoxLayout()
        self.move_to = QComboBox(right)
        self.move_to.setEditable(True)
        self.move_to.setToolTip("A viseme of the phoneme, or a new name for a new viseme")
        row.addWidget(self.move_to, 1)
        self.move_button = QPushButton("Move selected", right)
        self.move_button.clicked.connect(self._move_selected)
        row.addWidget(self.move_button)
        self.exclude_button = QPushButton("Exclude selected", right)
        self.exclude_button.setToolTip("Take the selected realisations (outliers) out of "
                                       "every viseme")
        self.exclude_button.clicked.connect(self._exclude_selected)
        row.addWidget(self.exclude_button)
        moves.addRow("to viseme", row)
        self.selection_info = QLabel(HINT, right)
        self.selection_info.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        moves.addRow(self.selection_info)
        rlay.addLayout(moves)
        split.addWidget(left)
        split.addWidget(right)
        split.setSizes([420, 480])
        lay.addWidget(split, 1)

        self.model.changed.connect(self.refresh)
        self.refresh()

    # -- the clustering job ----------------------------------------------------------
    def settings(self):
        """The ``ClusteringSettings`` the panel's fields say (over the stored ones)."""
        store = self.ctx.session.store if self.ctx.session.is_open else None
        return backend.clustering_settings_with(
            backend.clustering_settings(store), k_min=self.k_min.value(),
            k_max=self.k_max.value(), runs=self.runs.value(), seed=self.seed.value(),
            separation_factor=self.separation.value())

    def run_clustering(self) -> None:
        """Cluster the stored targets with the panel's settings, off the GUI thread."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        try:
            settings = self.settings()
        except ValueError as exc:
            self.ctx.messages.exception(exc, "clustering not started")
            return
        self._busy(True)
        self.worker = self.ctx.run_job("viseme clustering", backend.cluster, s.session, s.store,
                                       settings, on_result=self._clustered,
                                       on_progress=self._progress,
                                       on_finished=self._finished)

    def build_database(self) -> None:
        """Build and store the session's database (clustering first when needed)."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        self._busy(True)
        self.worker = self.ctx.run_job("viseme database", backend.build_database, s.session,
                                       s.store, on_result=self._built,
                                       on_progress=self._progress, on_finished=self._finished)

    def cancel(self) -> None:
        if self.worker is not None:
            self.worker.cancel()

    def _busy(self, busy: bool) -> None:
        self.cluster_button.setEnabled(not busy)
        self.database_button.setEnabled(not busy)
        self.cancel_button.setEnabled(busy)
        self.progress.setVisible(busy)
        self.progress.setValue(0)

    def _progress(self, done: int, total: int) -> None:
        self.progress.setMaximum(max(total, 1))
        self.progress.setValue(done)

    def _clustered(self, record) -> None:
        ks = ", ".join(f"[{p}] {v['k']}" for p, v in record["phonemes"].items())
        self.ctx.messages.info(f"{len(record['visemes'])} visemes from "
                               f"{record['n_realisations']} targets: {ks}")
        self.model.changed.emit()

    def _built(self, db) -> None:
        self.database = db
        self.ctx.messages.info(f"viseme database: {len(db['visemes'])} visemes, "
                               f"{len(db['excluded'])} realisations excluded (saved in the "
                               "project; Export visemes.json... writes the file)")
        for item in db["edits"]["skipped"]:
            self.ctx.messages.warning(f"decision skipped: {item['reason']}")
        self.model.changed.emit()

    def _finished(self) -> None:
        self.worker = None
        self._busy(False)

    # -- reading the store -------------------------------------------------------------
    def refresh(self, *_) -> None:
        """Read the clustering, the decisions and the tables again and redraw."""
        s = self.ctx.session
        self.state = self.model.state()
        self.rows = []
        text, colour = "", "#000000"
        if self.state is not None:
            cl = self.state["clustering"]
            if cl is not None and cl["inputs"] != self._settings_shown:
                self._settings_shown = cl["inputs"]    # the fields follow a new clustering
                st = cl["settings"]
                for box, key in ((self.k_min, "k_min"), (self.k_max, "k_max"),
                                 (self.runs, "runs"), (self.seed, "seed")):
                    box.setValue(int(st[key]))
                self.separation.setValue(float(st["separation_factor"]))
            if self.state["problem"]:
                text = self.state["problem"]
            elif self.state["out_of_date"]:
                text = ("OUT OF DATE: the targets changed since the clustering; press Cluster "
                        "again (your decisions are kept)")
                colour = "#b00000"
            else:
                try:
                    self.rows = backend.viseme_table(s.session, s.store)
                except ValueError as exc:
                    text = backend.in_window_terms(str(exc))
                vs = self.state["visemes"]
                if not text:
                    text = (f"{len(vs.visemes)} visemes of {len(cl['phonemes'])} phonemes from "
                            f"{cl['n_realisations']} targets; noise {cl['noise_mm']} mm, a split "
                            f"needs {cl['min_separation_mm']} mm; {len(vs.applied)} decisions")
                    if vs.skipped:
                        text += f" ({len(vs.skipped)} no longer apply)"
        self.status.setText(text)
        self.status.setStyleSheet(f"color: {colour}")
        self._fill_phonemes()
        self._fill_table()
        self._draw()

    def _fill_phonemes(self) -> None:
        current = self.phoneme.currentText()
        names = [ALL]
        if self.state is not None and self.state["clustering"] is not None:
            names += list(self.state["clustering"]["phonemes"])
        self.phoneme.blockSignals(True)
        self.phoneme.clear()
        self.phoneme.addItems(names)
        if current in names:
            self.phoneme.setCurrentText(current)
        elif len(names) > 1:
            self.phoneme.setCurrentIndex(1)
        self.phoneme.blockSignals(False)

    def _phoneme_chosen(self, *_) -> None:
        self.selected.clear()
        self._fill_table()
        self._draw()

    def _fill_table(self) -> None:
        ph = self.phoneme.currentText()
        rows = [r for r in self.rows if ph == ALL or r["phoneme"] == ph]
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            values = (str(r["table"]), r["viseme"], r["phoneme"], r["contexts"],
                      str(r["members"]), f"{r['relative_instant']:+.2f} ± {r['relative_std']:.2f}")
            for j, v in enumerate(values):
                self.table.setItem(i, j, QTableWidgetItem(v))
        self.table.resizeColumnsToContents()

    def table_text(self) -> list[tuple[str, str]]:
        """``(viseme, contexts)`` of every row the table shows (as the paper's tables)."""
        return [(self.table.item(i, 1).text(), self.table.item(i, 3).text())
                for i in range(self.table.rowCount())]

    def _visemes_of(self, phoneme: str) -> list[str]:
        vs = (self.state or {}).get("visemes")
        if vs is None:
            return []
        return [n for n, v in vs.visemes.items() if v["phoneme"] == phoneme]

    def _arrange_plots(self, size) -> None:
        """The Davies-Bouldin curve beside the scatter when their place (`size`, the right
        half's, less its legend and decision rows) is wide and short (a dock under the
        views), under it otherwise: neither is squashed flat."""
        rows = self.legend.sizeHint().height() + 2 * self.move_to.sizeHint().height()
        side = size.width() > 1.2 * max(size.height() - rows, 1)
        if side != self._side_by_side:
            self._side_by_side = side
            self.plots.setDirection(QBoxLayout.Direction.LeftToRight if side
                                    else QBoxLayout.Direction.TopToBottom)
            self.plots.setStretch(0, 2 if side else 3)
            self.plots.setStretch(1, 1)
            # stacked in a tall narrow place: the dock scrolls rather than flatten them
            self.graphics.setMinimumHeight(0 if side else 160)
            self.db_graphics.setMinimumHeight(0 if side else 110)

    def eventFilter(self, watched, event) -> bool:
        if watched is self._plots_place and event.type() == QEvent.Type.Resize:
            self._arrange_plots(event.size())
        return super().eventFilter(watched, event)

    def _draw(self) -> None:
        self.scatter.clear()
        self.db_plot.clear()
        self.legend.setText("")
        self._points = []
        ph = self.phoneme.currentText()
        self.move_to.clear()
        state = self.state or {}
        vs = state.get("visemes")
        if vs is None or ph == ALL:
            self.scatter_plot.setTitle("choose a phoneme" if vs is not None else "")
            self._say_selection()
            return
        names = self._visemes_of(ph)
        self.move_to.addItems(names)
        clustering = state["clustering"]
        phones = set(clustering["phonemes"].get(ph, {}).get("phones", [ph]))
        phoneme_of = clustering["settings"].get("phoneme_of", {})
        reals = [r for r in state["realisations"]
                 if phoneme_of.get(r.phone, r.phone) == ph or r.phone in phones]
        if not reals:
            self._say_selection()
            return
        xy, share = backend.plane_of(np.array([r.target for r in reals]))
        self._points = [r.id for r in reals]
        excluded = set(vs.excluded)
        spots = []
        for (x, y), r in zip(xy, reals):
            name = vs.viseme_of(r.id)
            if r.id in excluded or name is None:
                brush, symbol = pg.mkBrush("#bbbbbb"), "x"
            else:
                brush = pg.mkBrush(PALETTE[names.index(name) % len(PALETTE)])
                symbol = "t" if r.doubtful else "o"
            pen = pg.mkPen("#000000", width=2.5) if r.id in self.selected else pg.mkPen("w")
            spots.append({"pos": (x, y), "data": r.id, "brush": brush, "symbol": symbol,
                          "pen": pen})
        self.scatter.addPoints(spots)
        keys = [f'<span style="color:{PALETTE[i % len(PALETTE)]}">&#9679;</span> &lt;{n}&gt;'
                for i, n in enumerate(names)]
        if excluded & set(self._points):
            keys.append('<span style="color:#999999">&#10005;</span> excluded')
        if any(r.doubtful for r in reals):
            keys.append("&#9650; doubtful (held)")
        self.legend.setText("&nbsp;&nbsp; ".join(keys))
        self.scatter_plot.setTitle(f"[{ph}]: {len(reals)} targets", color="#000000")
        self.scatter_plot.setToolTip("The targets' first two principal components (PCA of "
                                     "the 12-D targets)")
        self.scatter_plot.autoRange(padding=0.12)
        self.scatter_plot.setLabel("bottom", f"PC1 (mm, {100 * share[0]:.0f} %)")
        self.scatter_plot.setLabel("left", f"PC2 (mm, {100 * share[1]:.0f} %)")
        k, index, chosen = backend.davies_bouldin_curve(clustering, ph)
        if k.size:
            self.db_plot.plot(k, index, pen=pg.mkPen("#1f77b4", width=2), symbol="o",
                              symbolSize=6)
            if chosen in k:
                j = int(np.flatnonzero(k == chosen)[0])
                self.db_plot.plot([chosen], [index[j]], pen=None, symbol="o", symbolSize=12,
                                  symbolBrush="#d62728")
        self.db_plot.setTitle(f"[{ph}]: k = {chosen}" + ("" if k.size else
                                                           " (too few targets for an index)"),
                              color="#000000")
        if k.size:
            self.db_plot.autoRange(padding=0.12)
        self._say_selection()

    # -- selection and decisions -----------------------------------------------------------
    def _points_clicked(self, _item, points, event=None) -> None:
        ids = [p.data() for p in points]
        additive = event is not None and bool(event.modifiers() & Qt.KeyboardModifier.ControlModifier)
        self.select(ids, add=additive)

    def select(self, ids, *, add: bool = False) -> None:
        """Select realisations of the scatter by id (`add`: toggle them in the selection)."""
        if not add:
            self.selected = set()
        for rid in ids:
            self.selected ^= {str(rid)}
        self._draw()

    def points_in(self, rect: QRectF) -> list[str]:
        """Ids of the scatter's realisations inside `rect` (view coordinates)."""
        data = self.scatter.data
        if len(data) == 0:
            return []
        x, y = data["x"], data["y"]
        inside = ((x >= rect.left()) & (x <= rect.right()) & (y >= rect.top())
                  & (y <= rect.bottom()))
        return [str(rid) for rid in data["data"][inside]]

    def select_box(self, rect: QRectF, add: bool = False) -> list[str]:
        """Select the realisations inside `rect` (view coordinates; `add`: to the ones
        selected already); returns those inside."""
        ids = self.points_in(rect)
        self.selected = (self.selected if add else set()) | set(ids)
        self._draw()
        return ids

    def _say_selection(self) -> None:
        vs = (self.state or {}).get("visemes")
        if not self.selected or vs is None:
            self.selection_info.setText(HINT)
            return
        where = [vs.viseme_of(rid) or "excluded" for rid in sorted(self.selected)]
        if len(where) <= 4:
            names = ", ".join(f"{rid} ({w})" for rid, w in zip(sorted(self.selected), where))
        else:
            counts = {w: where.count(w) for w in sorted(set(where))}
            names = f"{len(where)} realisations: " + ", ".join(
                f"{n} {'excluded' if w == 'excluded' else f'in ⟨{w}⟩'}"
                for w, n in counts.items())
        self.selection_info.setText(f"selected: {names}")

    def push_decision(self, edit) -> bool:
        """Push a decision edit; a refusal is said, nothing changes."""
        if not self.ctx.session.is_open:
            return False
        text = edit.text()      # a refused edit is deleted by the stack
        try:
            self.ctx.undo.push(edit)
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, f"{text}: not done")
            return False
        self.ctx.messages.info(f"{text} (saved; Ctrl+Z undoes it)")
        return True

    def decide(self, op: str, text: str, *args, **kwargs) -> bool:
        """Record one decision as an undoable edit; a refusal is said, nothing changes."""
        return self.push_decision(VisemeDecision(self.model, op, text, *args, **kwargs))

    def _group(self, ids, verb: str, viseme: str | None) -> tuple[list[str], str]:
        """The realisations of `ids` a move to `viseme` (None: an exclusion) would change,
        and what is said of the others."""
        vs = (self.state or {}).get("visemes")
        ids = sorted(str(r) for r in ids)
        if vs is None:
            return ids, ""
        now = {rid: vs.viseme_of(rid) for rid in ids}
        keep = [rid for rid in ids if now[rid] is not None and now[rid] != viseme]
        there = sum(1 for rid in ids if now[rid] == viseme and viseme is not None)
        out = sum(1 for rid in ids if now[rid] is None)
        notes = ([f"{there} in ⟨{viseme}⟩ already"] if there else []) + \
            ([f"{out} excluded already" if viseme is None else f"{out} excluded (left out)"]
             if out else [])
        return keep, "; ".join(notes)

    def _apply_group(self, ids, op: str, viseme: str | None) -> int:
        keep, notes = self._group(ids, op, viseme)
        if notes:
            self.ctx.messages.info(f"{op}: {notes}")
        if not keep:
            return 0
        to = f" to ⟨{viseme}⟩" if viseme is not None else ""
        text = (f"{op} {keep[0]}{to}" if len(keep) == 1
                else f"{op} {len(keep)} realisations{to}")
        args = (lambda rid: (rid, viseme)) if viseme is not None else (lambda rid: (rid,))
        ok = self.push_decision(VisemeDecisions(self.model, text,
                                                [(op, args(rid), {}) for rid in keep]))
        if ok:
            self.selected.clear()
            self._draw()
        return len(keep) if ok else 0

    def move(self, ids, viseme: str) -> int:
        """Move realisations into `viseme` as one undoable edit (those in it already and
        excluded ones left out, said); returns how many moved."""
        return self._apply_group(ids, "move", viseme)

    def exclude(self, ids) -> int:
        """Exclude realisations (outliers) as one undoable edit; returns how many."""
        return self._apply_group(ids, "exclude", None)

    def _move_selected(self) -> None:
        to = self.move_to.currentText().strip()
        if self.selected and to:
            self.move(self.selected, to)

    def _exclude_selected(self) -> None:
        if self.selected:
            self.exclude(self.selected)

    def _table_visemes(self) -> list[str]:
        rows = sorted({i.row() for i in self.table.selectedIndexes()})
        return [self.table.item(r, 1).text() for r in rows]

    def _merge_selected(self) -> None:
        names = self._table_visemes()
        if len(names) < 2:
            self.ctx.messages.warning("select two visemes of one phoneme in the table to merge")
            return
        for other in names[1:]:
            self.decide("merge", f"merge ⟨{other}⟩ into ⟨{names[0]}⟩", names[0], other)

    def _split_selected(self) -> None:
        names = self._table_visemes()
        if len(names) != 1:
            self.ctx.messages.warning("select one viseme in the table to split")
            return
        self.decide("split", f"split ⟨{names[0]}⟩ in 2", names[0], 2, seed=self.seed.value(),
                    runs=self.runs.value())

    def _rename_selected(self) -> None:
        names = self._table_visemes()
        if len(names) != 1:
            self.ctx.messages.warning("select one viseme in the table to rename")
            return
        to, ok = QInputDialog.getText(self, "Rename viseme", f"New name of ⟨{names[0]}⟩:",
                                      text=names[0])
        if ok and to.strip() and to.strip() != names[0]:
            self.decide("rename", f"rename ⟨{names[0]}⟩ to ⟨{to.strip()}⟩", names[0], to.strip())

    # -- exports --------------------------------------------------------------------------------
    def _database(self) -> dict | None:
        s = self.ctx.session
        if not s.is_open:
            return None
        db = s.store.get_visemes()
        if db is None:
            self.ctx.messages.warning("no viseme database yet: press Build database first")
        return db

    def _ask_path(self, title: str, name: str, pattern: str) -> str | None:
        folder = self.ctx.session.session.folder if self.ctx.session.is_open else Path.cwd()
        path, _ = QFileDialog.getSaveFileName(self, title, str(Path(folder) / name), pattern)
        return path or None

    def export(self, path: str | Path | None) -> list:
        """Write the stored database to `path` (asked when None) as visemes.json."""
        db = self._database()
        path = path or (db is not None and self._ask_path("Export the viseme database",
                                                          "visemes.json", "JSON (*.json)"))
        if db is None or not path:
            return []
        try:
            written = backend.export_database(db, json_path=path)
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, "database not exported")
            return []
        self.ctx.messages.info(f"wrote {written[0]}")
        return written

    def export_tables(self, path: str | Path | None) -> list:
        """Write the paper's tables of the stored database as CSV."""
        db = self._database()
        path = path or (db is not None and self._ask_path("Export the viseme tables",
                                                          "visemes_table.csv", "CSV (*.csv)"))
        if db is None or not path:
            return []
        try:
            written = backend.export_database(db, csv_path=path)
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, "tables not exported")
            return []
        self.ctx.messages.info(f"wrote {written[0]}")
        return written
