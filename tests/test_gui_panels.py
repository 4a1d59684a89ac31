"""The tracking and calibration panels on a tiny session with tracks written in its project:
undoable reference points and regions of interest, markers a view never sees, the gaps list,
the progress bar, the detected-dots switch."""

from __future__ import annotations

import numpy as np
import pytest

from _gui_helpers import click, make_window, set_frame, view_to_widget, wait_for_layout
from analysis.markers import DEFAULT_MARKERS, REFERENCE_POINTS, TRACK_FLAGS
from analysis.session.store import ProjectStore
from conftest import write_minimal_session

pytestmark = pytest.mark.gui

#: what each view's tracks never place (P2b and R1 are out of the left camera's sight)
UNSEEN = {"left": ("P2b", "R1"), "right": ()}


def _tracks(n_frames: int, view: str):
    """Tracks of every marker in every frame except the ones `view` never sees, and a gap."""
    markers = list(DEFAULT_MARKERS)
    uv = np.empty((n_frames, len(markers), 2))
    for j in range(len(markers)):
        uv[:, j] = (4.0 + 2.5 * j, 10.0 + j % 5)
    flags = np.zeros(uv.shape[:2], np.uint8)
    for name in UNSEEN[view]:
        uv[:, markers.index(name)] = np.nan
        flags[:, markers.index(name)] = TRACK_FLAGS["missing"]
    uv[1:3, markers.index("P3")] = np.nan  # a real gap of frames 1-2
    flags[1:3, markers.index("P3")] = TRACK_FLAGS["missing"]
    return uv, flags, {"markers": markers}


def _add_tracks(win) -> None:
    for view in ("left", "right"):
        win.session.store.put_tracks(view, *_tracks(win.frames.n_frames, view))
    win.session.results_changed("tracks")


@pytest.fixture
def win(qtbot, tmp_path, minimal_session):
    window = make_window(qtbot, tmp_path, minimal_session, frame=2)
    wait_for_layout(qtbot, window)  # (clicked where the pictures are)
    return window


def _items(combo) -> list[str]:
    return [combo.itemText(i) for i in range(combo.count())]


def test_labelling_skips_markers_the_view_never_sees(qtbot, win):
    tracking, graphics = win.panels["tracking"], win.view.graphics
    left = win.view.panes["left"]
    # before tracking every marker is offered and labelled in turn
    assert _items(tracking.marker_combo) == list(DEFAULT_MARKERS)
    tracking.marker_combo.setCurrentText("P4")
    tracking.label_button.setChecked(True)
    click(graphics, view_to_widget(left, graphics, 20, 20))
    assert win.session.store.labels("left") == (2, {"P4": pytest.approx((20, 20), abs=1.0)})
    assert win.ctx.label_tool.marker == "P2b"

    _add_tracks(win)
    assert tracking.unseen_info.text() == "never tracked in left: P2b, R1 (not visible to that camera, or not labelled)"
    # still offered (an untracked marker may only lack its label), after the others
    assert _items(tracking.marker_combo)[-2:] == ["P2b", "R1"]
    tracking.marker_combo.setCurrentText("P4")
    assert win.ctx.label_tool.marker == "P4" and tracking.label_button.isChecked()
    click(graphics, view_to_widget(left, graphics, 30, 25))
    assert win.session.store.labels("left")[1]["P4"] == pytest.approx((30, 25), abs=1.0)
    assert win.ctx.label_tool.marker == "R2"  # neither P2b nor R1: left never sees them
    assert tracking.marker_combo.currentText() == "R2"
    # the right view sees P2b: labelling there goes on to it, and the panel shows that view
    right = win.view.panes["right"]
    tracking.marker_combo.setCurrentText("P4")
    click(graphics, view_to_widget(right, graphics, 30, 25))
    assert win.session.store.labels("right")[1]["P4"] == pytest.approx((30, 25), abs=1.0)
    assert win.ctx.label_tool.marker == "P2b"
    assert tracking.view_combo.currentText() == "right"
    assert tracking.marker_combo.currentText() == "P2b"
    # a marker chosen by hand is placed even where the tracks never had it
    tracking.view_combo.setCurrentText("left")
    tracking.marker_combo.setCurrentText("R1")
    tracking.correct_button.setChecked(True)
    assert win.ctx.label_tool.action == "correct" and win.ctx.label_tool.marker == "R1"
    click(graphics, view_to_widget(left, graphics, 12, 30))
    (c,) = [c for c in win.session.store.corrections("left") if c.marker == "R1"]
    assert (c.u, c.v) == pytest.approx((12, 30), abs=1.0)


