"""Pinhole cameras with OpenCV-style lens distortion, one view or a stacked group.

Shape convention (as aniposelib): views, then frames or points, then
coordinates; a missing observation is NaN. Distortion coefficients follow
OpenCV's order ``[k1, k2, p1, p2, k3]``; ``P = K [R | t]`` maps world
millimetres to *undistorted* pixels, and :meth:`Camera.project` adds the
distortion, giving the pixels the camera sees.

:class:`CameraGroup` is the façade: calibrate, bundle-adjust, project,
triangulate, reprojection error, to and from JSON. One camera's JSON form
(``calibration.json`` and the simulator's ``truth.json`` alike) is written by
:func:`camera_to_dict` and read by :func:`camera_from_dict`.

Examples
--------
>>> K = [[800.0, 0.0, 360.0], [0.0, 800.0, 288.0], [0.0, 0.0, 1.0]]
>>> left = Camera("left", K=K, dist=[-0.1], t=[0.0, 0.0, 1000.0])
>>> right = Camera("right", K=K, R=rodrigues([0.0, -0.3, 0.0]), t=[300.0, 0.0, 1000.0])
>>> group = CameraGroup([left, right])
>>> X = np.array([[0.0, 0.0, 0.0], [20.0, -10.0, 30.0]])
>>> uv = group.project(X)                      # (n_views, n_points, 2) distorted pixels
>>> uv.shape
(2, 2, 2)
>>> bool(np.allclose(group.triangulate(uv), X))
True
>>> again = CameraGroup.from_dict(group.to_dict())
>>> again.names, bool(np.allclose(again.P, group.P))
(['left', 'right'], True)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Iterator, NamedTuple, Sequence

import numpy as np

from analysis.errors import WorkbenchError

if TYPE_CHECKING:
    from analysis.capture.bundle import BundleResult
    from analysis.capture.calibration import CameraCalibration, LensModel

IMAGE_SIZE = (720, 576)

#: The keys of one camera's JSON object (``calibration.json`` and ``truth.json``;
#: docs/formats.md). Writers may add more (the calibration's residuals, the
#: simulator's ``centre``); readers ignore what they do not know.
CAMERA_KEYS = ("K", "dist", "R", "t", "P", "image_size")


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrices from rotation vectors (axis times angle in radians).

    Parameters
    ----------
    rvec : (..., 3) ndarray

    Returns
    -------
    (..., 3, 3) ndarray
    """
    rvec = np.asarray(rvec, dtype=float)
    theta = np.linalg.norm(rvec, axis=-1)[..., None, None]
    k = np.zeros(rvec.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -rvec[..., 2], rvec[..., 1]
    k[..., 1, 0], k[..., 1, 2] = rvec[..., 2], -rvec[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -rvec[..., 1], rvec[..., 0]
    small = theta < 1e-12
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices, the inverse of :func:`rodrigues`.

    Parameters
    ----------
    R : (..., 3, 3) ndarray

    Returns
    -------
    (..., 3) ndarray
    """
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's radial-tangential distortion to normalised image coordinates.

    Parameters
    ----------
    xy : (..., 2) ndarray
        Ideal normalised coordinates ``(X/Z, Y/Z)``.
    dist : (5,) ndarray
        ``[k1, k2, p1, p2, k3]``.

    Returns
    -------
    (..., 2) ndarray
    """
    k1, k2, p1, p2, k3 = _dist5(dist)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def undistort_normalized(xy: np.ndarray, dist: np.ndarray, *, iterations: int = 20) -> np.ndarray:
    """Invert :func:`distort_normalized` by fixed-point iteration.

    Parameters
    ----------
    xy : (..., 2) ndarray
        Distorted normalised coordinates.
    dist : (5,) ndarray
    iterations : int
        Fixed-point steps; 20 bring lens distortion of a few percent at the
        image corners below 1e-6 px.

    Returns
    -------
    (..., 2) ndarray
    """
    dist = _dist5(dist)
    if not np.any(dist):
        return np.array(xy, dtype=float)
    k1, k2, p1, p2, k3 = dist
    xd, yd = xy[..., 0], xy[..., 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x = (xd - dx) / radial
        y = (yd - dy) / radial
    return np.stack([x, y], axis=-1)


def _dist5(dist: Any) -> np.ndarray:
    d = np.zeros(5)
    if dist is not None:
        dist = np.asarray(dist, dtype=float).ravel()
        if dist.size > 5:
            raise WorkbenchError(f"distortion must have at most 5 coefficients "
                                 f"[k1, k2, p1, p2, k3], got {dist.size}")
        d[:dist.size] = dist
    return d


class CameraParameters(NamedTuple):
    """What :func:`camera_from_dict` reads: the fields of a :class:`Camera` but its name."""

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]


def camera_to_dict(K: np.ndarray, dist: np.ndarray, R: np.ndarray, t: np.ndarray,
                   size: Sequence[int]) -> dict[str, Any]:
    """One camera as its JSON object, with the keys :data:`CAMERA_KEYS`.

    Parameters
    ----------
    K : (3, 3) ndarray
    dist : (5,) ndarray
        ``[k1, k2, p1, p2, k3]``.
    R : (3, 3) ndarray
    t : (3,) ndarray
        World-to-camera: ``X_cam = R @ X + t`` (mm).
    size : (int, int)
        Image width and height.

    Returns
    -------
    dict
        ``K``, ``dist``, ``R``, ``t``, ``P = K [R | t]`` as nested lists and
        ``image_size`` as ``[width, height]``.
    """
    K = np.asarray(K, dtype=float)
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float).reshape(3)
    P = K @ np.hstack([R, t[:, None]])
    return {"K": K.tolist(), "dist": _dist5(dist).tolist(), "R": R.tolist(), "t": t.tolist(),
            "P": P.tolist(), "image_size": [int(size[0]), int(size[1])]}


def camera_from_dict(data: dict[str, Any], *, name: str = "") -> CameraParameters:
    """Read one camera's JSON object (:func:`camera_to_dict`).

    ``dist`` defaults to no distortion and ``image_size`` to
    :data:`IMAGE_SIZE`; ``size`` is read where ``image_size`` is absent (the
    key of ``truth.json`` files written before the two shared this format).
    ``P`` is not read: it follows from the others.

    Parameters
    ----------
    data : dict
    name : str
        View name, for the messages.

    Returns
    -------
    CameraParameters

    Raises
    ------
    WorkbenchError
        Naming the camera when K, R or t is missing, of the wrong shape or not
        finite, or the distortion has more than five coefficients.
    """
    try:
        K = np.asarray(data["K"], dtype=float)
        R = np.asarray(data["R"], dtype=float)
        t = np.asarray(data["t"], dtype=float).ravel()
        dist = np.asarray(data.get("dist", np.zeros(5)), dtype=float).ravel()
        size = tuple(int(v) for v in data.get("image_size", data.get("size", IMAGE_SIZE)))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise WorkbenchError(f"camera '{name}': needs numeric K, R, t ({exc})") from None
    if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
        raise WorkbenchError(f"camera '{name}': K and R must be 3x3 and t three numbers")
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise WorkbenchError(f"camera '{name}': K, R and t must be finite")
    if len(size) != 2:
        raise WorkbenchError(f"camera '{name}': image_size must be [width, height], got {size}")
    return CameraParameters(K=K, dist=_dist5(dist), R=R, t=t, size=(size[0], size[1]))


@dataclass
class Camera:
    """One calibrated view.

    Attributes
    ----------
    name : str
        View name, e.g. ``"left"``.
    K : (3, 3) ndarray
        Intrinsic matrix (pixels).
    dist : (5,) ndarray
        Distortion ``[k1, k2, p1, p2, k3]``.
    R : (3, 3) ndarray
        World-to-camera rotation.
    t : (3,) ndarray
        World-to-camera translation (mm): ``X_cam = R @ X + t``.
    size : (int, int)
        Image width and height in pixels.
    """

    name: str
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    size: tuple[int, int] = IMAGE_SIZE

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = _dist5(self.dist)
        self.R = np.asarray(self.R, dtype=float).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=float).reshape(3)
        self.size = (int(self.size[0]), int(self.size[1]))

    @property
    def P(self) -> np.ndarray:
        """``(3, 4)`` projection matrix ``K [R | t]`` (world mm to undistorted pixels)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def center(self) -> np.ndarray:
        """``(3,)`` optical centre in world coordinates."""
        return -self.R.T @ self.t

    def depth(self, points3d: np.ndarray) -> np.ndarray:
        """``(...,)`` z of `points3d` ``(..., 3)`` in the camera frame (mm)."""
        return np.asarray(points3d, dtype=float) @ self.R[2] + self.t[2]

    def project(self, points3d: np.ndarray) -> np.ndarray:
        """Distorted pixel positions of world points.

        Parameters
        ----------
        points3d : (..., 3) ndarray

        Returns
        -------
        (..., 2) ndarray
        """
        xc = np.asarray(points3d, dtype=float) @ self.R.T + self.t
        xy = xc[..., :2] / xc[..., 2:3]
        xy = distort_normalized(xy, self.dist)
        K = self.K
        u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
        v = K[1, 1] * xy[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def undistort(self, points2d: np.ndarray) -> np.ndarray:
        """Undistorted pixel positions (what ``P`` predicts) of observed pixels.

        Parameters
        ----------
        points2d : (..., 2) ndarray
            Distorted pixels; NaN stays NaN.

        Returns
        -------
        (..., 2) ndarray
        """
        uv = np.asarray(points2d, dtype=float)
        if not np.any(self.dist):
            return uv.copy()
        K = self.K
        y = (uv[..., 1] - K[1, 2]) / K[1, 1]
        x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        xy = undistort_normalized(np.stack([x, y], axis=-1), self.dist)
        return np.stack([K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2],
                         K[1, 1] * xy[..., 1] + K[1, 2]], axis=-1)

    def to_dict(self) -> dict[str, Any]:
        """This camera's JSON object (:func:`camera_to_dict`)."""
        return camera_to_dict(self.K, self.dist, self.R, self.t, self.size)

    @classmethod
    def from_dict(cls, name: str, data: dict[str, Any]) -> "Camera":
        """Build a camera from its JSON object (:func:`camera_from_dict`), e.g. a
        ``calibration.json`` or ``truth.json`` camera."""
        return cls(name, *camera_from_dict(data, name=name))


