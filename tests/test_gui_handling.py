"""The window under a technician's hands (issue 15): deliberate offset changes, relabelling,
label order, tracked shares, the empty window, layout and wording."""

from __future__ import annotations

import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QWheelEvent
from PySide6.QtWidgets import QApplication

from analysis.session.manifest import load_session
from tests._gui_helpers import make_window


def _wheel(widget, notches: int = 1) -> None:
    pos = QPointF(widget.width() / 2, widget.height() / 2)
    event = QWheelEvent(pos, widget.mapToGlobal(pos), QPoint(0, 0), QPoint(0, 120 * notches),
                        Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier,
                        Qt.ScrollPhase.NoScrollPhase, False)
    QApplication.sendEvent(widget, event)


def test_a_wheel_notch_over_an_offset_box_changes_nothing_unless_focused(qtbot, tmp_path,
                                                                          minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    spin = win.timeline.offsets["right"]
    assert not spin.hasFocus()
    _wheel(spin)
    assert spin.value() == 2
    assert load_session(minimal_session).cameras["right"].start_frame == 2
    assert win.undo.count() == 0
    # clicked into, the box takes the wheel: a deliberate act
    spin.setFocus()
    qtbot.waitUntil(spin.hasFocus, timeout=2000)
    _wheel(spin)
    assert load_session(minimal_session).cameras["right"].start_frame == 3


def test_an_offset_change_over_tracks_is_confirmed(qtbot, tmp_path, minimal_session):
    from analysis.capture.session_tracking import track_session
    from analysis.session.store import open_store

    (minimal_session / "labels.json").write_text(
        '{"frame": 2, "left": {"P1": [16.0, 24.0]}, "right": {"P1": [10.0, 24.0]}}')
    session = load_session(minimal_session)
    with open_store(session) as store:
        track_session(session, store)
    win = make_window(qtbot, tmp_path, minimal_session, frame=4)
    asked = []

    def refuse(view, value, tracked):
        asked.append((view, value, tuple(tracked)))
        return False

    win.timeline.ask_offset_change = refuse
    win.timeline.offsets["right"].setValue(4)
    assert asked == [("right", 4, ("left", "right"))]
    assert load_session(minimal_session).cameras["right"].start_frame == 2
    assert win.timeline.offsets["right"].value() == 2  # shown back as it is
    assert win.undo.count() == 0
    win.timeline.ask_offset_change = lambda *a: True
    win.timeline.offsets["right"].setValue(4)
    assert load_session(minimal_session).cameras["right"].start_frame == 4


def _all_labels(minimal_session, view="left", frame=2, but=()):
    import json

    from analysis.markers import DEFAULT_MARKERS

    pts = {m: [2.0 + 3 * i, 5.0] for i, m in enumerate(DEFAULT_MARKERS) if m not in but}
    (minimal_session / "labels.json").write_text(json.dumps({"frame": frame, view: pts}))


def test_relabelling_with_every_label_placed_stays_armed(qtbot, tmp_path, minimal_session):
    from tests._gui_helpers import click, view_to_widget, wait_for_layout

    _all_labels(minimal_session)
    win = make_window(qtbot, tmp_path, minimal_session, frame=2)
    tracking, graphics, left = win.panels["tracking"], win.view.graphics, win.view.panes["left"]
    wait_for_layout(qtbot, win)
    tracking.marker_combo.setCurrentText("P3")
    tracking.label_button.setChecked(True)
    click(graphics, view_to_widget(left, graphics, 30, 35))
    assert win.session.store.labels("left")[1]["P3"] == pytest.approx((30, 35), abs=1.0)
    assert tracking.label_button.isChecked()  # was unchecked: every label was placed
    assert win.ctx.label_tool.marker == "P4"
    assert "every marker of left is labelled: the next click replaces the label of P4" \
        in win.messages.messages[-1].text
    # another marker chosen, and clicked: placed (was silently nothing)
    tracking.marker_combo.setCurrentText("R5")
    click(graphics, view_to_widget(left, graphics, 12, 40))
    assert win.session.store.labels("left")[1]["R5"] == pytest.approx((12, 40), abs=1.0)
    assert tracking.label_button.isChecked() and win.ctx.label_tool.marker == "R6"


def test_a_skip_key_passes_by_a_marker_the_camera_does_not_see(qtbot, tmp_path, minimal_session):
    from PySide6.QtGui import QKeySequence

    from tests._gui_helpers import click, view_to_widget, wait_for_layout

    win = make_window(qtbot, tmp_path, minimal_session, frame=2)
    tracking, graphics, left = win.panels["tracking"], win.view.graphics, win.view.panes["left"]
    wait_for_layout(qtbot, win)
    assert win.act_skip.shortcut() == QKeySequence("S")
    tracking.marker_combo.setCurrentText("P4")
    tracking.label_button.setChecked(True)
    click(graphics, view_to_widget(left, graphics, 20, 20))
    assert win.ctx.label_tool.marker == "P2b"
    win.act_skip.trigger()
    assert win.ctx.label_tool.marker == "R1"
    assert tracking.marker_combo.currentText() == "R1"
    assert win.messages.messages[-1].text == "P2b skipped in left (not offered there again); next: R1"
    # relabelled P4: the next is R1, not the skipped P2b
    tracking.marker_combo.setCurrentText("P4")
    click(graphics, view_to_widget(left, graphics, 22, 30))
    assert win.ctx.label_tool.marker == "R1"
    assert "P2b" not in win.session.store.labels("left")[1]


def test_tracked_share_counts_the_markers_the_camera_sees(qtbot, tmp_path, minimal_session):
    import numpy as np

    from analysis.capture.tracking import Tracks

    win = make_window(qtbot, tmp_path, minimal_session)
    uv = np.full((10, 3, 2), np.nan)
    uv[:, 0] = 5.0  # P1 in every frame
    uv[:5, 1] = 7.0  # P2 in half of them; P2b never
    tracks = Tracks(uv, np.zeros((10, 3), np.uint8), ("P1", "P2", "P2b"))
    win.panels["tracking"]._tracked({"left": tracks})
    text = win.messages.messages[-1].text
    # was "left 50.0 % of marker-frames": P2b, which the camera never sees, counted as lost
    assert text.startswith("tracked: left 75.0 % of the marker-frames of the 2 markers it sees "
                           "(never seen: P3, P4, P2b, R1, R2"), text


def test_the_empty_window_disables_session_tools_and_says_what_to_do(qtbot, tmp_path,
                                                                      minimal_session):
    win = make_window(qtbot, tmp_path)
    tracking, traj = win.panels["tracking"], win.panels["trajectories"]
    tools = [tracking.label_button, tracking.correct_button, tracking.absent_button,
             tracking.prev_flag, tracking.next_flag, tracking.defaults_button,
             traj.targets_button]
    assert not any(w.isEnabled() for w in tools)
    assert win.view.hint.isVisible() and not win.view.graphics.isVisible()
    assert "Open session" in win.view.hint.text() and "New session" in win.view.hint.text()
    from PySide6.QtWidgets import QToolBar

    toolbar = win.findChild(QToolBar, "toolbar_main")
    assert win.act_new in toolbar.actions()
    assert win.open_session(minimal_session)
    assert all(w.isEnabled() for w in tools)
    assert not win.view.hint.isVisible() and win.view.graphics.isVisible()
    win.session.close()
    assert not any(w.isEnabled() for w in tools) and win.view.hint.isVisible()


def test_new_session_dialog_proposes_a_new_folder_and_asks_speaker_and_markers(
        qtbot, tmp_path, minimal_session):
    from capture_app.dialogs.new_session import NewSessionDialog

    dialog = NewSessionDialog()
    qtbot.addWidget(dialog)
    dialog.left.setText(str(minimal_session / "left.avi"))
    dialog.right.setText(str(minimal_session / "right.avi"))
    dialog.audio.setText(str(minimal_session / "audio.wav"))
    dialog.helmet.setText(str(minimal_session / "helmet.json"))
    # the media folder holds a session already: a new subfolder, said where it writes
    new = minimal_session / "session"
    assert dialog.folder.text() == str(new)
    assert dialog.where.text() == f"Create writes {new / 'session.json'} (a new folder)"
    # the videos carry no sound: the error names no session.json that does not exist
    dialog.estimate_offsets()
    assert dialog.error.text().startswith("offsets not estimated: the cameras carry no audio")
    assert "session.json" not in dialog.error.text()
    dialog.speaker.setText("S01")
    dialog.markers.setCurrentText("P1 P2 P3 P4 R1-R3")
    dialog.create()
    assert dialog.created == new, dialog.error.text()
    made = load_session(new)
    assert made.extra["speaker"] == "S01"
    assert made.markers == ("P1", "P2", "P3", "P4", "R1", "R2", "R3")
    assert load_session(minimal_session).markers != made.markers  # the media's own untouched
    dialog.markers.setCurrentText("P1 P2 R1")
    dialog.folder.setText(str(tmp_path / "other"))
    dialog.create()
    assert "must hold the target's fiducials" in dialog.error.text()
    assert not (tmp_path / "other").exists()


def test_f1_help_opens_a_window_of_its_own_and_wording(qtbot, tmp_path, minimal_session):
    import json

    win = make_window(qtbot, tmp_path, minimal_session)
    before = len(win.messages.messages)
    (help_action,) = [a for a in win.actions() if a.shortcut().toString() == "F1"]
    help_action.trigger()
    assert win.help_dialog.isVisible()
    text = win.help_dialog.text.toPlainText()
    assert "Space" in text and "play / pause" in text and "skip the marker" in text
    assert len(win.messages.messages) == before  # not one long line in the message log
    # "labels left: 0 in frame -" and "1 runs"
    tracking = win.panels["tracking"]
    assert tracking.labels_info.text() == "labels: left none yet; right none yet"
    (minimal_session / "labels.json").write_text(json.dumps({"frame": 2, "left": {"P1": [5, 5]}}))
    win.session.results_changed("labels")
    assert tracking.labels_info.text() == "labels: left 1 in frame 2; right none yet"



def test_trajectory_plot_recovers_after_a_small_window_and_reset_layout(qtbot, tmp_path,
                                                                          minimal_session):
    from PySide6.QtCore import QSettings, Qt

    from capture_app.main_window import MainWindow

    win = make_window(qtbot, tmp_path, minimal_session)
    traj = win.docks["trajectories"]
    win.resize(320, 240)
    qtbot.waitUntil(lambda: win.height() < 700, timeout=2000)
    win.resizeDocks([traj], [30], Qt.Orientation.Vertical)  # squeezed, as a small window does
    win.save_layout()  # saved while small
    win.resize(1400, 900)
    qtbot.waitUntil(lambda: traj.height() >= 220, timeout=2000)
    again = MainWindow(settings=QSettings(str(tmp_path / "settings.ini"),
                                          QSettings.Format.IniFormat))
    qtbot.addWidget(again)
    again.resize(1400, 900)
    again.show()
    qtbot.waitExposed(again)
    qtbot.waitUntil(lambda: again.docks["trajectories"].height() >= 220, timeout=2000)
    # View > Reset layout: a floating, hidden dock comes back in its place
    again.docks["messages"].setFloating(True)
    again.docks["trajectories"].hide()
    again.act_reset_layout.trigger()
    qtbot.waitUntil(lambda: again.docks["trajectories"].isVisible()
                    and again.docks["trajectories"].height() >= 200, timeout=2000)
    assert not again.docks["messages"].isFloating()


def test_trajectory_window_0_shows_the_whole_session_and_pages_turn(qtbot, tmp_path,
                                                                     minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["trajectories"]
    panel._t_end = 0.12  # the trajectories' last instant (7 frames at 50 fps)
    panel.window.setValue(0.0)
    panel._frame_changed(3)
    lo, hi = panel.plots[0].vb.viewRange()[0]
    assert (lo, hi) == pytest.approx((0.0, 0.12), abs=1e-9)
    # a span: the range moves only when the cursor leaves its middle (no re-plot each frame)
    panel.window.setValue(0.1)
    win.frames.set_frame(1)
    panel._frame_changed(1)
    first = tuple(panel.plots[0].vb.viewRange()[0])
    assert first[1] - first[0] == pytest.approx(0.1, abs=1e-6)
    win.frames.set_frame(2)
    panel._frame_changed(2)
    assert tuple(panel.plots[0].vb.viewRange()[0]) == first


def test_the_timeline_fits_half_a_1920_screen(qtbot, tmp_path, minimal_session):
    """With both offset boxes, the timeline takes at most 640 px (was 699: a window of
    1024 px could not hold it beside the step panels)."""
    win = make_window(qtbot, tmp_path, minimal_session)
    assert set(win.timeline.offsets) == {"left", "right"}
    assert win.timeline.minimumSizeHint().width() <= 640
    win.frames.set_frame(3)
    qtbot.waitUntil(lambda: win.timeline.time.text() == "0.060 s / 7 fr", timeout=2000)


def test_detection_settings_basic_first_with_units_and_a_large_preview(qtbot, tmp_path,
                                                                       minimal_session):
    from PySide6.QtWidgets import QLabel

    win = make_window(qtbot, tmp_path, minimal_session)
    form = win.panels["tracking"].form
    assert not form.advanced.isVisible() and form.advanced_toggle.isVisible()
    assert form.controls["threshold"].isVisible() and not form.controls["clahe_clip"].isVisible()
    form.advanced_toggle.click()
    assert form.controls["clahe_clip"].isVisible()
    labels = [w.text() for w in form.findChildren(QLabel)]
    assert "min area (px²)" in labels or any(t.startswith("min area (") for t in labels), labels
    tip = form.controls["min_area"].toolTip()
    assert not tip.startswith("min_area") and tip.endswith("(setting 'min_area')")
    preview = win.panels["tracking"].preview
    assert preview.minimumHeight() >= 200


def test_playback_drops_frames_evenly_and_says_so(qtbot):
    """A frame that takes 50 ms to show at 50 fps: playback shows every 3rd frame, evenly,
    and says the stride (the clock is the test's own: nothing timed)."""
    from capture_app.models.timeline import FrameModel

    frames = FrameModel(n_frames=400, fps=50.0)
    now = [0.0]
    frames._elapsed_ms = lambda: now[0]
    shown, strides = [], []

    def draw(frame):
        shown.append(frame)
        now[0] += 50.0  # the cost of drawing it

    frames.frameChanged.connect(draw)
    frames.strideChanged.connect(strides.append)
    frames.set_playing(True)
    for _ in range(200):
        now[0] += 5.0  # a tick every 5 ms
        frames._tick()
    frames.set_playing(False)
    assert strides and strides[-1] == 3
    tail = shown[-20:]
    assert set(b - a for a, b in zip(tail, tail[1:])) == {3}  # evenly
    # and on time: the frame shown last is the one due on the clock (within a stride)
    assert abs(shown[-1] - now[0] * 50 / 1000) <= 2 * 3
    # a cheap frame: every frame
    frames.set_frame(0)
    frames.frameChanged.disconnect(draw)
    frames.frameChanged.connect(lambda f: shown.append(f))
    shown.clear()
    frames.set_playing(True)
    for _ in range(30):
        now[0] += 20.0
        frames._tick()
    assert frames.stride == 1 and set(b - a for a, b in zip(shown, shown[1:])) == {1}


def test_the_timeline_says_when_playback_drops_frames(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    win.frames.strideChanged.emit(3)
    assert win.messages.messages[-1].text.startswith("playback shows every 3rd frame, evenly "
                                                     "(17 of 50 a second)")
    assert "every 3rd frame" in win.timeline.play.toolTip()


def test_trajectory_target_symbols_have_a_legend(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    legend = win.panels["trajectories"].legend
    assert legend.isVisible()
    assert "\u25cf" in legend.text() and "\u25cb" in legend.text() and "slows down" in legend.text()
