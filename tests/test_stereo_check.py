"""The stereo pass after 2D tracking, on synthetic two-view tracks with known answers;
scenes drawn from the simulator's distribution; the track quality codes."""

import re
from pathlib import Path

import numpy as np
import pytest

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.stereo_check import StereoCheckSettings, check_stereo
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL, FILLED, MISSING, quality
from analysis.simulate import cameras as cams, geometry
from analysis.simulate.scenes import (HELD_BACK_SCENES, SCENE_FIELDS, TUNING_SCENES, draw_scene,
                                      scene_options)
from _track_helpers import looking_dets

FPS = 50.0


def _rig():
    rig = cams.make_rig(distance_mm=1000, focal_px=1800, angle_deg=90, distortion=0.1,
                        elevation_deg=4, size=(720, 576), rng=np.random.default_rng(1))
    return rig, CameraGroup([Camera.from_dict(v, rig[v].to_dict()) for v in ("left", "right")])


def _scene(n=60):
    """Helmet fixed, the head still; P1..P4, P2b moving smoothly (a lip opening 10 mm)."""
    helmet = geometry.default_helmet()
    face = geometry.default_face().rest.copy()
    t = np.arange(n) / FPS
    head = np.empty((n, 20, 3))
    head[:, :5] = face
    head[:, 2, 1] -= 5 * (1 - np.cos(2 * np.pi * t))          # P3 down and back
    head[:, 3, 1] -= 3 * (1 - np.cos(2 * np.pi * t))          # P4 with the jaw
    head[:, 5:] = helmet
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(15), 0.0]))
    world = head @ R0.T - R0 @ np.array([0.0, 22.0, 45.0])
    return head, world, dict(zip(DEFAULT_MARKERS[5:], helmet))


def _views(rig, world):
    uv = {v: cams.project(world, rig[v]) for v in ("left", "right")}
    flags = {v: np.zeros(world.shape[:2], np.uint8) for v in uv}
    return uv, flags


def test_consistent_views_pass_untouched():
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert not check.doubtful.any()
    assert np.nanmax(check.residual_px) < 0.01
    for v in uv:
        assert np.array_equal(check.flags[v], flags[v])


def test_a_wrong_dot_in_one_view_is_doubtful_there_and_relinked_with_detections():
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    true_p3 = uv["right"][:, 2].copy()
    uv["right"][30:36, 2] += (0.0, -9.0)           # P3 took a glint between the lips
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert (check.flags["right"][30:36, 2] & DOUBTFUL).all()
    assert not (check.flags["left"][30:36, 2] & DOUBTFUL).any()
    assert check.reasons["residual"] >= 6
    # with the frames' detections, the right dot is found again from the left view
    dets = {v: [np.vstack([u[f], u[f, 2] + (0.0, -9.0)]) for f in range(len(u))]
            for v, u in _views(rig, world)[0].items()}
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert check.relinked["right"] == 6
    assert np.allclose(check.uv["right"][:, 2], true_p3)
    assert not check.doubtful.any()


def test_a_marker_lost_in_one_view_is_refound_from_the_other():
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    truth = uv["left"][:, 3].copy()
    uv["left"][20:28, 3] = np.nan
    flags["left"][20:28, 3] = MISSING
    dets = {v: [u[f] for f in range(len(u))] for v, u in _views(rig, world)[0].items()}
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert check.refound["left"] == 8
    assert np.allclose(check.uv["left"][:, 3], truth)
    assert not (check.flags["left"][:, 3] & MISSING).any()


def test_implausible_face_geometry_is_flagged_even_where_both_views_agree():
    rig, group = _rig()
    head, world, helmet = _scene()
    bad = world.copy()
    bad[40, 2] = world[40, 0] + (0.0, 6.0, 0.0)       # P3 above P1, seen so by both cameras
    uv, flags = _views(rig, bad)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert check.doubtful[40, 2]
    assert check.reasons["lips_crossed"] == 1 and check.reasons["jump"] >= 1
    assert check.doubtful.sum() <= 2


def test_a_filled_position_the_other_view_contradicts_is_doubtful():
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    uv["left"][10, 1] += (0.0, 7.0)         # across the (about horizontal) epipolar line
    flags["left"][10, 1] = FILLED
    # no 3D prediction to fill it from (good frames 2 apart, at most 1 allowed)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS,
                         settings=StereoCheckSettings(max_predict_gap=1))
    assert check.flags["left"][10, 1] == FILLED | DOUBTFUL
    assert quality(check.flags["left"][10, 1]) == 3


def test_a_fill_of_one_view_is_placed_on_the_ray_of_the_other():
    # P3 hidden in the left view across its lowest point: the straight fill there is 2-3
    # px above it; the right view saw it, and the fill moves to the right view's ray where
    # the 3D path from the frames around puts it
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    truth = uv["left"][:, 2].copy()
    w = np.linspace(0, 1, 13)[1:-1, None]
    uv["left"][20:31, 2] = (1 - w) * truth[19] + w * truth[31]
    flags["left"][20:31, 2] = FILLED
    before = np.linalg.norm(uv["left"][20:31, 2] - truth[20:31], axis=-1).max()
    assert before > 2.0
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    after = np.linalg.norm(check.uv["left"][20:31, 2] - truth[20:31], axis=-1).max()
    assert after < 0.5 and after < 0.2 * before
    # still filled; doubtful: it moved more than a fill may bend (FILL_BEND_PX), and the
    # depth along the ray is a straight guess of a path that curved
    assert np.all(check.flags["left"][20:31, 2] == FILLED | DOUBTFUL)
    assert check.reasons["filled_from_other_view"] == 11
    assert np.array_equal(check.uv["right"], uv["right"])


