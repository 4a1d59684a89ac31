"""The checks that flag wrong positions the triangulation residual cannot see: a wrong dot
on the epipolar line, a marker one view alone sees jumping, a helmet point or a face marker
on the wrong dot, brief sightings, fills guessed across a movement; and a clean track that
none of them flags."""

import numpy as np

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.face_relations import face_outliers, fit_face_relations
from analysis.capture.plausible import bent_fills, brief_sightings, fills_from_doubtful
from analysis.capture.stereo_check import check_stereo
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL, MISSING
from analysis.simulate import cameras as cams, geometry

FPS = 50.0
N = 150
P2, P2B, R4 = DEFAULT_MARKERS.index("P2"), DEFAULT_MARKERS.index("P2b"), DEFAULT_MARKERS.index("R4")


def _rig():
    rig = cams.make_rig(distance_mm=1000, focal_px=1800, angle_deg=80, distortion=0.05,
                        elevation_deg=4, size=(720, 576), rng=np.random.default_rng(3))
    return rig, CameraGroup([Camera.from_dict(v, rig[v].to_dict()) for v in ("left", "right")])


def _speech(n=N):
    """Head-frame markers driven by three independent smooth gestures (jaw opening, lip
    protrusion, spreading of the corners), the head turning slowly."""
    t = np.arange(n) / FPS
    jaw = 6 * (1 - np.cos(2 * np.pi * 1.3 * t)) / 2
    pro = 3 * np.sin(2 * np.pi * 0.7 * t + 1.0)
    spread = 2 * np.sin(2 * np.pi * 1.9 * t)
    face = geometry.default_face().rest
    head = np.empty((n, 20, 3))
    head[:, :5] = face
    head[:, 0] += np.c_[0 * t, 0.3 * jaw, pro]                           # P1
    head[:, 1] += np.c_[spread, -0.3 * jaw, 0.5 * pro]                   # P2
    head[:, 2] += np.c_[0 * t, -jaw, pro]                                # P3
    head[:, 3] += np.c_[0 * t, -1.2 * jaw, -0.3 * jaw]                   # P4
    head[:, 4] += np.c_[-spread, -0.3 * jaw, 0.5 * pro]                  # P2b
    helmet = geometry.default_helmet()
    head[:, 5:] = helmet
    world = np.empty_like(head)
    for f in range(n):
        R = geometry.rotation_matrix(np.array([0.0, np.radians(-12 + 6 * t[f] / t[-1]), 0.0]))
        world[f] = head[f] @ R.T - R @ np.array([0.0, 22.0, 45.0])
    return world, dict(zip(DEFAULT_MARKERS[5:], helmet))


def _views(rig, world, noise=0.1, seed=0):
    rng = np.random.default_rng(seed)
    uv = {v: cams.project(world, rig[v]) + rng.normal(0, noise, world.shape[:2] + (2,))
          for v in ("left", "right")}
    return uv, {v: np.zeros(world.shape[:2], np.uint8) for v in uv}


def _doubt(check, view):
    return (check.flags[view] & DOUBTFUL) != 0


def test_a_clean_track_is_not_flagged():
    rig, group = _rig()
    world, helmet = _speech()
    uv, flags = _views(rig, world)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert not check.doubtful.any(), check.reasons


def test_a_wrong_dot_on_the_epipolar_line_is_doubtful_in_its_view_only():
    rig, group = _rig()
    world, helmet = _speech()
    uv, flags = _views(rig, world)
    # the left view takes a dot 12 mm farther along the right camera's ray: the two views
    # still agree (the point moved along the right ray), the triangulation residual is small
    right_cam = group.cameras[1]
    frames = np.arange(60, 67)
    ray = world[frames, P2] - right_cam.center
    wrong = world[frames, P2] + 12.0 * ray / np.linalg.norm(ray, axis=1, keepdims=True)
    uv["left"][frames, P2] = cams.project(wrong, rig["left"])
    assert np.linalg.norm(uv["left"][frames, P2] - cams.project(world[frames, P2], rig["left"]),
                          axis=1).min() > 5.0
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.nanmax(check.residual_px[frames, P2]) < 2.0            # stereo cannot see it
    assert _doubt(check, "left")[frames, P2].all()
    assert not _doubt(check, "right")[frames, P2].any()
    assert check.reasons["face_model"] >= len(frames)
    others = np.ones_like(check.doubtful)
    others[frames, P2] = False
    assert not (_doubt(check, "left") & others).any()


def test_a_marker_one_view_alone_sees_jumping_is_doubtful():
    rig, group = _rig()
    world, helmet = _speech()
    uv, flags = _views(rig, world)
    uv["right"][:, P2B] = np.nan                   # the right camera never sees P2b
    flags["right"][:, P2B] = MISSING
    frames = np.arange(80, 84)
    uv["left"][frames, P2B] += (9.0, 3.0)          # a glint on the teeth, for four frames
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert _doubt(check, "left")[frames, P2B].all()
    assert _doubt(check, "left")[:, P2B].sum() <= len(frames) + 2


def test_a_helmet_point_on_a_wrong_dot_along_the_epipolar_line_is_doubtful():
    rig, group = _rig()
    world, helmet = _speech()
    uv, flags = _views(rig, world)
    frames = np.arange(30, 40)
    ray = world[frames, R4] - group.cameras[0].center
    wrong = world[frames, R4] + 8.0 * ray / np.linalg.norm(ray, axis=1, keepdims=True)
    uv["right"][frames, R4] = cams.project(wrong, rig["right"])
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert _doubt(check, "right")[frames, R4].all()
    assert not _doubt(check, "left")[frames, R4].any()
    assert check.reasons["rigid"] == len(frames)


