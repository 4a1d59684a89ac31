"""Session pipeline: calibrate from labels/tracks, reconstruct, export, and the two commands."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from _calibration_helpers import (FIDS, REFS, helmet_points, make_cameras, make_motion,
                                  observe)
from analysis.capture.reconstruct import export_reconstruction, reconstruct_session
from analysis.capture.session_calibration import calibrate_session
from analysis.cli import main
from analysis.session.manifest import load_session
from analysis.session.store import open_store
from conftest import write_minimal_session

N_FRAMES = 30
LABEL_FRAME = 2
DIST = np.array([-0.2, 0.1, 0.0, 0.0, 0.0])


def _make(tmp_path, *, labels=True, sigma=0.2, head_motion=True, n_label_points=15):
    folder = write_minimal_session(tmp_path / "session")
    H = helmet_points()
    (folder / "helmet.json").write_text(json.dumps(
        {"units": "mm", "points": {n: p.tolist() for n, p in zip(REFS, H)}}))
    cams = make_cameras(dist=DIST)
    motion = make_motion(N_FRAMES, seed=5, head_motion=head_motion)
    rng = np.random.default_rng(5)
    ref = observe(cams, motion.world(H), sigma, rng)                   # (V, F, 15, 2)
    fid = observe(cams, motion.world(motion.fiducials), sigma, rng)    # (V, F, 5, 2)
    if labels:
        doc = {"frame": LABEL_FRAME}
        for v, c in enumerate(cams):
            doc[c.name] = {n: ref[v, LABEL_FRAME, i].tolist()
                           for i, n in enumerate(REFS[:n_label_points])}
        (folder / "labels.json").write_text(json.dumps(doc))
    session = load_session(folder)
    names = list(FIDS + REFS)
    with open_store(session) as store:
        for v, c in enumerate(cams):
            uv = np.concatenate([fid[v], ref[v]], axis=1)
            uv[7, 3] = np.nan      # P4 lost in one frame of one view
            store.put_tracks(c.name, uv, np.zeros(uv.shape[:2], np.uint8), {"markers": names})
    return session, motion


def test_calibrate_and_reconstruct_a_session(tmp_path):
    session, motion = _make(tmp_path)
    with open_store(session) as store:
        calls = []
        result = calibrate_session(session, store, progress=lambda d, t: calls.append((d, t)))
        assert result.observations.source == "labels+tracks"
        assert result.observations.frame == LABEL_FRAME
        assert calls[-1] == (2, 2)
        for view in ("left", "right"):
            stored = store.get_calibration(view)
            assert stored["frame"] == LABEL_FRAME
            assert set(stored["residuals"]) == set(REFS)
            assert stored["rms_px"] < 0.3
        rec = reconstruct_session(session, store)
        arrays, meta = store.get_arrays("trajectories")
    assert meta["markers"][:5] == list(FIDS) and meta["fps"] == 50.0
    assert arrays["head"].shape == (N_FRAMES, 20, 3)
    assert arrays["head_R"].shape == (N_FRAMES, 3, 3)
    assert np.isnan(rec.head[7, 3]).all() and np.isfinite(rec.head[7, 2]).all()
    err = rec.head[:, :4] - motion.fiducials[:, :4]
    rms = np.sqrt(np.nanmean(np.sum(err**2, axis=-1)))
    assert rms < 0.5
    # the helmet points themselves land on the helmet model in the head frame
    np.testing.assert_allclose(rec.head[:, 5:], np.broadcast_to(helmet_points(), (N_FRAMES, 15, 3)),
                               atol=1.0)
    assert np.nanmedian(rec.residual_px) < 0.4


def test_export_writes_calibration_json_and_trajectories_csv(tmp_path):
    session, motion = _make(tmp_path)
    with open_store(session) as store:
        calibrate_session(session, store)
        reconstruct_session(session, store)
        paths = export_reconstruction(session, store, tmp_path / "out")
    assert [p.name for p in paths] == ["calibration.json", "trajectories.csv"]
    doc = json.loads(paths[0].read_text())
    assert set(doc["cameras"]) == {"left", "right"}
    assert np.array(doc["cameras"]["left"]["P"]).shape == (3, 4)
    with open(paths[1], newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "time_s", "marker", "x", "y", "z", "residual_mm",
                       "quality"]
    assert len(rows) - 1 == N_FRAMES * 20 - 1     # one P4 missing
    p1 = [r for r in rows[1:] if r[2] == "P1" and r[0] == "10"][0]
    assert float(p1[1]) == pytest.approx(10 / 50.0)
    np.testing.assert_allclose([float(x) for x in p1[3:6]], motion.fiducials[10, 0], atol=1.0)


def test_tracks_are_used_when_there_are_no_labels(tmp_path):
    session, _ = _make(tmp_path, labels=False)
    with open_store(session) as store:
        result = calibrate_session(session, store, frame=12)
    assert result.observations.source == "tracks" and result.observations.frame == 12


def test_bundle_reports_held_out_improvement(tmp_path, capsys):
    session, _ = _make(tmp_path, sigma=0.3)
    assert main(["calibrate", str(session.folder), "--bundle"]) == 0
    out = capsys.readouterr().out
    assert "bundle adjustment over" in out and "held-out frames" in out
    with open_store(session) as store:
        b = store.get_calibration("left")["bundle"]
    for view in ("left", "right"):
        assert b["heldout_bundle_px"][view] < b["heldout_single_px"][view]


def test_commands_print_tables_and_refuse_degenerate_labels(tmp_path, capsys):
    session, _ = _make(tmp_path)
    folder = str(session.folder)
    assert main(["calibrate", folder, "--export-dlt", str(tmp_path / "rig.csv")]) == 0
    out = capsys.readouterr().out
    assert "R15" in out and "held-out" in out and "RMS" in out
    assert (tmp_path / "rig.csv").read_text().startswith("# left,right")
    assert main(["reconstruct", folder, "--csv", str(tmp_path / "t.csv")]) == 0
    out = capsys.readouterr().out
    assert "P1" in out and (tmp_path / "t.csv").is_file()
    # import the exported coefficients back: residuals against the labels are printed
    assert main(["calibrate", folder, "--import-dlt", str(tmp_path / "rig.csv")]) == 0
    out = capsys.readouterr().out
    assert "imported" in out and "R1" in out
    with open_store(session) as store:
        assert store.get_calibration("left")["method"] == "imported-dlt"

    bad, _ = _make(tmp_path / "bad", n_label_points=5)
    assert main(["calibrate", str(bad.folder)]) == 2
    err = capsys.readouterr().err
    assert "camera 'left'" in err and "at least 6 reference points" in err
    assert str(bad.labels_path) in err and len(err.strip().splitlines()) == 1


def test_labels_clicked_on_one_line_are_refused_naming_labels_json(tmp_path, capsys):
    session, _ = _make(tmp_path)
    doc = json.loads(session.labels_path.read_text())
    doc["right"] = {n: [100.0 + 10 * i, 50.0 + 5 * i] for i, n in enumerate(REFS)}
    session.labels_path.write_text(json.dumps(doc))
    assert main(["calibrate", str(session.folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(session.labels_path) in err and "camera 'right'" in err and "on one line" in err


def test_output_into_a_missing_folder_is_refused_before_any_work(tmp_path, capsys):
    session, _ = _make(tmp_path)
    folder = str(session.folder)
    missing = tmp_path / "no" / "such"
    assert main(["calibrate", folder, "--export-dlt", str(missing / "rig.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(missing) in err and "does not exist" in err
    with open_store(session) as store:
        assert store.get_calibration("left") is None           # refused before calibrating
    assert main(["calibrate", folder]) == 0
    assert main(["reconstruct", folder, "--csv", str(missing / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(missing) in err and "does not exist" in err
    assert not missing.exists()


def test_reconstruct_before_calibrate_is_a_clear_error(tmp_path, capsys):
    session, _ = _make(tmp_path)
    assert main(["reconstruct", str(session.folder)]) == 2
    assert "not calibrated: run `visemes calibrate` first" in capsys.readouterr().err


def test_labels_in_different_frames_are_refused(tmp_path):
    session, _ = _make(tmp_path)
    with open_store(session) as store:
        store.put_labels("right", 5, {n: (100.0 + i, 200.0) for i, n in enumerate(REFS)})
        with pytest.raises(ValueError, match="labelled in different frames"):
            calibrate_session(session, store)


def test_labels_are_sharpened_by_agreeing_tracks_only(tmp_path):
    session, _ = _make(tmp_path)
    labels = json.loads(session.labels_path.read_text())
    with open_store(session) as store:
        uv, flags, meta = store.get_tracks("left")
        j = meta["markers"].index("R3")
        k = meta["markers"].index("R4")
        uv[LABEL_FRAME, j] += [0.8, -0.5]     # the tracked centroid: sub-pixel off the click
        uv[LABEL_FRAME, k] += [9.0, 0.0]      # a tracked dot far from its label: not trusted
        store.put_tracks("left", uv, flags, meta)
        ref = calibrate_session(session, store).observations
    got = ref.points["left"]
    np.testing.assert_allclose(got[2], uv[LABEL_FRAME, j])
    np.testing.assert_allclose(got[3], labels["left"]["R4"])


def test_a_tracked_centroid_the_other_points_do_not_confirm_keeps_its_label(tmp_path):
    """Tuning scene 109: R5's tracked centroid 3.9 px off (within the 4 px a label is
    sharpened by), its label 0.4 px off; the calibration took the track and refused R5."""
    session, _ = _make(tmp_path)
    labels = json.loads(session.labels_path.read_text())
    with open_store(session) as store:
        uv, flags, meta = store.get_tracks("left")
        j = meta["markers"].index("R5")
        uv[LABEL_FRAME, j] += [3.0, 2.4]      # pulled 3.8 px off by something beside the dot
        store.put_tracks("left", uv, flags, meta)
        result = calibrate_session(session, store)
    got = result.observations.points["left"]
    np.testing.assert_allclose(got[4], labels["left"]["R5"])
    others = [i for i in range(15) if i != 4]
    np.testing.assert_allclose(got[others], uv[LABEL_FRAME, [meta["markers"].index(f"R{i + 1}")
                                                              for i in others]])
    assert result.observations.source == "labels+tracks"
    assert result.calibrations["left"].rms < 0.5


def test_single_frame_calibration_is_scored_on_held_out_frames(tmp_path, capsys):
    session, _ = _make(tmp_path)
    assert main(["calibrate", str(session.folder)]) == 0
    assert "held-out frames (12 tracked frames" in capsys.readouterr().out
    with open_store(session) as store:
        cal = store.get_calibration("right")
    assert LABEL_FRAME not in cal["heldout_frames"]
    assert 0.1 < cal["heldout_frames_px"] < 0.5


def test_progress_false_cancels(tmp_path):
    from analysis.errors import Cancelled

    session, _ = _make(tmp_path)
    with open_store(session) as store:
        with pytest.raises(Cancelled):
            calibrate_session(session, store, progress=lambda d, t: d < 1)
        assert store.get_calibration("left") is None
        calibrate_session(session, store)
        with pytest.raises(Cancelled):
            reconstruct_session(session, store, progress=lambda d, t: d < 2)
        assert store.get_arrays("trajectories") is None


def test_filled_gaps_are_flagged_in_the_trajectories(tmp_path):
    from analysis.markers import TRACK_FLAGS

    session, _ = _make(tmp_path)
    with open_store(session) as store:
        uv, flags, meta = store.get_tracks("right")
        flags[11, 0] |= TRACK_FLAGS["filled"]
        store.put_tracks("right", uv, flags, meta)
        calibrate_session(session, store)
        reconstruct_session(session, store)
        arrays, _ = store.get_arrays("trajectories")
    f = arrays["flags"]
    assert f[11, 0] == TRACK_FLAGS["filled"]
    assert f[7, 3] == TRACK_FLAGS["missing"]
    assert (f == 0).sum() == f.size - 2


def test_trajectories_know_when_they_are_out_of_date(tmp_path):
    """A person's correction (or its undo) after triangulating makes the stored
    trajectories out of date; triangulating again makes them current."""
    from analysis.capture.reconstruct import trajectories_out_of_date

    session, _ = _make(tmp_path)
    with open_store(session) as store:
        calibrate_session(session, store)
        assert trajectories_out_of_date(session, store) is None  # none yet
        reconstruct_session(session, store)
        assert trajectories_out_of_date(session, store) is False
        store.put_correction("left", 10, "P1", 300.0, 300.0)
        assert trajectories_out_of_date(session, store) is True
        store.delete_correction("left", 10, "P1")
        assert trajectories_out_of_date(session, store) is False
        store.put_correction("left", 10, "P1", 300.0, 300.0)
        reconstruct_session(session, store)
        assert trajectories_out_of_date(session, store) is False
        calibrate_session(session, store, frame=12)
        assert trajectories_out_of_date(session, store) is True