def test_scenes_are_drawn_within_their_documented_ranges():
    for scene in TUNING_SCENES:
        d = draw_scene(scene)
        assert set(d) == set(SCENE_FIELDS)
        half = d["camera_angle_deg"] / 2
        left, right = half + d["camera_offset_deg"], half - d["camera_offset_deg"]
        assert 30 <= left <= 50 and 30 <= right <= 50
        assert d["fps"] in (25.0, 30.0, 50.0, 60.0)
        assert not d["interlaced"] or d["fps"] >= 50
        o = scene_options(scene, image_size=(360, 288))
        assert o.image_size == (360, 288) and o.fps == d["fps"] and o.scene is None
    assert draw_scene(TUNING_SCENES[0]) != draw_scene(TUNING_SCENES[1])
    assert len({draw_scene(s)["fps"] for s in TUNING_SCENES}) >= 3


def test_no_test_uses_the_held_back_scenes():
    """The held-back scenes are for the evaluation alone."""
    assert not set(HELD_BACK_SCENES) & set(TUNING_SCENES)
    here = Path(__file__).parent
    numbers = re.compile("|".join(rf"\b{s}\b" for s in HELD_BACK_SCENES))
    for path in here.rglob("*.py"):
        assert not numbers.search(path.read_text(encoding="utf-8")), path


def test_a_scene_plan_has_its_own_helmet_and_rig():
    from analysis.simulate import SimulationOptions, plan_session
    scene = TUNING_SCENES[2]
    plan = plan_session(corpus="papa", seed=1, options=SimulationOptions(scene=scene))
    d = draw_scene(scene)
    assert plan.options.fps == d["fps"] and plan.options.scene is None
    shift = np.linalg.norm(plan.helmet - geometry.default_helmet(), axis=1)
    assert 0 < np.median(shift) < 4 * d["helmet_jitter_mm"]
    azimuths = sorted(np.degrees(np.arctan2(c.centre[0], c.centre[2])) for c in plan.rig.values())
    assert azimuths[0] < -25 and azimuths[1] > 25
    assert plan.n_frames == pytest.approx(plan.spoken.duration * d["fps"], abs=1)


def test_a_fill_across_a_movement_the_other_view_measured_is_doubtful():
    # P3 hidden in the left view for 5 frames while it dips 4 mm and comes back (scene 160's
    # chin at 30 frames/s): the straight fill, and the 3D path interpolated between the
    # gap's ends, miss the dip by several pixels; the right view measured it, away from the
    # straight line between the gap's ends: the fill is a guess, doubtful
    rig, group = _rig()
    head, world, helmet = _scene()
    dip = np.zeros(len(world))
    dip[20:27] = 4.0 * np.sin(np.pi * np.arange(1, 8) / 8)
    head = head.copy()
    head[:, 2, 1] -= dip
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(15), 0.0]))
    world = head @ R0.T - R0 @ np.array([0.0, 22.0, 45.0])
    uv, flags = _views(rig, world)
    truth = uv["left"][:, 2].copy()
    w = np.linspace(0, 1, 9)[1:-1, None]
    uv["left"][20:27, 2] = (1 - w) * truth[19] + w * truth[27]
    flags["left"][20:27, 2] = FILLED
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    err = np.linalg.norm(check.uv["left"][20:27, 2] - truth[20:27], axis=-1)
    assert err.max() > 3.0                            # the fill is wrong ...
    assert np.all(check.flags["left"][20:27, 2] == FILLED | DOUBTFUL)      # ... and says so
    assert check.reasons["bent_fill"] >= 1
    assert np.array_equal(check.uv["right"], uv["right"])
    # the same gap over a movement the other view saw straight is not a guess
    _, world, _ = _scene()
    uv, flags = _views(rig, world)
    truth = uv["left"][:, 2].copy()
    uv["left"][20:23, 2] = truth[20:23] + 0.1
    flags["left"][20:23, 2] = FILLED
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert not check.doubtful.any()


def test_a_refind_the_view_own_track_cannot_confirm_is_kept_but_doubtful():
    """A marker one view never tracked (hidden there) is 're-found' on a tooth or a glint
    beside where it would be: taken, since it agrees with the other view, but doubtful; a
    marker lost for a few frames and re-found next to its own track is not."""
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    p2b, p4 = DEFAULT_MARKERS.index("P2b"), DEFAULT_MARKERS.index("P4")
    hidden = uv["left"][:, p2b].copy()
    uv["left"][:, p2b] = np.nan
    flags["left"][:, p2b] = MISSING
    lost = uv["left"][:, p4].copy()
    uv["left"][20:28, p4] = np.nan
    flags["left"][20:28, p4] = MISSING
    clean = _views(rig, world)[0]
    glint = hidden + (1.5, 0.0)                      # along the (about horizontal) epipolar line
    dets = {"left": [np.vstack([np.delete(clean["left"][f], p2b, axis=0), glint[f]])
                     for f in range(len(world))],
            "right": [clean["right"][f] for f in range(len(world))]}
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    took = np.isfinite(check.uv["left"][:, p2b, 0])
    assert took.sum() >= 50                          # the glint agrees with the right view
    assert (check.flags["left"][took, p2b] & DOUBTFUL).all()
    assert check.reasons["unconfirmed"] == took.sum()
    assert np.allclose(check.uv["left"][:, p4], lost)
    assert not (check.flags["left"][:, p4] & DOUBTFUL).any()
    assert not (check.flags["right"][:, p2b] & DOUBTFUL).any()


