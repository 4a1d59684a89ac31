"""A killed window loses nothing it showed as saved (the edit is in the project first)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from analysis.session.store import ProjectStore

pytestmark = pytest.mark.gui

SCRIPT = textwrap.dedent("""
    import sys, time
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication
    from capture_app.main_window import MainWindow
    app = QApplication([])
    win = MainWindow(settings=QSettings(sys.argv[2], QSettings.Format.IniFormat))
    win.show()
    assert win.open_session(sys.argv[1])
    win.frames.set_frame(2)
    deadline = time.monotonic() + 600  # its pictures are decoded off the GUI thread
    while (win.view.waiting is not None or win.view.shown_frame != 2) \
            and time.monotonic() < deadline:
        app.processEvents()
        time.sleep(0.005)
    win.view.pointMoved.emit("left", "tracks", "P1", 21.5, 30.25)   # as a drag ends
    win.ctx.label_tool.arm("tracking", "P2")
    win.view.clicked.emit("right", 40.0, 12.0)                        # as a click
    print(win.messages.messages[-2].text, flush=True)
    print(win.messages.messages[-1].text, flush=True)
    while True:
        app.processEvents()
        time.sleep(0.01)
""")


def test_kill_after_edits_keeps_them(tmp_path, minimal_session):
    import numpy as np

    with ProjectStore(minimal_session / "project.sqlite") as store:
        uv = np.full((7, 2, 2), 10.0)
        store.put_tracks("left", uv, np.zeros((7, 2), np.uint8), {"markers": ["P1", "P2"]})
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(minimal_session),
                             str(tmp_path / "s.ini")], stdout=subprocess.PIPE, text=True, env=env)
    try:
        first = proc.stdout.readline()
        second = proc.stdout.readline()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert "(saved)" in first and "(saved)" in second, (first, second)
    with ProjectStore(minimal_session / "project.sqlite") as store:
        (corr,) = store.corrections("left")
        assert (corr.frame, corr.marker, corr.u, corr.v) == (2, "P1", 21.5, 30.25)
        assert store.labels("right") == (2, {"P2": (40.0, 12.0)})
