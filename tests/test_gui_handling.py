"""The window under a technician's hands (issue 15): deliberate offset changes, relabelling,
label order, tracked shares, the empty window, layout and wording."""

from __future__ import annotations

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
