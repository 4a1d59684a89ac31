"""Detection and tracking panel (Section 3.3).

Every detection setting as a control, generated from ``DetectionSettings``;
a live preview of a thresholding stage beside the original; labelling of
the markers in the first frame by clicking on the views; tracking off the
GUI thread with progress and cancel; the list of gaps and flagged frames.
Dragging a marker in a view corrects it (Edit > Undo takes it back).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFrame, QHBoxLayout, QLabel,
                               QProgressBar, QPushButton, QScrollArea, QSplitter, QTabWidget, QTreeWidget,
                               QTreeWidgetItem, QVBoxLayout, QWidget)

from analysis.markers import TRACK_FLAGS
from capture_app import backend
from capture_app.context import AppContext
from capture_app.models.labeling import never_seen
from capture_app.widgets.image_pane import bgra_to_gray
from capture_app.widgets.preview import PreviewWidget
from capture_app.widgets.settings_form import SettingsForm
from capture_app.widgets.wrapped_label import WrappedLabel

OWNER = "tracking"
FLAG_MASK = (TRACK_FLAGS["missing"] | TRACK_FLAGS["filled"] | TRACK_FLAGS["uncertain"]
             | TRACK_FLAGS["doubtful"])
GAP_FLAGS = ("missing", "filled", "uncertain", "doubtful")
PROPOSING = "proposing detection settings"     # the job's name in the messages


def labels_text(view: str, n: int, frame: int | None) -> str:
    """``"left 12 in frame 3"``, ``"right 1 in frame 0"``, ``"left none yet"``."""
    return f"{view} none yet" if not n else f"{view} {n} in frame {frame}"


def _scrolled(widget: QWidget) -> QScrollArea:
    scroll = QScrollArea()
    scroll.setWidget(widget)
    scroll.setWidgetResizable(True)
    return scroll


class TrackingPanel(QWidget):
    """Settings, preview, first-frame labels, the tracking job and the flagged frames."""

    MAX_ROWS = 2000
    #: ``((view, frame, settings), gray, result)`` of a preview computed in the background.
    previewComputed = Signal(object)

    def __init__(self, ctx: AppContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.worker = None
        outer = QVBoxLayout(self)
        outer.setContentsMargins(2, 2, 2, 2)
        split = QSplitter(Qt.Orientation.Vertical, self)
        outer.addWidget(split)

        # settings + preview
        top = QWidget(self)
        top_lay = QVBoxLayout(top)
        top_lay.setContentsMargins(0, 0, 0, 0)
        top_lay.setSpacing(4)  # (the whole panel fits a 1080 px screen)
        self.form = self.tracking_form = None
        if ctx.detection is None:
            top_lay.addWidget(QLabel("Marker detection (analysis.capture.detect) is not available."))
        else:
            tabs = QTabWidget(self)
            self.form = SettingsForm(ctx.detection, ctx.messages, self)
            tabs.addTab(_scrolled(self.form), "Detection settings")
            if ctx.tracking is not None:
                self.tracking_form = SettingsForm(ctx.tracking, ctx.messages, self)
                tabs.addTab(_scrolled(self.tracking_form), "Linking settings")
            self.settings_tabs = tabs
            self._fit_settings()
            self.form.advanced_toggle.toggled.connect(self._fit_settings)
            top_lay.addWidget(tabs)  # more room goes to the preview
            roi_row = QHBoxLayout()
            self.roi_button = QPushButton("Edit regions of interest", self)
            self.roi_button.setCheckable(True)
            self.roi_button.setToolTip("Drag and resize a rectangle in each view: dots are only "
                                       "searched inside it (the 'rois' detection setting)")
            self.roi_clear = QPushButton("Whole images", self)
            self.roi_clear.setToolTip("Search the whole image of every view")
            self.roi_info = WrappedLabel("", self)
            reset = self.defaults_button = QPushButton("Defaults", self)
            reset.setToolTip("Back to the default detection and linking settings")
            for w in (self.roi_button, self.roi_clear):
                roi_row.addWidget(w)
            roi_row.addStretch(1)
            top_lay.addLayout(roi_row)
            # the panel stays narrow beside the views (a half 1920 screen, a 1024 laptop):
            # short rows, long texts wrapped
            info_row = QHBoxLayout()
            info_row.addWidget(self.roi_info, 1)
            self.propose_button = QPushButton("Propose from labels", self)
            self.propose_button.setToolTip(
                "Detection settings under which the labelled dots are found and little else "
                "(from their polarity, contrast, size and shape): what would change is shown "
                "first, and applied on Apply (Edit > Undo takes it back)")
            info_row.addWidget(self.propose_button)
            info_row.addWidget(reset)
            top_lay.addLayout(info_row)
            top_lay.addWidget(self._proposal_box())
            self.propose_button.clicked.connect(self.propose_settings)
            self.roi_button.toggled.connect(self._edit_rois)
            self.roi_clear.clicked.connect(lambda: self._set_rois({}))
            ctx.view.roiChanged.connect(self._roi_changed)
            ctx.detection.settingsChanged.connect(self._show_roi_info)
            reset.clicked.connect(ctx.detection.reset)
            if ctx.tracking is not None:
                reset.clicked.connect(ctx.tracking.reset)
        right = QWidget(self)
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        row = QHBoxLayout()
        self.preview_on = QCheckBox("Live preview", right)
        self.preview_on.setChecked(True)
        self.view_combo = QComboBox(right)
        self.stage_combo = QComboBox(right)
        self.stage_combo.addItems(["pruned", "eroded", "dilated", "binary", "background_removed",
                                   "enhanced", "gray"])
        for combo in (self.view_combo, self.stage_combo):  # sized to short names, not the longest
            combo.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
            combo.setMinimumContentsLength(7)
        self.info = WrappedLabel("", right)
        for w in (self.preview_on, QLabel("view"), self.view_combo):
            row.addWidget(w)
        row.addStretch(1)
        rl.addLayout(row)
        self.preview = PreviewWidget(right)
        self.preview.setMinimumHeight(220)  # room to judge a threshold on the dots
        rl.addWidget(self.preview, 1)
        below = QHBoxLayout()  # the stage shown, under the preview that shows it
        below.addWidget(QLabel("stage"))
        below.addWidget(self.stage_combo)
        below.addWidget(self.info, 1)
        rl.addLayout(below)
        top_lay.addWidget(right, 1)
        split.addWidget(top)

        # labelling and tracking
        bottom = QWidget(self)
        bot = QVBoxLayout(bottom)
        bot.setContentsMargins(0, 0, 0, 0)
        bot.setSpacing(4)
        self.label_button = QPushButton("Label by clicking", bottom)
        self.label_button.setCheckable(True)
        self.label_button.setToolTip("Click each marker in the views of the first frame; the "
                                     "tracker starts from these labels")
        self.marker_combo = QComboBox(bottom)
        self.correct_button = QPushButton("Correct by clicking", bottom)
        self.correct_button.setCheckable(True)
        self.correct_button.setToolTip("Each click places the chosen marker in the shown frame "
                                       "(a manual correction; Edit > Undo takes it back). "
                                       "Dragging a tracked marker corrects it too.")
        self.absent_button = QPushButton("Absent here", bottom)
        self.absent_button.setToolTip("Mark the chosen marker as not visible in the shown frame "
                                      "of the view chosen above (the view last clicked)")
        self.prev_flag = QPushButton("< flagged", bottom)
        self.prev_flag.setToolTip("Previous frame where the chosen marker is missing, filled or "
                                  "uncertain in the view chosen above (Ctrl+Left)")
        self.next_flag = QPushButton("flagged >", bottom)
        self.next_flag.setToolTip("Next frame where the chosen marker is missing, filled or "
                                  "uncertain in the view chosen above (Ctrl+Right)")
        self.prev_flag.clicked.connect(lambda: self.goto_flagged(-1))
        self.next_flag.clicked.connect(lambda: self.goto_flagged(1))
        for key, d in (("Ctrl+Left", -1), ("Ctrl+Right", 1)):
            shortcut = QShortcut(QKeySequence(key), self)
            shortcut.setContext(Qt.ShortcutContext.WindowShortcut)
            shortcut.activated.connect(lambda d=d: self.goto_flagged(d))
        # short rows rather than long ones: the panel stays narrow beside the views
        for row_widgets in ((self.label_button, self.correct_button),
                            (QLabel("marker"), self.marker_combo, self.absent_button),
                            (self.prev_flag, self.next_flag)):
            lab = QHBoxLayout()
            for w in row_widgets:
                lab.addWidget(w)
            lab.addStretch(1)
            bot.addLayout(lab)
        self.labels_info = WrappedLabel("", bottom)
        bot.addWidget(self.labels_info)
        run = QHBoxLayout()
        self.track_button = QPushButton("Track both views", bottom)
        self.cancel_button = QPushButton("Cancel", bottom)
        self.cancel_button.setEnabled(False)
        self.progress = QProgressBar(bottom)
        self.progress.setFormat("%v / %m frames")
        self.progress.setMinimumWidth(60)  # its text needs more, and gets it beside two buttons
        self.show_dots = QCheckBox("Show detected dots in the views", bottom)
        for w in (self.track_button, self.cancel_button, self.progress):
            run.addWidget(w)
        bot.addLayout(run)
        bot.addWidget(self.show_dots)
        self.gaps = QTreeWidget(bottom)
        self.gaps.setHeaderLabels(["view", "marker", "frames", "flag"])
        self.gaps.setRootIsDecorated(False)
        self.gaps.setToolTip("Gaps and flagged frames; double-click to go there")
        # room for about 8 rows: the header plus 8 lines of text
        row_h = self.gaps.fontMetrics().height() + 4
        self.gaps.setMinimumHeight(self.gaps.header().sizeHint().height() + 8 * row_h
                                   + 2 * self.gaps.frameWidth())
        bot.addWidget(self.gaps, 1)
        self.gaps_info = WrappedLabel("", bottom)
        bot.addWidget(self.gaps_info)
        self.unseen_info = WrappedLabel("", bottom)
        self.unseen_info.setToolTip("Markers a view's tracks never place (not listed as gaps; "
                                    "labelling by clicking skips them in that view)")
        self.unseen_info.hide()
        bot.addWidget(self.unseen_info)
        split.addWidget(bottom)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)

        self._preview_timer = QTimer(self)
        self._preview_timer.setSingleShot(True)
        # while frames are stepped quickly the preview follows at most ~15 times a second
        self._preview_timer.setInterval(60)
        self._preview_timer.timeout.connect(self._preview_later)
        self._preview_pool: ThreadPoolExecutor | None = None
        self._preview_busy = self._preview_again = False
        self.previewComputed.connect(self._preview_computed)  # queued: emitted off the GUI thread
        ctx.frames.playingChanged.connect(self.schedule_preview)
        if ctx.detection is not None:
            ctx.detection.settingsChanged.connect(self.schedule_preview)
        ctx.frames.frameChanged.connect(self.schedule_preview)
        self.view_combo.currentIndexChanged.connect(self.schedule_preview)
        self.stage_combo.currentIndexChanged.connect(self.schedule_preview)
        self.preview_on.toggled.connect(self.schedule_preview)
        self.label_button.toggled.connect(self._label_toggled)
        self.correct_button.toggled.connect(self._correct_toggled)
        self.absent_button.clicked.connect(self.mark_absent)
        self.marker_combo.currentTextChanged.connect(self._marker_chosen)
        ctx.label_tool.changed.connect(self._tool_changed)
        self.track_button.clicked.connect(self.start_tracking)
        self.cancel_button.clicked.connect(self.cancel_tracking)
        self.show_dots.setChecked(ctx.view.options.dots)
        self.show_dots.toggled.connect(lambda on: ctx.view.set_options(dots=on))
        ctx.view.optionsChanged.connect(self._options_changed)
        ctx.view.clicked.connect(self._clicked_in)
        self.gaps.itemDoubleClicked.connect(self._goto_gap)
        ctx.session.opened.connect(self._session_opened)
        ctx.session.closed.connect(self._session_closed)
        ctx.session.tracksChanged.connect(self.update_gaps)
        ctx.session.offsetsChanged.connect(self.update_gaps)  # the recorded frames moved
        self.view_combo.currentTextChanged.connect(lambda _v: self._fill_markers())
        self.view_combo.currentTextChanged.connect(self._show_absent_target)
        self.marker_combo.currentTextChanged.connect(self._show_absent_target)
        ctx.session.labelsChanged.connect(self._update_labels_info)
        self.track_button.setEnabled(False)
        self._enable_session_tools(False)

    def _proposal_box(self) -> QFrame:
        """The settings proposed from the labels, what they change, Apply and Discard
        (hidden until a proposal is asked for)."""
        self._proposing = None           # the running proposal job
        self._proposal = None            # (session, [SettingChange]) shown, to apply
        box = self.proposal = QFrame(self)
        box.setFrameShape(QFrame.Shape.StyledPanel)
        lay = QVBoxLayout(box)
        lay.setContentsMargins(4, 4, 4, 4)
        self.proposal_text = WrappedLabel("", box)
        self.proposal_text.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        lay.addWidget(self.proposal_text)
        row = QHBoxLayout()
        self.apply_proposal = QPushButton("Apply", box)
        self.apply_proposal.setToolTip("Use the proposed detection settings (one change; "
                                       "Edit > Undo takes it back)")
        self.discard_proposal = QPushButton("Discard", box)
        self.discard_proposal.setToolTip("Keep the current detection settings")
        row.addStretch(1)
        row.addWidget(self.apply_proposal)
        row.addWidget(self.discard_proposal)
        lay.addLayout(row)
        self.apply_proposal.clicked.connect(self.apply_proposed_settings)
        self.discard_proposal.clicked.connect(self._close_proposal)
        box.hide()
        return box

    def _fit_settings(self, *_) -> None:
        """The basic detection settings all shown, without scrolling (the panel scrolls as
        a whole in a short window); opened, the advanced ones as far as there is room
        (they scroll in the rest), the preview taking what is left."""
        tabs, form = getattr(self, "settings_tabs", None), self.form
        if tabs is None:
            return
        # the form's rows wrap (label above control) when narrow: its height for its width
        width = max(form.width(), form.minimumSizeHint().width())
        height = form.heightForWidth(width) if form.hasHeightForWidth() else -1
        if height < 0:
            height = form.minimumSizeHint().height()
        bar = tabs.tabBar().sizeHint().height() + 12
        tabs.setMaximumHeight(bar + height)
        if not form.advanced_toggle.isChecked():
            tabs.setMinimumHeight(bar + height)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if self.form is not None and event.size().width() != event.oldSize().width():
            self._fit_settings()

    def _enable_session_tools(self, on: bool) -> None:
        """What acts on a session's frames or settings only works with a session open."""
        for w in (self.label_button, self.correct_button, self.absent_button, self.prev_flag,
                  self.next_flag, getattr(self, "defaults_button", None),
                  getattr(self, "propose_button", None),
                  getattr(self, "roi_button", None), getattr(self, "roi_clear", None)):
            if w is not None:
                w.setEnabled(on)

    # -- session -----------------------------------------------------------------
    def _session_opened(self, session) -> None:
        # an armed tool must not place a marker of the last session in this one
        self.ctx.label_tool.reset()
        self.view_combo.blockSignals(True)
        self.view_combo.clear()
        self.view_combo.addItems(list(session.views))
        self.view_combo.blockSignals(False)
        self.marker_combo.blockSignals(True)
        self.marker_combo.clear()
        self.marker_combo.blockSignals(False)
        self.track_button.setEnabled(True)
        self._enable_session_tools(True)
        self.progress.reset()
        self._close_proposal()
        # in later passes of the event loop (the views are drawn first)
        self.ctx.later(lambda: self._fill_opened(session))

    def _fill_opened(self, session) -> None:
        """The lists of the session just opened (unless another one is open by now)."""
        if self.ctx.session.session is not session:
            return
        yield from self._gaps_steps()
        yield
        self._update_labels_info()
        self._show_absent_target()
        self.schedule_preview()

    def _session_closed(self) -> None:
        self.progress.reset()
        self._close_proposal()
        self.ctx.label_tool.reset()
        self._enable_session_tools(False)
        if self.worker is None:
            self.track_button.setEnabled(False)
        self.update_gaps()
        self._show_absent_target()

    def _recorded(self, view: str) -> tuple[int, int]:
        """Half-open range of the session frames `view`'s camera recorded ((0, 0) if none)."""
        s = self.ctx.session
        if s.media is None or view not in s.views:
            return 0, 0
        try:
            lo, hi = s.media.frame_range(view)
        except (KeyError, ValueError, AttributeError):
            return 0, int(s.n_frames)
        return max(0, int(lo)), max(0, int(hi))

    def _show_absent_target(self, *_) -> None:
        view, marker = self.view_combo.currentText(), self.marker_combo.currentText()
        self.absent_button.setText(f"{marker} absent in {view}" if view and marker
                                   else "Absent here")

    def _options_changed(self, options) -> None:
        self.show_dots.blockSignals(True)
        self.show_dots.setChecked(bool(options.dots))
        self.show_dots.blockSignals(False)

    def _clicked_in(self, view: str, u: float = float("nan"), v: float = float("nan")) -> None:
        # connected before the main window's handler: the tool knows the view it advances in
        tool = self.ctx.label_tool
        tool.view = view
        if tool.owner != OWNER or view == self.view_combo.currentText() \
                or self.view_combo.findText(view) < 0:
            return
        if self.ctx.view.picture_at(view, u, v):
            return  # a click refused there: the panel stays on its view
        # the panel (gaps navigation, "absent") follows the view clicked; the armed marker
        # is offered there, so choosing the view does not re-arm another one
        self.view_combo.blockSignals(True)
        self.view_combo.setCurrentText(view)
        self.view_combo.blockSignals(False)
        self._fill_markers(rearm=False)
        self._show_absent_target()
        self.schedule_preview()

    def _fill_markers(self, rearm: bool = True) -> None:
        """Offer every marker of the session (the ones the preview's view's tracks never
        place last: they may only lack a label).

        When the chosen marker is no longer offered, the first one is chosen
        (and armed, if this panel armed the label tool and `rearm`).
        """
        s = self.ctx.session
        unseen = self.ctx.label_tool.unseen.get(self.view_combo.currentText(), frozenset())
        names = [m for m in s.markers if m not in unseen] + [m for m in s.markers if m in unseen]
        current = self.marker_combo.currentText()
        if names == [self.marker_combo.itemText(i) for i in range(self.marker_combo.count())]:
            return
        self.marker_combo.blockSignals(True)
        self.marker_combo.clear()
        self.marker_combo.addItems(names)
        if current in names:
            self.marker_combo.setCurrentText(current)
        self.marker_combo.blockSignals(False)
        if rearm and self.marker_combo.currentText() != current:
            self._marker_chosen(self.marker_combo.currentText())
        self._show_absent_target()

    # -- regions of interest ------------------------------------------------------------
    def _edit_rois(self, on: bool) -> None:
        self.ctx.view.show_rois(dict(self.ctx.detection.settings.rois) if on else None)

    def _roi_changed(self, view: str, roi) -> None:
        rois = dict(self.ctx.detection.settings.rois)
        rois[view] = tuple(int(x) for x in roi)
        if rois[view] == self.ctx.detection.settings.rois.get(view):
            return
        x, y, w, h = rois[view]
        self._set_rois(rois, f"{view}: region of interest {w}x{h} at ({x}, {y})")

    def _set_rois(self, rois: dict, text: str | None = None) -> None:
        """Change the regions of interest in one undoable edit (reported in the messages)."""
        from capture_app.models.edits import SetRois

        if rois != dict(self.ctx.detection.settings.rois):
            text = text or ("regions of interest: " + ("; ".join(
                f"{v}: {r[2]}x{r[3]} at ({r[0]}, {r[1]})" for v, r in rois.items())
                or "whole images"))
            try:
                self.ctx.undo.push(SetRois(self.ctx.detection, rois, text))
            except (ValueError, OSError) as exc:
                self.ctx.messages.exception(exc, "region of interest refused")
            else:
                self.ctx.messages.info(text)
                return  # the rectangles follow the settings (_show_roi_info)
        if self.roi_button.isChecked():  # back to the rectangles in the settings
            self._edit_rois(True)

    def _show_roi_info(self, settings) -> None:
        rois = getattr(settings, "rois", {}) or {}
        if self.roi_button.isChecked():  # also after Edit > Undo
            self._edit_rois(True)
        self.roi_info.setText("; ".join(f"{v}: {r[2]}x{r[3]} at ({r[0]}, {r[1]})"
                                        for v, r in rois.items()) or "whole images")

    # -- preview -------------------------------------------------------------------
    def stop_threads(self) -> None:
        """Wait for the preview being computed, if any (the window closes: no thread emits to
        a panel being deleted)."""
        self._preview_timer.stop()
        if self._preview_pool is not None:
            self._preview_pool.shutdown(wait=True)
            self._preview_pool = None
            self._preview_busy = False

    @property
    def drawing_pending(self) -> bool:
        """Whether the live preview is still to be computed or shown (a screenshot waits)."""
        return self._preview_timer.isActive() or self._preview_busy

    def schedule_preview(self, *_) -> None:
        """Recompute the preview soon (coalescing quick changes)."""
        if not self._preview_timer.isActive():
            self._preview_timer.start()

    def _preview_request(self) -> tuple | None:
        """``(view, frame, settings)`` the preview should show, or None (nothing to show)."""
        s = self.ctx.session
        if (not self.preview_on.isChecked() or self.ctx.detection is None or s.media is None
                or not self.view_combo.currentText() or not self.isVisible()):
            return None
        return self.view_combo.currentText(), self.ctx.frames.frame, self.ctx.detection.settings

    def _preview_compute(self, view: str, frame: int, settings):
        """``(gray, (images, offset, centroids, level))``, ``(None, None)`` where the camera
        did not record `frame`, or ``(None, error)`` (a ValueError); safe off the GUI thread."""
        try:
            image = self.ctx.session.display_frames(frame).get(view)  # as shown, decoded once
            gray = None if image is None else bgra_to_gray(image)
            if gray is None:
                return None, None
            got = backend.threshold_stages(gray, settings, view)
            if len(got[2]) == 0:        # nothing found: say why
                got = (*got, backend.why_no_dots(gray, settings, view))
            return gray, got
        except ValueError as exc:
            return None, exc

    def _preview_show(self, view: str, frame: int, gray, got) -> None:
        if isinstance(got, ValueError):
            self.ctx.messages.exception(got, "preview")
            return
        if gray is None:
            self.preview.show(None, None, "", note="(camera did not record this frame)")
            self.info.setText("")
            return
        images, offset, centroids, level = got[:4]
        stage = self.stage_combo.currentText()
        self.preview.show(gray, images.get(stage), stage, offset, centroids)
        self.info.setText(f"{view} frame {frame}: threshold level {level:.1f}, "
                          f"{len(centroids)} dots" + (f": {got[4]}" if len(got) > 4 else ""))

    def update_preview(self) -> None:
        """Recompute the preview of the current frame and view with the current settings
        (now, on this thread; the timer's updates run in the background)."""
        request = self._preview_request()
        if request is not None:
            self._preview_show(request[0], request[1], *self._preview_compute(*request))

    def _preview_later(self) -> None:
        """The timer's update: computed in a thread (the event loop keeps running; a step
        waits for no detection) and shown when done, if still wanted; none while playing
        (shown when playback stops)."""
        if self.ctx.frames.playing:
            return
        if self.ctx.gui is not None and self.ctx.gui.pending():
            self.schedule_preview()  # once the opening's pieces are done (the window idle)
            return
        if self._preview_busy:
            self._preview_again = True
            return
        request = self._preview_request()
        if request is None:
            return
        self._preview_busy = True
        if self._preview_pool is None:
            self._preview_pool = ThreadPoolExecutor(max_workers=1,
                                                    thread_name_prefix="detection-preview")

        def work():
            self.previewComputed.emit((request, *self._preview_compute(*request)))

        self._preview_pool.submit(work)

    def _preview_computed(self, got) -> None:
        request, gray, result = got
        self._preview_busy = False
        if self._preview_again or request != self._preview_request():
            self._preview_again = False
            self.schedule_preview()  # something changed meanwhile
            return
        self._preview_show(request[0], request[1], gray, result)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self.schedule_preview()

    # -- settings proposed from the labels ------------------------------------------------
    def propose_settings(self) -> None:
        """Propose detection settings from the labelled dots, in the background; what they
        would change is shown in the panel, to apply or discard."""
        s = self.ctx.session
        if not s.is_open or self.ctx.detection is None or self._proposing is not None:
            return
        labels = s.labels()
        if not any(labels.points.get(v) for v in s.views):
            self._show_proposal(
                "No labelled dots to propose detection settings from: place the markers in "
                "one frame first ('Label by clicking', then click each marker in the views), "
                "or put a labels.json in the session folder.", can_apply=False)
            self.ctx.messages.warning("detection settings not proposed: no marker is labelled "
                                      "in any frame")
            return
        self._show_proposal("Proposing detection settings from the labelled dots of "
                            + ", ".join(f"{v} frame {labels.frame[v]}" for v in s.views
                                        if labels.points.get(v)) + " ...", can_apply=False)
        session = s.session
        self._asked = len(self.ctx.messages.messages)
        self._proposing = self.ctx.run_job(
            PROPOSING, backend.propose_detection, session, s.store,
            self.ctx.detection.settings, with_progress=False,
            on_result=lambda got: self._proposed(session, got),
            on_finished=self._proposal_finished)
        self.propose_button.setEnabled(False)

    def _proposal_finished(self) -> None:
        worker, self._proposing = self._proposing, None
        self.propose_button.setEnabled(self.ctx.session.is_open)
        if worker is not None and not getattr(worker, "proposed", False):
            # it failed: its error (in the messages) said where the proposal was asked
            errors = [m.text for m in self.ctx.messages.messages[self._asked:]
                      if m.level == "error"]
            why = errors[-1] if errors else "see the messages"
            why = why[len(PROPOSING) + 2:] if why.startswith(PROPOSING + ": ") else why
            self._show_proposal(f"Not proposed: {why}", can_apply=False)

    def _proposed(self, session, got) -> None:
        if self._proposing is not None:
            self._proposing.proposed = True
        if self.ctx.session.session is not session:
            return                      # another session is open by now
        settings, report, changes = got
        views = list(report.labelled)
        lines = ["Proposed from the labelled dots of " + ", ".join(
            f"{v} frame {report.frames[v]}" if v in report.frames else v for v in views) + ":"]
        lines += report.lines()[:len(views)]
        if changes:
            lines.append("Would change:")
            lines += ["  " + c.text() for c in changes]
        else:
            lines.append("The current settings are the ones proposed: nothing to change.")
        self._proposal = (session, changes) if changes else None
        self._show_proposal("\n".join(lines), can_apply=bool(changes))
        self.ctx.messages.info("detection settings proposed from the labels: "
                               + "; ".join(report.lines()[:len(views)])
                               + (f"; {len(changes)} settings would change (Apply in the "
                                  "Detection and tracking panel)" if changes else
                                  "; nothing to change"))

    def _show_proposal(self, text: str, *, can_apply: bool) -> None:
        self.proposal_text.setText(text)
        self.apply_proposal.setEnabled(can_apply)
        self.apply_proposal.setVisible(can_apply)
        self.discard_proposal.setText("Discard" if can_apply else "Close")
        self.proposal.show()

    def _close_proposal(self) -> None:
        if not hasattr(self, "proposal"):
            return
        self._proposal = None
        self.proposal.hide()
        self.proposal_text.setText("")

    def apply_proposed_settings(self) -> None:
        """Apply the proposal shown, as one undoable change. Only the settings it changes
        are set: an edit made in the form since is kept."""
        from dataclasses import replace

        from capture_app.models.edits import SetSettings

        if self._proposal is None or self.ctx.detection is None:
            return
        session, changes = self._proposal
        if self.ctx.session.session is not session:
            self._close_proposal()
            return
        model = self.ctx.detection
        try:
            new = replace(model.settings, **{c.name: c.new for c in changes})
            self.ctx.undo.push(SetSettings(model, new, "detection settings proposed from "
                                                       "the labels"))
        except (ValueError, TypeError, OSError) as exc:
            self.ctx.messages.exception(exc, "proposed detection settings refused")
            return
        self._close_proposal()
        self.ctx.messages.info(f"detection settings proposed from the labels applied: "
                               f"{len(changes)} changed (Edit > Undo takes them back)")

    # -- labels ----------------------------------------------------------------------
    def _arm(self, on: bool, action: str) -> None:
        tool = self.ctx.label_tool
        marker = self.marker_combo.currentText()
        markers = self.ctx.session.markers if self.ctx.session.is_open else []
        if on and not marker and markers:
            marker = markers[0]              # the marker list is filled a pass after opening
        if on and marker:
            tool.arm(OWNER, marker, markers, action=action)
        elif on:
            button = self.label_button if action == "label" else self.correct_button
            button.setChecked(False)
            self.ctx.messages.warning(f"nothing to {action}: open a session first (File > Open "
                                      "or New session)")
        elif tool.action == action:
            tool.disarm(OWNER)

    def _label_toggled(self, on: bool) -> None:
        self._arm(on, "label")

    def _correct_toggled(self, on: bool) -> None:
        self._arm(on, "correct")

    def _marker_chosen(self, marker: str) -> None:
        tool = self.ctx.label_tool
        if tool.owner == OWNER and marker:
            tool.arm(OWNER, marker, self.ctx.session.markers, action=tool.action)

    def mark_absent(self) -> None:
        """A correction with no position: the chosen marker is not visible in the shown
        frame of the view chosen in the panel (the view last clicked).

        Refused, with a message, where that camera did not record the frame.
        """
        from capture_app.models.edits import CorrectMarker

        s = self.ctx.session
        view, marker, frame = self.view_combo.currentText(), self.marker_combo.currentText(), \
            self.ctx.frames.frame
        if not (s.is_open and view and marker):
            return
        lo, hi = self._recorded(view)
        if not lo <= frame < hi:
            self.ctx.messages.warning(f"{marker} not marked absent: the {view} camera did not "
                                      f"record session frame {frame}")
            return
        try:
            self.ctx.undo.push(CorrectMarker(s, view, frame, marker, float("nan"), float("nan")))
        except (ValueError, OSError) as exc:
            self.ctx.messages.exception(exc, "correction not saved")
        else:
            self.ctx.messages.info(f"{marker} marked absent in {view} frame {frame} (saved)")

    def _tool_changed(self) -> None:
        tool = self.ctx.label_tool
        mine = tool.owner == OWNER
        for button, action in ((self.label_button, "label"), (self.correct_button, "correct")):
            button.blockSignals(True)
            button.setChecked(mine and tool.action == action)
            button.blockSignals(False)
        if mine and tool.marker and tool.marker != self.marker_combo.currentText():
            if self.marker_combo.findText(tool.marker) < 0 and tool.view in self.ctx.session.views:
                # the tool moved to a marker of the view last clicked: show that view
                self.view_combo.blockSignals(True)
                self.view_combo.setCurrentText(tool.view)
                self.view_combo.blockSignals(False)
                self._fill_markers(rearm=False)
                self.schedule_preview()
            self.marker_combo.blockSignals(True)
            self.marker_combo.setCurrentText(tool.marker)
            self.marker_combo.blockSignals(False)
            self._show_absent_target()

    def _update_labels_info(self, *_) -> None:
        if not self.ctx.session.is_open:
            return
        labels = self.ctx.session.labels()
        self.labels_info.setText("labels: " + "; ".join(
            labels_text(v, len(labels.points.get(v, {})), labels.frame.get(v))
            for v in self.ctx.session.views))

    # -- tracking ----------------------------------------------------------------------
    def start_tracking(self) -> None:
        """Track both views with the current settings, off the GUI thread."""
        s = self.ctx.session
        if not s.is_open or self.worker is not None:
            return
        settings = None
        if self.ctx.tracking is not None and self.ctx.detection is not None:
            from dataclasses import replace
            settings = replace(self.ctx.tracking.settings, detection=self.ctx.detection.settings)
        self.worker = self.ctx.run_job("tracking", backend.track, s.session, s.store, settings,
                                       on_result=self._tracked, on_progress=self._progress,
                                       on_finished=self._finished)
        self.track_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.progress.setValue(0)

    def _tracked(self, result) -> None:
        self.ctx.session.results_changed("tracks")
        if isinstance(result, dict):
            from capture_app.models.labeling import tracked_summary

            self.ctx.messages.info("tracked: " + "; ".join(
                tracked_summary(view, t, self.ctx.session.markers)
                for view, t in result.items() if hasattr(t, "uv")))

    def cancel_tracking(self) -> None:
        """Ask the running tracking job to stop (nothing is stored then)."""
        if self.worker is not None:
            self.worker.cancel()

    def _progress(self, done: int, total: int) -> None:
        self.progress.setMaximum(max(total, 1))
        self.progress.setValue(done)

    def _finished(self) -> None:
        self.worker = None
        self.track_button.setEnabled(self.ctx.session.is_open)
        self.cancel_button.setEnabled(False)

    # -- gaps ------------------------------------------------------------------------------
    def update_gaps(self, *_) -> None:
        """List the runs of missing, filled, uncertain and doubtful frames of every marker.

        Only the frames each view's camera recorded are looked at. Markers a
        view's tracks never place are left out of its runs and named once under
        the list instead; the label tool skips them when it moves on, and the
        marker list offers them last.
        """
        for _ in self._gaps_steps():
            pass

    def _gaps_steps(self):
        """:meth:`update_gaps`, a generator: a piece per view (for the opening's queue)."""
        self.gaps.clear()
        s = self.ctx.session
        unseen = {view: never_seen(s.tracks(view), s.markers) for view in s.views}
        self.ctx.label_tool.set_unseen(unseen)
        self._fill_markers()
        notes = [f"never tracked in {view}: " + ", ".join(m for m in s.markers if m in names)
                 + " (not visible to that camera, or not labelled)"
                 for view, names in unseen.items() if names]
        self.unseen_info.setText("\n".join(notes))
        self.unseen_info.setVisible(bool(notes))
        if not s.is_open:
            self.gaps_info.setText("")
            return
        rows, total = [], 0
        for view in s.views:
            yield
            tracks = s.tracks(view)
            if tracks is None:
                continue
            lo, hi = self._recorded(view)
            hi = min(hi, tracks.flags.shape[0])
            if lo >= hi:
                continue
            for name, a, b, flag in backend.flag_runs(tracks.flags[lo:hi], tracks.markers,
                                                      names=GAP_FLAGS):
                if name in unseen[view]:
                    continue
                a, b = a + lo, b + lo
                total += 1
                if len(rows) < self.MAX_ROWS:
                    rows.append(QTreeWidgetItem([view, name, f"{a}-{b}" if b > a else str(a),
                                                 flag]))
                    rows[-1].setData(0, Qt.ItemDataRole.UserRole, a)
        yield
        self.gaps.addTopLevelItems(rows)
        any_tracks = any(s.tracks(v) is not None for v in s.views)
        self.gaps_info.setText("not tracked yet" if not any_tracks else
                               f"{total} run{'' if total == 1 else 's'} of missing, filled, "
                               "uncertain or doubtful frames"
                               + (f" (first {self.MAX_ROWS} listed)" if total > self.MAX_ROWS else ""))

    def _goto_gap(self, item: QTreeWidgetItem) -> None:
        """Show the first frame of a flagged run and choose its view and marker for correcting."""
        self.view_combo.setCurrentText(item.text(0))
        self.marker_combo.setCurrentText(item.text(1))
        self.ctx.frames.set_frame(int(item.data(0, Qt.ItemDataRole.UserRole)))

    def goto_flagged(self, direction: int) -> None:
        """Jump to the next (+1) or previous (-1) frame where the chosen marker is flagged.

        Frames the chosen view's camera did not record are skipped.
        """
        s = self.ctx.session
        view, marker = self.view_combo.currentText(), self.marker_combo.currentText()
        tracks = s.tracks(view) if s.is_open and view else None
        if tracks is None or marker not in tracks.markers:
            return
        lo, hi = self._recorded(view)
        flagged = lo + np.flatnonzero(tracks.flags[lo:hi, tracks.markers.index(marker)] & FLAG_MASK)
        now = self.ctx.frames.frame
        ahead = flagged[flagged > now] if direction > 0 else flagged[flagged < now][::-1]
        if ahead.size:
            self.ctx.frames.set_frame(int(ahead[0]))
        else:
            self.ctx.messages.info(f"no flagged frame of {marker} in {view} "
                                   f"{'after' if direction > 0 else 'before'} frame {now}")
