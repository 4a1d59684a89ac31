"""The workbench window, offscreen: sessions, stepping, offsets, settings, edits, screenshots."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest

from _gui_helpers import (click, drag, make_window, set_frame, view_to_widget, wait_drawn,
                          wait_for_layout)
from analysis.session.manifest import load_session
from analysis.session.stereo import StereoMedia
from analysis.markers import TRACK_FLAGS
from analysis.session.store import ProjectStore

pytestmark = pytest.mark.gui


def test_open_session_and_step_frames(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    # left starts at session frame 0, right at 2, 5 frames each -> frames 0..6
    assert win.frames.n_frames == 7
    QTest.keyClick(win, Qt.Key.Key_Right)
    QTest.keyClick(win, Qt.Key.Key_Right)
    QTest.keyClick(win, Qt.Key.Key_Right)
    assert win.frames.frame == 3
    QTest.keyClick(win, Qt.Key.Key_Left)
    assert win.frames.frame == 2
    wait_drawn(qtbot, win)  # a frame not decoded yet is drawn when it is, off the GUI thread
    with StereoMedia(load_session(minimal_session)) as media:
        want = media.frames(2)
    for view in ("left", "right"):
        shown = win.view.panes[view].image.image
        assert np.array_equal(shown, want[view])
    qtbot.waitUntil(lambda: win.timeline.spin.value() == 2, timeout=2000)  # follows the views
    assert "video 0" in win.view.panes["right"].title.text()
    QTest.keyClick(win, Qt.Key.Key_End)
    assert win.frames.frame == 6
    wait_drawn(qtbot, win)
    assert win.view.panes["left"].image.image is None  # left recorded 0..4 only


def test_playback_runs_to_the_end(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    QTest.keyClick(win, Qt.Key.Key_Space)
    assert win.frames.playing
    qtbot.waitUntil(lambda: not win.frames.playing, timeout=5000)
    assert win.frames.frame == 6


def test_bad_session_is_a_message_not_a_crash(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path)
    (minimal_session / "session.json").write_text('{"version": 1, "fps": 50,')
    assert not win.open_session(minimal_session)
    msg = win.messages.messages[-1]
    assert msg.level == "error" and "session.json" in msg.text and "not valid JSON" in msg.text
    assert not win.session.is_open
    assert not win.open_session(tmp_path / "nowhere")
    assert "not found" in win.messages.messages[-1].text


def test_offset_is_shown_and_saved(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    spin = win.timeline.offsets["right"]
    assert spin.value() == 2
    spin.setValue(4)
    assert load_session(minimal_session).cameras["right"].start_frame == 4
    assert win.frames.n_frames == 9
    win.frames.set_frame(4)
    wait_drawn(qtbot, win)  # (the reader of the moved video decodes it afresh)
    assert "video 0" in win.view.panes["right"].title.text()
    win.undo.undo()
    assert load_session(minimal_session).cameras["right"].start_frame == 2
    assert spin.value() == 2 and win.frames.n_frames == 7
    # the videos carry no sound: estimating the offsets is a message
    win.estimate_offsets()
    qtbot.waitUntil(lambda: win.messages.messages[-1].level == "error", timeout=10000)
    assert "offset estimation" in win.messages.messages[-1].text


def test_recent_sessions_and_layout_remembered(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    assert win.recent_sessions()[0] == str(minimal_session.resolve())
    win.docks["messages"].hide()
    win.close()
    win2 = make_window(qtbot, tmp_path)
    assert win2.recent_sessions()[0] == str(minimal_session.resolve())
    assert win2.recent_menu.actions()[0].text().endswith(str(minimal_session.resolve()))
    assert not win2.docks["messages"].isVisible()
    assert win2.docks["timeline"].isVisible()


def _put_tracks(folder, markers=("P1", "P2"), n_frames=7):
    uv = np.full((n_frames, len(markers), 2), np.nan)
    uv[:, 0] = np.c_[10 + 3 * np.arange(n_frames), np.full(n_frames, 24.0)]
    uv[:, 1] = np.c_[np.full(n_frames, 40.0), np.full(n_frames, 12.0)]
    flags = np.zeros((n_frames, len(markers)), np.uint8)
    flags[4:6, 1] = TRACK_FLAGS["missing"]
    uv[4:6, 1] = np.nan
    with ProjectStore(folder / "project.sqlite") as store:
        for view in ("left", "right"):
            store.put_tracks(view, uv, flags, {"markers": list(markers)})
    return uv


def test_drag_a_marker_saves_a_correction_with_undo(qtbot, tmp_path, minimal_session):
    uv = _put_tracks(minimal_session)
    win = make_window(qtbot, tmp_path, minimal_session)
    set_frame(qtbot, win, 1)  # (a click before its picture is shown places nothing)
    pane = win.view.panes["left"]
    graphics = win.view.graphics
    wait_for_layout(qtbot, win)
    start = view_to_widget(pane, graphics, *uv[1, 0])
    end = view_to_widget(pane, graphics, 30.0, 30.0)
    drag(graphics, start, end)
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        corr = store.corrections("left")
        assert [(c.frame, c.marker) for c in corr] == [(1, "P1")]
        assert abs(corr[0].u - 30.0) < 1.0 and abs(corr[0].v - 30.0) < 1.0
        got, flags, _ = store.get_tracks("left")
        assert flags[1, 0] & TRACK_FLAGS["manual"]
    # the view shows the corrected marker in the "manual" layer
    pts, names = pane.layer_points("manual")
    assert names == ("P1",) and np.allclose(pts[0], (corr[0].u, corr[0].v))
    win.undo.undo()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.corrections("left") == []
    win.undo.redo()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert len(store.corrections("left")) == 1
    # the list of gaps shows P2's missing frames in both views
    rows = [[win.panels["tracking"].gaps.topLevelItem(i).text(c) for c in range(4)]
            for i in range(win.panels["tracking"].gaps.topLevelItemCount())]
    assert ["left", "P2", "4", "missing"] in rows and ["right", "P2", "4-5", "missing"] in rows


def test_label_markers_by_clicking(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    panel.marker_combo.setCurrentText("P1")
    panel.label_button.setChecked(True)
    assert win.ctx.label_tool.marker == "P1"
    pane, graphics = win.view.panes["left"], win.view.graphics
    wait_for_layout(qtbot, win)
    click(graphics, view_to_widget(pane, graphics, 10.0, 24.0))
    assert win.ctx.label_tool.marker == "P2"  # moved on to the next marker
    click(graphics, view_to_widget(pane, graphics, 40.0, 12.0))
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        frame, pts = store.labels("left")
    assert frame == 0 and set(pts) == {"P1", "P2"}
    assert np.allclose(pts["P1"], (10, 24), atol=1.0) and np.allclose(pts["P2"], (40, 12), atol=1.0)
    assert pane.layer_points("labels")[1] == ("P1", "P2")
    win.undo.undo()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert set(store.labels("left")[1]) == {"P1"}


def test_label_button_before_the_marker_list_is_filled_arms_the_first_marker(
        qtbot, tmp_path, minimal_session):
    """The marker list is filled a pass after a session opens: a click on the button
    meanwhile arms the session's first marker instead of looking armed and doing nothing."""
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    panel.marker_combo.clear()
    panel.label_button.setChecked(True)
    assert win.ctx.label_tool.marker == win.ctx.session.markers[0]
    assert panel.label_button.isChecked()


