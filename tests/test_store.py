"""The project store: schema, round trips, corrections, and durability under kill -9."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from analysis.errors import StoreError
from analysis.markers import TRACK_FLAGS
from analysis.session.store import SCHEMA_VERSION, ProjectStore


def test_new_store_has_current_schema(tmp_path):
    with ProjectStore(tmp_path / "p.sqlite") as store:
        assert store.schema_version == SCHEMA_VERSION
        assert store.summary() == {}


def test_documents_and_arrays_round_trip(tmp_path):
    path = tmp_path / "p.sqlite"
    uv = np.random.default_rng(0).normal(size=(7, 3, 2))
    uv[2, 1] = np.nan
    with ProjectStore(path) as store:
        store.put_calibration("left", {"P": np.eye(3, 4).tolist(), "rms": 0.2})
        store.put_tracks("left", uv, np.zeros((7, 3), np.uint8), {"markers": ["P1", "P2", "P3"]})
        store.put_segmentation({"words": [[0.1, 0.5, "papa"]], "phones": [[0.1, 0.2, "p"]]})
    with ProjectStore(path, readonly=True) as store:
        assert store.get_calibration("left")["rms"] == 0.2
        got_uv, flags, meta = store.get_tracks("left")
        np.testing.assert_array_equal(got_uv, uv)
        assert meta["markers"] == ["P1", "P2", "P3"]
        assert store.get_segmentation()["words"] == [[0.1, 0.5, "papa"]]
        assert set(store.summary()) == {"calibration", "tracks/left", "segmentation"}


def test_corrections_are_kept_apart_and_applied(tmp_path):
    with ProjectStore(tmp_path / "p.sqlite") as store:
        uv = np.zeros((4, 2, 2))
        store.put_tracks("left", uv, np.zeros((4, 2), np.uint8), {"markers": ["P1", "P2"]})
        store.put_correction("left", 2, "P2", 10.5, 20.25)
        store.put_correction("left", 3, "P1", float("nan"), float("nan"))
        # re-tracking replaces the automatic result but not the person's edits
        store.put_tracks("left", uv + 1, np.zeros((4, 2), np.uint8), {"markers": ["P1", "P2"]})
        got, flags, _ = store.get_tracks("left")
        assert tuple(got[2, 1]) == (10.5, 20.25)
        assert flags[2, 1] & TRACK_FLAGS["manual"]
        assert np.isnan(got[3, 0]).all() and flags[3, 0] & TRACK_FLAGS["missing"]
        assert got[0, 0, 0] == 1
        raw, _, _ = store.get_tracks("left", corrected=False)
        assert raw[2, 1, 0] == 1
        assert len(store.corrections("left")) == 2


def test_failed_transaction_leaves_nothing(tmp_path):
    with ProjectStore(tmp_path / "p.sqlite") as store:
        store.put_document("targets", "current", [1])
        with pytest.raises(RuntimeError):
            with store.transaction() as cur:
                cur.execute("DELETE FROM documents")
                raise RuntimeError("boom")
        assert store.get_targets() == [1]


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "p.sqlite"
    ProjectStore(path).close()
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    con.close()
    with pytest.raises(StoreError, match="newer"):
        ProjectStore(path)


def test_garbage_file_is_refused(tmp_path):
    path = tmp_path / "project.sqlite"
    path.write_bytes(b"this is not a database" * 100)
    with pytest.raises(StoreError, match=str(path.name)):
        ProjectStore(path)
    assert path.read_bytes().startswith(b"this is not")


WRITER = textwrap.dedent("""
    import sys, numpy as np
    from analysis.session.store import ProjectStore
    store = ProjectStore(sys.argv[1])
    n = 0
    while True:
        n += 1
        big = np.full((400, 1000, 3), n, dtype=np.float64)   # ~9.6 MB a write
        store.put_arrays("trajectories", {"head": big, "n": np.array([n])}, {"n": n})
        print(n, flush=True)
""")


@pytest.mark.parametrize("delay", [0.3, 0.77])
def test_kill_during_write_keeps_last_commit(tmp_path, delay):
    path = tmp_path / "project.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)],
                            stdout=subprocess.PIPE, text=True)
    first = proc.stdout.readline()          # at least one commit happened
    assert first.strip() == "1"
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    committed = [int(x) for x in [first] + proc.stdout.read().split()]
    with ProjectStore(path) as store:
        assert store._conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        arrays, meta = store.get_arrays("trajectories")
    n = int(arrays["n"][0])
    # the stored state is one whole write: its array and metadata agree
    assert meta["n"] == n
    assert arrays["head"].shape == (400, 1000, 3)
    assert (arrays["head"] == n).all()
    # nothing reported as saved is lost (at most one more write landed unreported)
    assert committed[-1] <= n <= committed[-1] + 1


def test_atomic_text_leaves_the_old_file_when_writing_fails(tmp_path):
    from analysis.errors import WorkbenchError
    from analysis.session.files import atomic_text

    path = tmp_path / "targets.csv"
    path.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_text(path) as fh:
            fh.write("half of the new")
            raise RuntimeError("disk gone")
    assert path.read_text() == "old\n" and list(tmp_path.iterdir()) == [path]
    with atomic_text(path) as fh:
        fh.write("new\n")
    assert path.read_text() == "new\n" and list(tmp_path.iterdir()) == [path]
    with pytest.raises(WorkbenchError, match="folder to write x.csv in does not exist"):
        with atomic_text(tmp_path / "nowhere" / "x.csv"):
            pass
