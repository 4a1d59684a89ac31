"""Joint refinement of both cameras over many frames (bundle adjustment).

The helmet moves with the head, so each frame shows the 15 reference points
at another pose: many frames constrain the cameras far better than one. The
unknowns are every camera's pose and intrinsics (as in
:class:`~analysis.capture.calibration.LensModel`) and the helmet pose of every
frame but the reference one (whose helmet frame is the world frame, fixing
the gauge; the helmet's known geometry fixes the scale). ``least_squares``
solves it with an analytic sparse Jacobian: a residual depends only on its
camera's parameters and its frame's pose (``cv2.projectPoints`` gives the
camera block, the chain rule the pose block).

Arrays are views-first, as everywhere in :mod:`analysis.capture`:
observations ``(n_views, n_frames, n_points, 2)``, residuals
``(n_views, n_frames, n_points)``. :meth:`CameraGroup.bundle_adjust
<analysis.capture.cameras.CameraGroup.bundle_adjust>` is the same call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
import scipy.sparse
from scipy.optimize import least_squares

from analysis.capture.calibration import LensModel
from analysis.capture.cameras import Camera, CameraGroup, rodrigues, rotation_vector
from analysis.capture.headframe import kabsch
from analysis.errors import WorkbenchError
from analysis.progress import Progress, report


@dataclass
class BundleResult:
    """Cameras and helmet poses after joint refinement.

    Attributes
    ----------
    cameras : CameraGroup
    R : (n_frames, 3, 3) ndarray
        Helmet pose per frame: ``world = R @ helmet + t``.
    t : (n_frames, 3) ndarray
    residuals : (n_views, n_frames, n_points) ndarray
        Reprojection error (px) of each observation, NaN where unobserved.
    """

    cameras: CameraGroup
    R: np.ndarray
    t: np.ndarray
    residuals: np.ndarray

    def rms(self) -> np.ndarray:
        """``(n_views,)`` RMS reprojection error of each camera (px)."""
        r = self.residuals
        return np.sqrt(np.nanmean(r**2, axis=(1, 2)))

    @property
    def rms_all(self) -> float:
        """RMS reprojection error over every observation, px."""
        return float(np.sqrt(np.nanmean(self.residuals**2)))


def initial_poses(cameras: CameraGroup | Sequence[Camera], helmet: np.ndarray,
                  observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Helmet pose per frame from triangulation with fixed cameras and a rigid fit.

    Parameters
    ----------
    cameras : sequence of Camera
    helmet : (n_points, 3) ndarray
    observations : (n_views, n_frames, n_points, 2) ndarray
        Distorted pixels, NaN where unobserved.

    Returns
    -------
    R : (n_frames, 3, 3) ndarray
    t : (n_frames, 3) ndarray
    """
    world = CameraGroup(list(cameras)).triangulate(np.asarray(observations, dtype=float))
    return kabsch(helmet, world)


def _check(cameras: Sequence[Camera], helmet: np.ndarray, observations: np.ndarray) -> np.ndarray:
    obs = np.asarray(observations, dtype=float)
    if obs.ndim != 4 or obs.shape[0] != len(cameras) or obs.shape[2:] != (len(helmet), 2):
        raise WorkbenchError(f"observations must be ({len(cameras)} views, n_frames, "
                             f"{len(helmet)} points, 2), got shape {obs.shape}")
    return obs