def test_gaps_list_leaves_out_markers_a_view_never_sees(qtbot, win):
    tracking = win.panels["tracking"]
    _add_tracks(win)
    rows = [[tracking.gaps.topLevelItem(i).text(c) for c in range(4)]
            for i in range(tracking.gaps.topLevelItemCount())]
    left_rows = [r for r in rows if r[0] == "left"]
    assert left_rows == [["left", "P3", "1-2", "missing"]]
    assert not any(r[1] in UNSEEN["left"] for r in left_rows)
    assert tracking.gaps_info.text().startswith(f"{len(rows)} runs")
    assert tracking.unseen_info.text() == "never tracked in left: P2b, R1 (not visible to that camera, or not labelled)"
    assert not tracking.unseen_info.isHidden()
    # about 8 rows fit in the list
    tracking.gaps.addTopLevelItems([type(tracking.gaps.topLevelItem(0))(["x"] * 4)
                                    for _ in range(10)])
    row = tracking.gaps.visualItemRect(tracking.gaps.topLevelItem(0)).height()
    assert tracking.gaps.minimumHeight() >= 8 * row + tracking.gaps.header().height()
    # closing the session empties the list and the note
    win.session.close()
    assert tracking.gaps.topLevelItemCount() == 0 and tracking.unseen_info.isHidden()
    assert win.ctx.label_tool.unseen == {}


def test_tracked_reference_points_are_one_undoable_edit(qtbot, win):
    calibration = win.panels["calibration"]
    store = win.session.store
    store.put_labels("left", 4, {"P1": (5.0, 6.0), "R3": (7.0, 8.0)})
    win.session.results_changed("labels")
    _add_tracks(win)
    before = {view: store.labels(view) for view in ("left", "right")}
    count = win.undo.count()
    calibration.frame_spin.setValue(2)
    calibration.auto_button.click()
    assert win.undo.count() == count + 1
    assert "reference points of frame 2 from the tracks (left: 14, right: 15)" in \
        win.messages.messages[-1].text
    frame, left = store.labels("left")
    assert frame == 2 and set(left) == set(REFERENCE_POINTS) - {"R1"}
    assert store.labels("right")[0] == 2 and len(store.labels("right")[1]) == 15
    win.undo.undo()
    assert {view: store.labels(view) for view in ("left", "right")} == before
    assert win.session.labels().frame["left"] == 4  # the views see the restored labels too
    win.undo.redo()
    assert store.labels("left") == (frame, left)


def test_calibration_warnings_written_like_the_table(qtbot, win):
    calibration = win.panels["calibration"]
    residuals = {name: 0.01 for name in REFERENCE_POINTS}
    residuals["R4"] = 0.07
    for view in ("left", "right"):
        win.session.store.put_calibration(view, {
            "frame": 2, "method": "dlt", "rms_px": 0.03, "heldout_rms_px": 0.04,
            "residuals": residuals, "heldout_residuals": residuals})
    win.session.results_changed("calibration")
    calibration.threshold.setValue(0.05)
    row = list(REFERENCE_POINTS).index("R4")
    assert calibration.table.item(row, 0).text() == "0.07"
    text = calibration.summary.text()
    assert "Residual above 0.05 px: left R4 0.07, right R4 0.07" in text
    assert "0.1" not in text


