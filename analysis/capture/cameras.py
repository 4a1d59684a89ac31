"""Pinhole cameras with OpenCV-style lens distortion, one view or a stacked group.

Shape convention (as aniposelib): views, then points, then coordinates; a
missing observation is NaN. Distortion coefficients follow OpenCV's order
``[k1, k2, p1, p2, k3]``; ``P = K [R | t]`` maps world millimetres to
*undistorted* pixels, and :meth:`Camera.project` adds the distortion, giving
the pixels the camera sees.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from analysis.errors import WorkbenchError

IMAGE_SIZE = (720, 576)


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
        """JSON-ready camera: ``K``, ``dist``, ``R``, ``t``, ``P``, ``image_size``."""
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "R": self.R.tolist(),
                "t": self.t.tolist(), "P": self.P.tolist(), "image_size": list(self.size)}

    @classmethod
    def from_dict(cls, name: str, data: dict[str, Any]) -> "Camera":
        """Build a camera from :meth:`to_dict` output (or a ``truth.json`` camera)."""
        try:
            K = np.asarray(data["K"], dtype=float)
            R = np.asarray(data["R"], dtype=float)
            t = np.asarray(data["t"], dtype=float).ravel()
            dist = np.asarray(data.get("dist", np.zeros(5)), dtype=float).ravel()
        except (KeyError, TypeError, ValueError) as exc:
            raise WorkbenchError(f"camera '{name}': needs numeric K, R, t ({exc})") from None
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise WorkbenchError(f"camera '{name}': K and R must be 3x3 and t three numbers")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise WorkbenchError(f"camera '{name}': K, R and t must be finite")
        size = data.get("image_size", data.get("size", IMAGE_SIZE))
        return cls(name=name, K=K, dist=dist, R=R, t=t, size=tuple(size))


@dataclass
class CameraGroup:
    """Several views stacked: project, triangulate and measure error in one call.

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

    def __getitem__(self, name: str) -> Camera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(name)

    def project(self, points3d: np.ndarray) -> np.ndarray:
        """``(n_views, ..., 2)`` distorted pixels of world points ``(..., 3)``."""
        return np.stack([c.project(points3d) for c in self.cameras])

    def undistort(self, points2d: np.ndarray) -> np.ndarray:
        """``(n_views, ..., 2)`` undistorted pixels of observations ``(n_views, ..., 2)``."""
        self._check_views(points2d)
        return np.stack([c.undistort(p) for c, p in zip(self.cameras, points2d)])

    def triangulate(self, points2d: np.ndarray, *, refine: bool = True) -> np.ndarray:
        """World points from distorted observations ``(n_views, ..., 2)``; see
        :func:`analysis.capture.triangulation.triangulate`."""
        from analysis.capture.triangulation import triangulate

        pts = self.undistort(points2d)
        shape = pts.shape[1:-1]
        out = triangulate(pts.reshape(len(self), -1, 2), self.P, refine=refine)
        return out.reshape(shape + (3,))

    def reprojection_error(self, points3d: np.ndarray, points2d: np.ndarray) -> np.ndarray:
        """``(n_views, ...)`` distance in px between observations and projections."""
        self._check_views(points2d)
        return np.linalg.norm(self.project(points3d) - np.asarray(points2d, dtype=float), axis=-1)

    def _check_views(self, points2d: Any) -> None:
        if len(points2d) != len(self):
            raise WorkbenchError(f"expected observations from {len(self)} views "
                                 f"({', '.join(self.names)}), got {len(points2d)}")

    @classmethod
    def from_dicts(cls, cameras: dict[str, dict[str, Any]],
                   names: Sequence[str] | None = None) -> "CameraGroup":
        """Group from ``{view: camera dict}`` (:meth:`Camera.to_dict` or ``truth.json``
        form), in the order of `names` (default: the dict's)."""
        names = list(cameras) if names is None else list(names)
        return cls([Camera.from_dict(n, cameras[n]) for n in names])
