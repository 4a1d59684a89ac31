"""The linker after a lost dot: own gates, and identities checked against the helmet."""

from __future__ import annotations

import numpy as np

from analysis.capture.relink import helmet_projections
from analysis.capture.track_passes import ViewRows, unlink_off_the_helmet_rows
from analysis.capture.tracking import TrackingSettings, close_gaps, link, link_and_fill
from analysis.markers import TRACK_FLAGS

MISSING, FILLED = TRACK_FLAGS["missing"], TRACK_FLAGS["filled"]
GATES_25FPS = dict(gate=16.0, gate_growth=4.0, max_gate=40.0)   # gates_for_rate at 25 fps


def _slow_paths(n: int) -> np.ndarray:
    """Two dots moving as a lip corner at rest does (under 0.4 px a frame)."""
    t = np.arange(n, dtype=float)
    a = np.column_stack([100 + 3 * np.sin(2 * np.pi * t / 50), 100 + 2 * np.cos(2 * np.pi * t / 70)])
    return np.stack([a, a + [80.0, 5.0]], axis=1)


def test_a_marker_whose_dot_is_lost_does_not_take_a_glint_in_the_gate():
    # marker 0's dot goes undetected in frame 260 and a glint shows 10 px away, well
    # inside the 25 fps gate (16 px) but far beyond anything the marker's motion did
    paths = _slow_paths(300)
    glint = paths[260, 0] + [7.0, 7.0]
    dets = [p.copy() for p in paths]
    dets[260] = np.vstack([glint, paths[260, 1]])
    s = TrackingSettings(**GATES_25FPS)
    uv, flags = link(dets, paths[0], s)
    assert flags[260, 0] == MISSING and np.isnan(uv[260, 0, 0])
    ok = np.ones(300, bool)
    ok[260] = False
    assert np.abs(uv[ok] - paths[ok]).max() < 1e-9                   # every other frame its own dot
    uv, flags = link_and_fill(dets, paths[0], s)
    assert flags[260, 0] == FILLED and np.linalg.norm(uv[260, 0] - paths[260, 0]) < 0.5


def test_a_marker_back_from_a_gap_does_not_take_a_followed_markers_dot():
    # rig 311's right view at 25 fps: a helmet point (marker 1) lost for 6 frames comes back
    # with a grown gate 23 px from the lower lip's dot (marker 0), which is followed, and a
    # chin glint lies 14 px from the lip's dot. Taking the lip's dot and pushing the lip
    # onto the glint cost less than leaving the helmet point lost: the lip then sat on the
    # glint, and on the chin's dot after, to the end of the recording
    n = 40
    t = np.arange(n, dtype=float)
    lip = np.column_stack([376.0 + 0.05 * t, 355.0 + 0.3 * t])
    lip[:10:2, 1] += 5.0                         # a jerky start: the lip's gate stays wide
    helmet = np.tile([397.4, 356.2], (n, 1))
    glint = lip + [-4.0, 13.5]
    dets = [np.vstack([lip[k], helmet[k]]) for k in range(n)]
    for k in range(20, n):
        dets[k] = np.vstack([lip[k], glint[k]])
    uv, flags = link(dets, np.stack([lip[0], helmet[0]]), TrackingSettings(**GATES_25FPS))
    assert np.abs(uv[:, 0] - lip).max() < 1e-9                        # the lip keeps its dot
    assert np.all(flags[20:, 1] == MISSING)                           # the helmet point stays lost


def test_a_marker_back_from_a_gap_does_not_take_a_followed_markers_dot_inside_the_gate():
    # scene 468's right view at 30 fps: the mouth corner (marker 1), never detected there,
    # came back on a glint and, two frames later, on the lower lip's dot (marker 0) 9.7 px
    # from the glint, inside the gate; the lip, opening fast and stopping, was predicted
    # 12.7 px past its dot, so the corner's was the nearer claim. The lip then stayed lost
    # and the corner followed the lip's dot. Here 9.6 px and 10.3 px
    n = 30
    t = np.arange(n, dtype=float)
    y = np.r_[np.full(6, 460.0), 450.0, 440.0, 430.0, 420.0, 420.3 + 0.3 * t[:n - 10]]
    lip = np.column_stack([np.full(n, 417.0), y])
    corner = np.array([433.0, 394.0])
    glint = np.array([425.0, 415.0])             # in frame 8 only
    dets = [lip[k][None] for k in range(n)]
    dets[8] = np.vstack([lip[8], glint])
    s = TrackingSettings(gate=13.3, gate_growth=3.3, max_gate=33.3)   # gates_for_rate, 30 fps
    uv, flags = link(dets, np.stack([lip[0], corner]), s)
    assert np.allclose(uv[8, 1], glint)           # the corner took the glint (nothing else)
    assert np.abs(uv[:, 0] - lip).max() < 1e-9    # the lip keeps its dot throughout
    assert np.all(flags[9:, 1] == MISSING)        # the corner stays lost


