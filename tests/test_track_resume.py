"""Tracking keeps its work: cancelled, failed or killed runs leave their detections, and the
next run resumes from them; corrections still win; --restart starts over."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from _media_helpers import moving_markers, write_dot_session
from analysis.capture import track_checkpoint
from analysis.capture.session_tracking import track_session
from analysis.capture.tracking import MISSING
from analysis.errors import Cancelled
from analysis.session.manifest import load_session
from analysis.session.store import open_store

N = 120
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def long_session(tmp_path):
    paths = {"left": moving_markers(N, seed=5), "right": moving_markers(N, seed=6)}
    return write_dot_session(tmp_path / "dots", paths, start_frames=(0, 2), label_frame=3), paths


def _full(session_folder, tmp_path):
    """Tracks of an uninterrupted run from scratch, in a copy of the session."""
    import shutil
    copy = tmp_path / "fresh"
    shutil.copytree(session_folder, copy)
    (copy / "project.sqlite").unlink(missing_ok=True)
    s = load_session(copy)
    with open_store(s) as store:
        track_session(s, store, resume=False)
        return {v: store.get_tracks(v, corrected=False)[0] for v in s.views}


def test_cancelled_run_is_resumed_and_gives_the_same_tracks(long_session, tmp_path):
    folder, paths = long_session
    session = load_session(folder)
    with open_store(session) as store:
        with pytest.raises(Cancelled):
            track_session(session, store, progress=lambda d, t: d < 120, checkpoint_every=32)
        kept = {v: track_checkpoint.saved_frames(store, v) for v in session.views}
        assert sum(kept.values()) >= 120 and all(k % 16 == 0 and k > 0 for k in kept.values())
        uv, flags, meta = store.get_tracks("left")
        assert meta["partial"] and meta["frames_done"] == kept["left"]
        k = kept["left"]
        assert np.linalg.norm(uv[:k] - paths["left"][:k], axis=2).max() < 0.2
        assert np.all(flags[k:] == MISSING)

        seen = []
        track_session(session, store, progress=lambda d, t: seen.append(d))
        # the resumed run's first report already counts the frames kept
        assert seen[0] >= min(kept.values()) and seen[-1] == 2 * N - 2
        got = {v: store.get_tracks(v, corrected=False) for v in session.views}
        assert not got["left"][2].get("partial")
        assert all(track_checkpoint.saved_frames(store, v) == 0 for v in session.views)
        assert any("resumed after the" in m for _, _, m in store.history())
    full = _full(folder, tmp_path)
    for v in session.views:
        np.testing.assert_array_equal(got[v][0], full[v])


def test_corrections_win_over_a_resumed_run(long_session):
    folder, paths = long_session
    session = load_session(folder)
    with open_store(session) as store:
        with pytest.raises(Cancelled):
            track_session(session, store, progress=lambda d, t: d < 60, checkpoint_every=16)
        fix = tuple(float(x) for x in np.round(paths["left"][90, 2] + (0.7, -0.4), 1))
        store.put_correction("left", 90, "R3", *fix)
        track_session(session, store)
        uv, flags, _ = store.get_tracks("left")
        assert tuple(uv[90, 2]) == fix
        raw = store.get_tracks("left", corrected=False)[0]
        assert np.linalg.norm(raw[89:92, 2] - paths["left"][89:92, 2], axis=1).max() < 0.2


def test_complete_tracks_are_not_replaced_by_a_cancelled_rerun(long_session):
    folder, _ = long_session
    session = load_session(folder)
    with open_store(session) as store:
        track_session(session, store)
        before = store.get_tracks("left", corrected=False)[0]
        with pytest.raises(Cancelled):
            track_session(session, store, progress=lambda d, t: d < 40, resume=False,
                          checkpoint_every=16)
        after, _, meta = store.get_tracks("left", corrected=False)
        assert not meta.get("partial")
        np.testing.assert_array_equal(after, before)
        assert track_checkpoint.saved_frames(store, "left") > 0


CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from analysis.capture.session_tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    session = load_session(sys.argv[1])

    def progress(done, total):
        print(done, flush=True)
        if done >= 96:           # checkpoints of 16 frames are saved by now: wait to be killed
            print("ready", flush=True)
            sys.stdin.readline()
        return True

    with open_store(session) as store:
        track_session(session, store, progress=progress, checkpoint_every=16)
    print("finished", flush=True)
""")


def test_killed_run_keeps_its_detections_and_is_resumed(long_session, tmp_path):
    folder, _ = long_session
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(tests=str(ROOT / "tests")),
                             str(folder)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)
    lines = []
    for line in proc.stdout:
        lines.append(line.strip())
        if lines[-1] in ("ready", "finished"):
            break
    assert lines[-1] == "ready"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    session = load_session(folder)
    with open_store(session) as store:
        assert store._conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        kept = {v: track_checkpoint.saved_frames(store, v) for v in session.views}
        assert sum(kept.values()) >= 64
        seen = []
        track_session(session, store, progress=lambda d, t: seen.append(d))
        assert seen[0] >= min(kept.values())
        got = {v: store.get_tracks(v, corrected=False)[0] for v in session.views}
    full = _full(folder, tmp_path)
    for v in session.views:
        np.testing.assert_array_equal(got[v], full[v])


def test_cli_restart_starts_over(long_session, capsys):
    from analysis.cli import main

    folder, _ = long_session
    session = load_session(folder)
    with open_store(session) as store:
        with pytest.raises(Cancelled):
            track_session(session, store, progress=lambda d, t: d < 60, checkpoint_every=16)
    assert main(["track", str(folder), "--quiet", "--restart"]) == 0
    with open_store(session) as store:
        assert not any("resumed after the" in m for _, _, m in store.history())