def test_a_marker_on_another_marker_dot_gives_it_back():
    # right view, frames 30-35: P4's dot goes undetected and P4 takes the dot of P3, which
    # the tracker lost there; the left view saw both right
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    uv["right"][30:36, 3] = true["right"][30:36, 2]
    uv["right"][30:36, 2] = np.nan
    flags["right"][30:36, 2] = MISSING
    dets = {v: [np.vstack([u[f], u[f, 2] + (0.0, -9.0)]) for f in range(len(u))]
            for v, u in true.items()}
    for f in range(30, 36):
        dets["right"][f] = np.delete(dets["right"][f], 3, axis=0)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["right"][30:36, 2], true["right"][30:36, 2])
    assert np.isnan(check.uv["right"][30:36, 3]).all()
    assert np.all(check.flags["right"][30:36, 3] == MISSING)
    assert check.reasons["given_back"] == 6


def test_a_dot_another_marker_holds_doubtfully_is_reclaimed_farther_than_the_refind_radius():
    # right view: P3 lost over its opening (frames 14-36), the lower lip pushed 24 mm
    # forward there (a depth the prediction interpolated over the gap misses by more than
    # the re-find radius, along the epipolar line); P4's dot goes undetected at frames
    # 22-27 and P4 takes P3's dot; the left view saw both right
    rig, group = _rig()
    _, world, helmet = _scene()
    p3, p4 = DEFAULT_MARKERS.index("P3"), DEFAULT_MARKERS.index("P4")
    forward = geometry.rotation_matrix(np.array([0.0, -np.radians(15), 0.0])) @ (0.0, 0.0, 1.0)
    world[:, p3] += 12 * (1 - np.cos(2 * np.pi * np.arange(len(world)) / FPS))[:, None] * forward
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    uv["right"][14:37, p3] = np.nan
    flags["right"][14:37, p3] = MISSING
    uv["right"][22:28, p4] = true["right"][22:28, p3]
    dets = {v: [u[f].copy() for f in range(len(u))] for v, u in true.items()}
    for f in range(22, 28):
        dets["right"][f] = np.delete(dets["right"][f], p4, axis=0)
    for reclaim in (StereoCheckSettings().reclaim_px, StereoCheckSettings().refind_px):
        check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets,
                             settings=StereoCheckSettings(reclaim_px=reclaim))
        if reclaim == StereoCheckSettings().refind_px:      # the re-find alone: a swap
            assert np.allclose(check.uv["right"][22:28, p4], true["right"][22:28, p3])
            assert (check.flags["right"][22:28, p4] & DOUBTFUL).all()
            continue
        assert np.allclose(check.uv["right"][22:28, p3], true["right"][22:28, p3])
        assert np.isnan(check.uv["right"][22:28, p4]).all()
        assert not (check.flags["left"][22:28, [p3, p4]] & DOUBTFUL).any()


def test_a_position_that_is_another_marker_in_the_other_view_is_a_swap():
    from analysis.capture.stereo_check import _on_another_markers_dot

    rig, group = _rig()
    _, world, _ = _scene(10)
    uv, _ = _views(rig, world)
    obs = np.stack([uv["left"], uv["right"]])
    obs[1, 4:7, 3] = obs[1, 4:7, 2]                  # right: P4 on P3's dot
    observed = np.isfinite(obs[..., 0])
    disagree = np.zeros(observed.shape[1:], bool)
    disagree[4:7, 3] = True
    disagree[8, 1] = True                            # disagreeing, but on no other marker
    hit, whose = _on_another_markers_dot(group, obs, observed, disagree, world, 2.0, 12.0)
    assert hit[1, 4:7, 3].all() and hit.sum() == 3
    assert (whose[1, 4:7, 3] == 2).all() and (whose >= 0).sum() == 3   # P3's dot
    far = world.copy()
    far[:, 2] += 30.0                                # P3 expected elsewhere: no swap
    assert not _on_another_markers_dot(group, obs, observed, disagree, far, 2.0, 12.0)[0].any()


def test_refinds_of_a_marker_its_view_never_tracked_are_doubtful_however_long_the_run():
    # the left view never sees P2b (its own track never held it); a tooth where P2b would
    # be agrees with the right view for 8 frames, as well as the markers do; P4, lost by the
    # left tracker for 20 frames and re-found there, is confirmed by its run
    rig, group = _rig()
    _, world, helmet = _scene()
    clean, flags = _views(rig, world)
    rng = np.random.default_rng(3)
    uv = {v: u + rng.normal(0.0, 0.2, u.shape) for v, u in clean.items()}
    p2b, p4 = DEFAULT_MARKERS.index("P2b"), DEFAULT_MARKERS.index("P4")
    tooth = uv["left"][:, p2b].copy()
    uv["left"][:, p2b] = np.nan
    flags["left"][:, p2b] = MISSING
    lost = uv["left"][:, p4].copy()
    uv["left"][20:40, p4] = np.nan
    flags["left"][20:40, p4] = MISSING
    dets = {"left": [np.delete(uv["left"][f], p2b, axis=0) for f in range(len(world))],
            "right": [uv["right"][f] for f in range(len(world))]}
    for f in range(20, 40):
        dets["left"][f] = np.vstack([dets["left"][f], lost[f]])
    for f in range(30, 38):
        dets["left"][f] = np.vstack([dets["left"][f], tooth[f]])
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["left"][30:38, p2b], tooth[30:38])
    assert (check.flags["left"][30:38, p2b] & DOUBTFUL).all()
    assert np.allclose(check.uv["left"][:, p4], lost)
    assert not (check.flags["left"][:, p4] & DOUBTFUL).any()


