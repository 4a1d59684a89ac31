"""A one-view fill in frames where the other view's measured position is doubtful cannot be
checked against that view (it is neither placed on its ray nor judged there), and what failed
there was the 3D point the two make, half of it this guess: the fill is doubtful too."""

import numpy as np

from analysis.capture.stereo_check import check_stereo
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL
from analysis.simulate import cameras as cams

from test_doubtful_flags import FPS, _rig, _speech, _views
from test_fill_doubt import GAP, OUT_AND_BACK, P2, _fill_straight


def _corner_out_and_back(size_mm):
    """The speech scene's P2 out and back `size_mm` towards the speaker's left inside the
    gap's 4 frames, lost in the left view there and filled straight."""
    rig, group = _rig()
    world, helmet = _speech()
    world[GAP, P2] += OUT_AND_BACK * np.array([1.0, 0.0, 0.0]) * size_mm
    uv, flags = _views(rig, world)
    _fill_straight(uv, flags, "left")
    return rig, group, world, helmet, uv, flags


def test_a_fill_whose_other_view_is_doubtful_there_is_doubtful():
    # 10 mm out and back: the face model finds the right view's P2 (which measured it) off
    # where the other markers put P2, and blames it there; the left fill, 13 px off, was
    # left as it was, unjudged
    rig, group, world, helmet, uv, flags = _corner_out_and_back(10.0)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    err = np.linalg.norm(check.uv["left"][GAP, P2] - cams.project(world[GAP, P2], rig["left"]),
                         axis=1)
    assert err.max() > 10.0
    assert (check.flags["right"][GAP, P2] & DOUBTFUL).any(), check.reasons
    assert (check.flags["left"][GAP, P2] & DOUBTFUL).all(), check.reasons
    # the same gap with the corner moving on as around it: nothing doubtful
    rig, group, world, helmet, uv, flags = _corner_out_and_back(0.0)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)
    assert not check.doubtful.any(), check.reasons
