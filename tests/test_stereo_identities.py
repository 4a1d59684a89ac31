"""Face marker identities one view gives otherwise than the other: found from the pairings
that triangulate, the view to rename decided by the face's layout, renamed (scenes 1893,
8709 without labels: the left view's undetected chin dot, P2 and P3 named P3 and P4)."""

import numpy as np
import pytest

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.stereo_check import check_stereo
from analysis.capture.stereo_identities import layout_violations
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL, MISSING
from analysis.simulate import cameras as cams, geometry
from _track_helpers import looking_dets

FPS = 30.0
P1, P2, P3, P4, P2B = (DEFAULT_MARKERS.index(m) for m in ("P1", "P2", "P3", "P4", "P2b"))


def _setup(n=80):
    rig = cams.make_rig(distance_mm=1100, focal_px=1700, angle_deg=85, distortion=0.1,
                        elevation_deg=3, size=(720, 576), rng=np.random.default_rng(5))
    group = CameraGroup([Camera.from_dict(v, rig[v].to_dict()) for v in ("left", "right")])
    helmet = geometry.default_helmet()
    t = np.arange(n) / FPS
    head = np.empty((n, 20, 3))
    head[:, :5] = geometry.default_face().rest
    head[:, P3, 1] -= 6 * (1 - np.cos(2 * np.pi * 0.8 * t))
    head[:, P4, 1] -= 4 * (1 - np.cos(2 * np.pi * 0.8 * t))
    head[:, 5:] = helmet
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(12), 0.0]))
    world = head @ R0.T - R0 @ np.array([0.0, 22.0, 45.0])
    uv = {v: cams.project(world, rig[v]) for v in ("left", "right")}
    flags = {v: np.zeros((n, 20), np.uint8) for v in uv}
    return group, dict(zip(DEFAULT_MARKERS[5:], helmet)), uv, flags


def _shift_names(uv, flags, view):
    """`view` misses its chin dot and names P2, P3 as P3, P4."""
    truth = uv[view].copy()
    uv[view][:, P3], uv[view][:, P4] = truth[:, P2], truth[:, P3]
    uv[view][:, P2] = np.nan
    flags[view][:, P2] = MISSING
    return truth


def test_the_face_layout_rules():
    rest = geometry.default_face().rest
    names = ["P1", "P2", "P3", "P4", "P2b"]
    assert layout_violations(dict(zip(names, rest))) == 0
    # the left view's naming of scene 1893: the mouth corner as P3, the lower lip as P4
    assert layout_violations({"P1": rest[0], "P3": rest[1], "P4": rest[2]}) >= 1
    assert layout_violations({"P1": rest[0], "P2": rest[1], "P3": rest[2]}) == 0


@pytest.mark.parametrize("wrong", ["left", "right"])
def test_a_view_that_named_the_mouth_dots_shifted_is_renamed(wrong):
    group, helmet, uv, flags = _setup()
    right_view = "right" if wrong == "left" else "left"
    truth = _shift_names(uv, flags, wrong)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    got = check.uv[wrong]
    assert np.allclose(got[:, P2], truth[:, P2]) and np.allclose(got[:, P3], truth[:, P3])
    assert np.isnan(got[:, P4]).all() and (check.flags[wrong][:, P4] == MISSING).all()
    assert check.reasons["renamed"] == 2 * len(got)
    assert not (check.flags[wrong][:, [P2, P3]] & DOUBTFUL).any()
    assert np.array_equal(check.uv[right_view], uv[right_view])


def test_views_that_agree_are_not_renamed():
    group, helmet, uv, flags = _setup()
    # a brief swap of two markers in one view (5 frames) is the swap check's, not a renaming
    uv["left"][30:35, [P1, P3]] = uv["left"][30:35, [P3, P1]]
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert check.reasons["renamed"] == 0




def test_a_helmet_point_hidden_behind_a_face_marker_gives_the_dot_to_it():
    # the left view's R13 track held P1's dot (R13 right behind P1 there, hidden), and
    # left P1 is missing: the dot triangulates with the right view's P1 at a point 100 mm
    # nearer the camera than the head pose puts R13; the dot is P1's, R13 missing
    group, helmet, uv, flags = _setup()
    r13 = DEFAULT_MARKERS.index("R13")
    truth = uv["left"][:, P1].copy()
    uv["left"][:, r13] = truth
    uv["left"][:, P1] = np.nan
    flags["left"][:, P1] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.allclose(check.uv["left"][:, P1], truth)
    assert np.isnan(check.uv["left"][:, r13]).all()
    assert check.reasons["helmet_face_dot"] == len(truth)
    assert not (check.flags["left"][:, P1] & DOUBTFUL).any()