def test_a_lower_lip_seen_above_the_upper_lip_in_one_view_is_doubtful_there():
    # left view, frames 20-29: P3's track stuck on a dot above the mouth (a glint), while
    # the right view follows the lip
    from analysis.capture.headframe import fit_head_poses
    from analysis.capture.stereo_check import _lips_crossed_in_views

    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    p1, p3 = DEFAULT_MARKERS.index("P1"), DEFAULT_MARKERS.index("P3")
    uv["left"][20:30, p3] = uv["left"][20, p1] + (3.0, -25.0)
    poses = fit_head_poses(np.array(list(helmet.values())), world[:, 5:])
    obs = np.stack([uv["left"], uv["right"]])
    crossed = _lips_crossed_in_views(group, obs, poses.R, poses.t, p1, p3)
    assert crossed[0, 20:30].all() and crossed.sum() == 10
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert (check.flags["left"][20:30, p3] & DOUBTFUL).all()
    assert not (check.flags["left"][:20, p3] & DOUBTFUL).any()


def test_a_marker_whose_dot_another_column_holds_is_blamed_in_that_view():
    # scene 1616: the left P2b took P3's dot (frames 26-28), the left P3 a stray dot near
    # where a prediction across a long gap of the left P3 (frames 8-25) puts it, the right
    # P3 right; the left P3 is the wrong one, and takes its dot back from P2b
    from analysis.capture.headframe import to_world_frame
    from analysis.capture.stereo_check import _interpolate
    rig, group = _rig()
    head, _, helmet = _scene()
    opening = np.sin(np.pi * np.arange(22) / 22)                      # the lip opens, closes
    head[8:30, 2, 1] -= 12.0 * opening
    head[8:30, 3, 1] -= 7.2 * opening                                   # with the jaw
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(15), 0.0]))
    t0 = -R0 @ np.array([0.0, 22.0, 45.0])
    world = head @ R0.T + t0
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    gap = np.zeros(len(head), bool)
    gap[8:29] = True
    known = np.where(gap[:, None, None], np.nan, head)
    guess = _interpolate(known, np.isfinite(known[..., 0]), 25)       # across the gap
    stray = cams.project(to_world_frame(guess[:, :3], np.broadcast_to(R0, (len(head), 3, 3)),
                                        np.broadcast_to(t0, (len(head), 3))), rig["left"])[:, 2]
    uv["left"][8:26, 2] = np.nan
    flags["left"][8:26, 2] = MISSING
    uv["left"][26:29, 2] = stray[26:29]
    uv["left"][26:29, 4] = true["left"][26:29, 2]
    dets = {v: [u[f] for f in range(len(u))] for v, u in true.items()}
    for f in range(26, 29):
        dets["left"][f] = np.vstack([dets["left"][f], stray[f]])
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    got = check.uv["left"]
    assert np.linalg.norm(stray[26:29] - true["left"][26:29, 2], axis=-1).min() > 3.0
    assert np.allclose(got[26:29, 2], true["left"][26:29, 2])
    assert np.allclose(got[26:29, 4], true["left"][26:29, 4])          # its own dot again
    print({k: v for k, v in check.reasons.items() if v}); assert check.reasons["given_back"] == 3
    assert not (check.flags["right"][26:29, 2] & DOUBTFUL).any()


def test_a_helmet_point_a_view_holds_in_a_few_frames_only_is_left_missing_there():
    # scene 8540: the right view never sees R10 (behind the face), yet its R10 track took
    # P2's dot in 4 frames, one of them right where the pose puts R10
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    r10 = DEFAULT_MARKERS.index("R10")
    uv["right"][:, r10] = np.nan
    flags["right"][:, r10] = MISSING
    uv["right"][[20, 24, 26], r10] = uv["right"][[20, 24, 26], 1]
    flags["right"][[20, 24, 26], r10] = 0
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.isnan(check.uv["right"][:, r10]).all()
    assert (check.flags["right"][:, r10] == MISSING).all()
    assert check.reasons["unseen"] == 3
    assert np.allclose(check.uv["right"][:, 1], uv["right"][:, 1])      # P2 keeps its dot
    # ... not a helmet point the view sees in more frames than a confirming run
    uv["right"][10:20, r10] = _views(rig, world)[0]["right"][10:20, r10]
    flags["right"][10:20, r10] = 0
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert check.reasons["unseen"] == 0
    assert np.allclose(check.uv["right"][10:20, r10], uv["right"][10:20, r10])


def test_a_helmet_point_a_view_rarely_holds_must_sit_at_its_projection():
    # rig 311: the right view does not see R7, yet its R7 track holds another dot in 8
    # frames, 1.6-3 px from where the pose puts R7 (under the 3 px of the rigid check)
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    rng = np.random.default_rng(2)
    for v in uv:
        uv[v] += rng.normal(0.0, 0.05, uv[v].shape)
    r7 = DEFAULT_MARKERS.index("R7")
    own = uv["right"][:, r7].copy()
    uv["right"][:, r7] = np.nan
    flags["right"][:, r7] = MISSING
    uv["right"][10:18, r7] = own[10:18] + (2.0, 0.0)
    flags["right"][10:18, r7] = 0
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert (check.flags["right"][10:18, r7] & DOUBTFUL).all()
    # ... on its own dot it is not doubtful
    uv["right"][10:18, r7] = own[10:18]
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert not (check.flags["right"][10:18, r7] & DOUBTFUL).any()


