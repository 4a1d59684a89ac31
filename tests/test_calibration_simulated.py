"""End to end on simulated sessions (the word "papa"): real rendered H.264 video,
detection, tracking, calibration, triangulation and head-motion removal against truth.json.
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture.detect import detect_dots
from analysis.capture.helmet_id import identify_reference_points, nominal_cameras
from analysis.capture.reconstruct import export_reconstruction, reconstruct_session
from analysis.capture.session_calibration import calibrate_session
from analysis.capture.session_tracking import track_session
from analysis.markers import FIDUCIALS, REFERENCE_POINTS
from analysis.session.manifest import load_session
from analysis.session.stereo import StereoMedia
from analysis.session.store import open_store
from analysis.simulate import SimulationOptions, read_truth, simulate_session



def _run(folder, *, bundle=False):
    session = load_session(folder)
    truth = read_truth(folder)
    with open_store(session) as store:
        if store.get_tracks("left") is None:
            track_session(session, store)
        cal = calibrate_session(session, store, bundle=bundle)
        rec = reconstruct_session(session, store)
    cols = [rec.markers.index(m) for m in FIDUCIALS]
    tcols = [truth.markers.index(m) for m in FIDUCIALS]
    err = rec.head[:, cols] - truth.head[:, tcols]
    return session, truth, cal, rec, err


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    moving = simulate_session(root / "moving", corpus="papa", seed=1)
    still = simulate_session(root / "still", corpus="papa", seed=1,
                             options=SimulationOptions(head_motion=False))
    return moving, still


def rms3(err):
    return float(np.sqrt(np.nanmean(np.sum(err**2, axis=-1))))


def test_pipeline_recovers_head_frame_trajectories(sessions, tmp_path):
    session, truth, cal, rec, err = _run(sessions[0])
    assert cal.observations.source == "labels+tracks"
    frame = cal.observations.frame
    for view, c in cal.calibrations.items():
        # the camera centre, in the helmet frame of the labelled frame, against truth
        true_centre = truth.head_R[frame].T @ (truth.cameras[view].centre - truth.head_t[frame])
        assert np.linalg.norm(c.camera.center - true_centre) < 15.0
        assert c.rms < 0.3
    # head motion of up to 2.5 degrees and 3 mm is gone: P1..P4 within 0.3 mm RMS of truth
    assert rms3(err) < 0.3
    assert np.isfinite(err).all(axis=-1).mean() > 0.9
    # R1..R15 come back onto the helmet model
    rcols = [rec.markers.index(r) for r in REFERENCE_POINTS]
    got = rec.head[:, rcols]
    model = np.broadcast_to(session.helmet_array(), got.shape)
    assert rms3(got - model) < 0.3
    with open_store(session) as store:
        paths = export_reconstruction(session, store, tmp_path)
    assert [p.name for p in paths] == ["calibration.json", "trajectories.csv"]


def test_head_motion_removal_matches_the_still_session(sessions):
    *_, head_moving, err_moving = _run(sessions[0])
    *_, head_still, err_still = _run(sessions[1])
    cols = [head_moving.markers.index(m) for m in FIDUCIALS]
    diff = head_moving.head[:, cols] - head_still.head[:, cols]
    # the same face motion, recovered with and without head motion, agrees to within the
    # 3D error of the reconstruction itself
    assert rms3(diff) < max(rms3(err_moving), rms3(err_still)) * 1.5
    assert rms3(diff) < 0.3


def test_bundle_adjustment_runs_on_tracked_frames(sessions):
    *_, cal, _, err = _run(sessions[0], bundle=True)
    b = cal.bundle
    assert b["frames"] >= 12
    for view in ("left", "right"):
        assert b["heldout_bundle_px"][view] <= b["heldout_single_px"][view] * 1.05
        assert b["rms_px"][view] < 0.2
    assert rms3(err) < 0.3


def test_reference_points_identified_automatically_in_a_video_frame(sessions):
    session = load_session(sessions[0])
    truth = read_truth(sessions[0])
    frame = 10
    rcols = [truth.markers.index(r) for r in REFERENCE_POINTS]
    with StereoMedia(session) as media:
        for view in session.views:
            dots = detect_dots(media.frame(view, frame, gray=True))
            got = identify_reference_points(dots.centroids, session.helmet_array(),
                                            camera=nominal_cameras()[view])
            true_uv = truth.image[view][frame, rcols]
            visible = np.isfinite(true_uv[:, 0])
            assert np.array_equal(got.index >= 0, visible), view
            assert np.nanmax(np.linalg.norm(got.points2d - true_uv, axis=1)) < 1.0


def test_calibrate_session_identifies_points_when_nothing_is_labelled(sessions, tmp_path):
    import shutil

    folder = tmp_path / "unlabelled"
    shutil.copytree(sessions[0], folder)
    (folder / "labels.json").unlink()
    (folder / "project.sqlite").unlink(missing_ok=True)
    session = load_session(folder)
    truth = read_truth(folder)
    with open_store(session) as store:
        cal = calibrate_session(session, store, frame=10)
        assert cal.observations.source == "automatic"
        frame, stored = store.labels("left")
    assert frame == 10 and len(set(stored) & set(REFERENCE_POINTS)) >= 10
    # the fiducials are identified too (tracking starts from these labels), each on its dot
    assert {"P1", "P3", "P4"} <= set(stored)
    for name in set(stored) - set(REFERENCE_POINTS):
        np.testing.assert_allclose(stored[name], truth.image["left"][10, truth.markers.index(name)],
                                   atol=1.0, err_msg=name)
    true_uv = truth.image["left"][10, truth.markers.index("R8")]
    np.testing.assert_allclose(stored["R8"], true_uv, atol=1.0)
    for c in cal.calibrations.values():
        assert c.rms < 0.5
