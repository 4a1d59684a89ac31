"""Opening a session holds the window in short passes of the event loop (issue 15): the
GUI queue lets a pass go by after a costly one, panels hidden behind a tab are filled when
they are shown, the timeline keeps the offset boxes of the cameras it showed."""

from __future__ import annotations

import time

import pytest

from _gui_helpers import make_window
from capture_app.widgets.shown import shown

pytest.importorskip("pytestqt")


def test_the_gui_queue_lets_a_pass_go_by_after_costly_other_work(qtbot):
    """A pass of the event loop that has already done more than ``yield_ms`` of GUI-thread
    work since the queue's last pass (a repaint of what its pieces changed), or since a task
    was queued into the idle queue, runs no piece;
    the next one does (never two passes let go in a row)."""
    import gc

    from capture_app.workers import GuiQueue

    queue = GuiQueue(budget_ms=0.0, yield_ms=5.0)
    done = []

    def pieces():
        for i in range(3):
            done.append(i)
            yield

    collecting = gc.isenabled()
    gc.disable()  # (a collection between two passes run by hand would be their other work)
    try:
        _passes_by_hand(queue, pieces, done)
    finally:
        if collecting:
            gc.enable()


def _passes_by_hand(queue, pieces, done) -> None:
    queue.later(pieces)
    queue._timer.stop()  # the passes are run by hand here
    queue._last_cpu = time.thread_time() - 0.020  # queued, then 20 ms of the same pass's work
    queue._run()
    assert done == [] and queue.passes_let_go == 1  # let go
    queue._run()  # the task starts
    queue._run()
    assert done == [0] and queue.passes_let_go == 1
    queue._last_cpu = time.thread_time() - 0.020  # 20 ms of other work since its last pass
    queue._run()
    assert done == [0] and queue.passes_let_go == 2  # let go
    queue._last_cpu = time.thread_time() - 0.020
    queue._run()
    assert done == [0, 1] and queue.passes_let_go == 2  # not twice in a row
    queue._run()
    assert done == [0, 1, 2]


def test_a_hidden_checklist_is_read_when_shown(qtbot, tmp_path, minimal_session, monkeypatch):
    """The workflow checklist behind another tab is not read when a session opens (its read
    and its layout took 20-35 ms of the opening); shown, it is; asked, it answers."""
    from capture_app import backend

    reads = []
    real = backend.workflow_state
    monkeypatch.setattr(backend, "workflow_state", lambda s: reads.append(1) or real(s))
    win = make_window(qtbot, tmp_path, minimal_session)
    flow = win.panels["workflow"]
    assert not shown(flow) and reads == []
    assert flow.buttons["track"].isEnabled()  # (enabled at once all the same)
    win.docks["workflow"].raise_()
    qtbot.waitUntil(lambda: shown(flow) and reads == [1], timeout=3000)
    assert flow.state("session") == "done" and reads == [1]
    win.docks["tracking"].raise_()
    qtbot.waitUntil(lambda: not shown(flow), timeout=3000)
    win.session.results_changed("labels")
    assert reads == [1]  # hidden: left for later
    assert flow.states["label"][0] in ("done", "to do") and reads == [1, 1]  # asked: read


def test_a_hidden_calibration_panel_is_filled_when_shown(qtbot, tmp_path, minimal_session):
    win = make_window(qtbot, tmp_path, minimal_session)
    cal = win.panels["calibration"]
    assert not shown(cal) and cal.table.rowCount() == 0
    win.docks["calibration"].raise_()
    qtbot.waitUntil(lambda: cal.table.rowCount() == 16, timeout=3000)  # R1..R15 and RMS
    assert cal.points_info.text().startswith("reference points placed - left: 0/15")


def test_the_timeline_keeps_the_offset_boxes_of_the_cameras_it_showed(qtbot, tmp_path,
                                                                      minimal_session):
    import json

    win = make_window(qtbot, tmp_path, minimal_session)
    boxes = dict(win.timeline.offsets)
    assert [b.value() for b in boxes.values()] == [0, 2]
    manifest = json.loads((minimal_session / "session.json").read_text())
    manifest["cameras"]["right"]["start_frame"] = 1
    (minimal_session / "session.json").write_text(json.dumps(manifest))
    win.session.close()
    assert not win.timeline.offset_box.isVisibleTo(win.timeline)
    assert win.open_session(minimal_session)
    assert win.timeline.offsets == boxes  # the same boxes, the new offsets
    assert [b.value() for b in boxes.values()] == [0, 1]
    assert win.timeline.offset_box.isVisibleTo(win.timeline)
    manifest["cameras"] = {"left": manifest["cameras"]["left"]}
    (minimal_session / "session.json").write_text(json.dumps(manifest))
    assert win.open_session(minimal_session)
    assert list(win.timeline.offsets) == ["left"] and win.timeline.offsets["left"] is not \
        boxes["left"]


def test_a_screenshot_waits_for_the_live_preview(qtbot, tmp_path, minimal_session):
    """``visemes-app --screenshot`` waits until the panels are filled: the detection preview
    too (it is computed once the opening's pieces are done, off the GUI thread)."""
    from PySide6.QtWidgets import QApplication

    from capture_app.main import _wait_opened

    win = make_window(qtbot, tmp_path)
    panel = win.panels["tracking"]
    assert win.open_session(minimal_session, background=True)
    assert _wait_opened(QApplication.instance(), win)
    assert not panel.drawing_pending
    assert panel.info.text().startswith("left frame 2:"), panel.info.text()


def test_closing_the_window_waits_for_the_preview_thread(qtbot, tmp_path, minimal_session,
                                                         monkeypatch):
    """The detection preview is computed in a thread of the tracking panel, which emits its
    result to the panel: closing the window waits for it (a panel deleted while a thread
    emits to it crashes now and then)."""
    import threading

    from capture_app import backend

    started, finished = threading.Event(), threading.Event()
    stages = backend.threshold_stages

    def slow(*args, **kwargs):
        started.set()
        time.sleep(0.5)  # a long detection
        try:
            return stages(*args, **kwargs)
        finally:
            finished.set()

    monkeypatch.setattr(backend, "threshold_stages", slow)
    win = make_window(qtbot, tmp_path, minimal_session)
    win.panels["tracking"].schedule_preview()
    qtbot.waitUntil(started.is_set, timeout=5000)
    win.close()
    assert finished.is_set()
