"""The stereo check's decisions do not depend on the frame helmet.json gives its points in."""

from dataclasses import replace

import numpy as np

from analysis.capture.cameras import CameraGroup, rodrigues
from analysis.capture.helmet_frame import _nominal, helmet_in_head_frame
from analysis.capture.stereo_check import check_stereo
from analysis.markers import DEFAULT_MARKERS, REFERENCE_POINTS
from tests.test_stereo_blocks import FPS, _scene

MOTION = rodrigues(np.array([0.4, -1.1, 2.0])), np.array([120.0, -40.0, 300.0])


def _moved(helmet, group):
    """The helmet's points and the calibration's world moved by :data:`MOTION` together."""
    R, t = MOTION
    helmet = {name: R @ np.asarray(p) + t for name, p in helmet.items()}
    group = CameraGroup([replace(c, R=c.R @ R.T, t=c.t - c.R @ R.T @ t)
                         for c in group.cameras])
    return helmet, group


def test_a_helmet_file_moved_rigidly_with_its_calibration_gives_the_same_flags():
    uv, flags, group, helmet, dets = _scene()
    moved_helmet, moved_group = _moved(helmet, group)
    world = np.array([helmet[n] for n in REFERENCE_POINTS]) + [0.0, -30.0, 60.0]
    R, t = MOTION
    assert np.allclose(moved_group.project(world @ R.T + t), group.project(world))
    want = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert want.doubtful.any() and want.reasons["face_model"] and want.refound["left"]
    for g in (moved_group, group):                  # the calibration's world moved, or not
        got = check_stereo(uv, flags, g, DEFAULT_MARKERS, moved_helmet, fps=FPS, dets=dets)
        assert got.reasons == want.reasons
        assert got.refound == want.refound and got.relinked == want.relinked
        for v in uv:
            assert np.array_equal(got.flags[v], want.flags[v])
            assert np.allclose(got.uv[v], want.uv[v], equal_nan=True, atol=1e-6)


def test_helmet_in_head_frame_undoes_a_rigid_motion_whatever_one_point_does():
    nominal = dict(zip(REFERENCE_POINTS, _nominal()))
    nominal["R10"] = nominal["R10"] + [60.0, -70.0, 40.0]       # placed elsewhere
    moved, _ = _moved(nominal, CameraGroup([]))
    back = helmet_in_head_frame(moved)
    assert all(np.allclose(back[n], nominal[n], atol=1e-6) for n in REFERENCE_POINTS)
    mirrored = {n: p * [-1.0, 1.0, 1.0] for n, p in moved.items()}
    assert all(np.array_equal(helmet_in_head_frame(mirrored)[n], mirrored[n])
               for n in REFERENCE_POINTS)