def test_a_face_marker_on_a_helmet_point_dot_gives_it_to_the_helmet_point():
    # the right view's P2 track took R10's dot for 12 frames (R10 lost there): R10's dot,
    # where the head pose projects it, disagrees with the left view's P2
    group, helmet, uv, flags = _setup()
    r10 = DEFAULT_MARKERS.index("R10")
    dot = uv["right"][:, r10].copy()
    uv["right"][40:52, P2] = dot[40:52]
    uv["right"][40:52, r10] = np.nan
    flags["right"][40:52, r10] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.allclose(check.uv["right"][40:52, r10], dot[40:52])
    assert np.isnan(check.uv["right"][40:52, P2]).all()
    assert check.reasons["helmet_face_dot"] == 12
    # a face marker measured right where a helmet point behind it projects keeps its dot
    group, helmet, uv, flags = _setup()
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert check.reasons["helmet_face_dot"] == 0


def _corner_scene(n=80, below_mm=0.0, sway_mm=3.0):
    """`_setup`'s rig with the mouth corner P2 moving `sway_mm` sideways and back, and the
    helmet's R10 100 mm behind P2's rest place (`below_mm` under it) on the right camera's
    ray (the right view does not see R10 there: P2 hides it)."""
    rig = cams.make_rig(distance_mm=1100, focal_px=1700, angle_deg=85, distortion=0.1,
                        elevation_deg=3, size=(720, 576), rng=np.random.default_rng(5))
    group = CameraGroup([Camera.from_dict(v, rig[v].to_dict()) for v in ("left", "right")])
    t = np.arange(n) / FPS
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(12), 0.0]))
    t0 = -R0 @ np.array([0.0, 22.0, 45.0])
    head = np.empty((n, 20, 3))
    head[:, :5] = geometry.default_face().rest
    head[:, P2, 0] += sway_mm * np.sin(2 * np.pi * 0.8 * t)
    helmet = geometry.default_helmet().copy()
    r10 = DEFAULT_MARKERS.index("R10")
    centre = R0.T @ (group.cameras[1].center - t0)             # the right camera, head frame
    rest = geometry.default_face().rest[P2] - np.array([0.0, below_mm, 0.0])
    helmet[r10 - 5] = rest + 100.0 * (rest - centre) / np.linalg.norm(rest - centre)
    head[:, 5:] = helmet
    world = head @ R0.T + t0
    uv = {v: cams.project(world, rig[v]) for v in ("left", "right")}
    flags = {v: np.zeros((n, 20), np.uint8) for v in uv}
    return group, dict(zip(DEFAULT_MARKERS[5:], helmet)), uv, flags


def test_a_helmet_point_on_a_moving_mouth_corner_dot_gives_it_to_the_corner():
    # scene 1374: the right view never tracked P2 and never sees R10 (behind P2); its R10
    # track took P2's dot, up to 3 px from where the head pose puts R10 as the lip moves
    group, helmet, uv, flags = _corner_scene()
    r10 = DEFAULT_MARKERS.index("R10")
    dot = uv["right"][:, P2].copy()
    uv["right"][:, r10] = dot
    uv["right"][:, P2] = np.nan
    flags["right"][:, P2] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    # ... the dot is P2's where it lies off R10's projection (not where the lip passes it)
    off = np.linalg.norm(dot - check.uv["right"][:, P2], axis=-1) < 1e-6
    moved = np.isnan(check.uv["right"][:, r10][:, 0])
    assert moved.sum() >= 0.8 * len(dot) and np.array_equal(off, moved)
    assert check.reasons["helmet_face_dot"] == moved.sum()


