"""Head pose from the helmet points and fiducials expressed in the head frame.

The helmet's reference points R1..R15 are rigid with the head. In every
frame their triangulated world positions give the head pose by a rigid
least-squares fit (Kabsch 1976; Umeyama 1991 without scale), solved for all
frames at once with a batched 3x3 SVD. A point whose fit residual is far
above the others' (a mistracked dot) is dropped and the frame refitted.
Then ``head = R^T (world - t)`` removes the involuntary head motion.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from analysis.errors import WorkbenchError


@dataclass
class HeadPoses:
    """Per-frame pose of the helmet: ``world = R @ head + t``.

    Attributes
    ----------
    R : (n_frames, 3, 3) ndarray
        NaN in frames with fewer than three usable points.
    t : (n_frames, 3) ndarray
    residual : (n_frames, n_points) ndarray
        Distance (mm) between each observed point and the fitted model point,
        NaN where the point was not observed.
    used : (n_frames, n_points) bool ndarray
        Points the final fit used (observed, and not rejected as outliers or doubtful).
    rms : (n_frames,) ndarray
        RMS residual of the used points (mm).
    """

    R: np.ndarray
    t: np.ndarray
    residual: np.ndarray
    used: np.ndarray
    rms: np.ndarray

    @property
    def rejected(self) -> np.ndarray:
        """``(n_frames, n_points)`` observed points the fit left out (outliers, or doubtful)."""
        return np.isfinite(self.residual) & ~self.used


def kabsch(model: np.ndarray, observed: np.ndarray, weights: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transforms best mapping `model` onto `observed`, for many frames at once.

    Minimises ``sum_i w_i |R m_i + t - o_i|^2`` per frame (Kabsch / Umeyama
    without scale), with a determinant correction so ``R`` is a rotation.

    Parameters
    ----------
    model : (n_points, 3) ndarray
        Points in the body (head) frame.
    observed : (n_frames, n_points, 3) ndarray
        Their world positions per frame; NaN where not observed.
    weights : (n_frames, n_points) ndarray, optional
        Non-negative weights; 0 drops a point.

    Returns
    -------
    R : (n_frames, 3, 3) ndarray
    t : (n_frames, 3) ndarray
        NaN for frames with fewer than three weighted points.
    """
    model = np.asarray(model, dtype=float)
    observed = np.asarray(observed, dtype=float)
    if observed.ndim == 2:
        R, t = kabsch(model, observed[None], None if weights is None else np.asarray(weights)[None])
        return R[0], t[0]
    if model.ndim != 2 or model.shape[1] != 3 or observed.shape[1:] != model.shape:
        raise WorkbenchError(f"model must be (n_points, 3) and observed (n_frames, n_points, 3); "
                             f"got {model.shape} and {observed.shape}")
    ok = np.all(np.isfinite(observed), axis=-1)
    w = ok.astype(float) if weights is None else np.where(ok, np.asarray(weights, float), 0.0)
    obs = np.where(ok[..., None], observed, 0.0)
    wsum = w.sum(axis=1)
    safe = np.where(wsum > 0, wsum, 1.0)[:, None]
    mc = (w @ model) / safe
    oc = np.einsum("fn,fni->fi", w, obs) / safe
    H = np.einsum("fn,fni,fnj->fij", w, model[None] - mc[:, None], obs - oc[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", U, Vt)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("fji,fjk,flk->fil", Vt, D, U)
    t = oc - np.einsum("fij,fj->fi", R, mc)
    bad = (w > 0).sum(axis=1) < 3
    R[bad] = np.nan
    t[bad] = np.nan
    return R, t


def fit_head_poses(model: np.ndarray, observed: np.ndarray, *, outlier_ratio: float = 4.0,
                   outlier_min_mm: float = 1.0, max_rejected: int = 3,
                   doubtful: np.ndarray | None = None, min_trusted: int = 4) -> HeadPoses:
    """Per-frame helmet pose with an outlier check.

    Points marked `doubtful` are left out of a frame's fit where at least `min_trusted`
    others are observed (one wrong point among a few moves the least-squares pose so that
    its own residual is no outlier: issue865's right R10, behind P2 from that camera,
    filled between sightings of P2's dot, 3-11 mm off, the pose 1.1-1.4 mm RMS off over
    8-9 points). In each frame, the point with the largest residual is then dropped when its
    residual exceeds both `outlier_min_mm` and `outlier_ratio` times the
    median residual of the frame's other points; the frame is then refitted,
    up to `max_rejected` times. Frames are processed together.

    Parameters
    ----------
    model : (n_points, 3) ndarray
        R1..R15 in the head frame (``helmet.json``).
    observed : (n_frames, n_points, 3) ndarray
        Their triangulated world positions; NaN where not triangulated.
    outlier_ratio, outlier_min_mm : float
        Rejection thresholds.
    max_rejected : int
        At most this many points dropped per frame by the outlier check.
    doubtful : (n_frames, n_points) bool ndarray, optional
        Points whose tracks are doubtful there.
    min_trusted : int
        Fewest observed points that are not doubtful for the doubtful ones to be left out.

    Returns
    -------
    HeadPoses
    """
    model = np.asarray(model, dtype=float)
    observed = np.asarray(observed, dtype=float)
    seen = np.all(np.isfinite(observed), axis=-1)
    used = seen.copy()
    if doubtful is not None:
        trusted = seen & ~np.asarray(doubtful, bool)
        enough = trusted.sum(axis=1) >= min_trusted
        used[enough] = trusted[enough]
    start = used.copy()
    for _ in range(max_rejected):
        R, t = kabsch(model, observed, used.astype(float))
        residual = _residuals(model, observed, R, t)
        res_used = np.where(used, residual, np.nan)
        worst = np.nanargmax(np.where(np.isfinite(res_used), res_used, -1.0), axis=1)
        frames = np.arange(len(observed))
        worst_res = res_used[frames, worst]
        others = res_used.copy()
        others[frames, worst] = np.nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            typical = np.nanmedian(others, axis=1)
        n_rejected = (start & ~used).sum(axis=1)
        with np.errstate(invalid="ignore"):
            drop = (worst_res > outlier_min_mm) & (worst_res > outlier_ratio * typical) & \
                (used.sum(axis=1) > 4) & (n_rejected < max_rejected)
        if not np.any(drop):
            break
        used[frames[drop], worst[drop]] = False
    R, t = kabsch(model, observed, used.astype(float))
    residual = _residuals(model, observed, R, t)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = used.sum(axis=1)
        rms = np.sqrt(np.where(used, residual**2, 0.0).sum(axis=1) / n)
    rms[n < 3] = np.nan
    return HeadPoses(R=R, t=t, residual=residual, used=used, rms=rms)


def _residuals(model: np.ndarray, observed: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    pred = np.einsum("fij,nj->fni", R, model) + t[:, None, :]
    return np.linalg.norm(pred - observed, axis=-1)


def to_head_frame(world: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Express world points in the head frame: ``head = R^T (world - t)``.

    Parameters
    ----------
    world : (n_frames, n_markers, 3) ndarray
    R : (n_frames, 3, 3) ndarray
    t : (n_frames, 3) ndarray
        Head pose per frame (``world = R @ head + t``).

    Returns
    -------
    (n_frames, n_markers, 3) ndarray
    """
    world = np.asarray(world, dtype=float)
    return np.einsum("fji,fnj->fni", R, world - t[:, None, :])


def to_world_frame(head: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_head_frame`: ``world = R @ head + t`` (same shapes)."""
    return np.einsum("fij,fnj->fni", R, np.asarray(head, dtype=float)) + t[:, None, :]
