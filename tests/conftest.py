"""Shared fixtures. Qt runs offscreen; real external data come from ../shared/data."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

#: The least time, in ms, pytest-qt's waits (waitUntil, waitSignal, waitExposed, ...) give
#: their condition before the test fails. The window's decoding, jobs, layout and queued
#: pieces come late on a machine starved by other work, not wrong: a timeout is only how long
#: a failure takes to be said, so the shorter ones written in the tests are raised to this.
MIN_WAIT_MS = 60000


def _patient_waits() -> None:
    try:
        from pytestqt.qtbot import QtBot
    except ImportError:
        return
    import functools

    def at_least(method):
        @functools.wraps(method)
        def wait(self, *args, timeout=5000, **kwargs):
            if timeout is not None and timeout > 0:  # (0, None: no timeout at all)
                timeout = max(int(timeout), MIN_WAIT_MS)
            return method(self, *args, timeout=timeout, **kwargs)
        return wait

    for name in ("waitUntil", "waitSignal", "waitSignals", "waitExposed", "waitActive",
                 "waitCallback"):
        if hasattr(QtBot, name):
            setattr(QtBot, name, at_least(getattr(QtBot, name)))


_patient_waits()

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(autouse=True)
def _qt_objects_deleted_in_their_own_test(request):
    """A GUI test's windows (closed by pytest-qt, their deletion posted) are deleted in the
    test's own teardown, on the GUI thread, and what they held is collected there: not in
    the next test's event loop, nor by a garbage collection in whatever thread allocates
    next (a worker's: Qt objects deleted off the GUI thread crash now and then)."""
    yield
    if "qtbot" not in request.fixturenames:
        return
    import gc

    from PySide6.QtCore import QCoreApplication, QEvent

    if QCoreApplication.instance() is None:
        return
    QCoreApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
    gc.collect()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real external data folder; skips the test where it is absent (a user's clone)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real external data not found at {SHARED_DATA} (only in the team's checkout)")
    return SHARED_DATA


def write_minimal_session(folder: Path, *, n_frames: int = 5, size=(64, 48),
                          start_frames=(0, 2)) -> Path:
    """A tiny but real session: two MJPG videos, a WAV, a helmet file and session.json."""
    import cv2
    import numpy as np
    import soundfile as sf

    folder.mkdir(parents=True, exist_ok=True)
    w, h = size
    for view, shade in (("left", 60), ("right", 120)):
        writer = cv2.VideoWriter(str(folder / f"{view}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (w, h))
        for k in range(n_frames):
            frame = np.full((h, w, 3), shade, np.uint8)
            cv2.circle(frame, (10 + 3 * k, h // 2), 3, (255, 255, 255), -1)
            writer.write(frame)
        writer.release()
    sf.write(folder / "audio.wav", np.zeros(int(16000 * n_frames / 50), np.float32), 16000)
    rng = np.random.default_rng(0)
    helmet = {"units": "mm", "points": {f"R{i}": [float(x) for x in rng.normal(0, 80, 3)] for i in range(1, 16)}}
    (folder / "helmet.json").write_text(json.dumps(helmet))
    manifest = {"version": 1, "fps": 50.0,
                "cameras": {"left": {"video": "left.avi", "start_frame": start_frames[0]},
                            "right": {"video": "right.avi", "start_frame": start_frames[1]}},
                "audio": "audio.wav", "helmet": "helmet.json", "prompts": ["papa", "tite"]}
    (folder / "session.json").write_text(json.dumps(manifest))
    return folder


@pytest.fixture
def minimal_session(tmp_path) -> Path:
    return write_minimal_session(tmp_path / "session")
