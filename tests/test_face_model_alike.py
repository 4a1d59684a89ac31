"""A face marker both views measure and agree on, off where the other face markers put it
about alike in both images, is the face model's own error (doubted only at twice its limit);
seen off in one image only (near the prediction in the other), it is a wrong dot on that other
view's ray, doubtful in the view that sees it off."""

import numpy as np

from analysis.capture.stereo_check import check_stereo
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL

from test_doubtful_flags import FPS, _rig, _speech, _views

P3 = DEFAULT_MARKERS.index("P3")
N = 300


def _lower_lip_bump(direction, size_mm):
    """The speech scene's P3 moved `size_mm` along `direction` (world) and back over about
    30 frames around frame 150, as measured by both views (the lip did move there)."""
    rig, group = _rig()
    world, helmet = _speech(N)
    bump = np.exp(-0.5 * ((np.arange(N) - 150) / 6.0) ** 2)
    d = np.asarray(direction, float)
    world[:, P3] += bump[:, None] * d / np.linalg.norm(d) * size_mm
    uv, flags = _views(rig, world)
    return check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS)


def _doubt(check, view):
    return (check.flags[view][:, P3] & DOUBTFUL) != 0


def test_a_point_both_views_see_off_the_face_model_alike_is_the_models_error():
    # 4 mm: in frames 146, 153 and 154 the right image shows P3 1.03-1.12 times the model's
    # limit off, the left 0.88-0.99 times: a point both views agree on was doubtful in the
    # right view alone
    check = _lower_lip_bump((1.0, 1.0, 0.0), 4.0)
    assert not _doubt(check, "left").any() and not _doubt(check, "right").any(), check.reasons


def test_a_point_one_view_sees_off_the_face_model_and_the_other_not_stays_doubtful():
    # along the left camera's ray: the left image shows it 0.1-0.2 times the model's limit
    # off, the right up to 1.66 times (what a wrong right dot on the left ray looks like)
    check = _lower_lip_bump((1.0, 0.0, 1.0), 5.0)
    assert _doubt(check, "right").any() and not _doubt(check, "left").any(), check.reasons
