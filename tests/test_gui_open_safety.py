"""Opening a damaged project or a session whose video moved, in the window (issue 15)."""

from __future__ import annotations

import json

from tests.test_store_safety import _damage, _filled_store


def test_a_damaged_project_gives_a_message_and_a_read_only_look(qtbot, tmp_path,
                                                                minimal_session, capfd,
                                                                monkeypatch):
    from tests._gui_helpers import make_window, set_frame

    _filled_store(minimal_session / "project.sqlite")
    _damage(minimal_session / "project.sqlite")
    before = (minimal_session / "project.sqlite").read_bytes()
    win = make_window(qtbot, tmp_path)
    capfd.readouterr()
    assert not win.open_session(minimal_session)          # offscreen: no question, refused
    assert "damaged" in win.messages.messages[-1].text
    assert not win.session.is_open
    monkeypatch.setattr(win, "ask_damaged", lambda exc: True)
    assert win.open_session(minimal_session)
    assert win.session.readonly and win.session.calibration("left")["rms_px"] == 0.25
    assert "read-only" in win.messages.messages[-1].text
    set_frame(qtbot, win, 3)                                # the views drawn
    win.panels["tracking"].start_tracking()                 # refused before any work
    qtbot.waitUntil(lambda: win.panels["tracking"].worker is None, timeout=5000)
    assert any("read-only" in m.text and "tracking" in m.text for m in win.messages.messages)
    win.session.close()
    assert (minimal_session / "project.sqlite").read_bytes() == before
    err = capfd.readouterr().err
    assert "Traceback" not in err and "KeyError" not in err


def test_a_moved_video_can_be_located_or_left_out(qtbot, tmp_path, minimal_session,
                                                  monkeypatch):
    from tests._gui_helpers import make_window

    moved = tmp_path / "moved"
    moved.mkdir()
    (minimal_session / "right.avi").rename(moved / "right.avi")
    win = make_window(qtbot, tmp_path)
    assert not win.open_session(minimal_session)
    assert "video of camera 'right' not found" in win.messages.messages[-1].text
    monkeypatch.setattr(win, "ask_missing_video", lambda exc: "without")
    assert win.open_session(minimal_session)
    assert win.session.views == ("left",)
    assert "camera 'right' is not shown" in win.messages.messages[-1].text
    monkeypatch.setattr(win, "ask_missing_video", lambda exc: str(moved / "right.avi"))
    assert win.open_session(minimal_session)
    assert win.session.views == ("left", "right")
    data = json.loads((minimal_session / "session.json").read_text())
    assert data["cameras"]["right"]["video"] == "../moved/right.avi"
