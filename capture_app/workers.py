"""One pattern for every long job: a QRunnable on the global QThreadPool.

The job is a plain function from :mod:`analysis` that takes a
``progress(done, total)`` callback; the callback returns False once the user
asked to cancel, and the analysis function then raises
:class:`analysis.errors.Cancelled`. Signals live on a separate QObject
(superqt ``_qthreading`` style) and are delivered on the GUI thread.
"""

from __future__ import annotations

import sys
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
            try:
                self.busyChanged.emit(False)
            except RuntimeError:  # the window (and this pool) deleted before the job's end
                pass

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


class GuiQueue(QObject):
    """Work that must run on the GUI thread, done a piece at a time between the event
    loop's other work (so that no pass of it holds the window for long).

    A task is a callable, or a generator function: each ``next()`` of its generator is
    one piece (the function returns or the generator ends: done). Pieces run in the order
    their tasks were queued, one pass of the event loop after another, as many in a pass
    as fit in `budget_ms` of wall time (at least one).

    A pass of the event loop handles the events posted since the last one (the repaint of
    what the last pieces changed, the layouts, the results of background jobs) and then
    the timers that are due, this queue's among them: what the pieces change is painted
    in the same pass as the next pieces run. So when the GUI thread has worked more than
    `yield_ms` of CPU time since the queue's last pass (a costly repaint), or since a task
    was queued into the idle queue, the queue lets that pass go by and runs in the next one
    (never twice in a row: other steady work, playback say, does not hold it up for good).

    Parameters
    ----------
    budget_ms : float
        Wall time a pass of the queue may take, in ms, before it lets the event loop run.
    yield_ms : float
        GUI-thread CPU time, in ms, spent since the queue's last pass on other work above
        which the queue waits for the next pass.
    """

    #: Everything queued is done (the queue is empty again).
    drained = Signal()

    def __init__(self, parent: QObject | None = None, budget_ms: float = 4.0,
                 yield_ms: float = 6.0):
        from collections import deque

        from PySide6.QtCore import QTimer

        super().__init__(parent)
        self.budget_ms = float(budget_ms)
        self.yield_ms = float(yield_ms)
        self._last_cpu: float | None = None  # GUI-thread CPU time when the last pass ended
        self._waited = False  # the last pass was let go by (never twice in a row)
        self.passes_let_go = 0
        self._tasks: deque = deque()  # [key, callable or generator]
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(0)
        self._timer.timeout.connect(self._run)

    def later(self, task: Callable[[], Any], key: Any = None) -> None:
        """Queue `task` (see the class); a task queued with the `key` of one still waiting
        replaces it (the newer one is the one that counts, e.g. a redraw)."""
        if key is not None:
            self.cancel(key)
        if not self._tasks:  # idle until now: the work counted from here (the rest of this
            import time      # pass, e.g. the opening's other slots, and what it posts)

            self._last_cpu = time.thread_time()
        self._tasks.append([key, task])
        if not self._timer.isActive():
            self._timer.start()

    def cancel(self, key: Any) -> None:
        """Forget the tasks queued with `key` (a generator started already is closed)."""
        for entry in [e for e in self._tasks if e[0] == key]:
            self._tasks.remove(entry)
            if hasattr(entry[1], "close"):
                entry[1].close()

    def pending(self, key: Any = None) -> bool:
        """Whether any task (of `key`) is still to run."""
        return any(key is None or e[0] == key for e in self._tasks)

    def flush(self) -> None:
        """Run everything queued to its end now (a synchronous caller wants it done)."""
        while self._tasks:
            self._piece()
        self._timer.stop()

    def _piece(self) -> None:
        entry = self._tasks[0]
        task = entry[1]
        try:
            if callable(task) and not hasattr(task, "__next__"):
                got = task()
                if hasattr(got, "__next__"):  # a generator function: its pieces from now on
                    entry[1] = got
                    return
                self._tasks.popleft()
                return
            next(task)
        except StopIteration:
            self._tasks.popleft()
        except Exception:
            if self._tasks and self._tasks[0] is entry:
                self._tasks.popleft()
            sys.excepthook(*sys.exc_info())  # said in the window (its excepthook), not lost

    def _run(self) -> None:
        import time

        if (self._last_cpu is not None and not self._waited
                and 1000 * (time.thread_time() - self._last_cpu) > self.yield_ms):
            self._waited = True  # a costly pass already (a repaint): the pieces in the next
            self.passes_let_go += 1
            self._last_cpu = time.thread_time()
            self._timer.start()
            return
        self._waited = False
        t0 = time.perf_counter()
        while self._tasks:
            self._piece()
            if 1000 * (time.perf_counter() - t0) >= self.budget_ms:
                break
        self._last_cpu = time.thread_time()
        if self._tasks:
            self._timer.start()
        else:
            self.drained.emit()