def test_a_helmet_point_on_its_own_dot_behind_a_lost_mouth_corner_keeps_it():
    # scenes 1471, 5107: the corner turned away, the right view sees R10 on its own dot,
    # which lies on the left P2's epipolar line: R10 keeps it (at its projection)
    group, helmet, uv, flags = _corner_scene()
    r10 = DEFAULT_MARKERS.index("R10")
    own = uv["right"][:, r10].copy()
    uv["right"][:, P2] = np.nan
    flags["right"][:, P2] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.allclose(check.uv["right"][:, r10], own)
    assert check.reasons["helmet_face_dot"] == 0


def test_two_corners_that_only_share_an_epipolar_line_are_not_renamed():
    # rig 309: the left view never sees P2b, the right never P2; the left P2 and the right
    # P2b lie at about the same height, so they triangulate within the residual limit
    # (1.0-1.5 px here), far above the 0.05 px at which the views' own pairings agree
    group, helmet, uv, flags = _setup()
    rng = np.random.default_rng(3)
    for v in uv:
        uv[v] += rng.normal(0.0, 0.05, uv[v].shape)
    uv["right"][:, P2B, 1] += 2.0
    for v, gone in (("left", P2B), ("right", P2)):
        uv[v][:, gone] = np.nan
        flags[v][:, gone] = MISSING
    from analysis.capture.stereo_check import reproject_residuals
    _, cross = reproject_residuals(group, np.stack([uv["left"][:, P2], uv["right"][:, P2B]]))
    assert 0.5 < np.median(cross) < 2.0                  # the residual limit does not tell
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert check.reasons["renamed"] == 0
    assert np.array_equal(check.uv["left"][:, P2], uv["left"][:, P2])
    assert np.isnan(check.uv["left"][:, P2B]).all()


def test_a_rarely_seen_helmet_point_on_its_own_dot_under_a_lost_corner_keeps_it():
    # scene issue826: the right view never tracks P2; R10, 100 mm behind P2 on the right
    # camera's ray, shows in a few frames, 0.6 px from where the head pose puts it (the
    # pose's error there); its dot pairs with the left R10 (0.0 px) better than with the
    # left P2 (0.8 px, within the residual limit): neither the helmet-face owners nor a
    # re-find of P2 takes it from R10
    group, helmet, uv, flags = _corner_scene(below_mm=1.0)
    r10 = DEFAULT_MARKERS.index("R10")
    held = np.zeros(len(uv["right"]), bool)
    held[36:42] = True
    uv["right"][:, P2] = np.nan
    flags["right"][:, P2] = MISSING
    uv["right"][~held, r10] = np.nan
    flags["right"][~held, r10] = MISSING
    own = uv["right"][:, r10].copy()
    helmet["R10"] = np.asarray(helmet["R10"]) + np.array([0.0, 0.4, 0.0])
    dets = {v: [u[np.isfinite(u[:, 0])] for u in uv[v]] for v in uv}
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["right"][held, r10], own[held])
    assert np.isnan(check.uv["right"][:, P2]).all()
    assert check.reasons["helmet_face_dot"] == 0


def test_a_brief_sighting_of_a_face_marker_on_a_helmet_point_dot_gives_it_back():
    # issue810: the right P2, its own dot undetected at a grazing angle, on R10's dot in one
    # frame between gaps of 8 frames, 7.2 px from the left P2's: no run of the track
    # confirms it. Here: the right view loses P2 in frames 10-69 but for frame 40, on R10's
    # dot there (no path of P2 reaches it), R10 lost there
    group, helmet, uv, flags = _setup()
    r10 = DEFAULT_MARKERS.index("R10")
    dot = uv["right"][40, r10].copy()
    uv["right"][10:70, P2] = np.nan
    flags["right"][10:70, P2] = MISSING
    uv["right"][40, P2] = dot
    flags["right"][40, P2] = 0
    uv["right"][40, r10] = np.nan
    flags["right"][40, r10] = MISSING
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.isnan(check.uv["right"][40, P2]).all()
    assert np.allclose(check.uv["right"][40, r10], dot)
    assert check.reasons["helmet_face_dot"] == 1


