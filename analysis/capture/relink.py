"""Identities checked against the helmet's rigid geometry after linking (Section 3.3).

The frame-to-frame linker (:func:`~analysis.capture.tracking.link`) knows each marker's
motion only. When a helmet point is hidden and a dot appears near where it was, or a
face marker loses its dot next to a helmet dot, the linker may give the dot to the wrong
marker, and that marker then follows it as if it were its own. The helmet says otherwise:
its points move together, so in every frame with enough of them tracked a projection of
the helmet (DLT, fitted with the worst point left out: :func:`helmet_projections`) tells
where each one is. From it :func:`~analysis.capture.track_passes.unlink_off_the_helmet_rows`
takes back, before the lost helmet points are recovered
(:func:`~analysis.capture.identify.recover_reference_points`):

- a helmet point tracked away from its projection (another dot taken while it was hidden);
- a face marker on the projection of a helmet point that holds no position there (it took
  the helmet point's dot).
"""

from __future__ import annotations

import numpy as np

from analysis.capture.identify import batched_dlt
from analysis.markers import TRACK_FLAGS

__all__ = ["helmet_projections"]

MISSING = TRACK_FLAGS["missing"]


def helmet_projections(uv: np.ndarray, reference3d: np.ndarray, *, min_points: int = 8,
                       outlier_px: float = 3.0, max_rms: float = 1.5
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Each helmet point's projection in the frames with enough tracked helmet points.

    A projection matrix is fitted per frame (DLT) to the tracked helmet points; where a
    point is more than `outlier_px` off that fit, it is refitted without each point in
    turn and the fit that leaves out the point whose absence fits the others best is
    kept, so that one wrong point does not move the others' projections.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
        Tracked positions, NaN where missing.
    reference3d : (n_markers, 3) ndarray
        Helmet coordinates (mm), NaN rows for the markers not on the helmet.
    min_points : int
        Fewest tracked helmet points (besides the one left out) of a fit.
    outlier_px : float
        Distance from the first fit beyond which the farthest point is left out.
    max_rms : float
        Largest RMS residual (px) of the points kept for a frame's projection to be used.

    Returns
    -------
    proj : (n_frames, n_markers, 2) ndarray
        Projections of the helmet points (NaN for the other markers and the frames
        without a usable fit).
    kept : (n_frames, n_markers) bool ndarray
        The tracked helmet points each frame's fit used.
    """
    n, m = uv.shape[:2]
    proj = np.full((n, m, 2), np.nan)
    kept = np.zeros((n, m), dtype=bool)
    ref3 = np.asarray(reference3d, float)
    ref = np.flatnonzero(np.isfinite(ref3[:, 0]))
    if ref.size <= min_points or n == 0:
        return proj, kept
    X = ref3[ref]
    x = uv[:, ref]
    have = np.isfinite(x[..., 0])
    frames = np.flatnonzero(have.sum(axis=1) > min_points)
    if frames.size == 0:
        return proj, kept
    x, use = x[frames], have[frames]
    Xh = np.c_[X, np.ones(len(X))]

    def project(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = np.einsum("fij,nj->fni", batched_dlt(X, x, mask), Xh)
        with np.errstate(all="ignore"):
            p = h[..., :2] / h[..., 2:3]
            err = np.where(mask, np.linalg.norm(p - x, axis=2), np.nan)
        return p, err

    p, err = project(use)
    worst = np.where(np.isfinite(err), err, -1.0).max(axis=1)
    out = np.flatnonzero(worst > outlier_px)
    if out.size:
        # the fit leaving out the point whose absence fits the others best
        x_all, have_all = x, have[frames]
        x, sub = x_all[out], have_all[out]
        best = np.full(out.size, np.inf)
        best_p, best_err = p[out].copy(), err[out].copy()
        best_use = use[out].copy()
        for i in np.flatnonzero(sub.any(axis=0)):
            mask = sub.copy()
            mask[:, i] = False
            h = np.einsum("fij,nj->fni", batched_dlt(X, x, mask), Xh)
            with np.errstate(all="ignore"):
                pi = h[..., :2] / h[..., 2:3]
                ei = np.where(sub, np.linalg.norm(pi - x, axis=2), np.nan)
                score = np.sqrt(np.nanmean(np.where(mask, ei, np.nan) ** 2, axis=1))
            better = sub[:, i] & (score < best)
            best[better] = score[better]
            best_p[better], best_err[better], best_use[better] = pi[better], ei[better], mask[better]
        p[out], err[out], use[out] = best_p, best_err, best_use
        x = x_all
    with np.errstate(all="ignore"):
        rms = np.sqrt(np.nanmean(np.where(use, err, np.nan) ** 2, axis=1))
    good = np.isfinite(rms) & (rms <= max_rms)
    proj[frames[good][:, None], ref[None, :]] = p[good]
    kept[frames[good][:, None], ref[None, :]] = use[good]
    return proj, kept