def test_a_chin_only_one_view_sees_is_doubtful_where_it_leaves_the_jaw():
    # rig 333: the left view never sees the chin (P4); in frames 30-44 the right P4 sits on
    # a highlight halfway towards the lower lip (there 12 px off). Nothing triangulates it,
    # so only the jaw, which carries both, tells: the lip-chin distance is half its median
    rig, group = _rig()
    _, world, helmet = _scene(90)
    uv, flags = _views(rig, world)
    p3, p4 = DEFAULT_MARKERS.index("P3"), DEFAULT_MARKERS.index("P4")
    uv["left"][:, p4] = np.nan
    flags["left"][:, p4] = MISSING
    step = uv["right"][:, p3] - uv["right"][:, p4]
    uv["right"][30:45, p4] += 0.5 * step[30:45]
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert (check.flags["right"][30:45, p4] & DOUBTFUL).all()
    assert not (check.flags["right"][:30, p4] & DOUBTFUL).any()
    # the lower lip, which both views see and triangulate, is not blamed
    assert not (check.flags["right"][:, p3] & DOUBTFUL).any()
    assert check.reasons["jaw_span"] == 15
    from analysis.capture.plausible import jaw_span_outliers

    off = jaw_span_outliers(uv["right"][:, p3], uv["right"][:, p4])
    assert off[30:45].all() and off.sum() == 15
    uv["right"][40, p3] = np.nan                     # a frame without the lip: no judgement
    assert not jaw_span_outliers(uv["right"][:, p3], uv["right"][:, p4])[40]


def test_a_fill_between_dots_unlike_the_marker_is_doubtful_too():
    # rig 333's right chin again, which the left view never sees: on a highlight near its
    # dot in frames 40-44 and 47-51 (three times its area, brighter), filled in 45-46. The
    # highlight's positions are doubtful for their look; the fill between them, made from
    # them, is no better
    from analysis.capture.detect import compact_looks
    from analysis.capture.tracking import FrameDots

    rig, group = _rig()
    _, world, helmet = _scene(120)
    uv, flags = _views(rig, world)
    n, m = flags["left"].shape
    p4 = DEFAULT_MARKERS.index("P4")
    uv["left"][:, p4] = np.nan
    flags["left"][:, p4] = MISSING
    clean = {v: u.copy() for v, u in uv.items()}
    area = {v: np.full((n, m), 30.0) for v in uv}
    contrast = {v: np.full((n, m), 150.0) for v in uv}
    glint = np.r_[40:45, 47:52]
    clean["right"][glint, p4] += (2.0, -1.5)
    area["right"][glint, p4], contrast["right"][glint, p4] = 90.0, 230.0
    uv["right"][40:52, p4] += (2.0, -1.5)
    flags["right"][45:47, p4] = FILLED
    clean["right"][45:47, p4] = np.nan                  # the chin's own dot undetected there
    dets = {v: FrameDots() for v in uv}
    for v, u in clean.items():
        for f in range(n):
            ok = np.isfinite(u[f, :, 0])
            dets[v].append((u[f][ok], compact_looks(area[v][f][ok], contrast[v][f][ok],
                                                    np.full(ok.sum(), 240.0))))
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    doubt = (check.flags["right"][:, p4] & DOUBTFUL) != 0
    assert doubt[glint].all()
    assert doubt[45:47].all()                                      # the fill between them
    assert not doubt[:38].any() and not doubt[54:].any()


def test_a_return_from_a_gap_the_other_view_only_loosely_confirms_is_doubtful_with_its_run():
    # scene 454: the right P2, hidden for 23 frames, came back on a dot 11 px off along the
    # epipolar line, 0.6-0.9 px from the left P2 (its consistent positions 0.06), for four
    # frames (one filled) and was lost again. Here: back in frames 36-39 on a dot 4.5 px off
    # (2.5 mm nearer the left camera on its ray, 1.4 px off the line), 38 filled; the lower
    # lip back from a gap in the same frames on its own dot is not doubtful
    rig, group = _rig()
    _, world, helmet = _scene(90)
    uv, flags = _views(rig, world)
    p2, p3 = DEFAULT_MARKERS.index("P2"), DEFAULT_MARKERS.index("P3")
    left, right = group.cameras
    ray = world[:, p2] - left.center
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    wrong = right.project(world[:, p2] - 2.5 * ray)
    line = wrong - uv["right"][:, p2]
    assert (np.linalg.norm(line[36:40], axis=1) > 4.0).all()
    wrong += 1.4 * np.stack([-line[:, 1], line[:, 0]], axis=1) / \
        np.linalg.norm(line, axis=1, keepdims=True)
    for j in (p2, p3):
        uv["right"][20:36, j] = np.nan
        flags["right"][20:36, j] = MISSING
    uv["right"][36:40, p2] = wrong[36:40]
    uv["right"][38, p2] = 0.5 * (wrong[37] + wrong[39])
    flags["right"][38, p2] = FILLED
    uv["right"][40:46, p2] = np.nan
    flags["right"][40:46, p2] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert (check.residual_px[[36, 37, 39], p2] > 0.5).all()
    doubt = (check.flags["right"] & DOUBTFUL) != 0
    assert np.flatnonzero(doubt[:, p2]).tolist() == [36, 37, 38, 39]
    assert not doubt[:, p3].any() and not (check.flags["left"] & DOUBTFUL).any()
    assert check.reasons["loose_return"] == 1


