"""Identification of R1..R15 without labels on rigs other than the nominal one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from _media_helpers import StillStereoMedia

from analysis.capture.cameras import Camera
from analysis.capture.helmet_id import identify_on_any_rig, identify_view
from analysis.errors import WorkbenchError
from analysis.simulate.cameras import look_at

ROOT = Path(__file__).resolve().parents[1]


def _layout(rng) -> np.ndarray:
    """Another helmet: the simulator's layout, each point moved by 6 mm (sd per axis)."""
    from analysis.simulate.geometry import default_helmet
    return default_helmet() + rng.normal(0, 6.0, (15, 3))


MOUTH = np.array([[0, -20, 95], [25, -35, 85], [-25, -35, 85], [0, -45, 95], [0, -75, 90]])
"""P1, P2 (the speaker's left), P2b, P3, P4 in the head frame, mm."""


def _scene(rng, helmet, az, el, dist, f, size=(720, 576), k1=0.12, camera=False):
    """The dots one camera sees: the visible helmet points (distorted), five mouth dots
    and four stray blobs, shuffled; and the row of each helmet point (-1 hidden); with
    `camera`, the camera and the head's turn too."""
    yaw = np.radians(rng.uniform(-10, 10))
    Ry = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    a, e = np.radians(az), np.radians(el)
    centre = dist * np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
    R = look_at(centre, np.array([0.0, rng.uniform(-20, 20), rng.uniform(0, 40)]),
                roll=np.radians(rng.uniform(-3, 3)))
    K = np.array([[f, 0, size[0] / 2 + rng.uniform(-8, 8)],
                  [0, f, size[1] / 2 + rng.uniform(-8, 8)], [0, 0, 1]])
    cam = Camera(name="x", K=K, dist=[-k1, 0.6 * k1, 0, 0, 0], R=R @ Ry, t=-R @ centre, size=size)
    uv = cam.project(helmet)
    vis = (helmet @ Ry.T) @ (centre / dist) > -60          # facing the camera
    vis &= np.all((uv > 5) & (uv < np.array(size) - 5), axis=1)
    extra = np.vstack([cam.project(MOUTH @ Ry.T), rng.uniform([0, 0], size, (4, 2))])
    cands = np.vstack([uv[vis], extra]) + rng.normal(0, 0.1, (int(vis.sum()) + 9, 2))
    perm = rng.permutation(len(cands))
    truth = np.full(len(helmet), -1)
    truth[np.flatnonzero(vis)] = np.argsort(perm)[:vis.sum()]
    if camera:
        return cands[perm], truth, cam, Ry
    return cands[perm], truth


RIGS = [  # azimuth (deg off the midline, + the speaker's left), elevation, distance mm, f px
    (30, 0, 1300, 2200), (-30, 4, 1000, 1500), (45, -5, 800, 1300), (-48, 2, 1000, 1800),
    (60, 5, 1500, 2300), (-60, -3, 700, 1150), (42, 3, 1100, 2100), (-55, 0, 1600, 2900),
]


@pytest.mark.parametrize("az, el, dist, f", RIGS)
def test_identified_on_rigs_far_from_the_nominal_one(az, el, dist, f):
    rng = np.random.default_rng(abs(az) * 7 + dist)
    helmet = _layout(rng)
    cands, truth = _scene(rng, helmet, az, el, dist, f)
    got = identify_on_any_rig(cands, helmet)
    visible = truth >= 0
    assert np.all(got.index[visible] == truth[visible])          # every visible point, right
    assert int(((got.index >= 0) & ~visible).sum()) <= 1          # at most one hidden point


def test_failure_says_what_to_click_and_names_files_that_exist(tmp_path):
    from _media_helpers import moving_markers, write_dot_session
    from analysis.capture.identify import identify_session
    from analysis.session.manifest import load_session

    paths = {"left": moving_markers(6, seed=1), "right": moving_markers(6, seed=2)}
    folder = write_dot_session(tmp_path / "s", paths, start_frames=(0, 2))
    (folder / "labels.json").unlink()
    with pytest.raises(WorkbenchError) as err:
        identify_session(load_session(folder))
    text = str(err.value)
    assert "frame 2" in text and "'Label by clicking'" in text and "docs/formats.md" in text
    assert "docs/identification.md" in text and "0.8-1.8 m" in text     # the range tested
    assert ("(left.avi)" in text) or ("(right.avi)" in text)            # the video to click in
    assert str(folder / "labels.json") not in text        # no path to a file that is not there
    assert err.value.path == folder
    # a helmet of another layout than the nominal, without a 'face' entry: its frame was
    # taken as the head frame, and the message names the entry that would place the mouth
    assert "not the nominal one" in text and "add 'face'" in text and "helmet.json" in text


