"""Tracking with identities on real encoded videos of moving dots."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from analysis.capture.session_tracking import export_markers2d, track_session
from analysis.capture.track_passes import ViewRows, fill_gaps_rows
from analysis.capture.tracking import TrackingSettings, link, track_view
from analysis.errors import Cancelled, WorkbenchError
from analysis.session.manifest import load_session
from analysis.markers import TRACK_FLAGS
from analysis.session.store import open_store
from _media_helpers import moving_markers, render_dots, write_dot_session

MISSING, FILLED, MANUAL = TRACK_FLAGS["missing"], TRACK_FLAGS["filled"], TRACK_FLAGS["manual"]


def _frames(paths, visible=None, **kw):
    vis = np.ones(paths.shape[:2], bool) if visible is None else visible
    return [render_dots((240, 320), paths[k][vis[k]], 4.0, noise=2.0, seed=k, distractors=True,
                        **kw) for k in range(paths.shape[0])]


def test_track_view_keeps_identities_fills_short_gaps_leaves_long_ones():
    paths = moving_markers(60, seed=1)
    vis = np.ones(paths.shape[:2], bool)
    vis[20:23, 1] = False   # 3 frames: filled
    vis[30:45, 4] = False   # 15 frames: left for a person
    tracks = track_view(_frames(paths, vis), paths[0], TrackingSettings())
    err = np.linalg.norm(tracks.uv - paths, axis=2)
    observed = vis
    assert np.all(np.isfinite(err[observed]))
    assert err[observed].max() < 0.1                        # right identity, sub-pixel
    assert np.all(tracks.flags[20:23, 1] == FILLED)
    assert err[20:23, 1].max() < 0.5                        # the spline follows the path
    assert np.all(tracks.flags[30:45, 4] == MISSING) and np.all(np.isnan(tracks.uv[30:45, 4]))
    assert np.all(tracks.flags[observed] & (MISSING | FILLED) == 0)


def test_tracking_runs_backwards_from_a_middle_label_frame():
    paths = moving_markers(40, seed=2)
    tracks = track_view(_frames(paths), paths[25], start=25)
    err = np.linalg.norm(tracks.uv - paths, axis=2)
    assert err.max() < 0.1


def test_close_passes_keep_identities():
    # two dots moving towards each other, passing 12 px apart: prediction keeps them apart
    n = 40
    t = np.arange(n, dtype=float)
    a = np.column_stack([60 + 5 * t, np.full(n, 100.0)])
    b = np.column_stack([260 - 5 * t, np.full(n, 112.0)])
    paths = np.stack([a, b], axis=1)
    tracks = track_view(_frames(paths), paths[0], TrackingSettings(gate=6))
    assert np.linalg.norm(tracks.uv - paths, axis=2).max() < 0.1


def test_link_gate_and_anchor():
    # one marker jumps 30 px (beyond the gate) at row 5: lost, until a person anchors it
    dets = [np.array([[10.0 + k, 20.0]]) if k < 5 else np.array([[40.0 + k, 20.0]])
            for k in range(10)]
    uv, flags = link(dets, np.array([[10.0, 20.0]]))
    assert np.all(flags[5:, 0] == MISSING)
    uv, flags = link(dets, np.array([[10.0, 20.0]]), anchors={7: {0: (47.5, 20.5)}})
    assert np.all(flags[5:7, 0] == MISSING)
    assert np.allclose(uv[7:, 0, 0], 40.0 + np.arange(7, 10))   # snapped to the detections


def test_fill_gaps_is_a_spline_through_observations():
    t = np.arange(20, dtype=float)
    uv = np.stack([np.column_stack([t ** 2 / 10, 3 * t])], axis=1)
    flags = np.zeros((20, 1), np.uint8)
    uv[8:11] = np.nan
    flags[8:11] = MISSING
    filled, fflags = uv.copy(), flags.copy()
    fill_gaps_rows(ViewRows.of(filled, fflags), 3)
    assert np.allclose(filled[8:11, 0, 0], t[8:11] ** 2 / 10, atol=1e-6)
    assert np.all(fflags[8:11] == FILLED)
    untouched, uflags = uv.copy(), flags.copy()
    fill_gaps_rows(ViewRows.of(untouched, uflags), 2)
    assert np.all(np.isnan(untouched[8:11])) and np.all(uflags[8:11] == MISSING)


@pytest.fixture
def dot_session(tmp_path):
    n = 30
    paths = {"left": moving_markers(n, seed=3), "right": moving_markers(n, seed=4)}
    return write_dot_session(tmp_path / "dots", paths, start_frames=(0, 2), label_frame=5), paths


def test_track_session_stores_tracks_by_session_frame(dot_session, tmp_path):
    folder, paths = dot_session
    session = load_session(folder)
    calls = []
    with open_store(session) as store:
        result = track_session(session, store, progress=lambda d, t: calls.append((d, t)))
        uv, flags, meta = store.get_tracks("right")
        assert meta["markers"] == list(session.markers)
        assert uv.shape == (30, 6, 2)
        assert np.all(flags[:2] == MISSING) and np.all(np.isnan(uv[:2]))  # not recorded
        # MJPEG (qscale 3) and the default centroid level 0.5: a few hundredths of a pixel
        assert np.linalg.norm(uv[2:] - paths["right"][2:], axis=2).max() < 0.2
        left = store.get_tracks("left")[0]
        assert np.linalg.norm(left - paths["left"], axis=2).max() < 0.2
        assert result["left"].tracked_share() == 1.0
        assert calls[-1] == (58, 58) and [d for d, _ in calls] == sorted({d for d, _ in calls})

        # a person's correction survives re-tracking and anchors it
        fix = tuple(float(x) for x in np.round(paths["left"][10, 1] + (0.8, -0.5), 1))
        store.put_correction("left", 10, "R2", *fix)
        track_session(session, store)
        uv, flags, _ = store.get_tracks("left")
        assert tuple(uv[10, 1]) == fix and flags[10, 1] == MANUAL
        raw = store.get_tracks("left", corrected=False)[0]
        assert np.linalg.norm(raw[10, 1] - paths["left"][10, 1]) < 0.2   # automatic result kept
        assert np.linalg.norm(raw - paths["left"], axis=2).max() < 0.2

        paths_out = export_markers2d(session, store, tmp_path / "out")
    with open(paths_out[0], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["frame", "time_s", "view", "marker", "u", "v"]
    assert len(rows) == 30 * 6 + 28 * 6
    hit = [r for r in rows if r["view"] == "left" and r["frame"] == "10" and r["marker"] == "R2"]
    assert float(hit[0]["u"]) == fix[0] and float(hit[0]["time_s"]) == pytest.approx(0.2)


def test_track_session_cancelled_keeps_the_frames_tracked(dot_session):
    folder, paths = dot_session
    session = load_session(folder)
    with open_store(session) as store:
        with pytest.raises(Cancelled):
            track_session(session, store, progress=lambda d, t: d < 10)
        # the first batch (16 frames) of the left view was detected before the cancel
        uv, flags, meta = store.get_tracks("left")
        assert meta["partial"] and meta["frames_done"] == 16
        assert np.linalg.norm(uv[:16] - paths["left"][:16], axis=2).max() < 0.2
        assert np.all(flags[16:] == MISSING)


def test_track_session_sets_opencv_threads_only_when_asked_and_restores_them(dot_session,
                                                                            monkeypatch):
    import cv2

    folder, _ = dot_session
    session = load_session(folder)
    before = cv2.getNumThreads()
    set_to = []
    real = cv2.setNumThreads
    monkeypatch.setattr(cv2, "setNumThreads", lambda n: (set_to.append(n), real(n))[1])
    with open_store(session) as store:
        track_session(session, store)                 # a library call: process state untouched
        assert set_to == []
        track_session(session, store, opencv_threads=1)   # the command line's opt-in
    assert set_to == [1, before] and cv2.getNumThreads() == before


def test_track_session_needs_labels(dot_session):
    folder, _ = dot_session
    (folder / "labels.json").unlink()
    session = load_session(folder)
    with open_store(session) as store, pytest.raises(WorkbenchError, match="no labelled frame"):
        track_session(session, store, identify=False)


def test_cli_track_and_export(dot_session, tmp_path, capsys):
    from analysis.cli import main

    folder, paths = dot_session
    out = tmp_path / "export"
    assert main(["track", str(folder), "--quiet", "--gate", "7", "--save-settings",
                 "--export", str(out)]) == 0
    text = capsys.readouterr().out
    assert "left: 6 markers over 30 frames: 180 positions observed, 0 filled, 0 missing" in text
    assert (out / "markers2d.csv").is_file()
    with open_store(load_session(folder)) as store:
        assert store.get_document("settings", "tracking")["gate"] == 7
    assert main(["track", str(folder), "--roi", "left:1,2,3"]) == 2
    assert "--roi must be VIEW:X,Y,W,H" in capsys.readouterr().err
    assert main(["track", str(folder), "--view", "top"]) == 2


def _helmet_views(n_frames=30, seed=0):
    """(n_frames, 15, 2) projections of a random rigid helmet under a slowly moving camera."""
    rng = np.random.default_rng(seed)
    X = rng.normal(0, 80, (15, 3))
    uv = []
    for k in range(n_frames):
        a = 0.02 * np.sin(k / 5)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        Xc = X @ R.T + [0, 0, 1000 + k]
        uv.append(1800 * Xc[:, :2] / Xc[:, 2:] + [360, 288])
    return X, np.array(uv)


def test_nonrigid_reference_points_finds_a_mouth_dot_taken_for_a_helmet_point():
    from analysis.capture.identify import nonrigid_reference_points, recover_reference_points

    X, uv = _helmet_views()
    ref = np.vstack([np.full((2, 3), np.nan), X])      # two fiducials, then 15 helmet points
    tracks = np.concatenate([np.full((30, 2, 2), np.nan), uv], axis=1)
    assert not nonrigid_reference_points(tracks, ref).any()
    wrong = tracks.copy()
    wrong[:, 9] += np.column_stack([np.zeros(30), 6 * np.sin(np.arange(30) / 2)])  # speaks
    assert np.flatnonzero(nonrigid_reference_points(wrong, ref)).tolist() == [9]

    # a helmet point lost by the tracker comes back from the others' projection
    lost = tracks.copy()
    lost[10:20, 12] = np.nan
    flags = np.where(np.isnan(lost[..., 0]), MISSING, 0).astype(np.uint8)
    dets = [np.vstack([uv[k], [[5.0, 5.0]]]) for k in range(30)]   # every dot + a stray one
    back, bflags = recover_reference_points(lost, flags, dets, ref)
    assert np.allclose(back[:, 2:], uv) and np.all(bflags[:, 2:] == 0)


def test_flag_runs_per_marker_and_flag():
    from analysis.capture.tracking import FlagRun, flag_runs

    f = np.zeros((8, 3), np.uint8)
    f[0:2, 0] = TRACK_FLAGS["missing"]
    f[4, 0] = TRACK_FLAGS["filled"]
    f[3:8, 2] = TRACK_FLAGS["uncertain"]
    f[7, 2] |= TRACK_FLAGS["missing"]
    f[2, 1] = TRACK_FLAGS["manual"]
    assert flag_runs(f, ("A", "B", "C")) == [
        FlagRun("A", 0, 1, "missing"), FlagRun("A", 4, 4, "filled"),
        FlagRun("C", 3, 7, "uncertain"), FlagRun("C", 7, 7, "missing")]
    assert flag_runs(f, "ABC", names=["manual"]) == [("B", 2, 2, "manual")]
    assert flag_runs(np.zeros((0, 3), np.uint8), "ABC") == []
    with pytest.raises(WorkbenchError, match="do not match 2 markers"):
        flag_runs(f, ("A", "B"))
    with pytest.raises(WorkbenchError, match="unknown track flag 'lost'"):
        flag_runs(f, "ABC", names=["lost"])


def test_views_tracked_on_disjoint_cpus_restore_the_thread_affinity():
    import os
    import threading

    from analysis.capture.session_tracking import _cpu_groups, _on_cpus

    if not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs CPU affinity and at least two CPUs")
    allowed = os.sched_getaffinity(0)
    groups = _cpu_groups(2)
    assert groups[0] and groups[1] and not groups[0] & groups[1]
    assert groups[0] | groups[1] == allowed
    assert _cpu_groups(1) == [None] and _cpu_groups(len(allowed) + 1) == [None] * (len(allowed) + 1)
    seen = {}

    def work() -> None:
        with _on_cpus(groups[1]):
            seen["inside"] = os.sched_getaffinity(0)
            child = threading.Thread(target=lambda: seen.update(child=os.sched_getaffinity(0)))
            child.start()
            child.join()
        seen["after"] = os.sched_getaffinity(0)

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert seen["inside"] == groups[1] and seen["child"] == groups[1]   # decoder threads too
    assert seen["after"] == allowed and os.sched_getaffinity(0) == allowed  # caller untouched
    with _on_cpus(None):
        assert os.sched_getaffinity(0) == allowed