def test_a_position_nothing_confirms_between_two_doubtful_ones_is_doubtful():
    # scene 502's right P2, back from a gap on a dot 15 px off for frames 90-95: doubtful as
    # an uncertain return in 90 and for its residual in 92, but not in 91, where the left
    # P2 was filled and nothing triangulated it. Here: back on a dot 5 px off in 40
    # (uncertain), 41 with the left P2 filled, 42 with the left P2 measured, then lost again
    from analysis.markers import UNCERTAIN

    rig, group = _rig()
    _, world, helmet = _scene(90)
    uv, flags = _views(rig, world)
    p2 = DEFAULT_MARKERS.index("P2")
    uv["right"][20:40, p2] = np.nan
    flags["right"][20:40, p2] = MISSING
    uv["right"][40:43, p2] += (0.0, 5.0)
    flags["right"][40, p2] = UNCERTAIN
    uv["right"][43:60, p2] = np.nan
    flags["right"][43:60, p2] = MISSING
    flags["left"][41, p2] = FILLED
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    doubt = (check.flags["right"][:, p2] & DOUBTFUL) != 0
    assert np.flatnonzero(doubt).tolist() == [40, 41, 42]
    assert check.reasons["between_doubtful"] == 1
    # the left P2, measured alone between two of its own doubtful positions far apart, is not
    assert not (check.flags["left"][:, p2] & DOUBTFUL)[:40].any()


def test_a_column_on_another_marker_dot_for_a_run_gives_it_to_that_marker():
    # scene 539: the left P2b, which the left view never sees, on P3's dot for most of the
    # recording, the left P3 on other dots there (a glint): the left P3's typical dot is the
    # glint's, so P3's own dot, re-found from the right view, did not look like it. Here:
    # P2b on P3's dot in frames 20-99, P3 on a glint 9 px above it (three times its area)
    from analysis.capture.detect import compact_looks
    from analysis.capture.tracking import FrameDots

    rig, group = _rig()
    _, world, helmet = _scene(120)
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    n, m = flags["left"].shape
    p3, p2b = DEFAULT_MARKERS.index("P3"), DEFAULT_MARKERS.index("P2b")
    glint = true["left"][:, p3] + (0.0, -9.0)
    uv["left"][:, p2b] = np.nan
    flags["left"][:, p2b] = MISSING
    uv["left"][20:100, p2b] = true["left"][20:100, p3]
    flags["left"][20:100, p2b] = 0
    uv["left"][20:100, p3] = glint[20:100]
    dets = {v: FrameDots() for v in uv}
    for v, u in true.items():
        for f in range(n):
            d = np.delete(u[f], p2b, axis=0) if v == "left" else u[f]
            area, contrast = np.full(len(d), 30.0), np.full(len(d), 150.0)
            if v == "left" and 20 <= f < 100:
                d = np.vstack([d, glint[f]])
                area, contrast = np.r_[area, 90.0], np.r_[contrast, 230.0]
            dets[v].append((d, compact_looks(area, contrast, np.full(len(d), 240.0))))
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["left"][:, p3], true["left"][:, p3])
    assert np.isnan(check.uv["left"][:, p2b]).all()
    assert not (check.flags["left"][:, p3] & DOUBTFUL).any()
    assert check.reasons["given_back"] >= 80


def test_a_position_next_to_a_refind_that_jumps_off_its_path_is_doubtful():
    # scene 468's right P2, back from a gap on a dot 11 px off along the epipolar line
    # (frame 324, doubtful), filled, on it again in 327 (0.35 px residual, 6.5 mm off in 3D:
    # the running median there was of those two alone), re-found on its own dot in 328-329.
    # Here: back in frame 40 (uncertain), 41-42 filled, 43, on a dot 4 mm along the left
    # view's ray, missing in 44-45 (its dot detected), then its own (the face model, which
    # would flag the dot too, set aside)
    from analysis.markers import UNCERTAIN

    rig, group = _rig()
    _, world, helmet = _scene(90)
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    p2 = DEFAULT_MARKERS.index("P2")
    ray = world[:, p2] - group.cameras[0].center
    deep = world[:, p2] + 4.0 * ray / np.linalg.norm(ray, axis=1, keepdims=True)
    wrong = cams.project(deep[:, None], rig["right"])[:, 0]
    uv["right"][20:40, p2] = np.nan
    flags["right"][20:40, p2] = MISSING
    uv["right"][[40, 43], p2] = wrong[[40, 43]]
    flags["right"][40, p2] = UNCERTAIN
    flags["right"][41:43, p2] = FILLED
    uv["right"][41:43, p2] = wrong[41:43]
    uv["right"][44:46, p2] = np.nan
    flags["right"][44:46, p2] = MISSING
    dets = {v: [u[f] for f in range(len(u))] for v, u in true.items()}
    for f in (40, 43):
        dets["right"][f] = np.vstack([np.delete(dets["right"][f], p2, axis=0), wrong[f]])
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets,
                         settings=StereoCheckSettings(face_floor_mm=50.0))
    assert np.allclose(check.uv["right"][44:46, p2], true["right"][44:46, p2])
    doubt = (check.flags["right"][:, p2] & DOUBTFUL) != 0
    assert doubt[40] and doubt[43]
    assert not doubt[44:].any() and not (check.flags["left"][:, p2] & DOUBTFUL).any()


