"""What every panel shares: the models, the undo stack, the worker pool."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from PySide6.QtCore import Qt
from PySide6.QtGui import QUndoStack

from capture_app.models.messages import MessageLog
from capture_app.models.session import SessionModel
from capture_app.models.timeline import FrameModel
from capture_app.workers import GuiQueue, Worker, WorkerPool


@dataclass
class AppContext:
    """The shared state of one main window."""

    session: SessionModel
    frames: FrameModel
    messages: MessageLog
    undo: QUndoStack
    workers: WorkerPool
    detection: Any = None          # SettingsModel of DetectionSettings
    tracking: Any = None           # SettingsModel of TrackingSettings (linking part)
    view: Any = None               # capture_app.widgets.stereo_view.StereoView
    label_tool: Any = None         # capture_app.models.labeling.LabelTool
    gui: GuiQueue | None = None    # GUI-thread work done a piece at a time (opening a session)

    def later(self, task: Callable[[], Any], key: Any = None) -> None:
        """Run `task` on the GUI thread in a later pass of the event loop, a piece at a time
        (:class:`capture_app.workers.GuiQueue`); at once when there is no queue."""
        if self.gui is None:
            got = task()
            for _ in got if hasattr(got, "__next__") else ():
                pass
            return
        self.gui.later(task, key)

    def run_job(self, name: str, fn: Callable[..., Any], *args: Any,
                on_result: Callable[[Any], None] | None = None, with_progress: bool = True,
                on_finished: Callable[[], None] | None = None,
                on_progress: Callable[[int, int], None] | None = None,
                **kwargs: Any) -> Worker:
        """Run an analysis call off the GUI thread; its outcome arrives as a message.

        `on_result`, `on_progress` and `on_finished` (called once, however the job
        ends) are connected before the job starts: a job that fails at once cannot
        finish before its panel hears of it. Panels pass them here rather than
        connecting to the returned worker's signals.
        """
        worker = Worker(fn, *args, with_progress=with_progress, **kwargs)
        worker.name = name

        def returned(result):
            try:
                if on_result is not None:
                    on_result(result)
            except Exception as exc:  # a failing display must not take the window down
                self.messages.exception(exc, name)
            else:
                self.messages.info(f"{name}: done")

        worker.signals.returned.connect(returned)
        worker.signals.errored.connect(lambda exc: self.messages.exception(exc, name))
        worker.signals.cancelled.connect(lambda: self.messages.warning(f"{name}: cancelled"))
        if on_progress is not None:
            worker.signals.progress.connect(on_progress)
        if on_finished is not None:     # queued: after the caller has kept the worker
            worker.signals.finished.connect(on_finished, Qt.ConnectionType.QueuedConnection)
        self.workers.start(worker)
        self.messages.info(f"{name}: started")
        return worker