def test_too_few_dots_is_a_clear_error():
    with pytest.raises(WorkbenchError, match="only 3 dots detected"):
        identify_on_any_rig(np.zeros((3, 2)), np.zeros((15, 3)))
    with pytest.raises(WorkbenchError):
        identify_view(np.random.default_rng(0).uniform(0, 700, (20, 2)),
                      np.random.default_rng(1).normal(0, 80, (15, 3)), view="top")


@pytest.mark.parametrize("az, el, dist, f", RIGS[:4])
def test_a_stray_blob_beside_a_helmet_point_is_not_a_mouth_dot(az, el, dist, f):
    """A session simulated as a new user would (scene 4242, no labels): a blob 15 px beside
    R4 (a bar's end) was taken for P1, the highest of the dots left, and P1 for P3."""
    from analysis.capture.identify import identify_dots

    rng = np.random.default_rng(abs(az) * 11 + dist)
    helmet = _layout(rng)
    cands, truth, cam, Ry = _scene(rng, helmet, az, el, dist, f, camera=True)
    mouth = cam.project(MOUTH @ Ry.T)
    far_corner = 2 if az > 0 else 1          # the mouth corner the face hides from the camera
    on_helmet = np.linalg.norm(cands[:, None] - cam.project(helmet)[None], axis=2).min(axis=1)
    on_mouth = np.linalg.norm(cands[:, None] - mouth[None], axis=2)
    keep = (on_helmet < 0.5) | (on_mouth.min(axis=1) < 0.5)       # no random blob
    keep &= on_mouth[:, far_corner] > 0.5
    seen = cam.project(helmet)[truth >= 0]
    top = seen[np.argsort(seen[:, 1])[:2]]                       # the two highest points
    cands = np.vstack([cands[keep], top + [15.0, 0.0]])
    points, _ = identify_dots(cands, helmet, view="x", size=(720, 576))
    named = {n: p for n, p in points.items() if n.startswith("P")}
    want = {n: m for k, (n, m) in enumerate(zip(("P1", "P2", "P2b", "P3", "P4"), mouth))
            if k != far_corner}
    assert set(named) == set(want)
    for name, p in named.items():
        assert np.linalg.norm(np.array(p) - want[name]) < 0.5, name


def test_a_mouth_dot_hidden_in_the_first_frame_does_not_rename_the_others(monkeypatch):
    """A 60 frames/s session simulated as a new user would (scene 9302, no labels): the chin
    dot P4 was hidden in the left view's first frame, the three mouth dots left were named
    by their layout, the lower lip P3 as the chin and the corner P2 as P3, and tracking
    followed those names through all 740 frames (1480 swaps). Another frame, where each view
    shows its usual number of mouth dots, is identified instead."""
    from types import SimpleNamespace

    import analysis.capture.detect as detect
    import analysis.session.stereo as stereo
    from analysis.capture.identify import identify_session

    rng = np.random.default_rng(5)
    helmet = _layout(rng)
    dots, mouths = {}, {}
    for view, az in (("left", 45), ("right", -45)):
        cands, truth, cam, Ry = _scene(rng, helmet, az, 2, 1000, 1800, camera=True)
        mouth = cam.project(MOUTH @ Ry.T)
        on_helmet = np.linalg.norm(cands[:, None] - cam.project(helmet)[None], axis=2).min(1)
        on_mouth = np.linalg.norm(cands[:, None] - mouth[None], axis=2)
        far_corner = 2 if az > 0 else 1
        keep = ((on_helmet < 0.5) | (on_mouth.min(axis=1) < 0.5)) & (on_mouth[:, far_corner] > 0.5)
        dots[view], mouths[view] = cands[keep], np.delete(mouth, far_corner, axis=0)
    chin = np.linalg.norm(dots["left"] - mouths["left"][-1], axis=1) < 0.5   # P4, left view

    def detected(gray, settings=None, view=None):
        shown = dots[gray.view]
        if gray.view == "left" and gray.frame in (0, 10):
            shown = shown[~chin]
        return SimpleNamespace(centroids=shown)

    monkeypatch.setattr(stereo, "StereoMedia", StillStereoMedia)
    monkeypatch.setattr(detect, "detect_dots", detected)
    session = SimpleNamespace(helmet_array=lambda: helmet, folder=Path("s"),
                              markers=("P1", "P2", "P3", "P4", "P2b",
                                       *(f"R{i}" for i in range(1, 16))))
    labels, _ = identify_session(session)
    assert labels.frame == {"left": 20, "right": 20}       # frames 0 and 10 lack the chin
    names = {"left": ("P1", "P2", "P3", "P4"), "right": ("P1", "P2b", "P3", "P4")}
    for view in ("left", "right"):
        got = {n: p for n, p in labels.points[view].items() if n.startswith("P")}
        assert set(got) == set(names[view]), view
        for name, want in zip(names[view], mouths[view]):
            assert np.linalg.norm(np.array(got[name]) - want) < 0.5, (view, name)


