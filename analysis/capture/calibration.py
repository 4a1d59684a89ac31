"""Camera calibration from the helmet's reference points (paper Section 3.3).

Per camera: the normalised 11-parameter direct linear transformation (DLT;
Abdel-Aziz & Karara 1971, normalised as in Hartley & Zisserman Sec. 7.1 and
4.4.4), its decomposition into ``K``, ``R``, ``t`` by RQ, and a non-linear
refinement of focal lengths, principal point, pose and radial distortion by
``scipy.optimize.least_squares``. Residuals are reported per point, on the
fitted points and held out (leave one point out). Degenerate input (fewer
than six points, coplanar or collinear points, a point behind the camera, one
point far off the rest) is refused with a message naming the problem.

The 11 DLT coefficients ``L1..L11`` are those of
``u = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)``,
``v = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)``
(mm in, pixels out, image origin at the top-left corner), i.e. ``P / P[2, 3]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares

from analysis.capture.cameras import CAMERA_KEYS, IMAGE_SIZE, Camera, rodrigues, rotation_vector
from analysis.errors import WorkbenchError

MIN_POINTS = 6
CALIBRATION_VERSION = 1


class CalibrationError(WorkbenchError):
    """The reference observations cannot give a trustworthy calibration."""


@dataclass
class CameraCalibration:
    """One calibrated camera and how well it fits its reference points.

    Attributes
    ----------
    camera : Camera
    names : list of str
        Reference points used, in the order of the residual arrays.
    residuals : (n,) ndarray
        Reprojection error of each fitted point (px).
    heldout : (n,) ndarray
        Error of each point predicted by a calibration fitted without it (px);
        NaN when not computed.
    dlt : (11,) ndarray
        The linear DLT coefficients ``L1..L11`` before refinement.
    frame : int or None
        Session frame of the observations.
    method : str
        ``"dlt"``, or ``"dlt+refine[...]"`` naming the refined parameters
        (:func:`describe_model`).
    """

    camera: Camera
    names: list[str]
    residuals: np.ndarray
    heldout: np.ndarray
    dlt: np.ndarray
    frame: int | None = None
    method: str = "dlt+refine"
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def rms(self) -> float:
        """RMS reprojection error of the fitted points (px)."""
        return float(np.sqrt(np.mean(self.residuals**2)))

    @property
    def heldout_rms(self) -> float:
        """RMS of the leave-one-out prediction errors (px)."""
        return float(np.sqrt(np.nanmean(self.heldout**2))) if np.any(np.isfinite(self.heldout)) \
            else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """The per-camera entry of ``calibration.json`` (``docs/formats.md``)."""
        out = self.camera.to_dict()
        out.update({
            "frame": self.frame,
            "method": self.method,
            "points": list(self.names),
            "residuals": {n: _num(r) for n, r in zip(self.names, self.residuals)},
            "heldout_residuals": {n: _num(r) for n, r in zip(self.names, self.heldout)},
            "rms_px": _num(self.rms),
            "heldout_rms_px": _num(self.heldout_rms),
            "dlt": [float(x) for x in self.dlt],
        })
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, name: str, data: dict[str, Any]) -> "CameraCalibration":
        """Rebuild from :meth:`to_dict` output (a ``calibration.json`` camera) for view `name`."""
        camera = Camera.from_dict(name, data)
        names = list(data.get("points", list(data.get("residuals", {}))))
        res = data.get("residuals", {})
        held = data.get("heldout_residuals", {})
        dlt = data.get("dlt") or dlt_coefficients(camera.P).tolist()
        extra = {k: v for k, v in data.items() if k not in {
            *CAMERA_KEYS, "frame", "method", "points", "residuals", "heldout_residuals",
            "rms_px", "heldout_rms_px", "dlt"}}
        return cls(camera=camera, names=names,
                   residuals=np.array([_nan(res.get(n)) for n in names]),
                   heldout=np.array([_nan(held.get(n)) for n in names]),
                   dlt=np.asarray(dlt, dtype=float), frame=data.get("frame"),
                   method=data.get("method", "dlt+refine"), extra=extra)


def _num(x: float) -> float | None:
    return None if not math.isfinite(float(x)) else float(x)


def _nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


# -- input checks ---------------------------------------------------------------

def check_reference_points(points3d: np.ndarray, points2d: np.ndarray,
                           names: Sequence[str] | None = None, *,
                           flatness: float = 0.01) -> np.ndarray:
    """Validate reference observations for a DLT; return the mask of usable points.

    Parameters
    ----------
    points3d : (n, 3) ndarray
        Known 3D positions (mm).
    points2d : (n, 2) ndarray
        Observed pixels, NaN where the point was not seen.
    names : sequence of str, optional
        Point names for the messages.
    flatness : float
        Points whose spread across their best plane (or line) is below this
        fraction of their largest spread count as coplanar (collinear).

    Returns
    -------
    (n,) bool ndarray
        Points with finite 3D and 2D coordinates.

    Raises
    ------
    CalibrationError
        Fewer than six usable points, the usable points coplanar or collinear,
        or their image positions collinear (or all one pixel).
    """
    points3d, points2d = _as_pairs(points3d, points2d)
    names = _names(names, len(points3d))
    ok = np.all(np.isfinite(points3d), axis=1) & np.all(np.isfinite(points2d), axis=1)
    n = int(ok.sum())
    if n < MIN_POINTS:
        seen = ", ".join(np.asarray(names)[ok]) or "none"
        raise CalibrationError(f"calibration needs at least {MIN_POINTS} reference points seen "
                               f"in the image, got {n} ({seen})")
    X = points3d[ok] - points3d[ok].mean(axis=0)
    s = np.linalg.svd(X, compute_uv=False)
    if s[0] <= 0 or s[1] < flatness * s[0]:
        raise CalibrationError(f"the {n} reference points are collinear: a camera cannot be "
                               f"calibrated from points on one line")
    if s[2] < flatness * s[0]:
        raise CalibrationError(f"the {n} reference points are coplanar: the 11-parameter DLT "
                               f"needs points spread in depth (not all on one plane)")
    x = points2d[ok] - points2d[ok].mean(axis=0)
    s2 = np.linalg.svd(x, compute_uv=False)
    if s2[0] <= 0 or s2[1] < flatness * s2[0]:
        what = "all at one pixel" if s2[0] <= 0 else "on one line"
        raise CalibrationError(f"the image positions of the {n} reference points are {what}: "
                               f"check that they are the clicked or detected dots "
                               f"({', '.join(np.asarray(names)[ok])})")
    return ok


def _as_pairs(points3d: Any, points2d: Any) -> tuple[np.ndarray, np.ndarray]:
    points3d = np.asarray(points3d, dtype=float)
    points2d = np.asarray(points2d, dtype=float)
    if points3d.ndim != 2 or points3d.shape[1] != 3:
        raise CalibrationError(f"3D points must be (n, 3), got shape {points3d.shape}")
    if points2d.shape != (len(points3d), 2):
        raise CalibrationError(f"2D points must be ({len(points3d)}, 2) to match the 3D points, "
                               f"got shape {points2d.shape}")
    return points3d, points2d


def _names(names: Sequence[str] | None, n: int) -> list[str]:
    if names is None:
        return [f"#{i + 1}" for i in range(n)]
    names = list(names)
    if len(names) != n:
        raise CalibrationError(f"{len(names)} point names for {n} points")
    return names


# -- linear DLT -----------------------------------------------------------------

def _normalizer(points: np.ndarray) -> np.ndarray:
    """Similarity moving the centroid to 0 and the mean distance to sqrt(dim)."""
    dim = points.shape[1]
    c = points.mean(axis=0)
    d = np.mean(np.linalg.norm(points - c, axis=1))
    s = math.sqrt(dim) / d if d > 0 else 1.0
    T = np.eye(dim + 1)
    T[:dim, :dim] *= s
    T[:dim, dim] = -s * c
    return T


def dlt(points3d: np.ndarray, points2d: np.ndarray) -> np.ndarray:
    """Projection matrix by the normalised direct linear transformation.

    Parameters
    ----------
    points3d : (n, 3) ndarray
        World points (mm), n >= 6, not coplanar.
    points2d : (n, 2) ndarray
        Their pixels.

    Returns
    -------
    (3, 4) ndarray
        ``P`` scaled so that ``P[2, 3] = 1`` (the 11-parameter form), sign
        chosen so that ``det(P[:, :3]) > 0``.

    Notes
    -----
    Both point sets are normalised (centroid at the origin, mean distance
    sqrt(3) and sqrt(2)) before the homogeneous least-squares solve by SVD,
    which makes the solution independent of the units and origin.
    """
    points3d, points2d = _as_pairs(points3d, points2d)
    T3 = _normalizer(points3d)
    T2 = _normalizer(points2d)
    X = points3d @ T3[:3, :3].T + T3[:3, 3]
    x = points2d @ T2[:2, :2].T + T2[:2, 2]
    n = len(X)
    Xh = np.hstack([X, np.ones((n, 1))])
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xh
    A[0::2, 8:12] = -x[:, 0:1] * Xh
    A[1::2, 4:8] = Xh
    A[1::2, 8:12] = -x[:, 1:2] * Xh
    Pn = np.linalg.svd(A)[2][-1].reshape(3, 4)
    P = np.linalg.inv(T2) @ Pn @ T3
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    return P / abs(P[2, 3]) if abs(P[2, 3]) > 1e-12 * np.abs(P).max() else P / np.abs(P).max()


def dlt_coefficients(P: np.ndarray) -> np.ndarray:
    """The 11 DLT coefficients ``L1..L11`` of a projection matrix (``P / P[2, 3]``).

    Parameters
    ----------
    P : (3, 4) ndarray

    Returns
    -------
    (11,) ndarray
    """
    P = np.asarray(P, dtype=float)
    if P.shape != (3, 4):
        raise CalibrationError(f"a projection matrix is 3x4, got shape {P.shape}")
    if abs(P[2, 3]) < 1e-12 * np.abs(P).max():
        raise CalibrationError("P[2, 3] is zero (the world origin lies in the camera's focal "
                               "plane): the 11-coefficient form does not exist")
    return (P / P[2, 3]).ravel()[:11]


def projection_from_dlt(coefficients: Sequence[float]) -> np.ndarray:
    """``(3, 4)`` projection matrix from the 11 DLT coefficients ``L1..L11``."""
    L = np.asarray(coefficients, dtype=float).ravel()
    if L.shape != (11,) or not np.all(np.isfinite(L)):
        raise CalibrationError(f"expected 11 finite DLT coefficients, got {L.size}")
    P = np.append(L, 1.0).reshape(3, 4)
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    return P


def decompose_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split a projection matrix into ``K``, ``R``, ``t`` (RQ decomposition).

    Parameters
    ----------
    P : (3, 4) ndarray
        Any scale and sign.

    Returns
    -------
    K : (3, 3) ndarray
        Upper triangular, positive diagonal, ``K[2, 2] = 1``.
    R : (3, 3) ndarray
        Rotation (``det R = +1``).
    t : (3,) ndarray
        So that ``P ~ K [R | t]``.
    """
    P = np.asarray(P, dtype=float)
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    K, R = scipy.linalg.rq(P[:, :3])
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R
    t = np.linalg.solve(K, P[:, 3])
    return K / K[2, 2], R, t