def test_a_helmet_point_is_refound_where_the_pose_puts_it_past_its_last_position():
    # scene 9005: the right R10, on its dot in 173-175 only there, held it in 173 alone; the
    # right P2, its own dot undetected, took R10's in 174-175. No prediction from the track
    # reaches past its last position; the pose puts R10 on that dot. Here: the right view
    # sees R10 in frames 10-19 and 30-32, its track holds 10-19 and 30, P2 on it in 31-32
    # (under the 3 frames in a row that give a face marker's dot to a helmet point by itself)
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    p2, r10 = DEFAULT_MARKERS.index("P2"), DEFAULT_MARKERS.index("R10")
    n = len(world)
    sees = np.zeros(n, bool)
    sees[10:20] = sees[30:33] = True
    held = sees.copy()
    held[31:33] = False
    uv["right"][~held, r10] = np.nan
    flags["right"][~held, r10] = MISSING
    uv["right"][31:33, p2] = true["right"][31:33, r10]
    dets = {v: [u[f] for f in range(n)] for v, u in true.items()}
    for f in range(n):
        gone = ([] if sees[f] else [r10]) + ([p2] if 31 <= f < 33 else [])
        dets["right"][f] = np.delete(true["right"][f], gone, axis=0)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["right"][30:33, r10], true["right"][30:33, r10])
    assert np.isnan(check.uv["right"][31:33, p2]).all()
    assert check.reasons["given_back"] == 2


def test_a_doubtful_face_marker_on_a_helmet_dot_off_its_path_leaves_it():
    # scene 582: the right P2, its own dot undetected in 4 frames, sat on R10's dot there
    # (0.2-0.3 px off R10's projection; the right view never tracks R10), 9 mm from its
    # path along the left P2's ray. Here: the right P2 on R10's dot in frames 30-31 (fewer
    # than the 3 in a row that give the dot to R10 by themselves), its own dot either side
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    p2, r10 = DEFAULT_MARKERS.index("P2"), DEFAULT_MARKERS.index("R10")
    uv["right"][:, r10] = np.nan
    flags["right"][:, r10] = MISSING
    uv["right"][30:32, p2] = true["right"][30:32, r10]
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.isnan(check.uv["right"][30:32, p2]).all()
    assert (check.flags["right"][30:32, p2] == MISSING).all()
    assert check.reasons["helmet_face_dot"] == 2
    assert np.allclose(check.uv["right"][:30, p2], true["right"][:30, p2])
    assert np.allclose(check.uv["right"][32:, p2], true["right"][32:, p2])
    # ... but a face marker on its own dot, on its path, where a helmet point hidden behind
    # it projects (R10 100 mm behind P2 on the right camera's ray) keeps it
    head, _, _ = _scene()
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(15), 0.0]))
    t0 = -R0 @ np.array([0.0, 22.0, 45.0])
    centre = R0.T @ (group.cameras[1].center - t0)
    rest = head[0, p2]
    head[:, r10] = rest + 100.0 * (rest - centre) / np.linalg.norm(rest - centre)
    uv, flags = _views(rig, head @ R0.T + t0)
    uv["right"][:, r10] = np.nan
    flags["right"][:, r10] = MISSING
    own = uv["right"][:, p2].copy()
    helmet = dict(zip(DEFAULT_MARKERS[5:], head[0, 5:]))
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.allclose(check.uv["right"][:, p2], own)
    assert check.reasons["helmet_face_dot"] == 0


def test_a_helmet_point_a_view_holds_in_single_sightings_only_is_left_missing_there():
    # scene 601: the left R13, behind P2b from there, held in 6 single frames over the
    # recording (over the 5 that leave it missing by their count), on P2b's dot where the
    # pose projects R13 or on others; the pose re-find then
    # took P2b's dot for it in 3 more. Here: the right R10 held in 6 single frames 10 apart,
    # filled between two, its dot detected in those frames and 3 more: left missing there
    # (the fill between kept, doubtful: interpolated from positions not its own)
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    r10 = DEFAULT_MARKERS.index("R10")
    n = len(world)
    held = np.zeros(n, bool)
    held[[5, 15, 25, 35, 45, 55]] = True
    filled = np.zeros(n, bool)
    filled[26:35] = True
    uv["right"][~(held | filled), r10] = np.nan
    flags["right"][~(held | filled), r10] = MISSING
    flags["right"][filled, r10] = FILLED
    dot = held.copy()
    dot[[20, 30, 40]] = True
    dets = {v: [u[f] for f in range(n)] for v, u in true.items()}
    for f in range(n):
        if not dot[f]:
            dets["right"][f] = np.delete(true["right"][f], [r10], axis=0)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.isnan(check.uv["right"][~filled, r10]).all()
    assert check.reasons["unseen"] == held.sum()
    assert (check.flags["right"][filled, r10] == FILLED | DOUBTFUL).all()  # from those
    # ... but one it holds in a run of 5 frames keeps its positions
    uv, flags = _views(rig, world)
    held[30:35] = True
    uv["right"][~held, r10] = np.nan
    flags["right"][~held, r10] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["right"][held, r10], true["right"][held, r10])


def _r10_behind_p2(above_mm=1.2):
    """The speech scene with R10 100 mm behind P2 on the right camera's ray, `above_mm`
    above it (1.2: about 1 px off in residual): the group, head-frame points, both views'
    tracks and flags, the true positions, and P2's and R10's columns."""
    rig, group = _rig()
    head, _, _ = _scene()
    p2, r10 = DEFAULT_MARKERS.index("P2"), DEFAULT_MARKERS.index("R10")
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(15), 0.0]))
    t0 = -R0 @ np.array([0.0, 22.0, 45.0])
    centre = R0.T @ (group.cameras[1].center - t0)
    rest = head[0, p2]
    ray = (rest - centre) / np.linalg.norm(rest - centre)
    head[:, r10] = rest + 100.0 * ray + np.array([0.0, above_mm, 0.0])
    uv, flags = _views(rig, head @ R0.T + t0)
    return group, head, uv, flags, {v: u.copy() for v, u in uv.items()}, p2, r10