def test_a_marker_whose_motion_was_jerky_keeps_a_wide_gate():
    # a marker whose predictions missed by 10 px (a jerky lip) keeps the gate that needs
    # for a while after: a 12 px jump 50 frames after it came to rest is still its own dot
    n = 300
    a = np.tile([200.0, 100.0], (n, 1))
    a[:200:2, 0] += 5.0                                          # zig-zag, then at rest
    a[250:] += [0.0, 12.0]                                       # a sudden drop
    dets = [p[None].copy() for p in a]
    uv, flags = link(dets, a[:1], TrackingSettings(**GATES_25FPS))
    assert np.all(flags[:, 0] == 0) and np.abs(uv[:, 0] - a).max() < 1e-9


def _helmet(n: int):
    """Twelve helmet points seen by a camera 1 m away while the head turns a little."""
    rng = np.random.default_rng(3)
    X = rng.uniform(-60, 60, (12, 3))
    f, c = 1800.0, np.array([320.0, 240.0])
    uv = np.empty((n, 12, 2))
    for k in range(n):
        a = 0.004 * k
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        Y = X @ R.T + [0.3 * k, 0.0, 1000.0]
        uv[k] = f * Y[:, :2] / Y[:, 2:3] + c
    return X, uv


def test_helmet_projection_ignores_one_wrong_point():
    X, truth = _helmet(30)
    uv = truth.copy()
    uv[:, 4] += [9.0, -6.0]                                      # point 4 on another dot
    proj, kept = helmet_projections(uv, X)
    assert np.abs(proj - truth).max() < 0.05
    assert not kept[:, 4].any() and kept[:, np.arange(12) != 4].all()


def test_unlink_off_the_helmet():
    n = 40
    X, helmet = _helmet(n)
    face = np.full((n, 3, 2), np.nan)
    # face marker 0 lost its dot and took helmet point 9's (hidden to the tracker then)
    face[10:20, 0] = helmet[10:20, 9]
    # face marker 1 passes over the spot of helmet point 9 during a long run of its own
    face[:, 1] = helmet[:, 9] + np.linspace(-30, 30, n)[:, None] * [1.0, 0.0]
    # face marker 2, a lip in front of helmet point 8 (never seen in this view), passes
    # within 3 px of where 8 projects but moves as a lip does
    face[:, 2] = helmet[:, 8] + 2.5 * np.sin(np.arange(n) / 3.0)[:, None] * [1.0, 0.6]
    uv = np.concatenate([helmet, face], axis=1)
    uv[5:25, 9] = np.nan                                         # helmet point 9 lost
    uv[30:35, 9] += [8.0, 3.0]                                   # then on a wrong dot
    uv[:, 8] = np.nan
    flags = np.where(np.isfinite(uv[..., 0]), 0, MISSING).astype(np.uint8)
    ref = np.vstack([X, np.full((3, 3), np.nan)])
    out, fl = uv.copy(), flags.copy()
    n_unlinked = unlink_off_the_helmet_rows(ViewRows.of(out, fl), ref)
    assert np.all(np.isnan(out[10:20, 12])) and np.all(fl[10:20, 12] == MISSING)
    assert np.all(np.isnan(out[30:35, 9])) and np.all(fl[30:35, 9] == MISSING)
    assert np.isfinite(out[:, 13, 0]).all() and np.isfinite(out[:, 14, 0]).all()
    keep = np.ones(uv.shape[:2], bool)
    keep[10:20, 12] = keep[30:35, 9] = False
    assert np.array_equal(out[keep], uv[keep], equal_nan=True) and n_unlinked == 15


