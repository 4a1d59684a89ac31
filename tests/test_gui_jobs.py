"""A job that fails at once leaves no panel busy (issue 15): every panel connects before start."""

from __future__ import annotations

import pytest

from capture_app import backend


class _AtOncePool:
    """A thread pool that runs a job to its end inside start(): the worst case of a job
    that fails before the panel's code after start() runs."""

    def start(self, worker):
        worker.run()

    def waitForDone(self, timeout_ms=0):
        return True


def _fail(*args, **kwargs):
    raise ValueError("fails at once")


@pytest.mark.parametrize("panel, method, job", [
    ("calibration", "calibrate", "calibrate"),
    ("calibration", "reconstruct", "reconstruct"),
    ("trajectories", "find_targets", "find_targets"),
    ("tracking", "start_tracking", "track"),
])
def test_a_job_failing_at_once_leaves_the_panel_ready(qtbot, tmp_path, minimal_session,
                                                      monkeypatch, panel, method, job):
    from tests._gui_helpers import make_window

    win = make_window(qtbot, tmp_path, minimal_session, frame=None)
    monkeypatch.setattr(backend, job, _fail)
    win.ctx.workers._pool = _AtOncePool()
    if panel == "trajectories":
        monkeypatch.setattr(win.ctx.session, "trajectories_out_of_date", lambda: False)
    p = win.panels[panel]
    getattr(p, method)()
    qtbot.waitUntil(lambda: p.worker is None, timeout=2000)
    assert not win.ctx.workers.active
    assert any("fails at once" in m.text for m in win.messages.messages)


def test_gui_queue_runs_tasks_a_piece_at_a_time_in_order(qtbot):
    """GuiQueue: tasks in order, a generator's pieces in passes of the event loop of their
    own (the budget 0: one piece a pass), a newer task of a key replacing the waiting one,
    flush() running the rest at once."""
    from PySide6.QtCore import QTimer

    from capture_app.workers import GuiQueue

    queue = GuiQueue(budget_ms=0.0)
    done, beats = [], []
    timer = QTimer()
    timer.timeout.connect(lambda: beats.append(len(done)))
    timer.start(0)

    def pieces(name, n):
        for i in range(n):
            done.append(f"{name}{i}")
            yield

    queue.later(lambda: pieces("a", 3))
    queue.later(lambda: done.append("b"), key="b")
    queue.later(lambda: done.append("b2"), key="b")  # replaces "b", still waiting
    queue.later(lambda: pieces("c", 2))
    assert done == []  # nothing on the caller's pass
    with qtbot.waitSignal(queue.drained, timeout=5000):
        pass
    timer.stop()
    assert done == ["a0", "a1", "a2", "b2", "c0", "c1"]
    assert len(set(b for b in beats if 0 < b < len(done))) >= 3  # the loop ran between pieces
    queue.later(lambda: pieces("d", 2))
    queue.flush()
    assert done[-2:] == ["d0", "d1"] and not queue.pending()
