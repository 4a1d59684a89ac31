"""One pattern for every long job: a QRunnable on the global QThreadPool.

The job is a plain function from :mod:`analysis` that takes a
``progress(done, total)`` callback; the callback returns False once the user
asked to cancel, and the analysis function then raises
:class:`analysis.errors.Cancelled`. Signals live on a separate QObject
(superqt ``_qthreading`` style) and are delivered on the GUI thread.
"""

from __future__ import annotations

import threading
import traceback
from typing import Any, Callable

from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal

from analysis.errors import Cancelled


class WorkerSignals(QObject):
    """Signals of a :class:`Worker`, emitted from its thread, received on the GUI thread."""

    started = Signal()
    progress = Signal(int, int)
    returned = Signal(object)
    errored = Signal(object)
    cancelled = Signal()
    finished = Signal()


class Worker(QRunnable):
    """Run ``fn(*args, progress=callback, **kwargs)`` off the GUI thread.

    Parameters
    ----------
    fn : callable
        The job. Receives the keyword argument ``progress`` unless
        `with_progress` is False.
    with_progress : bool
        Pass the progress callback to `fn`.
    """

    def __init__(self, fn: Callable[..., Any], *args: Any, with_progress: bool = True, **kwargs: Any):
        super().__init__()
        self.fn = fn
        self.args = args
        self.kwargs = kwargs
        self.with_progress = with_progress
        self.signals = WorkerSignals()
        self._cancel = threading.Event()
        self.done = threading.Event()
        self.setAutoDelete(False)

    def cancel(self) -> None:
        """Ask the job to stop at its next progress report."""
        self._cancel.set()

    @property
    def is_cancelled(self) -> bool:
        return self._cancel.is_set()

    def _progress(self, done: int, total: int) -> bool:
        self.signals.progress.emit(int(done), int(total))
        return not self._cancel.is_set()

    def run(self) -> None:
        self.signals.started.emit()
        try:
            kwargs = dict(self.kwargs)
            if self.with_progress:
                kwargs["progress"] = self._progress
            result = self.fn(*self.args, **kwargs)
        except Cancelled:
            self.signals.cancelled.emit()
        except Exception as exc:  # every failure reaches the window as a message
            exc.gui_traceback = traceback.format_exc()
            self.signals.errored.emit(exc)
        else:
            if self._cancel.is_set() and self.with_progress:
                self.signals.cancelled.emit()
            else:
                self.signals.returned.emit(result)
        finally:
            self.done.set()
            self.signals.finished.emit()


class WorkerPool(QObject):
    """Starts workers and keeps them alive until they finish."""

    busyChanged = Signal(bool)

    def __init__(self, parent: QObject | None = None, pool: QThreadPool | None = None):
        super().__init__(parent)
        self._pool = pool or QThreadPool.globalInstance()
        self._active: set[Worker] = set()

    def start(self, worker: Worker) -> Worker:
        """Start `worker` on the pool and keep it alive until it finishes."""
        was_busy = bool(self._active)
        self._active.add(worker)
        worker.signals.finished.connect(lambda w=worker: self._finished(w))
        self._pool.start(worker)
        if not was_busy:
            self.busyChanged.emit(True)
        return worker

    def _finished(self, worker: Worker) -> None:
        self._active.discard(worker)
        if not self._active:
            self.busyChanged.emit(False)

    @property
    def active(self) -> tuple[Worker, ...]:
        return tuple(self._active)

    def cancel_all(self) -> None:
        """Ask every running worker to stop."""
        for w in self._active:
            w.cancel()

    def wait(self, timeout_ms: int = 30000) -> bool:
        """Cancel nothing; block until every worker is done (used on close)."""
        return self._pool.waitForDone(timeout_ms)