def test_a_helmet_point_is_not_refound_on_a_dot_the_other_view_pairs_with_a_face_marker():
    # scene issue814 (with the mouth corner's edge-on dot detected): the right R10, behind
    # the head from there, held P2's dot (its track's only dots), filled between; where its
    # fill sat on P2's dot the right P2 was not re-found, and the pose re-find put R10 on
    # it (1.2-1.9 px with the left R10, 0.05-0.3 px with the left P2). Here: R10 100 mm
    # behind P2 on the right camera's ray, 1.2 mm above it (about 1 px off in residual);
    # the right track on P2's dot as R10 in frames 20-45, filled over 30-35, P2 never
    # tracked there
    group, head, uv, flags, true, p2, r10 = _r10_behind_p2()
    n = len(head)
    uv["right"][:, [p2, r10]] = np.nan
    flags["right"][:, [p2, r10]] = MISSING
    uv["right"][20:46, r10] = true["right"][20:46, p2]
    flags["right"][20:46, r10] = 0
    flags["right"][30:36, r10] = FILLED
    dets = {v: [u[f] for f in range(n)] for v, u in true.items()}
    for f in range(n):
        gone = [r10] + ([] if 20 <= f < 46 else [p2])
        dets["right"][f] = np.delete(true["right"][f], gone, axis=0)
    helmet = dict(zip(DEFAULT_MARKERS[5:], head[0, 5:]))
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    # R10's fill stays a fill (doubtful), not measured on P2's dot
    assert ((check.flags["right"][30:36, r10] & FILLED) != 0).all()


def test_a_face_marker_is_not_relinked_on_a_dot_the_other_view_pairs_with_a_helmet_point():
    # scene 745 (with the mouth corner's edge-on dot detected): the right P2, turned away
    # out of sight, on R10's dot for 16 frames (0.7-1.8 px with the left P2, 0.07-0.14 px
    # with the left R10), doubtful there; the re-link gave it the same dot, measured, and
    # R10's re-find found it taken. Here: R10 100 mm behind P2 on the right camera's ray,
    # 1.2 mm above it; the right P2 on R10's dot in frames 30-39, its own undetected there
    group, head, uv, flags, true, p2, r10 = _r10_behind_p2()
    n = len(head)
    uv["right"][30:40, p2] = true["right"][30:40, r10]
    uv["right"][30:40, r10] = np.nan
    flags["right"][30:40, r10] = MISSING
    dets = {v: [u[f] for f in range(n)] for v, u in true.items()}
    for f in range(30, 40):
        dets["right"][f] = np.delete(true["right"][f], [p2], axis=0)
    helmet = dict(zip(DEFAULT_MARKERS[5:], head[0, 5:]))
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["right"][30:40, r10], true["right"][30:40, r10])
    assert np.isnan(check.uv["right"][30:40, p2]).all()
    assert check.reasons["given_back"] == 10


def test_a_helmet_point_on_a_dot_far_smaller_than_the_view_helmet_dots_is_missing_there():
    # scene issue814 (with the mouth corner's edge-on dot detected): the right R10, behind
    # the head from there, held P2's sliver of a dot (7-10 px; that view's helmet dots
    # 51-66 px) where the pose projects R10, pairing with the left R10 to 0.03-0.3 px.
    # Here: the right view's helmet dots 60 px, the face's 30, R10's 8 px in frames 30-34
    rig, group = _rig()
    _, world, helmet = _scene()
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    r10 = DEFAULT_MARKERS.index("R10")

    def area(v, f):
        a = [30] * 5 + [60] * 15
        if v == "right" and 30 <= f < 35:
            a[r10] = 8
        return a
    dets = looking_dets(true, area)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.isnan(check.uv["right"][30:35, r10]).all()             # not re-found either
    assert (check.flags["right"][30:35, r10] == MISSING).all()
    assert np.allclose(check.uv["right"][:30, r10], true["right"][:30, r10])
    assert np.allclose(check.uv["right"][35:, r10], true["right"][35:, r10])
    assert check.reasons["unseen"] == 5


@pytest.mark.parametrize("dot_area", [25, 90])
def test_a_helmet_point_hidden_behind_a_face_marker_is_not_refound_on_its_dot(dot_area):
    # issue1119: the right R10, behind P2 from there (held in a few frames elsewhere), was
    # re-found on P2's 25 px dot, 0.26 px with the left R10, where the left P2 was hidden
    # and the right P2, alone on a helmet point's projection, doubtful (that view's helmet
    # dots 94 px, P2's 22): P2 gave the dot back. Here: R10 100 mm behind P2 on the right
    # camera's ray, 1.2 mm above it, held by the right view in frames 45-54 only; the left
    # P2 hidden in frames 30-32; face dots 25 px, helmet dots 90. A dot of the face's size
    # stays P2's; one of the helmet's size is R10's (the rule asks the dot's look).
    group, head, uv, flags, true, p2, r10 = _r10_behind_p2()
    seen = np.zeros(len(head), bool)
    seen[45:55] = True
    uv["right"][~seen, r10] = np.nan
    flags["right"][~seen, r10] = MISSING
    uv["left"][30:33, p2] = np.nan
    flags["left"][30:33, p2] = MISSING
    dets = looking_dets(uv, lambda v, f: [dot_area if j == p2 else 25 if j < 5 else 90
                                          for j in range(len(DEFAULT_MARKERS))])
    helmet = dict(zip(DEFAULT_MARKERS[5:], head[0, 5:]))
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    if dot_area == 25:
        assert np.allclose(check.uv["right"][30:33, p2], true["right"][30:33, p2])
        assert np.isnan(check.uv["right"][30:33, r10]).all()
        assert check.reasons["given_back"] == 0
    else:
        assert np.allclose(check.uv["right"][30:33, r10], true["right"][30:33, p2])
        assert check.reasons["given_back"] == 3
