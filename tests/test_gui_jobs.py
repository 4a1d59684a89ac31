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