def test_detection_setting_changes_the_preview(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    panel.update_preview()
    before = panel.preview.stage_image.copy()
    assert before.max() == 255  # the white dot survives the default chain
    assert "1 dots" in panel.info.text()
    panel.form.controls["min_area"].setValue(300.0)   # the 3 px dot is smaller than that
    panel.update_preview()
    after = panel.preview.stage_image
    assert after.max() == 0 and "0 dots" in panel.info.text()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.get_document("settings", "tracking")["detection"]["min_area"] == 300.0
    # a value the settings refuse is a message and leaves the settings alone
    panel.form.controls["max_area"].setValue(100.0)
    assert win.ctx.detection.settings.max_area != 100.0
    assert "min_area" in win.messages.messages[-1].text


def test_screenshot_command(tmp_path, minimal_session):
    from PySide6.QtGui import QImage

    from capture_app.main import main

    out = tmp_path / "window.png"
    assert main([str(minimal_session), "--screenshot", str(out), "--settings",
                 str(tmp_path / "s.ini"), "--size", "1400x850"]) == 0
    img = QImage(str(out))
    assert (img.width(), img.height()) == (1400, 850)
    panel = tmp_path / "tracking.png"
    assert main([str(minimal_session), "--screenshot", str(panel), "--panel", "tracking",
                 "--settings", str(tmp_path / "s.ini")]) == 0
    assert 0 < QImage(str(panel)).width() < 1000
    assert main([str(tmp_path / "nowhere"), "--screenshot", str(out)]) == 2
    assert main([str(minimal_session), "--screenshot", str(out), "--panel", "bogus",
                 "--settings", str(tmp_path / "s.ini")]) == 2


def test_new_session_builds_a_manifest(qtbot, tmp_path, minimal_session):
    from capture_app.dialogs.new_session import NewSessionDialog

    dialog = NewSessionDialog()
    qtbot.addWidget(dialog)
    folder = tmp_path / "new"
    dialog.folder.setText(str(folder))
    dialog.left.setText(str(minimal_session / "left.avi"))
    dialog.right.setText(str(minimal_session / "right.avi"))
    dialog.audio.setText(str(minimal_session / "audio.wav"))
    dialog.helmet.setText(str(minimal_session / "helmet.json"))
    dialog.starts["right"].setValue(2)
    dialog.prompts.setPlainText("papa tite\nfufo")
    dialog.create()
    assert dialog.created == folder.resolve()
    session = load_session(folder)
    assert session.prompts == ("papa", "tite", "fufo")
    assert session.cameras["right"].start_frame == 2
    assert session.audio.resolve() == (minimal_session / "audio.wav").resolve()
    assert json.loads((folder / "session.json").read_text())["cameras"]["left"]["video"] \
        == "../session/left.avi"
    bad = NewSessionDialog()
    qtbot.addWidget(bad)
    bad.folder.setText(str(tmp_path / "bad"))
    bad.left.setText(str(tmp_path / "missing.avi"))
    bad.right.setText(str(minimal_session / "right.avi"))
    bad.audio.setText(str(minimal_session / "audio.wav"))
    bad.helmet.setText(str(minimal_session / "helmet.json"))
    bad.create()
    assert bad.created is None and "not found" in bad.error.text()


def test_jobs_report_errors_and_cancellation_as_messages(qtbot, tmp_path):
    from analysis.errors import Cancelled, WorkbenchError

    win = make_window(qtbot, tmp_path)

    def bad(progress=None):
        progress(1, 3)
        raise WorkbenchError("helmet point R4 is missing", path="helmet.json")

    def counting(progress=None, n=1000):
        for i in range(n):
            if progress(i, n) is False:
                raise Cancelled("stop")
            time.sleep(0.002)
        return "finished"

    worker = win.ctx.run_job("bad job", bad)
    qtbot.waitUntil(worker.done.is_set, timeout=5000)
    qtbot.waitUntil(lambda: win.messages.messages[-1].level == "error", timeout=5000)
    assert win.messages.messages[-1].text == "bad job: helmet.json: helmet point R4 is missing"
    worker = win.ctx.run_job("long job", counting)
    worker.cancel()
    qtbot.waitUntil(lambda: "cancelled" in win.messages.messages[-1].text, timeout=5000)
    assert win.messages.messages[-1].text == "long job: cancelled"
    results = []
    worker = win.ctx.run_job("good job", counting, n=20, on_result=results.append)
    qtbot.waitUntil(lambda: bool(results), timeout=5000)
    assert results == ["finished"]


def test_unexpected_exception_in_a_slot_is_shown_not_fatal(qtbot, tmp_path, monkeypatch):
    import sys

    from capture_app.main import _install_excepthook

    win = make_window(qtbot, tmp_path)
    monkeypatch.setattr(sys, "excepthook", sys.excepthook)
    _install_excepthook(win)
    try:
        raise KeyError("R16")
    except KeyError:
        sys.excepthook(*sys.exc_info())
    msg = win.messages.messages[-1]
    assert msg.level == "error" and "KeyError" in msg.text and "R16" in msg.text
    assert "Traceback" in msg.details


def test_click_corrections_absent_marker_and_labels_file(qtbot, tmp_path, minimal_session):
    _put_tracks(minimal_session)
    (minimal_session / "labels.json").write_text(json.dumps(
        {"frame": 0, "left": {"P1": [10, 24], "P2": [34, 16]}, "right": {"P1": [11, 25]}}))
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    pane, graphics = win.view.panes["left"], win.view.graphics
    wait_for_layout(qtbot, win)
    # moving one label of labels.json keeps the file's other labels of that view
    drag(graphics, view_to_widget(pane, graphics, 34.0, 16.0), view_to_widget(pane, graphics, 44, 14))
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        frame, pts = store.labels("left")
    assert frame == 0 and set(pts) == {"P1", "P2"} and np.allclose(pts["P2"], (44, 14), atol=1)
    # correct by clicking: P2 placed where it was missing (frame 4)
    set_frame(qtbot, win, 4)
    panel.marker_combo.setCurrentText("P2")
    panel.correct_button.setChecked(True)
    assert (win.ctx.label_tool.action, win.ctx.label_tool.marker) == ("correct", "P2")
    click(graphics, view_to_widget(pane, graphics, 41.0, 13.0))
    # and P1 marked absent in the same frame
    panel.view_combo.setCurrentText("left")
    panel.marker_combo.setCurrentText("P1")
    panel.absent_button.click()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        uv, flags, meta = store.get_tracks("left")
    assert np.allclose(uv[4, 1], (41, 13), atol=1) and flags[4, 1] == TRACK_FLAGS["manual"]
    assert np.isnan(uv[4, 0]).all() and flags[4, 0] == TRACK_FLAGS["manual"] | TRACK_FLAGS["missing"]
    pts, names = pane.layer_points("manual")
    assert [n for n, p in zip(names, pts) if np.isfinite(p).all()] == ["P2"]
    win.undo.undo()
    win.undo.undo()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.corrections("left") == []


def test_flagged_frames_navigation(qtbot, tmp_path, minimal_session):
    _put_tracks(minimal_session)
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    gaps = panel.gaps
    item = next(gaps.topLevelItem(i) for i in range(gaps.topLevelItemCount())
                if gaps.topLevelItem(i).text(0) == "right")
    panel._goto_gap(item)
    assert (win.frames.frame, panel.view_combo.currentText(), panel.marker_combo.currentText()) \
        == (4, "right", "P2")
    panel.goto_flagged(1)
    assert win.frames.frame == 5
    panel.goto_flagged(1)
    assert win.frames.frame == 5 and "no flagged frame of P2" in win.messages.messages[-1].text
    win.frames.set_frame(6)
    panel.goto_flagged(-1)
    assert win.frames.frame == 5


def test_frame_model_clamps_and_emits_only_changes(qtbot):
    from capture_app.models.timeline import FrameModel

    model = FrameModel(n_frames=10, fps=50.0)
    seen = []
    model.frameChanged.connect(seen.append)
    model.set_frame(3)
    model.set_frame(3)
    model.step(100)
    model.step(-100)
    model.set_range(5)
    assert seen == [3, 9, 0] and model.frame == 0 and model.n_frames == 5
    model.set_frame(4)
    model.set_range(3)
    assert model.frame == 2 and model.time_s == pytest.approx(0.04)
    with qtbot.waitSignal(model.playingChanged, timeout=2000) as blocker:
        model.set_playing(True)
    assert blocker.args == [True] and model.frame == 0  # restarts from the beginning
    qtbot.waitUntil(lambda: not model.playing, timeout=2000)
    assert model.frame == 2


def test_region_of_interest_dragged_in_the_view(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    panel.update_preview()
    assert "1 dots" in panel.info.text()
    panel.roi_button.setChecked(True)
    roi = win.view.panes["left"]._roi
    assert roi is not None and tuple(roi.size()) == (64, 48)   # the whole image to start with
    roi.setPos((29.5, -0.5), finish=False)
    roi.setSize((34, 48), finish=True)                          # as a drag of a handle ends
    assert win.ctx.detection.settings.rois == {"left": (30, 0, 34, 48)}
    panel.update_preview()
    assert "0 dots" in panel.info.text()                         # the dot at x = 10 is outside
    assert panel.preview.stage_image.shape == (48, 34)
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.get_document("settings", "tracking")["detection"]["rois"] == {"left": [30, 0, 34, 48]}
    # moved past the image's left edge: slid back inside the 64x48 image, its size kept
    roi = win.view.panes["left"]._roi
    roi.setPos((-10.5, -0.5), finish=True)
    assert win.ctx.detection.settings.rois == {"left": (0, 0, 34, 48)}
    assert tuple(roi.size()) == (34, 48) and tuple(roi.pos()) == (-0.5, -0.5)
    # resized by a handle past the right edge: cut there, the left edge stays
    roi.setSize((80, 48), finish=True)
    assert win.ctx.detection.settings.rois == {"left": (0, 0, 64, 48)}
    # resized by a handle past the left edge: cut there, the right edge stays
    roi.setPos((-20.5, 7.5), finish=False)
    roi.setSize((84, 40), finish=True)
    assert win.ctx.detection.settings.rois == {"left": (0, 8, 64, 40)}
    # a drag that ends where it started is no edit
    n = win.undo.count()
    roi.setPos((-0.5, 7.5), finish=True)
    assert win.undo.count() == n
    # shrunk to a sliver: put back, no edit
    roi.setSize((1, 40), finish=True)
    assert win.undo.count() == n and tuple(roi.size()) == (64, 40)
    assert win.ctx.detection.settings.rois == {"left": (0, 8, 64, 40)}
    panel.roi_clear.click()
    assert win.ctx.detection.settings.rois == {}
    panel.roi_button.setChecked(False)
    assert win.view.panes["left"]._roi is None


def test_screenshot_leaves_the_user_settings_alone(tmp_path, minimal_session, monkeypatch):
    from capture_app.main import main

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    out = tmp_path / "shot.png"
    assert main([str(minimal_session), "--screenshot", str(out), "--panel", "views"]) == 0
    assert out.stat().st_size > 0
    assert not (tmp_path / "config").exists() or not any((tmp_path / "config").rglob("*"))


def test_session_opens_at_a_frame_every_camera_recorded(qtbot, tmp_path, minimal_session):
    # left records session frames 0..4, right 2..6: the first frame both show is 2
    win = make_window(qtbot, tmp_path, minimal_session, frame=None)
    assert win.frames.frame == 2
    for view in ("left", "right"):
        assert win.view.panes[view].image.image is not None
    assert "video 0" in win.view.panes["right"].title.text()
    win.session.close()
    # with labels in one frame of every view, it opens at the labels' frame
    (minimal_session / "labels.json").write_text(json.dumps(
        {"frame": 3, "left": {"P1": [10, 24]}, "right": {"P1": [11, 25]}}))
    assert win.open_session(minimal_session)
    assert win.frames.frame == 3
    wait_drawn(qtbot, win)
    pts, names = win.view.panes["left"].layer_points("labels")
    assert names == ("P1",) and np.allclose(pts, [[10, 24]])


def test_default_layout_gives_the_views_most_room(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    wait_for_layout(qtbot, win)
    traj, right = win.docks["trajectories"], win.docks["tracking"]
    assert traj.isVisible() and right.isVisible()
    assert traj.height() >= 200  # a readable trajectory plot
    assert win.view.width() >= 2 * right.width()  # large views, a narrow panel column
    assert win.view.graphics.height() >= 0.4 * win.height()


def test_markers_are_not_placed_outside_the_picture(qtbot, tmp_path, minimal_session):
    """A click or a drag outside the image, or in a view whose camera did not record the
    frame, saves nothing and says why."""
    uv = _put_tracks(minimal_session)
    win = make_window(qtbot, tmp_path, minimal_session, frame=1)
    panel = win.panels["tracking"]
    pane, graphics = win.view.panes["left"], win.view.graphics
    win.view.fit()
    wait_for_layout(qtbot, win)
    # drag P1 of the left view out past the image's left edge (64x48 pixels)
    drag(graphics, view_to_widget(pane, graphics, *uv[1, 0]), view_to_widget(pane, graphics, -9, 20))
    assert "not moved" in win.messages.messages[-1].text and "outside" in win.messages.messages[-1].text
    pts, names = pane.layer_points("tracks")
    assert np.allclose(pts[list(names).index("P1")], uv[1, 0])  # drawn back where it was
    # place a label outside the image
    panel.marker_combo.setCurrentText("P1")
    panel.label_button.setChecked(True)
    for uv in ((30.0, -6.0), (-6.0, 30.0), (30.0, 54.0)):  # above, left of, below the picture
        n = len(win.messages.messages)
        click(graphics, view_to_widget(pane, graphics, *uv))
        said = [m.text for m in win.messages.messages[n:]]
        assert len(said) == 1 and said[0].startswith("P1 not placed: (") \
            and "outside the left image" in said[0], (uv, said)
    # in the margins the layout leaves around the pictures (no image pane there): the
    # nearest pane's click, outside its picture
    box = pane.box.sceneBoundingRect()
    vp = graphics.viewport().rect()
    margins = [graphics.mapFromScene(box.center().x(), box.bottom() + 2),   # under the left view
               graphics.mapFromScene(box.left() - 2, box.center().y())]     # left of it
    for where in margins:
        assert vp.contains(where) and not box.contains(graphics.mapToScene(where)), where
        n = len(win.messages.messages)
        click(graphics, where)
        said = [m.text for m in win.messages.messages[n:]]
        assert len(said) == 1 and said[0].startswith("P1 not placed") \
            and "outside the left image" in said[0], (where, said)
    assert win.ctx.label_tool.marker == "P1"  # still offered: nothing was placed
    # the right camera starts at session frame 2: nothing of it at frame 1
    right = win.view.panes["right"]
    click(graphics, view_to_widget(right, graphics, 20.0, 20.0))
    assert "did not record" in win.messages.messages[-1].text
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.corrections("left") == [] and store.corrections("right") == []
        assert store.labels("left")[1] == {} and store.labels("right")[1] == {}
    assert win.undo.count() == 0


def test_overlay_switches_follow_the_views(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    assert not win.overlay_actions["dots"].isChecked()
    win.view.set_options(dots=True)  # as the tracking panel's "show detected dots" does
    assert win.overlay_actions["dots"].isChecked()
    win.overlay_actions["dots"].trigger()
    assert not win.view.options.dots


def test_redo_answers_ctrl_shift_z(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    win.panels["tracking"].marker_combo.setCurrentText("P1")
    win.panels["tracking"].label_button.setChecked(True)
    pane, graphics = win.view.panes["left"], win.view.graphics
    wait_for_layout(qtbot, win)
    click(graphics, view_to_widget(pane, graphics, 10.0, 24.0))
    assert win.undo.index() == 1
    QTest.keyClick(win, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert win.undo.index() == 0
    QTest.keyClick(win, Qt.Key.Key_Z,
                   Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier)
    assert win.undo.index() == 1


def test_a_click_labels_the_marker_the_panel_shows(qtbot, tmp_path, minimal_session):
    """Labelling both views in turn: every click places the marker the panel shows
    just before it (and the message names the next one), in whichever view."""
    win = make_window(qtbot, tmp_path, minimal_session, frame=2)
    panel = win.panels["tracking"]
    panel.marker_combo.setCurrentText("P1")
    panel.label_button.setChecked(True)
    left, right, graphics = win.view.panes["left"], win.view.panes["right"], win.view.graphics
    wait_for_layout(qtbot, win)
    placed = []
    for pane, view, u in ((left, "left", 10.0), (right, "right", 12.0), (left, "left", 20.0)):
        shown = panel.marker_combo.currentText()
        assert shown == win.ctx.label_tool.marker
        click(graphics, view_to_widget(pane, graphics, u, 24.0))
        placed.append((view, shown))
        assert win.messages.messages[-1].text.startswith(f"{shown} labelled")
        assert f"next: {win.ctx.label_tool.marker}" in win.messages.messages[-1].text
    assert placed == [("left", "P1"), ("right", "P2"), ("left", "P3")]
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert set(store.labels("left")[1]) == {"P1", "P3"}
        assert set(store.labels("right")[1]) == {"P2"}


def test_labels_start_over_in_another_frame_only_on_a_second_click(qtbot, tmp_path, minimal_session):
    """A view's labels belong to one frame: a click in another frame asks first; the
    second click there replaces them, and undo brings them back."""
    win = make_window(qtbot, tmp_path, minimal_session, frame=0)
    panel = win.panels["tracking"]
    panel.marker_combo.setCurrentText("P1")
    panel.label_button.setChecked(True)
    pane, graphics = win.view.panes["left"], win.view.graphics
    wait_for_layout(qtbot, win)
    click(graphics, view_to_widget(pane, graphics, 10.0, 24.0))
    click(graphics, view_to_widget(pane, graphics, 40.0, 12.0))
    set_frame(qtbot, win, 1)
    wait_for_layout(qtbot, win)
    win.ctx.label_tool.arm("tracking", "P1", win.ctx.label_tool.order)
    click(graphics, view_to_widget(pane, graphics, 12.0, 24.0))
    assert "click again" in win.messages.messages[-1].text
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.labels("left")[0] == 0 and set(store.labels("left")[1]) == {"P1", "P2"}
    click(graphics, view_to_widget(pane, graphics, 12.0, 24.0))
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        frame, pts = store.labels("left")
    assert frame == 1 and set(pts) == {"P1"}
    win.undo.undo()
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.labels("left")[0] == 0 and set(store.labels("left")[1]) == {"P1", "P2"}


def test_undo_and_redo_say_what_they_did_and_a_failed_save_changes_nothing(
        qtbot, tmp_path, minimal_session, monkeypatch):
    uv = _put_tracks(minimal_session)
    win = make_window(qtbot, tmp_path, minimal_session, frame=1)
    pane, graphics = win.view.panes["left"], win.view.graphics
    wait_for_layout(qtbot, win)
    drag(graphics, view_to_widget(pane, graphics, *uv[1, 0]), view_to_widget(pane, graphics, 30, 30))
    assert win.undo.index() == 1 and win.act_undo.isEnabled()
    assert "correct P1 in left frame 1" in win.act_undo.text()
    store = win.session.store

    def disk_full(*args, **kwargs):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(store, "delete_correction", disk_full)
    QTest.keyClick(win, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    last = win.messages.messages[-1].text
    assert "not undone" in last and "disk full (simulated)" in last
    assert "Error calling Python override" not in last
    assert win.undo.index() == 1  # the stack stays where the project is
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as ro:
        assert len(ro.corrections("left")) == 1
    monkeypatch.undo()
    QTest.keyClick(win, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert win.messages.messages[-1].text.startswith("undone: correct P1 in left frame 1")
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as ro:
        assert ro.corrections("left") == []
    QTest.keyClick(win, Qt.Key.Key_Z,
                   Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier)
    assert win.messages.messages[-1].text.startswith("redone: correct P1")


def test_an_offset_change_under_existing_tracks_is_flagged(qtbot, tmp_path, minimal_session):
    """Tracks record the offset they were made with; changing it says they no longer fit."""
    from analysis.capture.session_tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    (minimal_session / "labels.json").write_text(
        '{"frame": 2, "left": {"P1": [16.0, 24.0]}, "right": {"P1": [10.0, 24.0]}}')
    session = load_session(minimal_session)
    with open_store(session) as store:
        track_session(session, store)
        assert store.get_tracks("right")[2]["start_frame"] == 2
    win = make_window(qtbot, tmp_path, minimal_session, frame=4)
    assert "track again" not in win.view.panes["right"].title.text()
    win.timeline.offsets["right"].setValue(4)
    assert any("right tracks were made with start_frame 2 (now 4)" in m.text
               for m in win.messages.messages[-3:])
    wait_drawn(qtbot, win)
    assert "tracks made with start 2: track again" in win.view.panes["right"].title.text()
    assert "track again" not in win.view.panes["left"].title.text()
    assert not any("left tracks" in m.text for m in win.messages.messages)  # left unchanged
    # tracks that do not record their offset (made by an older version): told once
    with open_store(session) as store:
        uv, flags, meta = store.get_tracks("left", corrected=False)
        meta.pop("start_frame")
        store.put_tracks("left", uv, flags, meta)
    win.session.results_changed("tracks")
    for value in (1, 2, 0):
        win.timeline.offsets["left"].setValue(value)
    told = [m.text for m in win.messages.messages if "left tracks do not say" in m.text]
    assert len(told) == 1


def test_starting_labels_over_asks_each_view_once(qtbot, tmp_path, minimal_session):
    """Both views labelled in frame 2, then clicked in turn in frame 3: each view asks
    once, and its second click starts it over there."""
    win = make_window(qtbot, tmp_path, minimal_session, frame=2)
    for view in ("left", "right"):
        win.session.put_labels(view, 2, {"P1": (10.0, 24.0), "P2": (30.0, 24.0)})
    set_frame(qtbot, win, 3)
    win.ctx.label_tool.arm("tracking", "P1", ("P1", "P2", "P3"))
    left, right, graphics = win.view.panes["left"], win.view.panes["right"], win.view.graphics
    wait_for_layout(qtbot, win)
    click(graphics, view_to_widget(left, graphics, 13.0, 24.0))
    click(graphics, view_to_widget(right, graphics, 13.0, 24.0))
    assert sum("click again" in m.text for m in win.messages.messages[-2:]) == 2
    click(graphics, view_to_widget(left, graphics, 13.0, 24.0))
    click(graphics, view_to_widget(right, graphics, 13.0, 24.0))
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert store.labels("left") == (3, {"P1": pytest.approx((13.0, 24.0), abs=1.0)})
        # the tool moved on after left's P1: right's click places the P2 the panel showed
        assert store.labels("right") == (3, {"P2": pytest.approx((13.0, 24.0), abs=1.0)})
