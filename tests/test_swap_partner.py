"""A swap the stereo check moves back (a view's column on another marker's dot for a run of
frames, that marker missing there: the dot is given to it) leaves the moved column missing in
that view; the other view's position of that column, which disagreed only with the dot the
column held, is judged again: nothing blames it then."""

import numpy as np

from analysis.capture.stereo_check import check_stereo
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL, MISSING

from test_stereo_check import FPS, _rig, _scene, _views

P2, P3, P2B = (DEFAULT_MARKERS.index(m) for m in ("P2", "P3", "P2b"))
RUN = np.arange(20, 90)


def _right_p2_on_p3s_dot():
    """Scene issue830: the right P2, its own dot never detected (a mouth corner that camera
    does not see), missing for 20 frames, then on P3's dot for the rest of the recording,
    the right P3 on its dot in those 20 frames (the views' P3 pairing holds there: no
    rename), missing after; the left view right. P2b is not tracked (nothing puts P2 where
    its mirror is)."""
    rig, group = _rig()
    _, world, helmet = _scene(90)
    uv, flags = _views(rig, world)
    true = {v: u.copy() for v, u in uv.items()}
    for v in uv:
        uv[v][:, P2B] = np.nan
        flags[v][:, P2B] = MISSING
    uv["right"][:, P2] = np.nan
    flags["right"][:, P2] = MISSING
    uv["right"][RUN, P2] = true["right"][RUN, P3]
    flags["right"][RUN, P2] = 0
    uv["right"][RUN, P3] = np.nan
    flags["right"][RUN, P3] = MISSING
    dets = {v: [u[f] for f in range(len(u))] for v, u in true.items()}
    for v in dets:
        for f in range(len(dets[v])):
            dets[v][f] = np.delete(true[v][f], [P2B] + ([P2] if v == "right" else []), axis=0)
    return group, helmet, uv, flags, true, dets


def test_the_partner_of_a_column_moved_back_from_another_markers_dot_is_not_blamed():
    group, helmet, uv, flags, true, dets = _right_p2_on_p3s_dot()
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert np.allclose(check.uv["right"][RUN, P3], true["right"][RUN, P3])
    assert np.isnan(check.uv["right"][RUN, P2]).all()
    # the left P2, on its own dot throughout, disagreed with the right P2 only while that
    # held P3's dot: not doubtful once the dot is given back
    assert not (check.flags["left"][:, P2] & DOUBTFUL).any(), check.reasons
    assert not (check.flags["right"][:, P3] & DOUBTFUL).any(), check.reasons
