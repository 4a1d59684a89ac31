"""The command line under a new user's hands: bad arguments, files and folders (issue 15)."""

from __future__ import annotations

import json
import os
import stat

import pytest

from analysis.cli import main as cli


def test_track_checks_its_arguments_before_the_progress_bar(minimal_session, capsys):
    assert cli(["track", str(minimal_session), "--roi", "left:1,2,3"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "visemes track: error: --roi must be VIEW:X,Y,W,H, got 'left:1,2,3'"


def test_track_writes_no_progress_bar_into_a_log(minimal_session, capsys, monkeypatch):
    import analysis.capture.session_tracking as st

    calls = []

    def fake_track(session, store, *, progress, **kw):
        for k in range(500):
            calls.append(progress(k, 500))
        return {}

    monkeypatch.setattr(st, "track_session", fake_track)
    assert cli(["track", str(minimal_session)]) == 0
    assert len(calls) == 500 and all(calls)
    err = capsys.readouterr().err
    assert "tracking" not in err and "\r" not in err and len(err.splitlines()) <= 1


def test_export_to_an_existing_file_is_bad_input(minimal_session, tmp_path, capsys):
    target = tmp_path / "targets.csv"
    target.write_text("keep me\n")
    assert cli(["export", str(minimal_session), str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a file, not a folder" in err
    assert "internal error" not in err and target.read_text() == "keep me\n"


def test_simulate_into_an_existing_folder_says_force(tmp_path, capsys):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "notes.txt").write_text("x")
    assert cli(["simulate", str(out), "--corpus", "papa"]) == 2
    assert "--force" in capsys.readouterr().err


def test_written_files_get_the_mode_of_a_plain_write(tmp_path):
    from analysis.session import files

    old = os.umask(0o022)
    try:
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
        with files.atomic_text(tmp_path / "a.csv") as fh:
            fh.write("x")
        with files.atomic_binary(tmp_path / "b.c3d") as fh:
            fh.write(b"x")
    finally:
        os.umask(old)
    want = stat.S_IMODE(plain.stat().st_mode)
    assert want == 0o644
    assert stat.S_IMODE((tmp_path / "a.csv").stat().st_mode) == want
    assert stat.S_IMODE((tmp_path / "b.c3d").stat().st_mode) == want


def test_simulate_without_semaphores_names_what_failed_and_goes_on(monkeypatch, capsys):
    from analysis.simulate import speech

    def no_semaphores(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(speech, "ProcessPoolExecutor", no_semaphores)
    got = speech.synthesize_fresh([("papa", "pt-br", 175, 50)])
    assert len(got) == 1 and got[0].phones
    err = capsys.readouterr().err
    assert "multiprocessing cannot make its semaphores" in err and "Permission denied" in err


def test_nested_key_typo_lists_the_known_keys(minimal_session):
    from analysis.errors import ManifestError
    from analysis.session.manifest import load_session

    data = json.loads((minimal_session / "session.json").read_text())
    data["cameras"]["right"]["startframe"] = 2
    (minimal_session / "session.json").write_text(json.dumps(data))
    with pytest.raises(ManifestError, match=r"'cameras\.right\.startframe' \(known keys: "
                                            r"start_frame, video\)"):
        load_session(minimal_session)


def test_moved_video_opens_without_that_view_and_can_be_relocated(minimal_session, capsys):
    from analysis.session.manifest import MissingVideoError, load_session, write_session

    moved = minimal_session / "elsewhere"
    moved.mkdir()
    (minimal_session / "right.avi").rename(moved / "right.avi")
    with pytest.raises(MissingVideoError, match="video of camera 'right' not found") as exc:
        load_session(minimal_session)
    assert exc.value.view == "right"
    session = load_session(minimal_session, missing_video_ok=True)
    assert session.views == ("left",) and "right" in session.missing_cameras
    write_session(session)        # the missing camera is written back, not dropped
    assert json.loads((minimal_session / "session.json").read_text())["cameras"]["right"] == \
        {"video": "right.avi", "start_frame": 2}
    assert cli(["info", str(minimal_session)]) == 0
    out = capsys.readouterr().out
    assert "camera   left" in out and "right: video not found: right.avi" in out
    assert cli(["relocate", str(minimal_session), "right", str(moved / "right.avi")]) == 0
    capsys.readouterr()
    again = load_session(minimal_session)
    assert again.views == ("left", "right") and again.start_frames["right"] == 2
    assert json.loads((minimal_session / "session.json").read_text())["cameras"]["right"][
        "video"] == "elsewhere/right.avi"


def test_info_on_a_truncated_video_shows_what_it_can(minimal_session, capsys):
    from analysis.session.store import ProjectStore

    with ProjectStore(minimal_session / "project.sqlite") as store:
        store.put_calibration("left", {"rms_px": 0.31, "frame": 2})
    video = minimal_session / "right.avi"
    video.write_bytes(video.read_bytes()[:300])
    assert cli(["info", str(minimal_session)]) == 0
    out = capsys.readouterr().out
    assert "right.avi cannot be read" in out
    assert "left RMS 0.31 px" in out and "camera   left" in out
