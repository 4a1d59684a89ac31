"""Python's cyclic garbage collector kept on the GUI thread while a window is shown.

CPython collects reference cycles in whichever thread crosses its allocation threshold.
With the decoding, preview and job threads of the window running Python, a cycle that holds
Qt objects (a worker's signals, the plot items a redraw let go, a closed panel's timers)
would then be deleted off the GUI thread, under the GUI thread's feet: Qt does not allow
it, and it crashes now and then. While a window is shown, automatic collection is off and
the GUI thread collects on a timer instead, as Python would have: the young generations
when their thresholds are passed, the whole heap only when the objects that reached the
oldest generation since its last collection are a quarter of those it kept then (CPython's
own rule: a full collection walks every object, about 90 ms with a session open).
"""

from __future__ import annotations

import gc
import threading

from PySide6.QtCore import QObject, QTimer

INTERVAL_MS = 250
"""How often the GUI thread looks whether a collection is due."""

_holders: set[int] = set()
_enabled_before = True
_lock = threading.Lock()


def _drop(key: int) -> None:
    with _lock:
        if key not in _holders:
            return
        _holders.discard(key)
        if not _holders and _enabled_before:
            gc.enable()


class GuiThreadCollector(QObject):
    """Collects cycles on the GUI thread for `parent` (a window) while it is held.

    :meth:`hold` (when the window is shown) turns Python's automatic collection off for
    the process, :meth:`release` (when it closes) turns it back on once no window holds
    it; between them a timer of the window collects.

    Parameters
    ----------
    busy : callable, optional
        ``busy()`` True while a full collection should wait (playback, an opening): the
        young generations are collected meanwhile.
    """

    def __init__(self, parent: QObject, busy=None):
        super().__init__(parent)
        self._busy = busy
        self._timer = QTimer(self)
        self._timer.setInterval(INTERVAL_MS)
        self._timer.timeout.connect(self.collect_due)
        self._long_lived: int | None = None  # objects the last full collection kept
        key = id(self)
        # a window deleted without being closed: automatic collection back (no collection
        # here, in whatever thread the deletion runs)
        self.destroyed.connect(lambda *_: _drop(key))

    @property
    def held(self) -> bool:
        return id(self) in _holders

    def hold(self) -> None:
        """Collect on this thread (the GUI thread) from now on, not in any other."""
        global _enabled_before
        with _lock:
            if id(self) in _holders:
                return
            if not _holders:
                _enabled_before = gc.isenabled()
                gc.disable()
            _holders.add(id(self))
        self._timer.start()

    def release(self) -> None:
        """Stop collecting here; the last window to release turns automatic collection
        back on."""
        self._timer.stop()
        _drop(id(self))

    def collect_due(self) -> int:
        """Collect the generations whose thresholds are passed (as Python would have);
        returns the oldest generation collected (-1: none)."""
        t0, t1, t2 = gc.get_threshold()
        c0, c1, c2 = gc.get_count()
        if c0 <= t0:
            return -1
        if c1 + 1 <= t1:
            gc.collect(0)
            return 0
        if c2 + 1 > t2 and self._full_due():
            self.collect_full()
            return 2
        gc.collect(1)
        return 1

    def _full_due(self) -> bool:
        if self._busy is not None and self._busy():
            return False
        old = len(gc.get_objects(generation=2))
        if self._long_lived is None:
            self._long_lived = old  # (what there was when the window started collecting)
            return False
        return old - self._long_lived > self._long_lived / 4

    def collect_full(self) -> None:
        """A full collection now."""
        gc.collect()
        self._long_lived = len(gc.get_objects(generation=2))