def test_a_face_marker_on_its_own_dot_before_a_helmet_point_the_view_never_holds_keeps_it():
    # issue845 (issue-like seed 845): the left R13, right behind P2 from that camera, never
    # held by the left track; the left P2 on its own dot, disagreeing with the other view's
    # P2 for 4 frames (that view's P2 off): the dot stays P2's. Here: the right view never
    # holds R10 (P2 hides it; its dot within 1 px of R10's projection in frames 36-39), the
    # left P2 is 6 px off in those 4 frames
    group, helmet, uv, flags = _corner_scene()
    r10 = DEFAULT_MARKERS.index("R10")
    uv["right"][:, r10] = np.nan
    flags["right"][:, r10] = MISSING
    own = uv["right"][:, P2].copy()
    uv["left"][36:40, P2] += (0.0, 6.0)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert np.allclose(check.uv["right"][:, P2], own)
    assert np.isnan(check.uv["right"][:, r10]).all()
    assert check.reasons["helmet_face_dot"] == 0


@pytest.mark.parametrize("helmet_sized", [True, False])
def test_a_face_marker_back_on_a_helmet_sized_dot_the_view_never_held_gives_it_back(
        helmet_sized):
    # issue957: the right P2, back from a 13-frame gap onto R10's dot as R10 came into view
    # (68 px against P2's 11-14), held it for 29 frames, the right view never holding R10;
    # P2's own dot detected beside it. Here: the right P2 lost in frames 20-29 and on R10's
    # dot in 30-59 (helmet dots 60 px, face dots 12): the dot is R10's and P2 is re-found
    # on its own. A dot of the face's size stays P2's (issue845's rule: a helmet point the
    # view never holds is hidden, and a lone disagreement run is no evidence).
    group, helmet, uv, flags = _setup()
    r10 = DEFAULT_MARKERS.index("R10")
    true = {v: u.copy() for v, u in uv.items()}
    areas = [12] * 5 + [60] * 15

    def area(v, f):
        a = list(areas)
        if not helmet_sized:
            a[r10] = 12
        return a
    dets = looking_dets(true, area)
    uv["right"][:, r10] = np.nan
    flags["right"][:, r10] = MISSING
    uv["right"][20:30, P2] = np.nan
    flags["right"][20:30, P2] = MISSING
    uv["right"][30:60, P2] = true["right"][30:60, r10]
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    if helmet_sized:
        assert np.allclose(check.uv["right"][30:60, r10], true["right"][30:60, r10])
        assert check.reasons["helmet_face_dot"] == 30
        assert np.allclose(check.uv["right"][30:60, P2], true["right"][30:60, P2])
        assert not (check.flags["right"][30:60, P2] & DOUBTFUL).any()
    else:
        assert check.reasons["helmet_face_dot"] == 0
        assert np.isnan(check.uv["right"][30:60, r10]).all()


@pytest.mark.parametrize("turned_away", [True, False])
def test_a_corner_turned_away_before_a_helmet_point_on_its_ray_gives_the_dot_to_it(
        turned_away):
    # issue1142: the right P2, turned away (7-10 px), then on R10's dot (47-50 px; that
    # view's helmet dots 57) for 5 frames as R10, right behind P2 on the right camera's
    # ray, came into view: the dot paired with the left P2 within 0.6 px, and only its
    # look tells. Here: P2 still, R10 behind it on the right camera's ray, the right view
    # never holding R10; in frames 30-39 the right P2's dot is R10's (50 px against P2's
    # 8; helmet dots 60). The same track on P2's own dot throughout stays P2's.
    group, helmet, uv, flags = _corner_scene(sway_mm=0.0)
    r10 = DEFAULT_MARKERS.index("R10")
    true = {v: u.copy() for v, u in uv.items()}
    swapped = np.zeros(len(uv["right"]), bool)
    if turned_away:
        swapped[30:40] = True
    uv["right"][swapped, P2] = true["right"][swapped, r10]
    uv["right"][:, r10] = np.nan
    flags["right"][:, r10] = MISSING

    def area(v, f):
        a = [8] * 5 + [60] * 15
        if v == "right" and swapped[f]:
            a[P2] = 50
        return a
    looking = {v: u.copy() for v, u in true.items()}
    looking["right"][:, r10] = np.nan                       # one dot there: P2's, or R10's
    dets = looking_dets(looking, area)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    if turned_away:
        assert np.allclose(check.uv["right"][30:40, r10], true["right"][30:40, r10])
        assert np.isnan(check.uv["right"][30:40, P2]).all()
        assert check.reasons["helmet_face_dot"] == 10
    else:
        assert np.isnan(check.uv["right"][:, r10]).all()
        assert check.reasons["helmet_face_dot"] == 0
