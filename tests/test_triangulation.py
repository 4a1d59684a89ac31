"""Triangulation: round trips, missing views, refinement, residuals in px and mm."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from _calibration_helpers import FIDS, fiducial_points, helmet_points, make_cameras, observe
from analysis.capture.cameras import Camera, CameraGroup, rodrigues, rotation_vector
from analysis.capture.triangulation import (project, ray_distance, reprojection_error,
                                            triangulate, triangulate_with_residuals)
from analysis.errors import WorkbenchError


@pytest.fixture
def rig():
    return make_cameras()


def test_round_trip_recovers_points_exactly(rig):
    rng = np.random.default_rng(1)
    X = rng.uniform(-120, 120, (500, 3))
    P = CameraGroup(rig).P
    got = triangulate(project(X, P), P)
    np.testing.assert_allclose(got, X, atol=1e-8)
    np.testing.assert_allclose(triangulate(project(X, P), P, refine=False), X, atol=1e-8)


def test_missing_view_gives_nan_row_and_three_views_tolerate_one_missing(rig):
    third = Camera("top", K=rig[0].K, R=rodrigues(np.array([np.pi / 2, 0, 0])),
                   t=np.array([0.0, 0, 1000]))
    P = CameraGroup(rig + [third]).P
    X = fiducial_points()
    uv = project(X, P)
    uv[0, 1] = np.nan          # P2 missed by one of three views: still triangulated
    uv[0, 2] = uv[1, 2] = np.nan  # P3 seen by one view only: NaN
    got = triangulate(uv, P)
    np.testing.assert_allclose(got[[0, 1, 3, 4]], X[[0, 1, 3, 4]], atol=1e-8)
    assert np.all(np.isnan(got[2]))
    res = triangulate_with_residuals(uv, P)
    assert list(res.n_views) == [3, 2, 1, 3, 3]
    assert np.isnan(res.residual_px[2]) and np.isnan(res.residual_mm[2])


def test_refinement_minimises_reprojection_error(rig):
    rng = np.random.default_rng(2)
    X = rng.uniform(-100, 100, (2000, 3))
    P = CameraGroup(rig).P
    uv = project(X, P) + rng.normal(0, 0.5, (2, 2000, 2))
    lin = triangulate(uv, P, refine=False)
    ref = triangulate(uv, P)
    e_lin = np.nansum(reprojection_error(lin, uv, P) ** 2, axis=0)
    e_ref = np.nansum(reprojection_error(ref, uv, P) ** 2, axis=0)
    assert np.all(e_ref <= e_lin + 1e-9)
    assert e_ref.sum() < e_lin.sum()
    # 0.5 px at 1 m and f = 1800 px: about 0.2-0.3 mm per point in 3D
    err = np.linalg.norm(ref - X, axis=1)
    assert 0.1 < np.sqrt(np.mean(err**2)) < 0.6


def test_ray_distance_known_answer():
    P = np.array([[[1000.0, 0, 0, 0], [0, 1000, 0, 0], [0, 0, 1, 0]]])
    X = np.array([[3.0, 4.0, 1000.0]])
    uv = np.array([[[0.0, 0.0]]])    # the optical axis
    assert ray_distance(X, uv, P)[0, 0] == pytest.approx(5.0, rel=1e-5)
    assert reprojection_error(X, uv, P)[0, 0] == pytest.approx(5.0, rel=1e-9)


def test_residual_mm_matches_px_scaled_by_depth(rig):
    rng = np.random.default_rng(3)
    X = fiducial_points()
    P = CameraGroup(rig).P
    uv = project(X, P) + rng.normal(0, 1.0, (2, 5, 2))
    res = triangulate_with_residuals(uv, P)
    scale = 1000.0 / 1800.0
    np.testing.assert_allclose(res.residual_mm, res.residual_px * scale, rtol=0.2)


def test_distorted_group_round_trip():
    cams = make_cameras(dist=np.array([-0.25, 0.12, 0.001, -0.0005, 0.0]))
    g = CameraGroup(cams)
    X = np.vstack([helmet_points(), fiducial_points()])
    uv = g.project(X)
    assert np.max(np.abs(uv - CameraGroup(make_cameras()).project(X))) > 1.0
    np.testing.assert_allclose(g.triangulate(uv), X, atol=1e-6)
    # our distortion model is OpenCV's
    rv, _ = cv2.Rodrigues(cams[0].R)
    cv_uv, _ = cv2.projectPoints(X, rv, cams[0].t, cams[0].K, cams[0].dist)
    np.testing.assert_allclose(cams[0].project(X), cv_uv.reshape(-1, 2), atol=1e-8)


def test_rodrigues_matches_opencv_and_inverts():
    rng = np.random.default_rng(4)
    rv = rng.normal(0, 1, (20, 3))
    R = rodrigues(rv)
    for r, m in zip(rv, R):
        np.testing.assert_allclose(m, cv2.Rodrigues(r)[0], atol=1e-12)
    np.testing.assert_allclose(rodrigues(rotation_vector(R)), R, atol=1e-12)
    np.testing.assert_allclose(rodrigues(np.zeros(3)), np.eye(3))


def test_bad_shapes_raise_clear_errors(rig):
    P = CameraGroup(rig).P
    with pytest.raises(WorkbenchError, match="points2d must be"):
        triangulate(np.zeros((3, 4, 2)), P)
    with pytest.raises(WorkbenchError, match="P must be"):
        triangulate(np.zeros((2, 4, 2)), P[:, :2])
    with pytest.raises(WorkbenchError, match="2 views"):
        CameraGroup(rig).triangulate(np.zeros((3, 4, 2)))


def test_fiducials_under_noise_close_to_truth(rig):
    rng = np.random.default_rng(5)
    uv = observe(rig, fiducial_points(), 0.2, rng)
    got = CameraGroup(rig).triangulate(uv)
    assert got.shape == (len(FIDS), 3)
    assert np.max(np.linalg.norm(got - fiducial_points(), axis=1)) < 0.5


def test_large_batches_span_blocks_and_empty_input(rig):
    rng = np.random.default_rng(6)
    X = rng.uniform(-100, 100, (40000, 3))
    P = CameraGroup(rig).P
    uv = project(X, P)
    uv[1, ::7] = np.nan
    got = triangulate(uv, P)
    np.testing.assert_allclose(got[1::7], X[1::7], atol=1e-8)
    assert np.isnan(got[::7]).all()
    assert triangulate(np.zeros((2, 0, 2)), P).shape == (0, 3)