def camera_from_projection(P: np.ndarray, *, name: str = "",
                           size: tuple[int, int] = IMAGE_SIZE) -> Camera:
    """A distortion-free :class:`Camera` with the given projection matrix."""
    K, R, t = decompose_projection(P)
    return Camera(name=name, K=K, R=R, t=t, size=size)


# -- non-linear refinement ------------------------------------------------------

@dataclass(frozen=True)
class LensModel:
    """Which intrinsic parameters the refinement fits.

    Attributes
    ----------
    radial : int
        Radial distortion terms fitted: 0, 1 (k1), 2 (k1, k2) or 3 (k1, k2, k3).
    tangential : bool
        Fit p1, p2.
    fix_aspect : bool
        One focal length for both axes (square pixels).
    fix_principal_point : bool
        Keep cx, cy as they start.
    """

    radial: int = 1
    tangential: bool = False
    fix_aspect: bool = False
    fix_principal_point: bool = False

    def __post_init__(self) -> None:
        if self.radial not in (0, 1, 2, 3):
            raise CalibrationError(f"radial distortion terms must be 0, 1, 2 or 3, got {self.radial!r}")

    @property
    def n_intrinsics(self) -> int:
        """Number of intrinsic parameters the refinement fits."""
        return (1 if self.fix_aspect else 2) + (0 if self.fix_principal_point else 2) + \
            self.radial + (2 if self.tangential else 0)

    def pack(self, camera: Camera) -> np.ndarray:
        """The intrinsics of `camera` this model fits, as a parameter vector.

        In order: ``f`` (or ``fx, fy``), ``cx, cy`` (unless fixed), the radial
        terms ``k1, k2, k3`` fitted, ``p1, p2`` (if tangential).

        Returns
        -------
        (n_intrinsics,) ndarray

        Examples
        --------
        >>> cam = Camera("v", K=[[800, 0, 360], [0, 810, 288], [0, 0, 1]], dist=[-0.1, 0.02])
        >>> LensModel(radial=2).pack(cam).tolist()
        [800.0, 810.0, 360.0, 288.0, -0.1, 0.02]
        >>> K, dist = LensModel(radial=2).unpack(LensModel(radial=2).pack(cam), cam)
        >>> bool(np.allclose(K, cam.K) and np.allclose(dist, cam.dist))
        True
        """
        K, d = camera.K, camera.dist
        p = [math.sqrt(K[0, 0] * K[1, 1])] if self.fix_aspect else [K[0, 0], K[1, 1]]
        if not self.fix_principal_point:
            p += [K[0, 2], K[1, 2]]
        p += [d[0], d[1], d[4]][:self.radial]
        if self.tangential:
            p += [d[2], d[3]]
        return np.array(p, dtype=float)

    def unpack(self, params: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """``K`` (3, 3) and ``dist`` (5,) from a vector of :meth:`pack`.

        What the model does not fit is taken from `camera` (a fixed principal
        point) or zero (distortion terms not fitted); the skew is zero.
        """
        p = params
        if self.fix_aspect:
            fx = fy = p[0]
            i = 1
        else:
            fx, fy = p[0], p[1]
            i = 2
        if self.fix_principal_point:
            cx, cy = camera.K[0, 2], camera.K[1, 2]
        else:
            cx, cy = p[i], p[i + 1]
            i += 2
        dist = np.zeros(5)
        dist[[0, 1, 4][:self.radial]] = p[i:i + self.radial]
        i += self.radial
        if self.tangential:
            dist[2:4] = p[i:i + 2]
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return K, dist

    def jacobian_columns(self, J: np.ndarray) -> np.ndarray:
        """Columns of ``cv2.projectPoints``' Jacobian ``(2n, 15)`` (rvec, tvec, fx, fy, cx,
        cy, k1, k2, p1, p2, k3, ...) for the pose and this model's :meth:`pack` vector:
        ``(2n, 6 + n_intrinsics)``."""
        cols = [J[:, 0:6]]
        cols.append((J[:, 6] + J[:, 7])[:, None] if self.fix_aspect else J[:, 6:8])
        if not self.fix_principal_point:
            cols.append(J[:, 8:10])
        cols.append(J[:, [10, 11, 14][:self.radial]])
        if self.tangential:
            cols.append(J[:, 12:14])
        return np.hstack(cols)


def refine_camera(camera: Camera, points3d: np.ndarray, points2d: np.ndarray, *,
                  model: LensModel = LensModel()) -> Camera:
    """Refine pose, focal lengths, principal point and distortion by least squares.

    Minimises the sum of squared reprojection errors (px) with
    ``scipy.optimize.least_squares`` (Levenberg-Marquardt, analytic Jacobian
    from ``cv2.projectPoints``), starting from `camera` (usually the DLT's
    decomposition, skew dropped).

    Parameters
    ----------
    camera : Camera
        Starting point.
    points3d : (n, 3) ndarray
    points2d : (n, 2) ndarray
        Distorted pixel observations, all finite.
    model : LensModel
        Which intrinsics to fit.

    Returns
    -------
    Camera
    """
    import cv2

    points3d, points2d = _as_pairs(points3d, points2d)
    obj = np.ascontiguousarray(points3d, dtype=np.float64)
    target = points2d.ravel()
    x0 = np.concatenate([rotation_vector(camera.R), camera.t, model.pack(camera)])

    def project(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K, dist = model.unpack(x[6:], camera)
        uv, J = cv2.projectPoints(obj, x[:3].copy(), x[3:6].copy(), K, dist)
        return uv.reshape(-1), J

    def residual(x: np.ndarray) -> np.ndarray:
        return project(x)[0] - target

    def jacobian(x: np.ndarray) -> np.ndarray:
        return model.jacobian_columns(project(x)[1])

    method = "lm" if len(target) >= len(x0) else "trf"
    sol = least_squares(residual, x0, jac=jacobian, method=method, x_scale="jac",
                        xtol=1e-12, ftol=1e-12, max_nfev=200)
    K, dist = model.unpack(sol.x[6:], camera)
    return Camera(name=camera.name, K=K, dist=dist, R=rodrigues(sol.x[:3]), t=sol.x[3:6],
                  size=camera.size)


# -- the public calibration call --------------------------------------------------

def _fit(points3d: np.ndarray, points2d: np.ndarray, *, name: str, size: tuple[int, int],
         refine: bool, model: LensModel) -> tuple[Camera, np.ndarray]:
    P = dlt(points3d, points2d)
    camera = camera_from_projection(P, name=name, size=size)
    if refine:
        camera.K[0, 1] = 0.0
        camera = refine_camera(camera, points3d, points2d, model=model)
    return camera, P


def _behind(camera: Camera, points3d: np.ndarray, names: list[str]) -> None:
    depth = camera.depth(points3d)
    behind = depth <= 0
    if np.all(behind):
        raise CalibrationError("every reference point comes out behind the camera: the helmet "
                               "coordinates may be mirrored (not right-handed) or the image flipped")
    if np.any(behind):
        which = ", ".join(np.asarray(names)[behind])
        if int(behind.sum()) == 1:
            raise CalibrationError(f"reference point {which} comes out behind the camera: "
                                   f"check its 3D coordinates and its image position")
        raise CalibrationError(f"reference points {which} come out behind the camera: "
                               f"check their 3D coordinates and image positions")


def _outlier(points3d: np.ndarray, points2d: np.ndarray, names: list[str], *,
             ratio: float, min_px: float) -> None:
    """Raise naming the point whose leave-one-out DLT error is far above the rest."""
    n = len(points3d)
    if n < MIN_POINTS + 2:
        return
    loo = _loo_dlt_errors(points3d, points2d)
    worst = int(np.argmax(loo))
    keep = np.arange(n) != worst
    rest = _loo_dlt_errors(points3d[keep], points2d[keep])
    P = dlt(points3d[keep], points2d[keep])
    err = float(np.linalg.norm(_project_P(P, points3d[worst:worst + 1]) - points2d[worst]))
    typical = float(np.median(rest))
    if err > min_px and err > ratio * typical:
        raise CalibrationError(
            f"reference point {names[worst]} is off by {err:.1f} px from where the other "
            f"{n - 1} points put it (their typical held-out error is {typical:.2f} px): "
            f"check its label or its 3D coordinates, or leave it out")


def _project_P(P: np.ndarray, points3d: np.ndarray) -> np.ndarray:
    h = points3d @ P[:, :3].T + P[:, 3]
    return h[:, :2] / h[:, 2:3]


def _loo_dlt_errors(points3d: np.ndarray, points2d: np.ndarray) -> np.ndarray:
    n = len(points3d)
    out = np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        P = dlt(points3d[keep], points2d[keep])
        out[i] = np.linalg.norm(_project_P(P, points3d[i:i + 1]) - points2d[i])
    return out


#: Candidate refinements of ``model="auto"`` (the linear DLT, 11 parameters with skew,
#: competes too): pinhole with square pixels, with free aspect ratio. Lens distortion is
#: left to the bundle adjustment: from one frame's 15 points or fewer, all on the helmet,
#: k1 lowers the held-out error on those points yet extrapolates badly to the face below
#: them (on simulated sessions it raised the 3D error of P1..P4 by a third).
AUTO_MODELS = (LensModel(radial=0, fix_aspect=True), LensModel(radial=0))


def describe_model(model: LensModel | None) -> str:
    """Short name of a refinement model, e.g. ``"dlt+refine[f,c,k1]"``; ``"dlt"`` for None."""
    if model is None:
        return "dlt"
    parts = ["f" if model.fix_aspect else "fx,fy"]
    if not model.fix_principal_point:
        parts.append("c")
    parts += ["k1", "k2", "k3"][:model.radial]
    if model.tangential:
        parts.append("p1,p2")
    return "dlt+refine[" + ",".join(parts) + "]"


def _leave_one_out(camera: Camera, X: np.ndarray, x: np.ndarray, model: LensModel | None,
                   *, name: str, size: tuple[int, int]) -> np.ndarray:
    held = np.full(len(X), np.nan)
    if len(X) - 1 < MIN_POINTS:
        return held
    for i in range(len(X)):
        keep = np.arange(len(X)) != i
        if model is not None:
            # start from the full fit: the same minimum, reached in a few steps
            cam_i = refine_camera(camera, X[keep], x[keep], model=model)
        else:
            cam_i, _ = _fit(X[keep], x[keep], name=name, size=size, refine=False,
                            model=LensModel())
        held[i] = np.linalg.norm(cam_i.project(X[i]) - x[i])
    return held


def calibrate_camera(points3d: np.ndarray, points2d: np.ndarray, *,
                     names: Sequence[str] | None = None, name: str = "",
                     size: tuple[int, int] = IMAGE_SIZE, refine: bool = True,
                     model: LensModel | str = "auto", heldout: bool = True,
                     check_outliers: bool = True, outlier_ratio: float = 8.0,
                     outlier_min_px: float = 2.0, frame: int | None = None) -> CameraCalibration:
    """Calibrate one camera from reference points of known 3D position.

    Normalised 11-parameter DLT, RQ decomposition, then (if `refine`)
    least-squares refinement of pose, focal lengths, principal point and the
    distortion terms of `model`.

    Parameters
    ----------
    points3d : (n, 3) ndarray
        Reference points in the world (helmet) frame, mm.
    points2d : (n, 2) ndarray
        Their observed (distorted) pixels; NaN rows are left out.
    names : sequence of str, optional
        Point names (``R1``...), used in messages and the residual table.
    name : str
        View name.
    size : (int, int)
        Image width and height.
    refine : bool
        Run the non-linear refinement after the DLT.
    model : LensModel or "auto"
        Intrinsics fitted by the refinement. ``"auto"`` chooses among the
        linear DLT and :data:`AUTO_MODELS` (distortion-free) the one with the
        smallest leave-one-point-out error; pass e.g. ``LensModel(radial=1)``
        to fit k1 from this frame alone.
    heldout : bool
        Also compute leave-one-point-out prediction errors (one refit per
        point); always done for ``model="auto"``.
    check_outliers : bool
        Refuse a point whose held-out DLT error exceeds both `outlier_min_px`
        and `outlier_ratio` times the other points' typical held-out error.
    frame : int, optional
        Session frame of the observations (recorded in the result).

    Returns
    -------
    CameraCalibration
        ``method`` names the model used (see :func:`describe_model`).

    Raises
    ------
    CalibrationError
        For fewer than six points, coplanar or collinear points, a point
        behind the camera, or an outlier (named).
    """
    names = _names(names, len(np.asarray(points3d)))
    ok = check_reference_points(points3d, points2d, names)
    X = np.asarray(points3d, dtype=float)[ok]
    x = np.asarray(points2d, dtype=float)[ok]
    used = [n for n, k in zip(names, ok) if k]
    P = dlt(X, x)
    _behind(camera_from_projection(P, name=name, size=size), X, used)
    if check_outliers:
        _outlier(X, x, used, ratio=outlier_ratio, min_px=outlier_min_px)
    if not refine:
        candidates: list[LensModel | None] = [None]
    elif isinstance(model, str):
        if model != "auto":
            raise CalibrationError(f"unknown calibration model {model!r} (use 'auto' or a LensModel)")
        candidates = [None, *AUTO_MODELS] if len(X) - 1 >= MIN_POINTS else [AUTO_MODELS[0]]
    else:
        candidates = [model]
    best = None
    for cand in candidates:
        camera, _ = _fit(X, x, name=name, size=size, refine=cand is not None,
                         model=cand or LensModel())
        held = (_leave_one_out(camera, X, x, cand, name=name, size=size)
                if heldout or len(candidates) > 1 else np.full(len(X), np.nan))
        score = float(np.sqrt(np.nanmean(held**2))) if np.any(np.isfinite(held)) else 0.0
        if best is None or score < best[0]:
            best = (score, cand, camera, held)
    _, chosen, camera, held = best
    _behind(camera, X, used)
    residuals = np.linalg.norm(camera.project(X) - x, axis=1)
    return CameraCalibration(camera=camera, names=used, residuals=residuals, heldout=held,
                             dlt=dlt_coefficients(P), frame=frame, method=describe_model(chosen))


# -- files ----------------------------------------------------------------------

def calibration_document(calibrations: dict[str, CameraCalibration], **extra: Any) -> dict[str, Any]:
    """The JSON content of ``calibration.json``: ``{"version", "units", "cameras": {view: ...}}``."""
    doc: dict[str, Any] = {"version": CALIBRATION_VERSION, "units": "mm",
                           "cameras": {v: c.to_dict() for v, c in calibrations.items()}}
    doc.update(extra)
    return doc


def write_calibration_json(path: str | Path, calibrations: dict[str, CameraCalibration],
                           **extra: Any) -> Path:
    """Write ``calibration.json`` atomically (per camera P, K, dist, R, t, residuals)."""
    from analysis.session.manifest import write_json_atomic

    path = Path(path)
    write_json_atomic(path, calibration_document(calibrations, **extra))
    return path


def read_calibration_json(path: str | Path) -> dict[str, CameraCalibration]:
    """Read ``calibration.json`` written by :func:`write_calibration_json`.

    Raises
    ------
    WorkbenchError
        Naming the file and the camera that is malformed.
    """
    from analysis.session.manifest import read_json

    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), dict):
        raise CalibrationError("expected an object with a 'cameras' object", path=path)
    out = {}
    for view, cam in data["cameras"].items():
        try:
            out[view] = CameraCalibration.from_dict(view, cam)
        except WorkbenchError as exc:
            raise CalibrationError(exc.message, path=path) from None
        except (TypeError, ValueError, AttributeError, KeyError, IndexError,
                OverflowError) as exc:     # a value of the wrong type or size
            raise CalibrationError(f"camera '{view}' is malformed ({type(exc).__name__}: "
                                   f"{str(exc).splitlines()[0] if str(exc) else ''})",
                                   path=path) from None
        with np.errstate(over="ignore", invalid="ignore"):
            finite = bool(np.isfinite(out[view].camera.P).all())
        if not finite:
            raise CalibrationError(f"camera '{view}': its values are too large to make a "
                                   "projection matrix of finite numbers", path=path)
    return out