@dataclass
class CameraGroup:
    """Several views stacked: the façade of calibration, projection and triangulation.

    Every array is views-first, as in aniposelib: observations are
    ``(n_views, ..., 2)`` distorted pixels with NaN where a view did not see a
    point; world points are ``(..., 3)`` mm.

    Attributes
    ----------
    cameras : list of Camera
    """

    cameras: list[Camera]

    @property
    def names(self) -> list[str]:
        """View names, in camera order."""
        return [c.name for c in self.cameras]

    @property
    def P(self) -> np.ndarray:
        """``(n_views, 3, 4)`` projection matrices."""
        return np.stack([c.P for c in self.cameras])

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, name: str) -> Camera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(name)

    # -- geometry ----------------------------------------------------------------
    def project(self, points3d: np.ndarray) -> np.ndarray:
        """``(n_views, ..., 2)`` distorted pixels of world points ``(..., 3)``."""
        return np.stack([c.project(points3d) for c in self.cameras])

    def undistort(self, points2d: np.ndarray) -> np.ndarray:
        """``(n_views, ..., 2)`` undistorted pixels of observations ``(n_views, ..., 2)``."""
        self._check_views(points2d)
        return np.stack([c.undistort(p) for c, p in zip(self.cameras, points2d)])

    def triangulate(self, points2d: np.ndarray, *, refine: bool = True) -> np.ndarray:
        """World points from distorted observations ``(n_views, ..., 2)``; see
        :func:`analysis.capture.triangulation.triangulate`.

        Returns
        -------
        (..., 3) ndarray
            mm; NaN where fewer than two views saw the point.
        """
        from analysis.capture.triangulation import triangulate

        pts = self.undistort(points2d)
        shape = pts.shape[1:-1]
        out = triangulate(pts.reshape(len(self), -1, 2), self.P, refine=refine)
        return out.reshape(shape + (3,))

    def reprojection_error(self, points3d: np.ndarray, points2d: np.ndarray) -> np.ndarray:
        """``(n_views, ...)`` distance in px between observations ``(n_views, ..., 2)``
        and the projections of `points3d` ``(..., 3)``; NaN where unobserved."""
        self._check_views(points2d)
        return np.linalg.norm(self.project(points3d) - np.asarray(points2d, dtype=float), axis=-1)

    def _check_views(self, points2d: Any) -> None:
        if len(points2d) != len(self):
            raise WorkbenchError(f"expected observations from {len(self)} views "
                                 f"({', '.join(self.names)}), got {len(points2d)}")

    # -- calibration -------------------------------------------------------------
    @classmethod
    def calibrate(cls, points3d: np.ndarray, points2d: np.ndarray, *, names: Sequence[str],
                  point_names: Sequence[str] | None = None,
                  size: tuple[int, int] = IMAGE_SIZE, model: "LensModel | str" = "auto",
                  **options: Any) -> tuple["CameraGroup", list["CameraCalibration"]]:
        """Calibrate every view from reference points of known 3D position.

        Each view by :func:`~analysis.capture.calibration.calibrate_camera`
        (normalised DLT, then least-squares refinement): the views share the
        world frame of `points3d`.

        Parameters
        ----------
        points3d : (n_points, 3) ndarray
            Reference points, mm.
        points2d : (n_views, n_points, 2) ndarray
            Their distorted pixels per view; NaN where not seen.
        names : sequence of str
            View names.
        point_names : sequence of str, optional
            Reference point names, for the messages and residual tables.
        size : (int, int)
            Image width and height.
        model : LensModel or "auto"
        **options
            More keywords of :func:`~analysis.capture.calibration.calibrate_camera`.

        Returns
        -------
        group : CameraGroup
        calibrations : list of CameraCalibration
            Per view: residuals, held-out residuals, method.

        Raises
        ------
        CalibrationError
            Naming the view whose observations cannot be calibrated from.
        """
        from analysis.capture.calibration import CalibrationError, calibrate_camera

        names = list(names)
        if len(points2d) != len(names):
            raise WorkbenchError(f"expected observations from {len(names)} views "
                                 f"({', '.join(names)}), got {len(points2d)}")
        cals = []
        for name, obs in zip(names, points2d):
            try:
                cals.append(calibrate_camera(points3d, obs, names=point_names, name=name,
                                             size=size, model=model, **options))
            except CalibrationError as exc:
                raise CalibrationError(f"camera '{name}': {exc.message}", path=exc.path) from None
        return cls([c.camera for c in cals]), cals

    def bundle_adjust(self, helmet: np.ndarray, observations: np.ndarray,
                      **options: Any) -> "BundleResult":
        """Refine the cameras and a rigid object's pose per frame together.

        See :func:`analysis.capture.bundle.bundle_adjust`.

        Parameters
        ----------
        helmet : (n_points, 3) ndarray
            The object's points (mm) in its own frame.
        observations : (n_views, n_frames, n_points, 2) ndarray
            Distorted pixels, NaN where unobserved.
        **options
            ``model``, ``reference``, ``fix_cameras``, ``poses``, ``max_nfev``,
            ``progress``.

        Returns
        -------
        BundleResult
            ``.cameras`` is the refined :class:`CameraGroup`.
        """
        from analysis.capture.bundle import bundle_adjust

        return bundle_adjust(self, helmet, observations, **options)

    # -- files -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """``{"version": 1, "units": "mm", "cameras": {view: camera}}``, each camera as
        :func:`camera_to_dict`: the layout of ``calibration.json`` without the residuals."""
        return {"version": 1, "units": "mm",
                "cameras": {c.name: c.to_dict() for c in self.cameras}}

    @classmethod
    def from_dict(cls, data: dict[str, Any], names: Sequence[str] | None = None) -> "CameraGroup":
        """Group from :meth:`to_dict` output (or a ``calibration.json`` or ``truth.json``
        document): its ``"cameras"``, in the order of `names` (default: the document's).

        Raises
        ------
        WorkbenchError
            When there is no ``"cameras"`` object, a named view is missing or a
            camera is malformed.
        """
        cameras = data.get("cameras") if isinstance(data, dict) else None
        if not isinstance(cameras, dict):
            raise WorkbenchError("expected an object with a 'cameras' object")
        names = list(cameras) if names is None else list(names)
        missing = [n for n in names if n not in cameras]
        if missing:
            raise WorkbenchError(f"no camera '{missing[0]}' (cameras: {', '.join(cameras)})")
        return cls([Camera.from_dict(n, cameras[n]) for n in names])