def bundle_adjust(cameras: CameraGroup | Sequence[Camera], helmet: np.ndarray,
                  observations: np.ndarray, *,
                  model: LensModel = LensModel(radial=1, fix_aspect=True), reference: int = 0,
                  fix_cameras: bool = False, poses: tuple[np.ndarray, np.ndarray] | None = None,
                  max_nfev: int = 200, progress: Progress = None) -> BundleResult:
    """Refine cameras and per-frame helmet poses together.

    Parameters
    ----------
    cameras : CameraGroup or sequence of Camera
        Starting cameras (e.g. single-frame calibrations), world = helmet
        frame of frame `reference`.
    helmet : (n_points, 3) ndarray
        R1..R15 in the head frame (mm).
    observations : (n_views, n_frames, n_points, 2) ndarray
        Distorted pixels of the reference points; NaN where not seen.
    model : LensModel
        Intrinsics refined for every camera.
    reference : int
        Frame whose helmet pose stays the identity (the world frame). Ignored
        with `fix_cameras`.
    fix_cameras : bool
        Keep the cameras and fit only the poses (to evaluate cameras on
        held-out frames).
    poses : (R, t), optional
        Starting helmet poses; by default from :func:`initial_poses`.
    max_nfev : int
        Cap on residual evaluations.
    progress : callable, optional
        ``progress(done, max_nfev)`` after each evaluation; returning False cancels.

    Returns
    -------
    BundleResult

    Raises
    ------
    Cancelled
        When `progress` returns False.
    """
    cameras = list(cameras)
    helmet = np.asarray(helmet, dtype=float)
    obs = _check(cameras, helmet, observations)
    n_views, n_frames, n_points, _ = obs.shape
    valid = np.all(np.isfinite(obs), axis=-1)
    if poses is None:
        R0, t0 = initial_poses(cameras, helmet, obs)
    else:
        R0, t0 = (np.array(p, dtype=float) for p in poses)
    if fix_cameras:
        free_frames = np.arange(n_frames)
    else:
        R0[reference], t0[reference] = np.eye(3), np.zeros(3)
        free_frames = np.array([f for f in range(n_frames) if f != reference], dtype=int)
    lost = np.flatnonzero(~np.all(np.isfinite(t0), axis=1))
    if len(lost):
        raise WorkbenchError(f"frame {int(lost[0])}: too few reference points seen in both "
                             f"views to place the helmet")
    n_cam = 0 if fix_cameras else 6 + model.n_intrinsics
    cam0 = [np.concatenate([rotation_vector(c.R), c.t, model.pack(c)])
            for c in cameras]
    x0 = np.concatenate([np.concatenate(cam0) if n_cam else np.zeros(0),
                         np.concatenate([rotation_vector(R0[free_frames]),
                                         t0[free_frames]], axis=1).ravel()])
    frame_slot = np.full(n_frames, -1)
    frame_slot[free_frames] = np.arange(len(free_frames))
    vv, fv, pv = np.nonzero(valid)
    target = obs[valid]
    calls = [0]

    def unpack(x: np.ndarray) -> tuple[list[Camera], np.ndarray, np.ndarray]:
        cams = cameras
        if n_cam:
            cams = []
            for v, c in enumerate(cameras):
                p = x[v * n_cam:(v + 1) * n_cam]
                K, dist = model.unpack(p[6:], c)
                cams.append(Camera(name=c.name, K=K, dist=dist, R=rodrigues(p[:3]), t=p[3:6],
                                   size=c.size))
        q = x[n_views * n_cam:].reshape(-1, 6)
        R = R0.copy()
        t = t0.copy()
        R[free_frames] = rodrigues(q[:, :3])
        t[free_frames] = q[:, 3:]
        return cams, R, t

    def predict(x: np.ndarray) -> np.ndarray:
        cams, R, t = unpack(x)
        world = np.einsum("fij,nj->fni", R, helmet) + t[:, None, :]
        return np.stack([c.project(world) for c in cams])

    def residual(x: np.ndarray) -> np.ndarray:
        calls[0] += 1
        report(progress, min(calls[0], max_nfev), max_nfev)
        return (predict(x)[valid] - target).ravel()

    n_obs = len(fv)
    rows = np.arange(2 * n_obs).reshape(n_obs, 2)
    slot = frame_slot[fv]
    has = slot >= 0
    r_cam = np.repeat(rows, n_cam, axis=1).ravel()
    c_cam = np.tile(vv[:, None] * n_cam + np.arange(n_cam)[None], 2).ravel()
    r_pose = np.repeat(rows[has], 6, axis=1).ravel()
    c_pose = np.tile(n_views * n_cam + slot[has, None] * 6 + np.arange(6)[None], 2).ravel()
    r_idx = np.concatenate([r_cam, r_pose])
    c_idx = np.concatenate([c_cam, c_pose])
    dense = len(x0) <= 1500

    def jacobian(x: np.ndarray):
        # analytic: cv2.projectPoints gives d(uv)/d(camera); the chain rule through
        # X_cam = R_v (R_f h + t_f) + t_v gives d(uv)/d(pose_f), with cv2.Rodrigues' dR/dr
        cams, R, t = unpack(x)
        q = x[n_views * n_cam:].reshape(-1, 6)
        dR = np.zeros((n_frames, 3, 3, 3))
        for k, f in enumerate(free_frames):
            dR[f] = cv2.Rodrigues(q[k, :3].copy())[1].reshape(3, 3, 3)
        world = np.einsum("fij,nj->fni", R, helmet) + t[:, None, :]
        G = np.einsum("fkij,nj->fnik", dR, helmet)                   # dW_i / dr_k
        cam_vals = np.empty((n_obs, 2, n_cam))
        pose_vals = np.empty((n_obs, 2, 6))
        for v, c in enumerate(cams):
            _, J = cv2.projectPoints(world.reshape(-1, 3), rotation_vector(c.R), c.t.copy(),
                                     c.K, c.dist)
            J = J.reshape(n_frames, n_points, 2, -1)
            sel = vv == v
            Jv = J[fv[sel], pv[sel]]                                   # (n_sel, 2, 15)
            if n_cam:
                cam_vals[sel] = model.jacobian_columns(
                    Jv.reshape(-1, Jv.shape[-1])).reshape(-1, 2, n_cam)
            dW = Jv[..., 3:6] @ c.R                                    # d(uv)/d(world)
            pose_vals[sel, :, 3:] = dW
            pose_vals[sel, :, :3] = np.einsum("oaj,ojk->oak", dW, G[fv[sel], pv[sel]])
        data = np.concatenate([cam_vals.ravel(), pose_vals[has].ravel()])
        M = scipy.sparse.coo_matrix((data, (r_idx, c_idx)), shape=(2 * n_obs, len(x0)))
        return M.toarray() if dense else M.tocsr()

    if dense and len(x0) <= 2 * n_obs:
        sol = least_squares(residual, x0, jac=jacobian, method="lm", x_scale="jac",
                            xtol=1e-10, ftol=1e-10, max_nfev=max_nfev)
    else:
        sol = least_squares(residual, x0, jac=jacobian, method="trf", x_scale="jac",
                            tr_solver="exact" if dense else "lsmr",
                            xtol=1e-10, ftol=1e-10, max_nfev=max_nfev)
    cams, R, t = unpack(sol.x)
    res = np.full((n_views, n_frames, n_points), np.nan)
    res[valid] = np.linalg.norm(predict(sol.x)[valid] - target, axis=-1)
    return BundleResult(cameras=CameraGroup(list(cams)), R=R, t=t, residuals=res)


def heldout_frame_errors(cameras: CameraGroup | Sequence[Camera], helmet: np.ndarray,
                         observations: np.ndarray) -> np.ndarray:
    """Reprojection errors on frames the cameras were not fitted to.

    With the cameras fixed, only each frame's 6-DOF helmet pose is fitted to
    that frame's observations (all views at once); what is left is the
    cameras' error on unseen data.

    Parameters
    ----------
    cameras : CameraGroup or sequence of Camera
    helmet : (n_points, 3) ndarray
    observations : (n_views, n_frames, n_points, 2) ndarray

    Returns
    -------
    (n_views, n_frames, n_points) ndarray
        px, NaN where unobserved.
    """
    return bundle_adjust(cameras, helmet, observations, fix_cameras=True).residuals