def _camera_at(az, *, dist=1000.0, f=1800.0, size=(720, 576)):
    a = np.radians(az)
    centre = dist * np.array([np.sin(a), 0.05, np.cos(a)])
    R = look_at(centre, np.array([0.0, 0.0, 30.0]))
    K = np.array([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1]])
    return Camera(name="x", K=K, R=R, t=-R @ centre, size=size)


def test_a_hidden_helmet_point_on_a_visible_ones_dot_gives_it_back():
    """Rig 332's right view: R7, on the far side of the helmet, took R4's dot (R4 was set
    aside on a stray blob beside it); the DLT fits clearly better with R4 on it."""
    from analysis.capture.helmet_id import exchanged_points
    from analysis.simulate.geometry import default_helmet

    rng = np.random.default_rng(332)
    helmet = default_helmet()
    cam = _camera_at(-35.0)
    dots = cam.project(helmet) + rng.normal(0, 0.05, (15, 2))
    truth = np.arange(15)
    wrong = truth.copy()
    r4, r7 = 3, 6
    helmet_r7 = helmet.copy()
    # R7's projection 0.8 px from R4's dot: a hidden point that lines up with a visible one
    shifted = cam.project(helmet[[r4]])[0] + [0.6, 0.5]
    ray = np.linalg.solve(cam.K, np.r_[shifted, 1.0])
    centre = -cam.R.T @ cam.t
    depth = np.linalg.norm(helmet[r7] - centre)
    helmet_r7[r7] = centre + depth * (cam.R.T @ ray) / np.linalg.norm(ray)
    wrong[r7], wrong[r4] = r4, -1
    idx, _ = exchanged_points(dots, helmet_r7, wrong, cam)
    assert idx[r4] == r4 and idx[r7] == -1
    # the right identification is left as it is
    idx, _ = exchanged_points(dots, helmet_r7, np.where(np.arange(15) == r7, -1, truth), cam)
    assert idx[r4] == r4 and idx[r7] == -1


def test_a_helmet_point_behind_the_face_is_hidden_from_the_far_camera():
    """Rig 305's right view put R10 (beside the far cheek) on P1's dot: from the other side
    the face hides it; from its own side it is seen."""
    from analysis.capture.identify import behind_the_face
    from analysis.simulate.geometry import default_helmet

    helmet = default_helmet()
    r10 = 9
    assert helmet[r10, 0] > 80                     # on the speaker's left
    assert behind_the_face(_camera_at(-46.0, dist=1600.0, f=1300.0), helmet)[r10]
    assert not behind_the_face(_camera_at(60.0, dist=1600.0, f=1300.0), helmet)[r10]
    assert not behind_the_face(_camera_at(-46.0), helmet)[[2, 3, 4]].any()   # R3-R5, in front


def test_a_side_view_names_its_mouth_corner_from_the_other_view():
    """Rig 330's left view saw the face from 76 degrees: P2 beside a lip's edge 14 mm nearer
    the midline, along the same image row. The other view's P2 tells them apart."""
    from analysis.capture.helmet_frame import TYPICAL_MOUTH_MM
    from analysis.capture.identify import expected_fiducials, fiducials_by_other_views

    side, front = _camera_at(76.0, f=1100.0), _camera_at(-30.0, f=1100.0)
    assert expected_fiducials(side, side.size) == {"P2"}
    p2 = TYPICAL_MOUTH_MM[1]
    edge = p2 + [-8.0, 2.0, 11.0]                  # the lips' front edge
    dots = side.project(np.array([edge, p2]))
    named = fiducials_by_other_views(dots, side, {"P2"},
                                     {"right": {"P2": tuple(front.project(p2[None])[0])}},
                                     {"right": front})
    assert set(named) == {"P2"}
    assert np.allclose(named["P2"], dots[1])
    # a dot off the other view's epipolar line is not named
    off = dots[1] + [0.0, 3.0]
    assert fiducials_by_other_views(off[None], side, {"P2"},
                                    {"right": {"P2": tuple(front.project(p2[None])[0])}},
                                    {"right": front}) == {}


def test_a_blob_larger_than_a_painted_dot_is_no_fiducial():
    """Rig 305's right view (1.6 m, f 1300) named a 62 px highlight of the teeth P1 among
    12 px dots."""
    from analysis.capture.identify import largest_dot_area

    limit = largest_dot_area(_camera_at(-52.0, dist=1600.0, f=1300.0))
    assert 12 * 2 < limit < 62
