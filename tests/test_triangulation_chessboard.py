"""Real-data check: OpenCV's stereo chessboard pairs triangulated with our triangulation.

Calibrated with OpenCV (``findChessboardCorners``, ``cornerSubPix``,
``calibrateCamera``, ``stereoCalibrate``) in units of one square; every corner
of every pair is then triangulated by :mod:`analysis.capture.triangulation`,
and the recovered board must be planar with neighbouring corners one square
apart (measured here: mean 0.006, max 0.05 squares; plane RMS <= 0.02).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.triangulation import reprojection_error, triangulate_with_residuals

PATTERN = (9, 6)
PAIRS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)


@pytest.fixture(scope="module")
def chessboard(shared_data):
    folder = shared_data / "stereo-chessboard"
    board = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    board[:, :2] = np.mgrid[0:PATTERN[0], 0:PATTERN[1]].T.reshape(-1, 2)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1)
    left, right = [], []
    for i in PAIRS:
        views = []
        for side in ("left", "right"):
            img = cv2.imread(str(folder / f"{side}{i:02d}.jpg"), cv2.IMREAD_GRAYSCALE)
            assert img is not None, f"{side}{i:02d}.jpg unreadable"
            found, corners = cv2.findChessboardCorners(img, PATTERN)
            assert found, f"no chessboard in {side}{i:02d}.jpg"
            views.append(cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), crit))
        left.append(views[0])
        right.append(views[1])
    size = img.shape[::-1]
    obj = [board] * len(left)
    rms1, K1, d1, _, _ = cv2.calibrateCamera(obj, left, size, None, None)
    rms2, K2, d2, _, _ = cv2.calibrateCamera(obj, right, size, None, None)
    rms, K1, d1, K2, d2, R, T, _, _ = cv2.stereoCalibrate(
        obj, left, right, K1, d1, K2, d2, size, flags=cv2.CALIB_FIX_INTRINSIC)
    group = CameraGroup([Camera("left", K=K1, dist=d1.ravel(), size=size),
                         Camera("right", K=K2, dist=d2.ravel(), R=R, t=T.ravel(), size=size)])
    obs = np.stack([np.stack([c.reshape(-1, 2) for c in left]),
                    np.stack([c.reshape(-1, 2) for c in right])])     # (2, pairs, 54, 2)
    return {"group": group, "obs": obs, "rms_left": rms1, "rms_stereo": rms, "T": T.ravel()}


def test_opencv_calibration_matches_the_published_figures(chessboard):
    assert chessboard["rms_left"] == pytest.approx(0.196334638034, abs=0.01)
    assert np.linalg.norm(chessboard["T"]) == pytest.approx(3.336, abs=0.05)
    assert chessboard["rms_stereo"] < 0.3


def test_triangulated_board_is_planar_with_unit_squares(chessboard):
    group, obs = chessboard["group"], chessboard["obs"]
    X = group.triangulate(obs)                                   # (pairs, 54, 3)
    assert np.isfinite(X).all()
    grid = X.reshape(len(PAIRS), PATTERN[1], PATTERN[0], 3)
    steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=2), axis=-1).reshape(len(PAIRS), -1),
                            np.linalg.norm(np.diff(grid, axis=1), axis=-1).reshape(len(PAIRS), -1)],
                           axis=1)
    err = np.abs(steps - 1.0)
    assert err.mean() < 0.015, f"mean neighbour error {err.mean():.4f} squares"
    assert err.max() < 0.1, f"max neighbour error {err.max():.4f} squares"
    centred = X - X.mean(axis=1, keepdims=True)
    off_plane = np.linalg.svd(centred, compute_uv=False)[:, 2] / np.sqrt(X.shape[1])
    assert off_plane.max() < 0.05, f"board off its plane by {off_plane.max():.4f} squares RMS"
    # the board is in front of both cameras
    assert np.all(X[..., 2] > 0) and np.all(group["right"].depth(X) > 0)


def test_our_refined_triangulation_beats_opencvs_linear_one(chessboard):
    group, obs = chessboard["group"], chessboard["obs"]
    flat = group.undistort(obs.reshape(2, -1, 2))
    ours = triangulate_with_residuals(flat, group.P)
    h = cv2.triangulatePoints(group.P[0], group.P[1], flat[0].T.copy(), flat[1].T.copy())
    theirs = (h[:3] / h[3]).T
    e_ours = np.sum(reprojection_error(ours.points, flat, group.P) ** 2)
    e_cv = np.sum(reprojection_error(theirs, flat, group.P) ** 2)
    assert e_ours <= e_cv
    np.testing.assert_allclose(ours.points, theirs, atol=0.05)
    assert np.median(ours.residual_px) < 0.2
