"""Real-data check: OpenCV's stereo chessboard pairs triangulated with our triangulation.

Calibrated with OpenCV (``findChessboardCorners``, ``cornerSubPix``,
``calibrateCamera``, ``stereoCalibrate``) in units of one square; every corner
of every pair is then triangulated by :mod:`analysis.capture.triangulation`,
and the recovered board must be planar with neighbouring corners one square
apart (measured: mean 0.006, max 0.05 squares; off-plane RMS <= 0.02 squares;
``benchmarks/bench_calibration.py`` prints the figures).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from _calibration_helpers import board_errors, chessboard_rig
from analysis.capture.triangulation import reprojection_error, triangulate_with_residuals


@pytest.fixture(scope="module")
def chessboard(shared_data):
    return chessboard_rig(shared_data / "stereo-chessboard")


def test_opencv_calibration_matches_the_published_figures(chessboard):
    assert chessboard["rms_left"] == pytest.approx(0.196334638034, abs=0.01)
    assert np.linalg.norm(chessboard["T"]) == pytest.approx(3.336, abs=0.05)
    assert chessboard["rms_stereo"] < 0.3


def test_triangulated_board_is_planar_with_unit_squares(chessboard):
    group, obs = chessboard["group"], chessboard["obs"]
    X = group.triangulate(obs)                                   # (pairs, 54, 3)
    assert np.isfinite(X).all()
    err, off_plane = board_errors(X)
    assert err.mean() < 0.015, f"mean neighbour error {err.mean():.4f} squares"
    assert err.max() < 0.1, f"max neighbour error {err.max():.4f} squares"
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