def test_progress_bar_resets_with_another_session(qtbot, win, tmp_path):
    tracking = win.panels["tracking"]
    tracking._progress(7, 7)  # what the tracking job reports as it ends
    assert tracking.progress.text() == "7 / 7 frames"
    other = write_minimal_session(tmp_path / "other", n_frames=4)
    assert win.open_session(other)
    assert tracking.progress.value() < tracking.progress.minimum() and \
        tracking.progress.text() == ""
    tracking._progress(3, 4)
    win.session.close()
    assert tracking.progress.text() == ""


def test_region_of_interest_reported_and_undoable(qtbot, win):
    tracking = win.panels["tracking"]
    tracking.roi_button.setChecked(True)
    count = win.undo.count()
    win.view.roiChanged.emit("left", (4, 3, 30, 20))
    assert win.messages.messages[-1].text == "left: region of interest 30x20 at (4, 3)"
    assert win.ctx.detection.settings.rois == {"left": (4, 3, 30, 20)}
    assert win.undo.count() == count + 1
    from analysis.capture.session_tracking import load_tracking_settings
    with ProjectStore(win.session.session.folder / "project.sqlite", readonly=True) as store:
        assert load_tracking_settings(store).detection.rois == {"left": (4, 3, 30, 20)}
    win.view.roiChanged.emit("left", (4, 3, 30, 20))  # the same rectangle: no edit
    assert win.undo.count() == count + 1
    win.undo.undo()
    assert win.ctx.detection.settings.rois == {}
    assert tracking.roi_info.text() == "whole images"
    win.undo.redo()
    assert win.ctx.detection.settings.rois == {"left": (4, 3, 30, 20)}
    tracking.roi_clear.click()
    assert win.ctx.detection.settings.rois == {} and win.undo.count() == count + 2


def test_detected_dots_checkbox_follows_the_view_menu(qtbot, win):
    tracking, action = win.panels["tracking"], win.overlay_actions["dots"]
    assert tracking.show_dots.isChecked() == action.isChecked() == win.view.options.dots
    action.trigger()
    assert win.view.options.dots and tracking.show_dots.isChecked()
    action.trigger()
    assert not win.view.options.dots and not tracking.show_dots.isChecked()
    tracking.show_dots.setChecked(True)
    assert win.view.options.dots and action.isChecked()


def _unrecorded_flagged(win) -> None:
    """Tracks flagged missing wherever a camera did not record (left: 5-6, right: 0-1),
    besides the P3 gap of frames 1-2 (what a tracker stores)."""
    for view in ("left", "right"):
        uv, flags, meta = _tracks(win.frames.n_frames, view)
        lo, hi = win.session.media.frame_range(view)
        for rows in (slice(0, lo), slice(hi, None)):
            uv[rows] = np.nan
            flags[rows] = TRACK_FLAGS["missing"]
        win.session.store.put_tracks(view, uv, flags, meta)
    win.session.results_changed("tracks")


def test_gaps_and_flagged_navigation_skip_frames_a_camera_did_not_record(qtbot, win):
    tracking = win.panels["tracking"]
    assert win.session.media.frame_range("left") == (0, 5)
    assert win.session.media.frame_range("right") == (2, 7)
    _unrecorded_flagged(win)
    rows = [[tracking.gaps.topLevelItem(i).text(c) for c in range(4)]
            for i in range(tracking.gaps.topLevelItemCount())]
    # only the P3 gap, cut to the frames each camera recorded
    assert rows == [["left", "P3", "1-2", "missing"], ["right", "P3", "2", "missing"]]
    assert tracking.gaps_info.text().startswith("2 runs")
    tracking.view_combo.setCurrentText("right")
    tracking.marker_combo.setCurrentText("P1")
    win.frames.set_frame(6)
    tracking.goto_flagged(-1)
    assert win.frames.frame == 6
    assert "no flagged frame of P1 in right before frame 6" in win.messages.messages[-1].text
    tracking.marker_combo.setCurrentText("P3")
    tracking.goto_flagged(-1)
    assert win.frames.frame == 2
    tracking.goto_flagged(-1)  # frame 1 is flagged but the right camera did not record it
    assert win.frames.frame == 2
    tracking.view_combo.setCurrentText("left")
    tracking.marker_combo.setCurrentText("P1")
    win.frames.set_frame(3)
    tracking.goto_flagged(1)  # left frames 5-6 are flagged but not recorded
    assert win.frames.frame == 3


