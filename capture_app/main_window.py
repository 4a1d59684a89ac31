"""The workbench main window: stereo views in the middle, dockable panels around."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QCloseEvent, QKeySequence, QShortcut, QUndoStack
from PySide6.QtWidgets import (QDockWidget, QFileDialog, QFrame, QLabel, QMainWindow, QScrollArea,
                               QTabBar, QWidget)

from capture_app.context import AppContext
from capture_app.gui_gc import GuiThreadCollector
from capture_app.models.labeling import LabelTool
from capture_app.models.messages import MessageLog
from capture_app.models.session import SessionModel
from capture_app.models.timeline import FrameModel
from capture_app.panels.messages import MessagesPanel
from capture_app.widgets.stereo_view import StereoView
from capture_app.widgets.timeline import TimelineWidget
from capture_app.workers import GuiQueue, WorkerPool

MAX_RECENT = 8
ORG, APP = "visemes-workbench", "visemes-app"


class _HistoryAction(QAction):
    """Undo or Redo, named after the edit it would undo or redo."""

    def __init__(self, verb: str, parent: QWidget):
        super().__init__(verb, parent)
        self._verb = verb
        self.setEnabled(False)

    def name_edit(self, edit: str) -> None:
        self.setText(f"{self._verb} {edit}".strip())


class MainWindow(QMainWindow):
    """The window of one session at a time.

    Parameters
    ----------
    settings : QSettings, optional
        Where recent sessions and the window layout are remembered (the
        user's settings by default; tests pass a file of their own).
    """

    #: A session opened in the background is shown, its views and panels filled (True), or
    #: could not be opened (False).
    openFinished = Signal(bool)

    def __init__(self, settings: QSettings | None = None, parent: QWidget | None = None):
        super().__init__(parent)
        self._opening = None  # the worker opening a session in the background
        self._closing = False
        # reference cycles collected on this thread while the window is shown, never by the
        # decoding and job threads (they would delete Qt objects off the GUI thread)
        self.collector = GuiThreadCollector(
            self, busy=lambda: self.frames.playing or self.ctx.gui.pending())
        self.setWindowTitle("Visemes workbench")
        self.settings = settings if settings is not None else QSettings(ORG, APP)
        self.messages = MessageLog(self)
        self.session = SessionModel(self)
        self.frames = FrameModel(parent=self)
        self.undo = QUndoStack(self)
        self.ctx = AppContext(self.session, self.frames, self.messages, self.undo,
                              WorkerPool(self))
        self.ctx.gui = GuiQueue(self)  # opening's GUI-thread work, a piece at a time
        self.ctx.detection, self.ctx.tracking = _settings_models(self)
        self.ctx.label_tool = LabelTool(self)
        self._restart_labels: dict[str, int] = {}  # view: frame where a start-over was asked
        self._starts: dict[str, int] = {}  # each camera's start_frame, as last seen
        self._unknown_offset_told: set[str] = set()  # views warned of tracks without offset
        self.view = StereoView(self.session, self.frames, self.ctx.detection, self)
        self.view.later = self.ctx.later
        self.ctx.view = self.view
        self.setCentralWidget(self.view)
        self.setCorner(Qt.Corner.BottomRightCorner, Qt.DockWidgetArea.RightDockWidgetArea)
        self.setCorner(Qt.Corner.TopRightCorner, Qt.DockWidgetArea.RightDockWidgetArea)
        self.docks: dict[str, QDockWidget] = {}
        self.panels: dict[str, QWidget] = {}
        self.timeline = TimelineWidget(self.frames, self.session, self.messages, self, self.undo)
        self.timeline.later = self.ctx.later
        self._add_dock("timeline", "Timeline", self.timeline, Qt.DockWidgetArea.BottomDockWidgetArea)
        self._build_panels()
        messages = self._add_dock("messages", "Messages", MessagesPanel(self.messages, self),
                                  Qt.DockWidgetArea.BottomDockWidgetArea)
        timeline = self.docks["timeline"]
        if "trajectories" in self.docks:
            self.splitDockWidget(timeline, self.docks["trajectories"], Qt.Orientation.Vertical)
            self.splitDockWidget(self.docks["trajectories"], messages, Qt.Orientation.Horizontal)
        else:
            self.splitDockWidget(timeline, messages, Qt.Orientation.Vertical)
        if "segmentation" in self.docks and "trajectories" in self.docks:
            self._tabify(self.docks["trajectories"], self.docks["segmentation"])
            self.docks["trajectories"].raise_()
        self._build_actions()
        self._workflow_docks()
        self.status = QLabel("No session open: File > Open session (Ctrl+O) or New session (Ctrl+N)")
        self.statusBar().addPermanentWidget(self.status)
        self.messages.added.connect(lambda m: self.statusBar().showMessage(m.text, 8000))
        self.session.opened.connect(self._session_opened)
        self.session.closed.connect(self._session_closed)
        self.session.offsetsChanged.connect(self._update_range)
        self.session.offsetsChanged.connect(self._warn_tracks_offset)
        self.view.pointMoved.connect(self._point_moved)
        self.view.clicked.connect(self._clicked)
        self.resize(1500, 950)
        self._default_layout_pending = True
        self._initial_state = self.saveState()  # what View > Reset layout goes back to
        self._unsqueeze_timer = QTimer(self)
        self._unsqueeze_timer.setSingleShot(True)
        self._unsqueeze_timer.setInterval(0)
        self._unsqueeze_timer.timeout.connect(self._unsqueeze)
        self._restore_layout()

    # -- structure -------------------------------------------------------------
    def _add_dock(self, name: str, title: str, widget: QWidget, area,
                  scroll: bool = False) -> QDockWidget:
        """Dock `widget`; with `scroll`, inside a scroll area, so that a tall panel does not
        keep the window from fitting a small screen."""
        dock = QDockWidget(title, self)
        dock.setObjectName(f"dock_{name}")
        if scroll:
            area_widget = QScrollArea(dock)
            area_widget.setWidgetResizable(True)
            area_widget.setFrameShape(QFrame.Shape.NoFrame)
            area_widget.setWidget(widget)
            # scrolls up and down only: as wide as the panel needs, as before
            area_widget.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
            area_widget.setMinimumWidth(widget.minimumSizeHint().width()
                                        + area_widget.verticalScrollBar().sizeHint().width())
            dock.setWidget(area_widget)
        else:
            dock.setWidget(widget)
        self.addDockWidget(area, dock)
        self.docks[name] = dock
        self.panels[name] = widget
        if hasattr(widget, "dock_shown"):  # (a dock behind a tab is not shown nor hidden)
            dock.visibilityChanged.connect(lambda on, w=widget: on and w.dock_shown())
        return dock

    def _tabify(self, first: QDockWidget, second: QDockWidget) -> None:
        """`second` tabbed with `first`. Qt (6.12) makes two tab bars for the first tab of a
        second group made before the window is shown, and lays out only the last: the other
        stays where it was, drawn over the panels (the Trajectories dock's row of check
        boxes), and is shown again on every change of the layout. It is given no size
        (Qt never places it again)."""
        before = self._tab_bars()
        self.tabifyDockWidget(first, second)
        for bar in [b for b in self._tab_bars() if b not in before][:-1]:
            bar.setGeometry(0, 0, 0, 0)
            bar.hide()

    def _tab_bars(self) -> list[QTabBar]:
        """The tab bars of the docks' tab groups (the window's own children)."""
        return [b for b in self.findChildren(QTabBar) if b.parent() is self]

    def _restore_state(self, state) -> bool:
        """``restoreState``, after which the tab bars in use before (Qt (6.12) makes new
        ones and leaves the old ones shown where they were, with their old tabs) are given
        no size. Only a bar without tabs is ever handed out again, so none of these is."""
        before = [b for b in self._tab_bars() if b.count() > 0]
        if not self.restoreState(state):
            return False
        for bar in before:
            bar.setGeometry(0, 0, 0, 0)
            bar.hide()
        return True

    def _build_panels(self) -> None:
        from capture_app.panels import PANELS

        right = Qt.DockWidgetArea.RightDockWidgetArea
        first = None
        for name, title, factory, area in PANELS:
            try:
                widget = factory(self.ctx, self)
            except Exception as exc:  # a broken panel must not keep the window from opening
                self.messages.exception(exc, f"the {title} panel is not available")
                continue
            dock = self._add_dock(name, title, widget, area, scroll=area == right)
            if area == right:
                if first is None:
                    first = dock
                else:
                    self._tabify(first, dock)
        if first is not None:
            first.raise_()

    def _build_actions(self) -> None:
        menu = self.menuBar()
        tools = self.addToolBar("Main")
        tools.setObjectName("toolbar_main")

        def action(text, slot, shortcut=None, tip=None, checkable=False):
            a = QAction(text, self)
            if shortcut:
                a.setShortcut(QKeySequence(shortcut))
            if tip:
                a.setStatusTip(tip)
            a.setCheckable(checkable)
            a.triggered.connect(slot)
            self.addAction(a)
            return a

        file_menu = menu.addMenu("&File")
        self.act_new = action("&New session...", self.new_session, QKeySequence.StandardKey.New,
                              "Build session.json from two videos and an audio file")
        self.act_open = action("&Open session...", self.choose_session, QKeySequence.StandardKey.Open)
        file_menu.addAction(self.act_new)
        file_menu.addAction(self.act_open)
        self.recent_menu = file_menu.addMenu("Open &recent")
        self._fill_recent()
        file_menu.addAction(action("&Close session", self.session.close))
        file_menu.addSeparator()
        self.act_screenshot = action("Save &screenshot...", self._save_screenshot)
        file_menu.addAction(self.act_screenshot)
        file_menu.addAction(action("&Quit", self.close, QKeySequence.StandardKey.Quit))

        edit = menu.addMenu("&Edit")
        self.act_undo = self._history_action("&Undo", self.undo.canUndoChanged,
                                             self.undo.undoTextChanged, self.undo_edit)
        self.act_undo.setShortcut(QKeySequence.StandardKey.Undo)
        self.act_redo = self._history_action("&Redo", self.undo.canRedoChanged,
                                             self.undo.redoTextChanged, self.redo_edit)
        # Ctrl+Shift+Z (as the help says) and the platform's own (Ctrl+Y on some)
        redo_keys = [QKeySequence("Ctrl+Shift+Z")] + [
            k for k in QKeySequence.keyBindings(QKeySequence.StandardKey.Redo)
            if k != QKeySequence("Ctrl+Shift+Z")]
        self.act_redo.setShortcuts(redo_keys)
        edit.addAction(self.act_undo)
        edit.addAction(self.act_redo)

        session_menu = menu.addMenu("&Session")
        self.act_offsets = action("Estimate camera &offsets from audio", self.estimate_offsets,
                                  tip="Cross-correlate the cameras' sound with the audio file "
                                      "and set each start_frame")
        session_menu.addAction(self.act_offsets)

        play = menu.addMenu("&Playback")
        self.act_play = action("Play / pause", self.frames.toggle_playing, "Space")
        play.addAction(self.act_play)
        for text, key, delta in (("Next frame", "Right", 1), ("Previous frame", "Left", -1),
                                 ("Forward 10 frames", "Shift+Right", 10),
                                 ("Back 10 frames", "Shift+Left", -10)):
            play.addAction(action(text, lambda _=False, d=delta: self.frames.step(d), key))
        play.addAction(action("First frame", lambda: self.frames.set_frame(0), "Home"))
        play.addAction(action("Last frame", lambda: self.frames.set_frame(self.frames.n_frames - 1),
                              "End"))

        view_menu = menu.addMenu("&View")
        view_menu.addAction(action("&Fit images", self.view.fit, "F",
                                   "Show the whole image in each view"))
        self.act_reset_layout = action("&Reset layout", self.reset_layout,
                                       tip="Every panel back to its place and size")
        view_menu.addAction(self.act_reset_layout)
        for name, dock in self.docks.items():
            view_menu.addAction(dock.toggleViewAction())
        view_menu.addSeparator()
        self.overlay_actions = {}
        for key, text in (("dots", "Detected dots"), ("tracks", "Tracked markers"),
                          ("labels", "Hand labels"), ("reproj", "Reprojected 3D points"),
                          ("helmet", "Helmet model (head pose)"),
                          ("names", "Marker names"), ("residuals", "Residuals (px)")):
            a = action(text, lambda checked, k=key: self.view.set_options(**{k: checked}),
                       checkable=True)
            a.setChecked(getattr(self.view.options, key))
            view_menu.addAction(a)
            self.overlay_actions[key] = a
        self.view.optionsChanged.connect(self._options_changed)

        edit.addSeparator()
        edit.addAction(action("Stop &placing markers", lambda: self.ctx.label_tool.disarm(), "Esc",
                              "Clicks on the views place nothing any more"))
        self.act_skip = action("S&kip this marker", self.skip_marker, "S",
                               "Labelling: pass by the marker offered (one this camera does not "
                               "see) and offer the next one")
        edit.addAction(self.act_skip)

        help_menu = menu.addMenu("&Help")
        help_menu.addAction(action("&Keyboard and mouse", self._show_help, "F1"))

        tools.addAction(self.act_new)
        tools.addAction(self.act_open)
        tools.addAction(self.act_play)
        tools.addAction(self.act_undo)
        tools.addAction(self.act_redo)
        tools.addSeparator()
        for key in ("dots", "tracks", "labels", "reproj", "helmet"):
            tools.addAction(self.overlay_actions[key])

    def _workflow_docks(self) -> None:
        """The later steps' panels share the trajectories' place (tabs); the checklist gets
        its Export menu."""
        for name in ("visemes", "face", "segmentation"):  # scrolled: fit the window
            if name in self.docks:
                area = QScrollArea(self.docks[name])
                area.setWidgetResizable(True)
                area.setFrameShape(QFrame.Shape.NoFrame)
                area.setWidget(self.panels[name])
                self.docks[name].setWidget(area)
        below = [self.docks[n] for n in ("segmentation", "visemes", "face") if n in self.docks]
        if "trajectories" in self.docks:
            for dock in below:
                self._tabify(self.docks["trajectories"], dock)
            self.docks["trajectories"].raise_()
        if "workflow" in self.panels:
            self.panels["workflow"].add_menu(self.menuBar())
        self.setMinimumSize(0, 0)   # the layout's minimum again, now that the panels scroll

    # -- sessions --------------------------------------------------------------
    def open_session(self, folder: str | Path, *, readonly: bool = False,
                     missing_video_ok: bool = False, background: bool = False) -> bool:
        """Open a session folder; a bad one gives a message, never an exception.

        A damaged project file is said in one line, with the offer of a read-only look
        (:meth:`ask_damaged`); a moved video with the offer to locate it or to open
        without that view (:meth:`ask_missing_video`).

        With `background` (the menus, recent sessions, a new session), the slow part
        (the project file's check, indexing the videos, reading the stored results, the
        first decode: ``prepare_session``) runs in a worker while the window stays
        usable; the views' place and the status bar say "opening ...", and
        ``openFinished(ok)`` tells when the session is shown (or could not be). The
        return value then says whether the opening started.
        """
        if background:
            return self._open_in_background(folder, readonly, missing_video_ok)
        try:
            self.session.open(folder, readonly=readonly, missing_video_ok=missing_video_ok)
        except (ValueError, OSError) as exc:
            return self._open_failed(exc, folder, readonly, missing_video_ok, False)
        self.ctx.gui.flush()  # opened and shown on return, every panel filled
        self._say_opened()
        return True

    def _open_failed(self, exc, folder, readonly: bool, missing_video_ok: bool,
                     background: bool) -> bool:
        """Say why `folder` did not open, offering what can be done (and doing it)."""
        from analysis.errors import DamagedStoreError
        from analysis.session.manifest import MissingVideoError

        again = lambda **kw: self.open_session(  # noqa: E731
            folder, **{"readonly": readonly, "missing_video_ok": missing_video_ok,
                       "background": background, **kw})
        if isinstance(exc, DamagedStoreError):
            self.messages.exception(exc, "cannot open the session")
            return again(readonly=True) if self.ask_damaged(exc) else False
        if isinstance(exc, MissingVideoError):
            choice = self.ask_missing_video(exc)
            if choice == "without":
                return again(missing_video_ok=True)
            if choice:
                from capture_app.models.session import locate_video
                try:
                    locate_video(folder, exc.view, choice)
                except (ValueError, OSError) as failed:
                    self.messages.exception(failed, "the video was not relocated")
                    return False
                self.messages.info(f"session.json: the video of camera '{exc.view}' is now "
                                   f"{choice}")
                return again()
        self.messages.exception(exc, "cannot open the session")
        return False

    def _say_opened(self) -> None:
        if self.session.busy:
            self.messages.warning(f"opened read-only: {self.session.busy}; nothing is saved or "
                                  "computed until it has ended (then open the session again)")
        elif self.session.readonly:
            damaged = getattr(self.session.store, "damaged", None)
            self.messages.warning("opened read-only: nothing is saved or computed"
                                  + (" (what could be read of the damaged project file; "
                                     "`visemes repair` rebuilds it)" if damaged else ""))
        for view, cam in self.session.session.missing_cameras.items():
            self.messages.warning(f"camera '{view}' is not shown: its video {cam.get('video')} "
                                  "was not found")

    @property
    def opening(self) -> bool:
        """Whether a session is being opened in the background."""
        return self._opening is not None

    def _open_in_background(self, folder, readonly: bool, missing_video_ok: bool) -> bool:
        from capture_app.models.session import prepare_session
        from capture_app.workers import Worker

        if self._opening is not None:
            self.messages.warning(f"still opening {self._opening.folder}: {folder} is not opened")
            return False
        worker = Worker(prepare_session, str(folder), readonly=readonly,
                        missing_video_ok=missing_video_ok, with_progress=False)
        worker.folder, worker.status_before = str(folder), self.status.text()
        self._opening = worker
        worker.signals.returned.connect(self._open_returned)
        worker.signals.errored.connect(
            lambda exc: self._open_errored(exc, folder, readonly, missing_video_ok))
        self.view.show_opening(str(folder))
        self.status.setText(f"opening {folder} ...")
        self.ctx.workers.start(worker)
        return True

    def _open_returned(self, opening) -> None:
        self._opening = None
        if self._closing:
            self.view.show_opening(None)
            opening.discard()
            return
        self.session.adopt(opening)
        self.view.show_opening(None)
        self._say_opened()
        # once the views and panels are filled (the pieces queued by the opening)
        self.ctx.later(lambda: self.openFinished.emit(True))

    def _open_errored(self, exc, folder, readonly: bool, missing_video_ok: bool) -> None:
        self.status.setText(self._opening.status_before)
        self._opening = None
        self.view.show_opening(None)
        if self._closing:
            return
        if isinstance(exc, (ValueError, OSError)):
            started = self._open_failed(exc, folder, readonly, missing_video_ok, True)
        else:  # a bug: said in one line (the traceback in the message's details)
            self.messages.exception(exc, "cannot open the session")
            started = False
        if not started:
            self.openFinished.emit(False)

    def _can_ask(self) -> bool:
        from PySide6.QtGui import QGuiApplication

        return self.isVisible() and QGuiApplication.platformName() not in ("offscreen",
                                                                           "minimal")

    def ask_damaged(self, exc) -> bool:
        """Whether to look at a damaged project read-only (no dialog offscreen: no)."""
        if not self._can_ask():
            return False
        from PySide6.QtWidgets import QMessageBox

        answer = QMessageBox.question(
            self, "Damaged project file",
            f"{exc.message}\n\nLook at what can still be read, read-only (nothing is saved "
            "or computed)?", QMessageBox.StandardButton.Open | QMessageBox.StandardButton.Cancel)
        return answer == QMessageBox.StandardButton.Open

    def ask_missing_video(self, exc) -> str | None:
        """``"without"``, the path of the video where it is now, or None to give up."""
        if not self._can_ask():
            return None
        from PySide6.QtWidgets import QMessageBox

        box = QMessageBox(QMessageBox.Icon.Warning, "Video not found", exc.message, parent=self)
        locate = box.addButton("Locate...", QMessageBox.ButtonRole.AcceptRole)
        without = box.addButton(f"Open without '{exc.view}'", QMessageBox.ButtonRole.ActionRole)
        box.addButton(QMessageBox.StandardButton.Cancel)
        box.exec()
        if box.clickedButton() is without:
            return "without"
        if box.clickedButton() is locate:
            path, _ = QFileDialog.getOpenFileName(self, f"Video of camera '{exc.view}'",
                                                  str(exc.path.parent if exc.path else ""))
            return path or None
        return None

    def choose_session(self) -> None:
        """Ask for a session folder and open it."""
        start = self.settings.value("last_dir", str(Path.home()))
        folder = QFileDialog.getExistingDirectory(self, "Open session folder", start)
        if folder:
            self.open_session(folder, background=True)

    def new_session(self) -> None:
        """Build a session with the new-session dialog and open it."""
        from capture_app.dialogs.new_session import NewSessionDialog

        dialog = NewSessionDialog(self)
        if dialog.exec() and dialog.created is not None:
            self.open_session(dialog.created, background=True)

    def _session_opened(self, session) -> None:
        self.undo.clear()
        self._starts = {v: c.start_frame for v, c in session.cameras.items()}
        self._unknown_offset_told: set[str] = set()
        for model in (self.ctx.detection, self.ctx.tracking):
            if model is not None:  # (each in a pass of its own: the views are drawn first)
                model.store = self.session.store  # saved to this session's from now on
                self.ctx.later(lambda m=model: self._attach_settings(m, session))
        self._update_range()
        frame = self.session.opening_frame()  # a frame every camera recorded
        if frame == self.frames.frame:
            self.view.refresh()
        else:
            self.frames.set_frame(frame)
        self.setWindowTitle(f"Visemes workbench - {session.folder.name}")
        self.status.setText(f"{session.folder}  |  {session.fps:g} fps  |  "
                            f"{self.frames.n_frames} frames  |  views {', '.join(session.views)}")
        self._remember(session.folder)
        if self.session.media is None:
            self.messages.warning("media reader not available: frames are not shown")
        self.messages.info(f"opened {session.folder}")

    def _attach_settings(self, model, session) -> None:
        """The session's saved settings into `model` (unless another session is open now)."""
        if self.session.session is not session:
            return
        try:
            model.attach(self.session.store)
        except ValueError as exc:
            self.messages.exception(exc, "saved settings ignored, using the defaults")

    def _session_closed(self) -> None:
        self.undo.clear()
        self.frames.set_playing(False)
        self.frames.set_range(0)
        self.setWindowTitle("Visemes workbench")
        self.status.setText("No session open")

    def _update_range(self, *_) -> None:
        self.frames.set_range(self.session.n_frames, self.session.session.fps)

    def _remember(self, folder: Path) -> None:
        recent = [str(folder)] + [r for r in self.recent_sessions() if r != str(folder)]
        self.settings.setValue("recent", recent[:MAX_RECENT])
        self.settings.setValue("last_dir", str(Path(folder).parent))
        self._fill_recent()

    def recent_sessions(self) -> list[str]:
        """Folders of the sessions opened last, newest first."""
        value = self.settings.value("recent", [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])]

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        recent = self.recent_sessions()
        for i, folder in enumerate(recent):
            a = self.recent_menu.addAction(f"&{i + 1} {folder}")
            a.triggered.connect(lambda _=False, f=folder: self.open_session(f, background=True))
        self.recent_menu.setEnabled(bool(recent))

    HELP = ("Space play/pause; Left/Right step one frame (Shift: 10); Home/End first/last "
            "frame; F fit the images; Ctrl+Z/Ctrl+Shift+Z undo/redo; Esc stops placing markers; "
            "Ctrl+Left/Right previous/next flagged frame of the chosen marker. In the views: "
            "wheel zooms, drag pans, drag a marker or label to move it (saved at once), click to "
            "place the marker chosen in a panel when labelling or correcting is on.")

    def _show_help(self) -> None:
        """F1: the keyboard and mouse help in a window of its own (not the message log)."""
        from capture_app.dialogs.help import HelpDialog

        if getattr(self, "help_dialog", None) is None:
            self.help_dialog = HelpDialog(self)
        self.help_dialog.show()
        self.help_dialog.raise_()

    def estimate_offsets(self) -> None:
        """Set every camera's start_frame from its audio track (one undoable edit each)."""
        from capture_app import backend
        from capture_app.models.edits import SetStartFrame

        if not self.session.is_open:
            return

        def apply(estimates):
            for view, est in estimates.items():
                self.undo.push(SetStartFrame(self.session, view, est.frames, self.messages))
            self.messages.info("offsets from audio: " + ", ".join(
                f"{v} start_frame {e.frames} (lag {e.lag_s * 1000:.1f} ms, score {e.score:.2f})"
                for v, e in estimates.items()) + " (saved to session.json)")

        self.ctx.run_job("offset estimation", backend.estimate_offsets, self.session.session,
                         with_progress=False, on_result=apply)

    # -- edits from the views ------------------------------------------------------
    def _history_action(self, text: str, can_changed, text_changed, slot) -> QAction:
        """An Undo or Redo action over the stack, enabled and named as the stack says."""
        a = _HistoryAction(text, self)
        can_changed.connect(a.setEnabled)
        text_changed.connect(a.name_edit)  # a slot of the action: let go when it is deleted
        a.triggered.connect(slot)
        return a

    def undo_edit(self) -> None:
        """Undo the last edit, saying what was undone; a failed save changes nothing."""
        self._step_history(self.undo.undoText(), self.undo.undo, "undone")

    def redo_edit(self) -> None:
        """Redo the last undone edit, saying what was redone."""
        self._step_history(self.undo.redoText(), self.undo.redo, "redone")

    def _step_history(self, text: str, step, done: str) -> None:
        undoing = done == "undone"
        if not (self.undo.canUndo() if undoing else self.undo.canRedo()):
            return
        index = self.undo.index()
        command = self.undo.command(index - 1 if undoing else index)
        step()
        failed = getattr(command, "failed", None)
        if failed is not None:
            # the stack moved although the project did not: put it back where it was (the
            # edit's other half rewrites what is saved already)
            self.undo.setIndex(index)
            self.messages.exception(failed, f"{text} not {done} (the project is as it was)")
        elif getattr(command, "messages", None) is None:  # (an edit with a log speaks itself)
            self.messages.info(f"{done}: {text} (saved)")

    def _warn_tracks_offset(self) -> None:
        """After an offset change: say whether the tracks of the view changed were made
        with another offset (once for tracks that do not record theirs)."""
        starts = {v: c.start_frame for v, c in self.session.session.cameras.items()}
        changed = [v for v, s in starts.items() if self._starts.get(v, s) != s]
        self._starts = starts
        for view in changed:
            tracks = self.session.tracks(view)
            made = None if tracks is None else tracks.meta.get("start_frame")
            now = starts[view]
            if tracks is not None and made is None:
                if view in self._unknown_offset_told:
                    continue
                self._unknown_offset_told.add(view)
                self.messages.warning(
                    f"the {view} tracks do not say which start_frame they were made with (they "
                    f"are older than that record): check that they still sit on the dots, or "
                    f"track again")
            elif made is not None and made != now:
                self.messages.warning(
                    f"the {view} tracks were made with start_frame {made} (now {now}): they no "
                    f"longer sit on the dots; track again, or set the offset back")

    def _options_changed(self, options) -> None:
        """The overlay switches show the views' options, whoever changed them."""
        for key, a in self.overlay_actions.items():
            if a.isChecked() != getattr(options, key):
                a.blockSignals(True)
                a.setChecked(getattr(options, key))
                a.blockSignals(False)

    def _point_moved(self, view: str, layer: str, marker: str, u: float, v: float) -> None:
        from capture_app.models.edits import CorrectMarker, PlaceLabel

        frame = self.frames.frame
        refused = self.view.picture_at(view, u, v)
        if refused:
            self.messages.warning(f"{marker} not moved: {refused}")
            self.view.refresh_overlays()  # drawn back where it was
            return
        if layer != "labels" and not self._confirm_correction(view, frame, marker, u, v):
            self.view.refresh_overlays()  # drawn back where it was
            return
        try:
            if layer == "labels":
                self.undo.push(PlaceLabel(self.session, view, frame, marker, u, v))
            else:
                self.undo.push(CorrectMarker(self.session, view, frame, marker, u, v))
        except (ValueError, OSError) as exc:
            self.messages.exception(exc, "edit not saved")
            self.view.refresh_overlays()
        else:
            self.messages.info(f"{marker} moved to ({u:.1f}, {v:.1f}) in {view} frame {frame} "
                               "(saved)")

    def _confirm_correction(self, view: str, frame: int, marker: str, u: float,
                            v: float) -> bool:
        """Whether to save a correction: asked when it is far from any plausible position
        (``analysis.capture.plausible``); always warned in the messages."""
        from capture_app import backend

        doubt = backend.correction_doubt(self.session.tracks(view), frame, marker, u, v)
        if doubt is None:
            return True
        ok = self.ask_confirm_correction(f"{view} frame {frame}: {doubt}")
        self.messages.warning(f"{view} frame {frame}: {doubt} "
                              + ("(saved as placed)" if ok else "(not saved)"))
        return ok

    def ask_confirm_correction(self, text: str) -> bool:
        """Ask whether to save a doubtful correction (no dialog offscreen: saved, warned)."""
        if not self._can_ask():
            return True
        from PySide6.QtWidgets import QMessageBox

        answer = QMessageBox.question(self, "Correction far from the track",
                                      f"{text}\n\nSave it as placed?",
                                      QMessageBox.StandardButton.Save
                                      | QMessageBox.StandardButton.Cancel)
        return answer == QMessageBox.StandardButton.Save

    def _clicked(self, view: str, u: float, v: float) -> None:
        from capture_app.models.edits import CorrectMarker, PlaceLabel

        tool = self.ctx.label_tool
        if tool.marker is None or not self.session.is_open:
            return
        frame = self.frames.frame
        labels = self.session.labels()
        marker = tool.marker  # always the one the panel shows
        refused = self.view.picture_at(view, u, v)
        if refused:
            self.messages.warning(f"{marker} not placed: {refused}")
            return
        if tool.action == "correct":
            if not self._confirm_correction(view, frame, marker, u, v):
                return
            try:
                self.undo.push(CorrectMarker(self.session, view, frame, marker, u, v))
            except (ValueError, OSError) as exc:
                self.messages.exception(exc, "correction not saved")
            else:
                self.messages.info(f"{marker} placed at ({u:.1f}, {v:.1f}) in {view} frame "
                                   f"{frame} (saved)")
            return
        if labels.points.get(view) and labels.frame.get(view) != frame:
            # a view's labels belong to one frame: starting over elsewhere replaces them,
            # so it takes a second click in this frame
            if self._restart_labels.get(view) != frame:
                self._restart_labels[view] = frame
                self.messages.warning(
                    f"{marker} not placed: the {len(labels.points[view])} labels of {view} are in "
                    f"frame {labels.frame[view]}; click again here to start them over in frame "
                    f"{frame} (they are replaced; Ctrl+Z brings them back)")
                return
            self.messages.warning(f"labels of {view} start over in frame {frame} (the ones of "
                                  f"frame {labels.frame[view]} are replaced)")
        self._restart_labels.pop(view, None)
        try:
            self.undo.push(PlaceLabel(self.session, view, frame, marker, u, v))
        except (ValueError, OSError) as exc:
            self.messages.exception(exc, "label not saved")
            return
        placed = self.session.labels().points.get(view, {})
        tool.advance(placed, view)
        after = f"; next: {tool.marker}" if tool.marker and tool.marker != marker else ""
        if tool.marker and tool.all_labelled(placed, view):
            after = (f"; every marker of {view} is labelled: the next click replaces the label "
                     f"of {tool.marker} (choose another marker, S skips one, Esc stops)")
        self.messages.info(f"{marker} labelled at ({u:.1f}, {v:.1f}) in {view} frame {frame} "
                           f"(saved){after}")

    def skip_marker(self) -> None:
        """Labelling by clicking: pass by the offered marker in the view last clicked (not
        offered there again in this session) and offer the next one."""
        tool = self.ctx.label_tool
        if not self.session.is_open or tool.marker is None or tool.action != "label":
            return
        view = tool.view or (self.session.views[0] if self.session.views else None)
        skipped = tool.skip(self.session.labels().points.get(view, {}), view)
        self.messages.info(f"{skipped} skipped in {view} (not offered there again); "
                           f"next: {tool.marker}")

    # -- layout and screenshots ---------------------------------------------------------
    def _default_sizes(self) -> None:
        """The default layout: the synchronized views get most of the window; the step
        panels a narrow column on the right; the trajectory plot a readable strip under
        the views, beside a small message log."""
        width, height = max(self.width(), 800), max(self.height(), 600)
        right = [d for n, d in self.docks.items() if n in ("tracking", "calibration")]
        if right:
            self.resizeDocks(right[:1], [int(min(460, max(360, 0.26 * width)))],
                             Qt.Orientation.Horizontal)
        if "trajectories" in self.docks:
            traj = self.docks["trajectories"]
            traj.widget().setMinimumHeight(max(200, traj.widget().minimumSizeHint().height()))
            self.resizeDocks([traj, self.docks["messages"]],
                             [int(0.78 * width), int(0.22 * width)], Qt.Orientation.Horizontal)
            self.resizeDocks([traj], [int(min(380, max(250, 0.36 * height)))],
                             Qt.Orientation.Vertical)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self._closing = False
        self.collector.hold()
        if self._default_layout_pending:
            # sized once the window has its real size (no saved layout to restore)
            self._default_layout_pending = False
            self._default_sizes()
        else:
            self._unsqueeze_timer.start()  # a layout saved from a small window

    SQUEEZED_PX = 150
    """A trajectory dock lower than this, in a window tall enough for more, is given its
    default height back (after the window has been small, or a layout saved then)."""

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if event.size().height() > event.oldSize().height():
            self._unsqueeze_timer.start()

    def _unsqueeze(self) -> None:
        traj = self.docks.get("trajectories")
        if traj is None or not traj.isVisible() or traj.isFloating() or self.height() < 600:
            return
        if traj.height() < self.SQUEEZED_PX:
            self.resizeDocks([traj], [int(min(380, max(250, 0.36 * self.height())))],
                             Qt.Orientation.Vertical)

    def reset_layout(self) -> None:
        """View > Reset layout: every dock back to its place (none floating, all shown) and
        the default sizes."""
        self._restore_state(self._initial_state)
        for dock in self.docks.values():
            dock.setFloating(False)
            dock.show()
        if "trajectories" in self.docks:
            self.docks["trajectories"].raise_()
        self._default_sizes()
        self.messages.info("layout reset (saved when the window closes)")

    def _restore_layout(self) -> None:
        geometry = self.settings.value("geometry")
        state = self.settings.value("state")
        if geometry is not None:
            self.restoreGeometry(geometry)
        if state is not None and self._restore_state(state):
            self._default_layout_pending = False

    def save_layout(self) -> None:
        """Remember the window geometry and the dock layout."""
        self.settings.setValue("geometry", self.saveGeometry())
        self.settings.setValue("state", self.saveState())
        self.settings.sync()

    def closeEvent(self, event: QCloseEvent) -> None:
        self._closing = True  # a session still opening is closed when it arrives
        self.frames.set_playing(False)
        self.save_layout()
        self.ctx.workers.cancel_all()
        self.ctx.workers.wait(10000)
        for panel in self.panels.values():  # their own threads done (none emits to a panel
            stop = getattr(panel, "stop_threads", None)  # being deleted)
            if stop is not None:
                stop()
        self.session.close()
        super().closeEvent(event)
        if event.isAccepted():
            self.collector.release()

    def panel_widget(self, name: str) -> QWidget:
        """The widget of a panel by name (``views`` is the stereo view)."""
        if name in ("views", "view", "stereo"):
            return self.view
        if name not in self.panels:
            raise ValueError(f"no panel named '{name}' (panels: views, {', '.join(self.panels)})")
        return self.panels[name]

    def screenshot(self, path: str | Path, panel: str | None = None) -> Path:
        """Render the window (or one panel) to a PNG file."""
        widget = self if panel is None else self.panel_widget(panel)
        if panel is not None and panel in self.docks:
            self.docks[panel].show()
            self.docks[panel].raise_()
        from PySide6.QtWidgets import QApplication
        QApplication.processEvents()
        path = Path(path)
        if not widget.grab().save(str(path)):
            raise ValueError(f"cannot write the screenshot to {path}")
        return path

    def _save_screenshot(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save screenshot", "screenshot.png", "PNG (*.png)")
        if path:
            try:
                self.screenshot(path)
            except ValueError as exc:
                self.messages.exception(exc)


def _settings_models(parent):
    """Models of the detection settings and the tracker's linking settings (None if absent)."""
    from capture_app import backend
    from capture_app.models.settings import SettingsModel

    try:
        detection = SettingsModel(backend.detection_settings_class(), backend.load_detection,
                                  backend.save_detection, parent)
        tracking = SettingsModel(backend.tracking_settings_class(), backend.load_tracking,
                                 backend.save_tracking, parent)
    except ImportError:
        return None, None
    return detection, tracking
