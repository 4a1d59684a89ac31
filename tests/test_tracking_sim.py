"""Detection and tracking end to end on simulated sessions, scored against truth.json."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from analysis.capture.evaluation import score_tracks
from analysis.capture.session_tracking import export_markers2d, track_session
from analysis.session.manifest import load_session
from analysis.session.store import open_store
from analysis.simulate import SimulationOptions, read_truth, simulate_session


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim") / "papa"
    return simulate_session(folder, corpus="papa", seed=3)


def test_simulated_session_tracks_to_truth(simulated, tmp_path):
    session = load_session(simulated)
    truth = read_truth(simulated)
    with open_store(session) as store:
        track_session(session, store)
        for view in session.views:
            uv, flags, meta = store.get_tracks(view)
            s = score_tracks(uv, flags, truth.image[view], truth.markers, meta["markers"])
            # measured on this session: rms 0.07-0.10 px, every visible marker-frame tracked
            assert s["rms_px"] < 0.12, (view, s)
            assert s["swaps"] == 0 and s["wrong"] == 0 and s["false_positions"] == 0, (view, s)
            assert s["tracked_share"] >= 0.995, (view, s)
        written = export_markers2d(session, store, tmp_path)
    with open(written[0], newline="") as fh:
        rows = list(csv.DictReader(fh))
    row = next(r for r in rows if r["view"] == "right" and r["marker"] == "P1")
    k = int(row["frame"])
    expected = truth.image["right"][k, truth.markers.index("P1")]
    assert np.hypot(float(row["u"]) - expected[0], float(row["v"]) - expected[1]) < 0.5
    assert k >= truth.start_frame["right"]


def test_simulated_session_without_labels_is_identified(tmp_path):
    folder = simulate_session(tmp_path / "nolabels", corpus="papa", seed=4,
                              options=SimulationOptions(labels=False))
    session = load_session(folder)
    truth = read_truth(folder)
    with open_store(session) as store:
        track_session(session, store)
        for view in session.views:
            frame, placed = store.labels(view)
            assert len(placed) >= 14
            uv, flags, meta = store.get_tracks(view)
            s = score_tracks(uv, flags, truth.image[view], truth.markers, meta["markers"])
            assert s["swaps"] == 0 and s["wrong"] == 0 and s["false_positions"] == 0, (view, s)
            assert s["tracked_share"] >= 0.995, (view, s)


def test_interlaced_simulated_session_tracks_fields(tmp_path):
    # PAL-style: 25 frames/s woven from two fields; session frames are fields at 50/s
    folder = simulate_session(tmp_path / "pal", corpus="papa", seed=1,
                              options=SimulationOptions(interlaced=True))
    session = load_session(folder)
    truth = read_truth(folder)
    assert session.interlaced and session.fps == 50.0
    with open_store(session) as store:
        track_session(session, store)
        for view in session.views:
            uv, flags, meta = store.get_tracks(view)
            s = score_tracks(uv, flags, truth.image[view], truth.markers, meta["markers"])
            # measured: 0.086-0.112 px, the fields' missing lines interpolated
            assert s["rms_px"] < 0.15, (view, s)
            assert s["swaps"] == 0 and s["false_positions"] == 0, (view, s)
            assert s["tracked_share"] >= 0.995, (view, s)


def test_camera_offsets_from_the_audio_inside_simulated_videos(tmp_path):
    from analysis.session.stereo import estimate_start_frames

    folder = simulate_session(tmp_path / "av", corpus="papa", seed=1,
                              options=SimulationOptions(audio_in_video=True,
                                                        right_start_frame=7))
    est = estimate_start_frames(load_session(folder))
    assert {v: e.frames for v, e in est.items()} == {"left": 0, "right": 7}
    assert est["right"].lag_s == pytest.approx(7 / 50, abs=1e-3)
    assert min(e.score for e in est.values()) > 0.9
