"""Helpers for the GUI tests: a window with its own settings file, mouse on pyqtgraph views.

What the window does off the GUI thread or in a later pass of its event loop (decoding,
jobs, layout) is waited for on its condition, with timeouts generous enough for a machine
starved by other work (a timeout is only how long a failure takes to be said)."""

from __future__ import annotations

from pathlib import Path

import pytest
from PySide6.QtCore import QPoint, QPointF, QSettings, Qt
from PySide6.QtTest import QTest


def _espeak_ok() -> bool:
    try:
        from analysis.speech.espeak import synthesize
        synthesize("pa", voice="pt-br")
    except Exception:
        return False
    return True


needs_espeak = pytest.mark.skipif(not _espeak_ok(), reason="eSpeak NG (pt-br) not installed")
"""Skip a test where eSpeak NG cannot speak pt-br."""


#: How long a helper waits for a condition, in ms, before the test fails.
WAIT_MS = 60000


def make_window(qtbot, tmp_path: Path, session: Path | None = None, frame: int | None = 0):
    """The window with `session` open at session frame `frame` (None: where it opens)."""
    from capture_app.main_window import MainWindow

    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    window = MainWindow(settings=settings)
    qtbot.addWidget(window)
    window.resize(1400, 900)
    window.show()
    qtbot.waitExposed(window, timeout=WAIT_MS)
    window.activateWindow()
    qtbot.waitUntil(window.isActiveWindow, timeout=WAIT_MS)
    window.view.setFocus()
    if session is not None:
        assert window.open_session(session), window.messages.messages[-1].text
        if frame is not None:
            window.frames.set_frame(frame)
        wait_drawn(qtbot, window)
    return window


def wait_drawn(qtbot, window, timeout: int = WAIT_MS) -> None:
    """Wait until the views show the timeline's frame (a step to a frame not decoded yet
    returns at once; its pictures are drawn when decoded, off the GUI thread)."""
    view = window.view
    qtbot.waitUntil(lambda: view.waiting is None and view.shown_frame == window.frames.frame,
                    timeout=timeout)


def set_frame(qtbot, window, frame: int) -> None:
    """Go to session `frame` and wait until the views show it."""
    window.frames.set_frame(frame)
    wait_drawn(qtbot, window)


def wait_for_layout(qtbot, window, timeout: int = WAIT_MS) -> None:
    """Wait until the views show the timeline's frame (with a session open: a click on a
    picture not shown yet places nothing) and the window's layout has settled: the geometry
    of its docks, of the views' viewport and of every image pane (view range, where the image
    lands on the widget) is the same on two checks in a row, with the event loop run between
    them."""
    view = window.view
    if window.session.is_open:
        wait_drawn(qtbot, window, timeout)

    def geometry():
        panes = tuple((p.box.viewRect().getRect(), view_to_widget(p, view.graphics, 0, 0).toTuple(),
                       view_to_widget(p, view.graphics, 1, 1).toTuple())
                      for p in view.panes.values())
        docks = tuple(d.geometry().getRect() for d in window.docks.values())
        return view.graphics.viewport().size().toTuple(), docks, panes

    wait_settled(qtbot, geometry, timeout=timeout)


def wait_settled(qtbot, state, ready=None, timeout: int = WAIT_MS) -> None:
    """Wait until `state()` is the same on two checks in a row, with the event loop run
    between them (and `ready()` holds, if given): what a layout, a resize or a redraw
    queued for a later pass of the event loop has been done."""
    last = [None]

    def settled() -> bool:
        now = state()
        same = now == last[0]
        last[0] = now
        return same and (ready is None or bool(ready()))

    qtbot.waitUntil(settled, timeout=timeout)


def view_to_widget(pane, graphics, u: float, v: float) -> QPoint:
    """Widget pixel of image point (u, v) of `pane` inside `graphics` (a GraphicsView)."""
    scene = pane.box.mapViewToScene(QPointF(u, v))
    return graphics.mapFromScene(scene)


def drag(graphics, start: QPoint, end: QPoint, steps: int = 5) -> None:
    """Press at `start`, move out past the drag threshold and back to `end`, release."""
    vp = graphics.viewport()
    QTest.mousePress(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    away = start + QPoint(25, 25)
    for a, b in ((start, away), (away, end)):
        for i in range(1, steps + 1):
            QTest.mouseMove(vp, a + (b - a) * (i / steps), 10)
    QTest.mouseRelease(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, end, 10)


def click(graphics, pos: QPoint) -> None:
    QTest.mouseClick(graphics.viewport(), Qt.MouseButton.LeftButton,
                     Qt.KeyboardModifier.NoModifier, pos)
