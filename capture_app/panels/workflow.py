"""The whole workflow in the window: a checklist of the steps in their order, each with its
state (done / out of date / to do, from the project and its digests: ``backend.workflow_state``)
and the button that runs it or opens the panel where it is done; and the Export menu
(every file whose result exists, the skipped ones said).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction
from PySide6.QtWidgets import (QFileDialog, QGridLayout, QLabel, QMenu, QMenuBar, QPushButton,
                               QSizePolicy, QVBoxLayout, QWidget)

from capture_app import backend
from capture_app.context import AppContext
from capture_app.models.visemes import visemes_model
from capture_app.widgets.shown import shown

STEPS = (
    # (step, title, button, what the button does: a method name of WorkflowPanel)
    ("session", "New session", "New session...", "new_session"),
    ("label", "Label the markers", "Label...", "label"),
    ("calibrate", "Calibrate", "Calibrate", "calibrate"),
    ("track", "Track", "Track", "track"),
    ("correct", "Correct the tracks", "Correct...", "correct"),
    ("triangulate", "Triangulate", "Triangulate", "triangulate"),
    ("segment", "Segment the audio", "Align all", "segment"),
    ("correct segmentation", "Correct the segmentation", "Open editor", "edit_segmentation"),
    ("targets", "Articulatory targets", "Find targets", "targets"),
    ("visemes", "Cluster the visemes", "Cluster", "cluster"),
    ("database", "Viseme database", "Build database", "database"),
    ("preview", "Preview the face", "Animate", "preview"),
    ("export", "Export", "Export all...", "export"),
)
COLOURS = {"done": "#1a7f37", "out of date": "#b35900", "to do": "#555555"}


class WorkflowPanel(QWidget):
    """The checklist of a session's steps."""

    def sizeHint(self):
        """A size that leaves the window its size: the dock scrolls what does not fit."""
        from PySide6.QtCore import QSize
        return QSize(*(260, 400))

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.main = parent
        self.worker = None
        self._states: dict[str, tuple[str, str]] = {}
        self._stale = False  # the states were not read when last asked: the panel was hidden
        # the last export: (session folder, export folder, files written, the other steps'
        # states then), so the checklist keeps it done until a result changes
        self.exported: tuple[Path, Path, int, dict] | None = None
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        grid = QGridLayout()
        grid.setColumnStretch(1, 1)
        self.state_labels: dict[str, QLabel] = {}
        self.buttons: dict[str, QPushButton] = {}
        for i, (step, title, button, method) in enumerate(STEPS):
            grid.addWidget(QLabel(f"{i + 1}. {title}", self), 2 * i, 0)
            state = QLabel("", self)
            # cut rather than widen the column; the whole line is the tooltip
            state.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
            self.state_labels[step] = state
            grid.addWidget(state, 2 * i + 1, 0, 1, 2)
            b = QPushButton(button, self)
            b.clicked.connect(getattr(self, method))
            self.buttons[step] = b
            grid.addWidget(b, 2 * i, 1, Qt.AlignmentFlag.AlignRight)
        lay.addLayout(grid)
        lay.addStretch(1)
        s = ctx.session
        # (not on `opened`: the viseme model's `changed` says an opened session a pass of
        # the event loop later, not in the pass that shows it)
        for sig in (s.closed, s.calibrationChanged, s.trajectoriesChanged,
                    s.segmentationChanged, s.targetsChanged, s.offsetsChanged):
            sig.connect(self.refresh)
        s.opened.connect(self._enable_buttons)
        s.tracksChanged.connect(self.refresh)
        s.labelsChanged.connect(self.refresh)
        # every edit, undo and redo emits one of these (not also the undo stack's
        # indexChanged: the checklist is read once per edit)
        visemes_model(ctx).changed.connect(self.refresh)
        self.refresh()

    # -- states -------------------------------------------------------------------------
    @property
    def states(self) -> dict[str, tuple[str, str]]:
        """``{step: (state, detail)}`` of the open session (read now if it was left for
        when the checklist is shown)."""
        if self._stale:
            self._read()
        return self._states

    def refresh(self, *_) -> None:
        """Read every step's state from the project again; while the checklist is hidden
        (a tab behind another), when it is shown (or its states asked for)."""
        self._enable_buttons()
        if shown(self):
            self._read()
        else:
            self._stale = True

    def _enable_buttons(self, *_) -> None:
        is_open = self.ctx.session.is_open
        for step, b in self.buttons.items():
            b.setEnabled(step == "session" or is_open)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self.dock_shown()

    def dock_shown(self) -> None:
        """The panel's dock was shown (its tab chosen): the states left for then are read."""
        if self._stale:
            self._read()

    def _read(self) -> None:
        self._stale = False
        s = self.ctx.session
        if not s.is_open:
            self._states = {step: ("to do", "") for step, *_ in STEPS}
            self._states["session"] = ("to do", "File > New session or Open session")
        else:
            try:
                self._states = {"session": ("done", s.session.folder.name),
                                **backend.workflow_state(s)}
                self._states["export"] = self._export_state(s.session.folder, self._states)
            except (ValueError, OSError) as exc:
                self._states = {step: ("to do", "") for step, *_ in STEPS}
                self.ctx.messages.exception(exc, "the checklist could not read the project")
        for step, *_ in STEPS:
            state, detail = self._states.get(step, ("to do", ""))
            text = (f'<span style="color:{COLOURS[state]}"><b>{state}</b></span>'
                    + (f" — {detail}" if detail else ""))
            label = self.state_labels[step]
            if label.text() != text:  # (a label's new text lays the panel out again)
                label.setText(text)
                label.setToolTip(f"{state}: {detail}" if detail else state)
        self._enable_buttons()

    def _export_state(self, session_folder: Path, states: dict) -> tuple[str, str]:
        if self.exported is None or self.exported[0] != session_folder:
            return states["export"]
        _, folder, n, then = self.exported
        now = {k: v for k, v in states.items() if k != "export"}
        return (("done", f"{n} files in {folder.name}") if now == then else
                ("out of date", f"the results changed since the export into {folder.name}"))

    def state(self, step: str) -> str:
        """``"done"``, ``"out of date"`` or ``"to do"``."""
        return self.states.get(step, ("to do", ""))[0]

    # -- what each button does ----------------------------------------------------------------
    def _panel(self, name: str, raise_dock: bool = True):
        main = self.main
        if main is None or name not in getattr(main, "panels", {}):
            self.ctx.messages.warning(f"the {name} panel is not available in this window")
            return None
        if raise_dock and name in main.docks:
            main.docks[name].show()
            main.docks[name].raise_()
        return main.panels[name]

    def new_session(self) -> None:
        if self.main is not None:
            self.main.new_session()

    def label(self) -> None:
        p = self._panel("tracking")
        if p is not None:
            p.label_button.setChecked(True)
            self.ctx.messages.info("click each marker on the views, in the order the Detection "
                                   "and tracking panel shows")

    def calibrate(self) -> None:
        p = self._panel("calibration")
        if p is not None:
            p.calibrate_button.click()

    def track(self) -> None:
        p = self._panel("tracking")
        if p is not None:
            p.track_button.click()

    def correct(self) -> None:
        p = self._panel("tracking")
        if p is not None:
            p.correct_button.setChecked(True)

    def triangulate(self) -> None:
        p = self._panel("calibration")
        if p is not None:
            p.reconstruct_button.click()

    def segment(self) -> None:
        p = self._panel("segmentation")
        if p is not None:
            p.align_all()

    def edit_segmentation(self) -> None:
        self._panel("segmentation")

    def targets(self) -> None:
        p = self._panel("trajectories")
        if p is not None:
            p.find_targets()

    def cluster(self) -> None:
        p = self._panel("visemes")
        if p is not None:
            p.run_clustering()

    def database(self) -> None:
        p = self._panel("visemes")
        if p is not None:
            p.build_database()

    def preview(self) -> None:
        p = self._panel("face")
        if p is not None:
            p.animate_session()

    def export(self, folder: str | Path | None = None):
        """Export every result of the session into `folder` (asked when None), off the GUI
        thread; the files written and the ones skipped (and why) are said."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return None
        if not folder:
            folder = QFileDialog.getExistingDirectory(self, "Export the session's results into",
                                                      str(s.session.folder / "export"))
            if not folder:
                return None
        into = Path(folder)
        self.worker = self.ctx.run_job("export", backend.export_all, s.session, s.store,
                                       str(folder),
                                       on_result=lambda r: self._exported(r, into),
                                       on_finished=self._finished)
        return self.worker

    def _exported(self, result, folder: Path) -> None:
        written, skipped = result
        s = self.ctx.session
        if s.is_open:
            try:
                then = {"session": ("done", s.session.folder.name), **backend.workflow_state(s)}
            except (ValueError, OSError):
                then = None
            if then is not None:
                then.pop("export", None)
                self.exported = (s.session.folder, folder, len(written), then)
        self.refresh()
        self.ctx.messages.info("exported " + ", ".join(Path(p).name for p in written))
        for line in skipped:
            self.ctx.messages.warning(line)

    def _finished(self) -> None:
        self.worker = None

    # -- the window's Export menu ------------------------------------------------------------
    def add_menu(self, bar: QMenuBar) -> QMenu:
        """Put an Export menu in the window's menu bar (before Help)."""
        menu = QMenu("E&xport", bar)
        everything = QAction("Export &all results...", menu)
        everything.setStatusTip("Every file whose result exists (calibration, markers, "
                                "trajectories, TextGrid, targets, visemes.json, tables)")
        everything.triggered.connect(lambda: self.export(None))
        menu.addAction(everything)
        menu.addSeparator()
        for text, panel, method in (("Viseme &database (visemes.json)...", "visemes", "export"),
                                    ("Viseme &tables (CSV)...", "visemes", "export_tables")):
            a = QAction(text, menu)
            a.triggered.connect(lambda _=False, p=panel, m=method: self._panel_call(p, m))
            menu.addAction(a)
        face = self.main.panels.get("face") if self.main is not None else None
        if face is not None:
            anim = menu.addMenu("&Face animation")
            for suffix, description in backend.animation_formats():
                a = anim.addAction(f"{suffix}  {description}")
                a.triggered.connect(lambda _=False, s=suffix: face.export(None, s))
        help_action = next((a for a in bar.actions() if a.text().replace("&", "") == "Help"),
                           None)
        if help_action is not None:
            bar.insertMenu(help_action, menu)
        else:
            bar.addMenu(menu)
        self.export_menu = menu
        return menu

    def _panel_call(self, name: str, method: str) -> None:
        p = self._panel(name)
        if p is not None:
            getattr(p, method)(None)
