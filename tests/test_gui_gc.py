"""Reference cycles holding Qt objects are collected on the GUI thread while a window is open
(CPython collects in whichever thread allocates past its threshold: a decoding or job thread
would otherwise delete Qt objects off the GUI thread, which crashes now and then)."""

from __future__ import annotations

import gc
import threading

import pytest
from PySide6.QtCore import QObject

pytest.importorskip("pytestqt")


class _Cycle:
    """A reference cycle holding a QObject; notes the thread that finalised it."""

    def __init__(self, seen: list):
        self.me = self
        self.obj = QObject()
        self.seen = seen

    def __del__(self):
        self.seen.append(threading.get_ident())


def _churn(keep: list) -> None:
    """Allocate containers well past generation 0's threshold: Python would collect in the
    thread that does this."""
    for _ in range(20 * gc.get_threshold()[0]):
        keep.append([None])


def test_a_window_keeps_collection_on_the_gui_thread(qtbot, tmp_path):
    from capture_app import gui_gc
    from _gui_helpers import make_window

    assert not gui_gc._holders and gc.isenabled()  # (every window of the tests before closed)
    window = make_window(qtbot, tmp_path)
    assert window.collector.held and not gc.isenabled()
    seen: list[int] = []
    _Cycle(seen)
    keep: list = []
    worker = threading.Thread(target=_churn, args=(keep,))
    worker.start()
    worker.join()
    assert seen == []  # not collected by the thread that allocated
    qtbot.waitUntil(lambda: bool(seen), timeout=10 * gui_gc.INTERVAL_MS + 5000)
    assert seen == [threading.get_ident()]  # collected by the GUI thread's timer
    del keep
    window.close()
    assert not window.collector.held and gc.isenabled()  # the last window gave it back


def test_collection_is_held_until_the_last_window_closes(qtbot, tmp_path):
    from _gui_helpers import make_window

    for name in "ab":
        (tmp_path / name).mkdir()
    first = make_window(qtbot, tmp_path / "a")
    second = make_window(qtbot, tmp_path / "b")
    first.close()
    assert not gc.isenabled()
    second.close()
    assert gc.isenabled()
    second.show()  # shown again: held again
    assert not gc.isenabled()
    second.close()
    assert gc.isenabled()