def test_a_face_marker_on_the_dot_of_a_helmet_point_the_view_never_tracks_is_unlinked():
    # issue904's right view: R10 (helmet point 8 here) is never given its dot by the
    # linker, and P2 (face marker 0) sits on that dot for the whole recording, 0.1-0.3 px
    # from where the other helmet points put R10; a lip in front of another helmet point
    # the view never tracks (9: hidden behind it) passes 1-2 px from where 9 projects
    n = 60
    X, helmet = _helmet(n)
    rng = np.random.default_rng(7)
    dots = helmet + rng.normal(0.0, 0.05, helmet.shape)              # detection noise
    face = np.full((n, 2, 2), np.nan)
    face[:, 0] = dots[:, 8]
    face[:, 1] = helmet[:, 9] + (1.0 + 0.5 * np.sin(np.arange(n) / 4.0))[:, None] * [0.8, 0.6]
    uv = np.concatenate([dots, face], axis=1)
    uv[:, 8:10] = np.nan
    flags = np.where(np.isfinite(uv[..., 0]), 0, MISSING).astype(np.uint8)
    ref = np.vstack([X, np.full((2, 3), np.nan)])
    out, fl = uv.copy(), flags.copy()
    n_unlinked = unlink_off_the_helmet_rows(ViewRows.of(out, fl), ref)
    assert np.all(np.isnan(out[:, 12])) and np.all(fl[:, 12] == MISSING)
    assert np.array_equal(out[:, 13], uv[:, 13]) and n_unlinked == n
    # calibrated, the stereo check judges such a dot by its depth: left as it is here
    out, fl = uv.copy(), flags.copy()
    assert unlink_off_the_helmet_rows(ViewRows.of(out, fl), ref, never_held=False) == 0
    assert np.array_equal(out, uv, equal_nan=True)


def _reversal(n: int = 60) -> np.ndarray:
    """A lower lip released at 25 frames/s: down 5 px a frame, then up 15 px in one frame
    (frame 30), 20 px from its prediction, which the pass does not follow, and down again."""
    y = np.full(n, 200.0)
    y[10:30] = 200.0 + 5.0 * np.arange(1, 21)
    y[30:] = y[29]
    y[30], y[31], y[32] = y[29] - 15.0, y[29] - 22.0, y[29] - 18.0
    y[33:] = y[29] - 15.0
    return np.column_stack([np.full(n, 300.0), y])[:, None, :]


def test_a_gap_left_by_a_fast_reversal_is_closed_from_its_far_end():
    path = _reversal()
    dets = [p.copy() for p in path]
    lost = link(dets, path[0], TrackingSettings(**GATES_25FPS, close_gaps=0))[1]
    assert (lost[30:32, 0] == MISSING).all()                  # the pass loses it there
    uv, flags = link(dets, path[0], TrackingSettings(**GATES_25FPS))
    assert np.all(flags[:, 0] == 0) and np.abs(uv - path).max() < 1e-9


def test_a_gap_whose_motion_turns_at_its_last_frame_is_closed_where_both_sides_lead():
    # a lower lip at 30 frames/s (issue 14's rig, scene issue809's right P3): up 12.5 px a
    # frame twice, then down again, the pass losing it for three frames; followed back from
    # the far end, frames 14 and 13 are where the chain leads, frame 12 is not (the motion
    # turned between 12 and 13) but lies where frames 11 and 13 both lead
    y = np.r_[np.linspace(430.0, 449.2, 10), 451.3, 453.4, 440.7, 428.3, 432.7, 439.7,
              440.4 + 0.5 * np.arange(14)]
    path = np.column_stack([np.full(y.size, 420.0), y])[:, None, :]
    uv = path.copy()
    flags = np.zeros((y.size, 1), np.uint8)
    uv[12:15] = np.nan
    flags[12:15] = MISSING
    dets = [p.copy() for p in path]
    assert close_gaps(dets, uv, flags, start=0, gate=8.0, ambiguity=1.5, max_gap=8,
                      min_run=5) == 3
    assert np.all(flags[:, 0] == 0) and np.abs(uv - path).max() < 1e-9


def test_a_gap_is_not_closed_through_a_dot_that_does_not_lead_back():
    # a still marker's dot hidden for three frames, a glint 10 px off meanwhile: followed
    # back from the far end the glint does not lead to where the marker was
    n = 40
    path = np.tile([100.0, 100.0], (n, 1))[:, None, :]
    uv = path.copy()
    flags = np.zeros((n, 1), np.uint8)
    uv[10:13] = np.nan
    flags[10:13] = MISSING
    dets = [p.copy() for p in path]
    for f in range(10, 13):
        dets[f] = np.array([[110.0, 100.0]])
    assert close_gaps(dets, uv, flags, start=0, gate=16.0, ambiguity=1.5, max_gap=8,
                      min_run=5) == 0
    assert (flags[10:13] == MISSING).all()
