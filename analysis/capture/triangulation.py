"""Stereo (or multi-view) triangulation: linear DLT, then reprojection-error refinement.

Everything is vectorised over points: the linear step and every Gauss-Newton
step accumulate one symmetric 3x3 system per point and solve it by its
closed-form adjugate, as elementwise operations over flat arrays (loops run
over the few views only), so 10^6 points cost a few hundred array passes,
not 10^6 solves.

Observations here are *undistorted* pixels, the ones ``P`` predicts; see
:meth:`analysis.capture.cameras.CameraGroup.triangulate` for distorted input.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from analysis.errors import WorkbenchError

_BLOCK = 16384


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


class _Normal:
    """The six distinct entries of symmetric 3x3 systems and their right-hand sides,
    one per point, as separate flat arrays (fast elementwise accumulation)."""

    def __init__(self, n: int):
        self.N = np.zeros((6, n))   # xx, xy, xz, yy, yz, zz
        self.b = np.zeros((3, n))

    def add_row(self, a0: np.ndarray, a1: np.ndarray, a2: np.ndarray, r: np.ndarray) -> None:
        """Accumulate ``a a^T`` and ``a r`` for rows ``a = (a0, a1, a2)``."""
        N, b = self.N, self.b
        N[0] += a0 * a0
        N[1] += a0 * a1
        N[2] += a0 * a2
        N[3] += a1 * a1
        N[4] += a1 * a2
        N[5] += a2 * a2
        b[0] += a0 * r
        b[1] += a1 * r
        b[2] += a2 * r

    def solve(self) -> np.ndarray:
        """``(n, 3)`` solutions by the adjugate; NaN where the system is singular."""
        a, bb, c, d, e, f = self.N
        A = d * f - e * e
        B = c * e - bb * f
        C = bb * e - c * d
        D = a * f - c * c
        E = bb * c - a * e
        F = a * d - bb * bb
        det = a * A + bb * B + c * C
        scale = np.abs(a * d * f) + 1e-300
        with np.errstate(invalid="ignore", divide="ignore"):
            inv = np.where(np.abs(det) > 1e-12 * scale, 1.0 / det, np.nan)
        r0, r1, r2 = self.b
        return np.stack([(A * r0 + B * r1 + C * r2) * inv,
                         (B * r0 + D * r1 + E * r2) * inv,
                         (C * r0 + E * r1 + F * r2) * inv], axis=-1)


def _views(points2d: np.ndarray, valid: np.ndarray):
    """Per view: u, v (0 where missing) and the 0/1 weight, as flat arrays."""
    for k in range(points2d.shape[0]):
        w = valid[k].astype(float)
        u = np.where(valid[k], points2d[k, :, 0], 0.0)
        v = np.where(valid[k], points2d[k, :, 1], 0.0)
        yield k, u, v, w


def _linear(points2d: np.ndarray, P: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Inhomogeneous linear DLT (``X_4 = 1``) in least squares over all valid views."""
    acc = _Normal(points2d.shape[1])
    for k, u, v, w in _views(points2d, valid):
        p0, p1, p2 = P[k]
        for coord, row in ((u, p0), (v, p1)):
            # the row (coord * p3 - p_row) of the DLT system, normalised so views weigh alike
            a0 = coord * p2[0] - row[0]
            a1 = coord * p2[1] - row[1]
            a2 = coord * p2[2] - row[2]
            a3 = coord * p2[3] - row[3]
            s = w / np.maximum(np.sqrt(a0 * a0 + a1 * a1 + a2 * a2), 1e-300)
            acc.add_row(a0 * s, a1 * s, a2 * s, -a3 * s)
    return acc.solve()


def _gauss_newton(X: np.ndarray, points2d: np.ndarray, P: np.ndarray, valid: np.ndarray,
                  iterations: int) -> np.ndarray:
    views = list(_views(points2d, valid))
    for _ in range(iterations):
        x, y, z = X[:, 0], X[:, 1], X[:, 2]
        acc = _Normal(len(X))
        for k, u, v, w in views:
            M = P[k]
            h0 = M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3]
            h1 = M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3]
            h2 = M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3]
            iz = w / h2
            pu = h0 / h2
            pv = h1 / h2
            # d(pu, pv)/dX = (M_row - p * M_3) / h2; residual p - observed
            for p_, obs, row in ((pu, u, M[0]), (pv, v, M[1])):
                acc.add_row((row[0] - p_ * M[2, 0]) * iz, (row[1] - p_ * M[2, 1]) * iz,
                            (row[2] - p_ * M[2, 2]) * iz, -(p_ - obs) * w)
        X = X + acc.solve()
    return X


def triangulate(points2d: np.ndarray, P: np.ndarray, *, refine: bool = True,
                iterations: int = 2) -> np.ndarray:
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
        Gauss-Newton steps (each is one 3x3 solve per point); two bring the
        result within 1e-7 mm of convergence for sub-pixel noise.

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
    n = points2d.shape[1]
    X = np.empty((n, 3))
    # blocks small enough for the temporaries to stay in cache
    for start in range(0, n, _BLOCK):
        sl = slice(start, start + _BLOCK)
        Xb = _linear(points2d[:, sl], P, valid[:, sl])
        if refine:
            Xb = _gauss_newton(Xb, points2d[:, sl], P, valid[:, sl], iterations)
        X[sl] = Xb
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
    n = points2d.shape[1]
    rms_px, rms_mm = np.empty(n), np.empty(n)
    # a block of points at a time (each point's residuals are its own): the temporaries
    # of a block, not of every point (a stereo check's block: 50 MB)
    for start in range(0, n, _BLOCK):
        sl = slice(start, start + _BLOCK)
        ok, seen = valid[:, sl], n_views[sl]
        px = reprojection_error(X[sl], points2d[:, sl], P)
        mm = ray_distance(X[sl], points2d[:, sl], P)
        with np.errstate(invalid="ignore", divide="ignore"):
            rms_px[sl] = np.sqrt(np.nansum(np.where(ok, px**2, np.nan), axis=0) / seen)
            rms_mm[sl] = np.sqrt(np.nansum(np.where(ok, mm**2, np.nan), axis=0) / seen)
    bad = n_views < 2
    rms_px[bad] = np.nan
    rms_mm[bad] = np.nan
    return Triangulation(points=X, residual_px=rms_px, residual_mm=rms_mm, n_views=n_views)
