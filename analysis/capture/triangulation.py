"""Stereo (or multi-view) triangulation: linear DLT, then reprojection-error refinement.

Everything is vectorised over points: the linear step and every Gauss-Newton
step solve one 3x3 system per point with closed-form (adjugate) inverses over
whole arrays, so 10^6 points cost a few dozen array passes, not 10^6 solves.

Observations here are *undistorted* pixels, the ones ``P`` predicts; see
:meth:`analysis.capture.cameras.CameraGroup.triangulate` for distorted input.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from analysis.errors import WorkbenchError


@dataclass
class Triangulation:
    """Triangulated points and how well they fit.

    Attributes
    ----------
    points : (n_points, 3) ndarray
        World points (mm), NaN where fewer than two views saw the point.
    residual_px : (n_points,) ndarray
        RMS over the views that saw the point of its reprojection error (px).
    residual_mm : (n_points,) ndarray
        RMS over those views of the distance from the point to the view's ray (mm).
    n_views : (n_points,) ndarray of int
        Views that saw the point.
    """

    points: np.ndarray
    residual_px: np.ndarray
    residual_mm: np.ndarray
    n_views: np.ndarray


def _check(points2d: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points2d = np.asarray(points2d, dtype=float)
    P = np.asarray(P, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (3, 4):
        raise WorkbenchError(f"P must be (n_views, 3, 4), got shape {P.shape}")
    if points2d.ndim != 3 or points2d.shape[-1] != 2 or points2d.shape[0] != P.shape[0]:
        raise WorkbenchError(f"points2d must be (n_views={P.shape[0]}, n_points, 2), "
                             f"got shape {points2d.shape}")
    return points2d, P


def _solve_sym3(N: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``N x = b`` for symmetric 3x3 `N` (n, 3, 3) and `b` (n, 3); NaN if singular."""
    a, bb, c = N[:, 0, 0], N[:, 0, 1], N[:, 0, 2]
    d, e, f = N[:, 1, 1], N[:, 1, 2], N[:, 2, 2]
    A = d * f - e * e
    B = c * e - bb * f
    C = bb * e - c * d
    D = a * f - c * c
    E = bb * c - a * e
    F = a * d - bb * bb
    det = a * A + bb * B + c * C
    scale = np.abs(a * d * f) + 1e-300
    det = np.where(np.abs(det) > 1e-12 * scale, det, np.nan)
    x0 = A * b[:, 0] + B * b[:, 1] + C * b[:, 2]
    x1 = B * b[:, 0] + D * b[:, 1] + E * b[:, 2]
    x2 = C * b[:, 0] + E * b[:, 1] + F * b[:, 2]
    return np.stack([x0, x1, x2], axis=-1) / det[:, None]