def test_absent_refused_where_unrecorded_and_acts_on_the_view_clicked(qtbot, win):
    tracking, graphics = win.panels["tracking"], win.view.graphics
    _add_tracks(win)
    store = win.session.store
    win.frames.set_frame(1)
    tracking.view_combo.setCurrentText("right")
    tracking.marker_combo.setCurrentText("P1")
    assert tracking.absent_button.text() == "P1 absent in right"
    count = win.undo.count()
    tracking.absent_button.click()
    assert win.undo.count() == count and store.corrections("right") == []
    msg = win.messages.messages[-1]
    assert msg.level == "warning"
    assert msg.text == "P1 not marked absent: the right camera did not record session frame 1"
    # correct mode: a click in the left view makes the panel (and "absent") act on left
    set_frame(qtbot, win, 3)  # (a click before its picture is shown places nothing)
    tracking.marker_combo.setCurrentText("P4")
    tracking.correct_button.setChecked(True)
    left = win.view.panes["left"]
    click(graphics, view_to_widget(left, graphics, 20, 22))
    assert tracking.view_combo.currentText() == "left"
    assert tracking.marker_combo.currentText() == "P4" == win.ctx.label_tool.marker
    assert tracking.absent_button.text() == "P4 absent in left"
    j = list(DEFAULT_MARKERS).index("P4")
    assert win.session.tracks("left").uv[3, j] == pytest.approx((20, 22), abs=1.0)
    tracking.absent_button.click()
    assert win.undo.count() == count + 2
    assert np.isnan(win.session.tracks("left").uv[3, j]).all()
    assert np.isfinite(win.session.tracks("right").uv[3, j]).all()
    assert win.messages.messages[-1].text == "P4 marked absent in left frame 3 (saved)"
    # a click refused where the camera did not record leaves the panel on its view
    set_frame(qtbot, win, 0)  # (refused for the camera, not for a picture not shown yet)
    click(graphics, view_to_widget(win.view.panes["right"], graphics, 20, 22))
    assert "did not record" in win.messages.messages[-1].text
    assert tracking.view_combo.currentText() == "left"
    assert store.corrections("right") == []


def test_opening_or_closing_a_session_disarms_clicking(qtbot, win, tmp_path):
    tracking, calibration = win.panels["tracking"], win.panels["calibration"]
    tool, graphics = win.ctx.label_tool, win.view.graphics
    tracking.label_button.setChecked(True)
    assert tool.owner == "tracking" and tool.marker == "P1"
    other = write_minimal_session(tmp_path / "other", n_frames=4)
    assert win.open_session(other)
    assert tool.owner is None and tool.marker is None and tool.view is None
    assert not tracking.label_button.isChecked() and not tracking.correct_button.isChecked()
    set_frame(qtbot, win, 2)  # (nothing placed because the tool is disarmed)
    click(graphics, view_to_widget(win.view.panes["left"], graphics, 20, 20))
    assert win.session.store.labels("left") is None or not win.session.store.labels("left")[1]
    assert win.undo.count() == 0
    tracking.correct_button.setChecked(True)
    assert tool.action == "correct" and tool.owner == "tracking"
    win.session.close()
    assert tool.owner is None and not tracking.correct_button.isChecked()
    assert win.open_session(other)
    calibration.click_button.setChecked(True)
    assert tool.owner == "calibration" and tool.marker == "R1"
    win.session.close()
    assert tool.owner is None and not calibration.click_button.isChecked()
    assert not calibration.click_button.isEnabled()
    assert win.open_session(other)
    assert tool.owner is None and calibration.click_button.isEnabled()