def write_dlt_file(path: str | Path, coefficients: dict[str, np.ndarray]) -> Path:
    """Write DLT coefficients as CSV: 11 rows (L1..L11), one column per view.

    The layout DLTdv/easyWand-style tools exchange; the first line is a
    ``#``-comment naming the views in column order.
    """
    path = Path(path)
    views = list(coefficients)
    L = np.stack([np.asarray(coefficients[v], dtype=float).ravel() for v in views], axis=1)
    if L.shape[0] != 11:
        raise CalibrationError(f"expected 11 DLT coefficients per view, got {L.shape[0]}")
    if not path.parent.is_dir():
        raise CalibrationError("the folder to write the DLT coefficients in does not exist",
                               path=path.parent)
    lines = ["# " + ",".join(views)] + [",".join(f"{x:.12g}" for x in row) for row in L]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def read_dlt_file(path: str | Path, views: Sequence[str]) -> dict[str, np.ndarray]:
    """Read 11 DLT coefficients per view from CSV (11 rows, one column per view).

    Parameters
    ----------
    path : str or Path
    views : sequence of str
        View names in column order, used when the file has no ``# names`` line.

    Returns
    -------
    dict
        ``{view: (11,) ndarray}``.

    Raises
    ------
    CalibrationError
        Naming the file and line of a malformed value or a wrong row or column count.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError("DLT coefficient file not found", path=path)
    names = list(views)
    rows: list[list[float]] = []
    try:
        text_lines = path.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"not UTF-8 text (byte {exc.start})", path=path) from None
    except OSError as exc:
        raise CalibrationError(f"cannot be read: {exc.strerror}", path=path) from None
    for lineno, line in enumerate(text_lines, 1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            header = [h.strip() for h in text[1:].replace("\t", ",").split(",") if h.strip()]
            if header:
                names = header
            continue
        parts = [p for p in text.replace("\t", ",").replace(" ", ",").split(",") if p]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise CalibrationError(f"not a number in {text!r}", path=path, line=lineno) from None
        if not all(math.isfinite(v) for v in values):
            raise CalibrationError("coefficients must be finite", path=path, line=lineno)
        if rows and len(values) != len(rows[0]):
            raise CalibrationError(f"{len(values)} columns, expected {len(rows[0])}",
                                   path=path, line=lineno)
        rows.append(values)
    if len(rows) != 11:
        raise CalibrationError(f"expected 11 rows of coefficients (L1..L11), got {len(rows)}",
                               path=path)
    L = np.array(rows)
    if L.shape[1] != len(names):
        raise CalibrationError(f"{L.shape[1]} columns of coefficients for views "
                               f"{', '.join(names)}", path=path)
    return {v: L[:, j] for j, v in enumerate(names)}
