"""Identification of R1..R15 among detected dots, from a rough camera or a few correspondences."""

from __future__ import annotations

import numpy as np
import pytest

from _calibration_helpers import fiducial_points, helmet_points, make_cameras
from analysis.capture.cameras import Camera, rodrigues
from analysis.capture.helmet_id import identify_reference_points, nominal_cameras
from analysis.errors import WorkbenchError

H = helmet_points()


def _scene(view: int, seed: int, *, n_spurious: int = 6, hide=()):
    rng = np.random.default_rng(seed)
    cam = make_cameras(dist=np.array([-0.2, 0.1, 0, 0, 0]))[view]
    uv = cam.project(H) + rng.normal(0, 0.3, (15, 2))
    keep = np.setdiff1d(np.arange(15), hide)
    cands = np.vstack([uv[keep], cam.project(fiducial_points()),
                       rng.uniform([0, 0], [720, 576], (n_spurious, 2))])
    perm = rng.permutation(len(cands))
    truth = np.full(15, -1)
    truth[keep] = np.argsort(perm)[:len(keep)]
    return cam, cands[perm], truth, rng


def _rough(nominal: Camera, rng, rot_deg=3.0) -> Camera:
    dR = rodrigues(np.deg2rad(rng.normal(0, rot_deg, 3)))
    return Camera(nominal.name, K=nominal.K * [[1.1, 1, 1], [1, 1.1, 1], [1, 1, 1]],
                  R=dR @ nominal.R, t=nominal.t * 1.05 + rng.normal(0, 20, 3))


@pytest.mark.parametrize("seed", range(12))
def test_all_points_found_from_a_rough_nominal_camera(seed):
    view = seed % 2
    cam, cands, truth, rng = _scene(view, seed)
    rough = _rough(nominal_cameras()[cam.name], rng)
    got = identify_reference_points(cands, H, camera=rough)
    np.testing.assert_array_equal(got.index, truth)
    assert np.nanmax(got.residual) < 2.0
    assert set(got.as_dict()) == {f"R{i}" for i in range(1, 16)}


def test_hidden_points_are_left_unidentified():
    cam, cands, truth, rng = _scene(0, 40, hide=(3, 9))
    got = identify_reference_points(cands, H, camera=_rough(nominal_cameras()["left"], rng))
    np.testing.assert_array_equal(got.index, truth)
    assert np.isnan(got.points2d[[3, 9]]).all() and got.n_found == 13


def test_six_hand_correspondences_need_no_camera():
    cam, cands, truth, _ = _scene(1, 41)
    corr = {f"R{i + 1}": int(truth[i]) for i in (0, 3, 6, 8, 11, 14)}
    got = identify_reference_points(cands, H, correspondences=corr)
    np.testing.assert_array_equal(got.index, truth)


def test_without_camera_or_correspondences_it_says_what_it_needs():
    _, cands, _, _ = _scene(0, 42)
    with pytest.raises(WorkbenchError, match="rough camera"):
        identify_reference_points(cands, H)
    with pytest.raises(WorkbenchError, match="not a reference point"):
        identify_reference_points(cands, H, correspondences={"R99": 0})


def test_too_few_dots_is_refused():
    cam = make_cameras()[0]
    with pytest.raises(WorkbenchError, match="could be identified"):
        identify_reference_points(cam.project(H[:4]), H, camera=nominal_cameras()["left"])
