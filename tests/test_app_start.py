"""visemes-app started where it cannot show a window (issue 15)."""

from __future__ import annotations

import os
import subprocess
import sys

from capture_app.main import no_display


def test_no_display_is_said_in_one_line_pointing_to_screenshot(minimal_session):
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    run = subprocess.run([sys.executable, "-m", "capture_app.main", str(minimal_session)],
                         env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--screenshot" in lines[0]


def test_which_environments_have_a_display():
    assert no_display({}, "linux") is not None
    assert no_display({"DISPLAY": ":0"}, "linux") is None
    assert no_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux") is None
    assert no_display({"QT_QPA_PLATFORM": "offscreen"}, "linux") is None
    assert no_display({"QT_QPA_PLATFORM": "xcb"}, "linux") is not None
    assert no_display({"QT_QPA_PLATFORM": "wayland", "DISPLAY": ":0"}, "linux") is not None
    assert no_display({}, "darwin") is None and no_display({}, "win32") is None