def test_a_face_marker_on_a_helmet_dot_gives_it_back_and_takes_the_blame():
    rig, group = _rig()
    world, helmet = _speech()
    uv, flags = _views(rig, world)
    frames = np.arange(100, 110)
    dot = uv["right"][frames, R4].copy()
    uv["right"][frames, P2] = dot                            # P2 took R4's dot
    uv["right"][frames, R4] = np.nan
    flags["right"][frames, R4] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    # the dot is R4's (where the head pose projects it, the views disagreeing on P2)
    assert np.allclose(check.uv["right"][frames, R4], dot)
    assert (check.flags["right"][frames, P2] == MISSING).all()
    assert not _doubt(check, "left")[frames, P2].any()
    # R4's track held on (R4 not lost): P2 leaves its dot (off P2's path, where the head pose
    # puts R4), R4 keeps it, and the left view is not blamed
    uv, flags = _views(rig, world)
    uv["right"][frames, P2] = uv["right"][frames, R4]
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert (check.flags["right"][frames, P2] == MISSING).all()
    assert np.array_equal(check.uv["right"][frames, R4], uv["right"][frames, R4])
    assert not _doubt(check, "right")[frames, R4].any()
    assert not _doubt(check, "left")[frames, P2].any()


def test_face_relations_predict_a_marker_from_the_others_and_find_the_odd_one():
    rng = np.random.default_rng(0)
    n = 200
    g = rng.normal(size=(n, 2))
    head = np.stack([np.c_[g[:, 0], g[:, 1], g[:, 0] + g[:, 1]],
                     np.c_[2 * g[:, 0], -g[:, 1], 1 + 0 * g[:, 0]],
                     np.c_[g[:, 1], g[:, 0] - g[:, 1], 3 * g[:, 0]]], axis=1)
    head += rng.normal(0, 0.05, head.shape)
    rel = fit_face_relations(head, np.ones((n, 3), bool))
    assert {(0, (1, 2)), (1, (0, 2)), (2, (0, 1))} <= set(rel.models)
    odd = head.copy()
    odd[50, 1] += (0.0, 0.0, 4.0)
    out, pred, limit = face_outliers(rel, odd, np.ones((n, 3), bool), factor=8.0, floor_mm=1.0)
    assert np.flatnonzero(out.any(axis=1)).tolist() == [50]
    assert out[50].tolist() == [False, True, False]
    assert np.linalg.norm(pred[50, 1] - head[50, 1]) < 0.5


def test_brief_sightings_bent_fills_and_fills_from_doubtful_positions():
    seen = np.array([1, 1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 1, 0, 1, 1, 1], bool)[:, None]
    assert np.flatnonzero(brief_sightings(seen)[:, 0]).tolist() == [6, 7]
    # a straight fill is not bent; one that swings 4 px off the line is
    uv = np.zeros((9, 2, 2))
    uv[:, :, 0] = np.arange(9)[:, None]
    uv[3:6, 1, 1] = (3.0, 4.0, 3.0)
    filled = np.zeros((9, 2), bool)
    filled[3:6] = True
    assert bent_fills(uv, filled).tolist() == [[False, c] for c in
                                               (False,) * 3 + (True,) * 3 + (False,) * 3]
    doubtful = np.zeros((9, 2), bool)
    doubtful[6, 0] = True
    assert np.flatnonzero(fills_from_doubtful(filled, doubtful)[:, 0]).tolist() == [3, 4, 5]
    assert not fills_from_doubtful(filled, doubtful)[:, 1].any()


def test_before_calibration_one_view_checks_flag_a_jump_and_its_fills_only():
    from analysis.capture.plausible import doubtful_in_one_view
    from analysis.markers import FILLED, MANUAL

    rig, _ = _rig()
    world, _ = _speech()
    uv, flags = _views(rig, world)
    left, fl = uv["left"], flags["left"]
    assert not doubtful_in_one_view(left, fl).any()            # a clean track
    left[80:84, P2B] += (9.0, 3.0)                              # a glint for four frames
    left[84:86, P2B] = np.nan                                   # then lost, then filled
    fl[84:86, P2B] = FILLED
    left[84:86, P2B] = left[83, P2B]
    fl[50, P2] = MANUAL                                         # a person's position stays
    left[50, P2] += (20.0, 0.0)
    bad = doubtful_in_one_view(left, fl)
    assert np.flatnonzero(bad[:, P2B]).tolist() == [80, 81, 82, 83, 84, 85]
    assert not bad[50, P2]


def test_sparse_sightings_among_fills_are_doubtful_a_marker_coming_into_view_is_not():
    from analysis.capture.plausible import sparse_sightings

    # hidden from frame 8 on but for sightings 5 and 2 frames apart (a glint in its place),
    # each a frame or two from the next: brief_sightings cannot see them
    seen = np.zeros((30, 2), bool)
    seen[:8, 0] = True
    seen[[14, 19, 21], 0] = True
    seen[12:, 1] = True                              # comes into view at frame 12, stays
    assert not brief_sightings(seen)[[19, 21], 0].any()
    assert np.flatnonzero(sparse_sightings(seen)[:, 0]).tolist() == [14, 19, 21]
    assert not sparse_sightings(seen)[:, 1].any()
    # in the stereo check, one view's sightings are doubtful there, the other view's not
    rig, group = _rig()
    world, helmet = _speech(60)
    uv, flags = _views(rig, world)
    gone = np.ones(60, bool)
    gone[[14, 19, 21]] = False
    gone[:8] = False
    uv["left"][gone, P2B] = np.nan
    flags["left"][gone, P2B] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert _doubt(check, "left")[[14, 19, 21], P2B].all()
    assert not _doubt(check, "left")[:8, P2B].any()
    assert not _doubt(check, "right")[:, P2B].any()