def _linear(points2d: np.ndarray, P: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Inhomogeneous linear DLT (``X_4 = 1``) in least squares over all valid views."""
    uv = np.where(valid[..., None], points2d, 0.0)
    w = valid.astype(float)
    # rows (u p3 - p1) and (v p3 - p2) of each view, zeroed for missing views
    Au = (uv[..., 0:1] * P[:, None, 2, :] - P[:, None, 0, :]) * w[..., None]
    Av = (uv[..., 1:2] * P[:, None, 2, :] - P[:, None, 1, :]) * w[..., None]
    # normalise each row: the linear system then weighs views alike
    Au /= np.maximum(np.linalg.norm(Au[..., :3], axis=-1, keepdims=True), 1e-300)
    Av /= np.maximum(np.linalg.norm(Av[..., :3], axis=-1, keepdims=True), 1e-300)
    N = np.einsum("vni,vnj->nij", Au[..., :3], Au[..., :3]) + \
        np.einsum("vni,vnj->nij", Av[..., :3], Av[..., :3])
    b = -(np.einsum("vni,vn->ni", Au[..., :3], Au[..., 3]) +
          np.einsum("vni,vn->ni", Av[..., :3], Av[..., 3]))
    return _solve_sym3(N, b)


def _gauss_newton(X: np.ndarray, points2d: np.ndarray, P: np.ndarray, valid: np.ndarray,
                  iterations: int) -> np.ndarray:
    w = valid.astype(float)
    uv = np.where(valid[..., None], points2d, 0.0)
    M = P[:, None, :, :3]
    for _ in range(iterations):
        h = np.einsum("vij,nj->vni", P[:, :, :3], X) + P[:, None, :, 3]
        z = h[..., 2]
        pred = h[..., :2] / z[..., None]
        r = (pred - uv) * w[..., None]
        # d(u, v)/dX = (M_row - pred * M_3) / z, per view and point
        J = (M[:, :, :2, :] - pred[..., None] * M[:, :, 2:3, :]) / z[..., None, None]
        J = J * w[..., None, None]
        JtJ = np.einsum("vnki,vnkj->nij", J, J)
        Jtr = np.einsum("vnki,vnk->ni", J, r)
        step = _solve_sym3(JtJ, Jtr)
        X = X - step
    return X


def triangulate(points2d: np.ndarray, P: np.ndarray, *, refine: bool = True,
                iterations: int = 3) -> np.ndarray:
    """Triangulate points seen in several views.

    Linear DLT triangulation (Hartley & Zisserman, Sec. 12.2, inhomogeneous
    form with ``X_4 = 1``) from every view that saw the point, then
    Gauss-Newton steps minimising the sum of squared reprojection errors.

    Parameters
    ----------
    points2d : (n_views, n_points, 2) ndarray
        Undistorted pixel observations; NaN for a view that missed the point.
    P : (n_views, 3, 4) ndarray
        Projection matrices (world mm to pixels).
    refine : bool
        Run the Gauss-Newton refinement after the linear step.
    iterations : int
        Gauss-Newton steps (each is one 3x3 solve per point).

    Returns
    -------
    (n_points, 3) ndarray
        World points; a NaN row where fewer than two views saw the point.

    Examples
    --------
    >>> P = np.array([[[1000., 0, 0, 0], [0, 1000, 0, 0], [0, 0, 1, 1000]],
    ...               [[0, 0, -1000., 0], [0, 1000, 0, 0], [1, 0, 0, 1000]]])
    >>> X = np.array([[10., 20, 30]])
    >>> np.round(triangulate(project(X, P), P), 6)
    array([[10., 20., 30.]])
    """
    points2d, P = _check(points2d, P)
    valid = np.all(np.isfinite(points2d), axis=-1)
    X = _linear(points2d, P, valid)
    if refine:
        X = _gauss_newton(X, points2d, P, valid, iterations)
    X[valid.sum(axis=0) < 2] = np.nan
    return X


def project(points3d: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Project world points with each projection matrix.

    Parameters
    ----------
    points3d : (n_points, 3) ndarray
    P : (n_views, 3, 4) ndarray

    Returns
    -------
    (n_views, n_points, 2) ndarray
        Undistorted pixels.
    """
    points3d = np.asarray(points3d, dtype=float)
    P = np.asarray(P, dtype=float)
    h = np.einsum("vij,nj->vni", P[:, :, :3], points3d) + P[:, None, :, 3]
    return h[..., :2] / h[..., 2:3]


def reprojection_error(points3d: np.ndarray, points2d: np.ndarray, P: np.ndarray, *,
                       mean: bool = False) -> np.ndarray:
    """Distance in pixels between observations and projections of the points.

    Parameters
    ----------
    points3d : (n_points, 3) ndarray
    points2d : (n_views, n_points, 2) ndarray
        Undistorted observations, NaN for missing.
    P : (n_views, 3, 4) ndarray
    mean : bool
        Return the mean over the views that saw each point instead.

    Returns
    -------
    (n_views, n_points) ndarray, or (n_points,) if `mean`
        NaN where the view missed the point.
    """
    points2d, P = _check(points2d, P)
    err = np.linalg.norm(project(points3d, P) - points2d, axis=-1)
    if mean:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(err, axis=0)
    return err


def ray_distance(points3d: np.ndarray, points2d: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Distance in mm from each point to each view's ray through its observation.

    Parameters
    ----------
    points3d : (n_points, 3) ndarray
    points2d : (n_views, n_points, 2) ndarray
        Undistorted observations, NaN for missing.
    P : (n_views, 3, 4) ndarray

    Returns
    -------
    (n_views, n_points) ndarray
    """
    points2d, P = _check(points2d, P)
    Minv = np.linalg.inv(P[:, :, :3])
    centers = -np.einsum("vij,vj->vi", Minv, P[:, :, 3])
    h = np.concatenate([points2d, np.ones(points2d.shape[:-1] + (1,))], axis=-1)
    d = np.einsum("vij,vnj->vni", Minv, h)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    rel = np.asarray(points3d, dtype=float)[None] - centers[:, None, :]
    return np.linalg.norm(np.cross(rel, d), axis=-1)


def triangulate_with_residuals(points2d: np.ndarray, P: np.ndarray, *,
                               refine: bool = True) -> Triangulation:
    """:func:`triangulate`, with each point's residual in pixels and millimetres.

    Parameters
    ----------
    points2d : (n_views, n_points, 2) ndarray
        Undistorted observations, NaN for missing.
    P : (n_views, 3, 4) ndarray
    refine : bool

    Returns
    -------
    Triangulation
    """
    points2d, P = _check(points2d, P)
    X = triangulate(points2d, P, refine=refine)
    valid = np.all(np.isfinite(points2d), axis=-1)
    n_views = valid.sum(axis=0)
    px = reprojection_error(X, points2d, P)
    mm = ray_distance(X, points2d, P)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms_px = np.sqrt(np.nansum(np.where(valid, px**2, np.nan), axis=0) / n_views)
        rms_mm = np.sqrt(np.nansum(np.where(valid, mm**2, np.nan), axis=0) / n_views)
    bad = n_views < 2
    rms_px[bad] = np.nan
    rms_mm[bad] = np.nan
    return Triangulation(points=X, residual_px=rms_px, residual_mm=rms_mm, n_views=n_views)
