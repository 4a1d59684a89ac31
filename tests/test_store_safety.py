"""A damaged or read-only project store: detected on open, refused for writing, repaired."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from analysis.cli import main as cli
from analysis.errors import DamagedStoreError, StoreError
from analysis.session import store as store_module
from analysis.session.store import ProjectStore, repair_store

MARKERS = [f"M{i}" for i in range(20)]


def _filled_store(path):
    rng = np.random.default_rng(1)
    with ProjectStore(path) as store:
        store.put_calibration("left", {"rms_px": 0.25, "frame": 3})
        for view in ("left", "right"):
            store.put_tracks(view, rng.random((1200, 20, 2)), np.zeros((1200, 20), np.uint8),
                             {"markers": MARKERS})
        for k in range(200):
            store.put_correction("left", k, "M1", 1.0, 2.0)
        store.put_segmentation({"words": [[0.0, 1.0, "papa"]], "phones": [[0.0, 1.0, "p"]]})
    return path


def _damage(path, n=8192):
    """Overwrite `n` bytes in the middle of the file, as the issue's damaged file."""
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:
        fh.seek(size // 2)
        fh.write(np.random.default_rng(0).integers(0, 256, n, dtype=np.uint8).tobytes())


def test_damaged_store_is_refused_on_open_and_said_in_one_line(tmp_path):
    path = _filled_store(tmp_path / "project.sqlite")
    _damage(path)
    with pytest.raises(DamagedStoreError, match=r"damaged .*visemes repair"):
        ProjectStore(path)
    with pytest.raises(DamagedStoreError):
        ProjectStore(path, readonly=True)
    look = ProjectStore(path, readonly=True, damaged_ok=True)   # a read-only look
    assert look.damaged and "visemes repair" in look.damaged
    assert look.get_calibration("left")["rms_px"] == 0.25
    with pytest.raises(StoreError, match="read-only"):
        look.check_writable("tracking")
    with pytest.raises(StoreError):
        look.put_document("targets", "current", [])
    look.close()


def test_healthy_store_passes_the_check(tmp_path):
    path = _filled_store(tmp_path / "project.sqlite")
    with ProjectStore(path) as store:
        assert store.damaged is None
        store.check_writable("tracking")


def test_repair_keeps_what_can_be_read_and_moves_the_damaged_file_aside(tmp_path):
    path = _filled_store(tmp_path / "project.sqlite")
    original = path.read_bytes()
    _damage(path)
    damaged = path.read_bytes()
    report = repair_store(path)
    assert report.damaged_copy.read_bytes() == damaged    # nothing deleted
    assert report.damaged_copy.name.startswith("project.sqlite.damaged-")
    assert sum(report.unreadable.values()) > 0
    with ProjectStore(path) as store:                    # passes the check again
        assert store.corrections("left")[0].u == 1.0 and len(store.corrections("left")) == 200
        assert store.get_calibration("left")["rms_px"] == 0.25
        kept = {r.split("/")[0] for r in report.results}
        assert "segmentation" in kept and store.get_segmentation()["words"][0][2] == "papa"
        assert store.history()[-1][1] == "repair"
    assert any("could not read" in line for line in report.lines())
    assert len(original) > 0


def _session_with_store(minimal_session):
    _filled_store(minimal_session / "project.sqlite")
    return minimal_session


def test_info_and_track_on_a_damaged_store_exit_2_in_one_line(minimal_session, capsys):
    folder = _session_with_store(minimal_session)
    _damage(folder / "project.sqlite")
    capsys.readouterr()
    assert cli(["info", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "damaged" in err and "internal error" not in err
    assert "visemes repair" in err
    before = (folder / "project.sqlite").read_bytes()
    assert cli(["track", str(folder), "--quiet"]) == 2     # refuses before computing
    assert "damaged" in capsys.readouterr().err
    assert (folder / "project.sqlite").read_bytes() == before
    assert cli(["repair", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "damaged-" in out and "kept:" in out
    assert cli(["info", str(folder)]) == 0
    assert "calibration" in capsys.readouterr().out


def test_repair_of_a_healthy_store_changes_nothing(minimal_session, capsys):
    folder = _session_with_store(minimal_session)
    before = (folder / "project.sqlite").read_bytes()
    assert cli(["repair", str(folder)]) == 0
    assert "passes" in capsys.readouterr().out
    assert (folder / "project.sqlite").read_bytes() == before
    assert not any("damaged" in p.name for p in folder.iterdir())


def test_reading_needs_no_write_access(minimal_session, capsys, monkeypatch):
    """A folder of another user: read as it is (immutable), writes refused in words.

    Root writes through any mode, so the read-only folder is simulated at the check the
    store makes (os.access); the chmod test below runs it for real as another user."""
    folder = _session_with_store(minimal_session)
    monkeypatch.setattr(store_module, "_writable", lambda path: False)
    capsys.readouterr()
    assert cli(["info", str(folder)]) == 0
    assert "calibration" in capsys.readouterr().out
    with ProjectStore(folder / "project.sqlite", readonly=True) as store:
        assert store.get_calibration("left")["frame"] == 3
    with pytest.raises(StoreError, match="write access"):
        ProjectStore(folder / "project.sqlite")
    assert cli(["track", str(folder), "--quiet"]) == 2
    assert "write access" in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through file modes: the read-only "
                    "folder is simulated in test_reading_needs_no_write_access")
def test_read_only_copy_can_be_looked_at(minimal_session):
    folder = _session_with_store(minimal_session)
    for p in folder.iterdir():
        p.chmod(0o444)
    folder.chmod(0o555)
    try:
        run = subprocess.run([sys.executable, "-m", "analysis", "info", str(folder)],
                             capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert "calibration" in run.stdout
    finally:
        folder.chmod(0o755)


def test_a_read_only_look_at_a_damaged_store_reads_what_can_be_read(tmp_path):
    from analysis.session.store import look_at_damaged

    path = _filled_store(tmp_path / "project.sqlite")
    _damage(path)
    damaged = path.read_bytes()
    look = look_at_damaged(path)
    assert look.damaged and "damaged" in look.damaged
    assert look.get_calibration("left")["rms_px"] == 0.25 and len(look.corrections()) == 200
    with pytest.raises(StoreError, match="read-only"):
        look.put_correction("left", 1, "M1", 0.0, 0.0)
    look.close()
    assert path.read_bytes() == damaged
    assert sorted(p.name for p in tmp_path.iterdir() if "damaged" in p.name) == []
