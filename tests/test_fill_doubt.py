"""A spline fill is a guess: it is doubtful wherever a check shows it may be wrong: across a
gap in which the motion turned more than a fill may bend (before calibration too), and in the
stereo check the whole run when one of its frames fails, both views' fills off the face model
(two guesses across one gap are no confirmation of each other), and a fill the other view
shows off by more than a fill may bend (it moved that far to reach that view's ray)."""

import numpy as np

from analysis.capture.plausible import (bent_fills, doubtful_fill_runs, doubtful_in_one_view,
                                        turning_fills)
from analysis.capture.stereo_check import check_stereo
from analysis.capture.track_passes import ViewRows, fill_gaps_rows
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL, FILLED, MISSING
from analysis.simulate import cameras as cams

from test_doubtful_flags import FPS, _rig, _speech, _views

P2, P2B = DEFAULT_MARKERS.index("P2"), DEFAULT_MARKERS.index("P2b")
GAP = np.arange(70, 74)                 # the frames filled, between observations 69 and 74
OUT_AND_BACK = np.array([0.5, 1.0, 1.0, 0.5])[:, None]


def _corners_spread(direction, size_mm, *, with_p2b=True):
    """The speech scene with the mouth corners moving out and back (head frame: the corner
    P2 along `direction`, P2b mirrored in x) over the gap's frames, faster than the
    gestures around them, and the tracks of its views."""
    rig, group = _rig()
    world, helmet = _speech()
    off = OUT_AND_BACK * np.asarray(direction, float) * size_mm
    world[GAP, P2] += off
    if with_p2b:
        world[GAP, P2B] += off * (-1.0, 1.0, 1.0)
    uv, flags = _views(rig, world)
    return rig, group, world, helmet, uv, flags


def _fill_straight(uv, flags, view, j=P2):
    """The gap of marker `j` in `view` filled on the straight line between its ends (what a
    spline through a track moving steadily either side of the gap gives)."""
    a, b = uv[view][GAP[0] - 1, j], uv[view][GAP[-1] + 1, j]
    w = ((GAP - GAP[0] + 1) / (len(GAP) + 1))[:, None]
    uv[view][GAP, j] = (1 - w) * a + w * b
    flags[view][GAP, j] = FILLED


def _doubt(check, view, j=P2):
    return (check.flags[view][GAP, j] & DOUBTFUL) != 0


def test_a_filled_run_is_doubtful_whole_in_the_stereo_check_where_one_of_its_frames_is():
    # the corners spread 4 mm in 4 frames, P2 lost in both views and filled straight; the
    # face model (P2 where P2b puts it) sees the right fill's middle frames off, not its
    # ends, which are as much a guess
    rig, group, world, helmet, uv, flags = _corners_spread((1.0, 0.0, 0.0), 4.0)
    for v in uv:
        _fill_straight(uv, flags, v)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert _doubt(check, "right").all(), check.reasons
    assert check.reasons["fill_run"] == 2


def test_both_views_fills_off_the_face_model_are_doubtful():
    # the corners spread 5 mm: both views' fills of P2 1.2-1.4 times the face model's limit
    # off (under the twice that two measured positions off alike need)
    rig, group, world, helmet, uv, flags = _corners_spread((1.0, 0.0, -1.0), 5.0)
    for v in uv:
        _fill_straight(uv, flags, v)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    err = np.linalg.norm(check.uv["left"][GAP, P2] - cams.project(world[GAP, P2], rig["left"]),
                         axis=1)
    assert err.max() > 10.0                     # (2.4 px in the right view)
    for v in uv:
        assert _doubt(check, v).all(), (v, check.reasons)


def test_a_fill_the_other_view_shows_off_by_more_than_a_bend_is_doubtful():
    # P2 alone goes out and back, mostly along the right camera's ray (which the right view
    # cannot see) and 2.75 px across it in the right image (under OTHER_VIEW_BEND_PX); the
    # left fill, straight, is moved 2.7 px to the right view's ray, its depth there the
    # straight 3D prediction's: 4.3 px off
    rig, group, world, helmet, uv, flags = _corners_spread((1.0, 0.5, -1.0), 2.0,
                                                           with_p2b=False)
    _fill_straight(uv, flags, "left")
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    err = np.linalg.norm(check.uv["left"][GAP, P2] - cams.project(world[GAP, P2], rig["left"]),
                         axis=1)
    assert err.max() > 4.0
    assert _doubt(check, "left").all(), check.reasons
    assert not _doubt(check, "right").any()
    # a fill the other view finds where the spline put it stays as it was
    rig, group, world, helmet, uv, flags = _corners_spread((1.0, 0.5, -1.0), 0.0,
                                                           with_p2b=False)
    _fill_straight(uv, flags, "left")
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert not check.doubtful.any(), check.reasons


def test_a_fill_across_a_gap_in_which_the_motion_turned_is_doubtful_in_one_view():
    # scene issue833's left P3 in frames 12-28: the lower lip falls 7-9 px a frame, stops,
    # is lost for 3 frames (in which it rose 15 px and fell back 5) and found 11 px above
    # where it stopped; the spline across bends under 2 px from the line between the ends
    u = [277.8, 277.89, 278.15, 280.03, 282.99, 285.74, 286.2, np.nan, np.nan, np.nan, 282.64,
         283.24, 282.98, 282.41, 281.65, 280.87, 280.17]
    v = [428.57, 427.85, 428.32, 434.25, 442.96, 450.18, 451.37, np.nan, np.nan, np.nan,
         440.61, 442.46, 442.04, 440.97, 439.46, 437.82, 436.24]
    uv = np.stack([u, v], axis=-1)[:, None].astype(np.float32)
    flags = np.where(np.isfinite(uv[..., 0]), 0, MISSING).astype(np.uint8)
    fill_gaps_rows(ViewRows.of(uv, flags), 5)
    filled = (flags & FILLED) != 0
    assert np.flatnonzero(filled[:, 0]).tolist() == [7, 8, 9]
    assert not bent_fills(uv, filled).any()
    assert np.flatnonzero(doubtful_in_one_view(uv, flags)[:, 0]).tolist() == [7, 8, 9]
    # the lip lost a frame before too (frame 17): its velocity into the gap is taken from
    # the observation before that one
    flags[5, 0] = FILLED
    assert turning_fills(uv, (flags & FILLED) == 0, (flags & FILLED) != 0)[7:10, 0].all()
    # the same gap in a steady motion (the lip falling on at its speed) is not doubtful
    steady = uv.copy()
    steady[10:, 0] = uv[6, 0] + (np.arange(10, 17)[:, None] - 6) * (uv[6, 0] - uv[5, 0])
    steady[7:10] = np.nan
    flags = np.where(np.isfinite(steady[..., 0]), 0, MISSING).astype(np.uint8)
    fill_gaps_rows(ViewRows.of(steady, flags), 5)
    assert not turning_fills(steady, (flags & FILLED) == 0, (flags & FILLED) != 0).any()
    assert not doubtful_in_one_view(steady, flags).any()


def test_a_filled_run_is_doubtful_whole_where_one_of_its_frames_is():
    filled = np.array([0, 1, 1, 1, 0, 1, 1, 0, 1], bool)[:, None]
    doubtful = np.array([0, 0, 1, 0, 1, 0, 0, 0, 0], bool)[:, None]
    assert np.flatnonzero(doubtful_fill_runs(filled, doubtful)[:, 0]).tolist() == [1, 2, 3]
