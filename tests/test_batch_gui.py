"""One writer per session between the window and ``visemes batch``: the window holds the
session's lock while it shows a session open for writing, and opens one a batch run is
writing read-only, saying so."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.batch.lock import lock_holder
from analysis.batch.tasks import SessionJob, run_session
from analysis.errors import WorkbenchError

from _batch_helpers import holder as hold_lock
from _gui_helpers import make_window

pytest.importorskip("pytestqt")


def _job(folder: Path) -> SessionJob:
    return SessionJob(folder.name, str(folder), "x", ("segment",))


def test_a_session_a_batch_run_is_writing_opens_read_only_and_says_so(qtbot, tmp_path,
                                                                       minimal_session):
    holder = hold_lock(minimal_session)
    try:
        window = make_window(qtbot, tmp_path, minimal_session)
        assert window.session.readonly
        said = [m.text for m in window.messages.messages if m.level == "warning"]
        assert any(t.startswith("opened read-only: a batch run is writing this session "
                                f"(pid {holder.pid} on ") for t in said), said
        with pytest.raises(WorkbenchError):  # nothing is written
            window.session.store.put_document("notes", "x", {"a": 1})
        window.session.close()
        assert lock_holder(minimal_session).startswith(f"pid {holder.pid} ")  # still theirs
    finally:
        holder.stdin.close()
        holder.wait()
    assert window.open_session(minimal_session)  # the batch has ended: open for writing
    assert not window.session.readonly and window.session.busy is None


def test_a_batch_run_skips_a_session_open_in_the_window_until_it_is_closed(qtbot, tmp_path,
                                                                          minimal_session):
    window = make_window(qtbot, tmp_path, minimal_session)
    assert not window.session.readonly
    busy = run_session(_job(minimal_session))
    assert busy["status"] == "busy" and busy["ran"] == []
    assert busy["error"].endswith(", the window): skipped")
    # the window opening the session it shows again shares its own lock: not busy
    assert window.open_session(minimal_session)
    assert not window.session.readonly
    assert run_session(_job(minimal_session))["status"] == "busy"
    window.session.close()
    freed = run_session(_job(minimal_session))
    assert freed["status"] != "busy", freed  # (segmenting a silent recording may fail)


def test_the_window_opening_in_the_background_takes_the_lock_too(qtbot, tmp_path,
                                                                 minimal_session):
    window = make_window(qtbot, tmp_path)
    with qtbot.waitSignal(window.openFinished, timeout=20000) as got:
        assert window.open_session(minimal_session, background=True)
    assert got.args == [True]
    assert run_session(_job(minimal_session))["status"] == "busy"
    window.close()  # closing the window closes the session and lets the lock go
    assert run_session(_job(minimal_session))["status"] != "busy"
