"""The simulated camera rig: two full pinhole cameras with lens distortion.

The world frame is the rig frame: origin at the point both cameras aim at,
y up, z towards the cameras (the speaker faces about +z), x towards the
"left" camera, which stands on the speaker's left. OpenCV's camera
convention (x right, y down, z along the optical axis) and distortion model
(k1, k2, p1, p2, k3) are used, so truth cameras are what ``cv2`` expects.

The simulator projects with OpenCV, independently of the camera model it is
used to test (:mod:`analysis.capture.cameras`); the two share only the file
format of a camera (:func:`~analysis.capture.cameras.camera_to_dict`), so that
``truth.json`` and ``calibration.json`` cameras are read alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from analysis.capture.cameras import camera_from_dict, camera_to_dict


@dataclass(frozen=True)
class TruthCamera:
    """One simulated camera.

    Attributes
    ----------
    name : str
        View name (``"left"`` or ``"right"``).
    K : (3, 3) ndarray
        Intrinsic matrix, pixels.
    dist : (5,) ndarray
        OpenCV distortion coefficients k1, k2, p1, p2, k3.
    R : (3, 3) ndarray
        World-to-camera rotation.
    t : (3,) ndarray
        World-to-camera translation, mm: ``x_cam = R @ x_world + t``.
    size : tuple of int
        Image width and height, pixels.
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int] = (720, 576)

    @property
    def P(self) -> np.ndarray:
        """``(3, 4)`` projection of world mm to undistorted pixels, ``K [R | t]``."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in the world frame, mm."""
        return -self.R.T @ self.t

    def to_dict(self) -> dict:
        """The truth.json entry of this camera: the camera format of ``calibration.json``
        (:func:`~analysis.capture.cameras.camera_to_dict`) plus ``centre``."""
        out = camera_to_dict(self.K, self.dist, self.R, self.t, self.size)
        out["centre"] = self.centre.tolist()
        return out

    @classmethod
    def from_dict(cls, name: str, data: dict) -> "TruthCamera":
        """Read a camera of truth.json (:meth:`to_dict`) for view `name`."""
        return cls(name, *camera_from_dict(data, name=name))


def look_at(centre: np.ndarray, target: np.ndarray, *, roll: float = 0.0) -> np.ndarray:
    """World-to-camera rotation of a camera at `centre` looking at `target` (OpenCV axes).

    Parameters
    ----------
    centre, target : (3,) ndarray
    roll : float
        Rotation about the optical axis, radians.
    """
    z = target - centre
    z = z / np.linalg.norm(z)
    down = np.array([0.0, -1.0, 0.0])
    y = down - z * (down @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    c, s = np.cos(roll), np.sin(roll)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R


def make_rig(*, distance_mm: float, focal_px: float, angle_deg: float, distortion: float,
             elevation_deg: float, size: tuple[int, int], rng: np.random.Generator,
             jitter: bool = True, offset_deg: float = 0.0) -> dict[str, TruthCamera]:
    """Two cameras `angle_deg` apart, each half of it to one side of the rig's z axis.

    Parameters
    ----------
    distance_mm : float
        Distance of each camera from the aim point.
    focal_px : float
        Nominal focal length in pixels.
    angle_deg : float
        Angle between the two optical axes, degrees.
    distortion : float
        Magnitude of radial distortion: k1 = -distortion, k2 = 0.6 * distortion
        (barrel distortion, a few pixels at the image corners for 0.1).
    elevation_deg : float
        Height of the cameras above the aim point, as an angle.
    size : (int, int)
        Image width and height.
    rng : numpy.random.Generator
        Seeds the small differences between the two cameras.
    jitter : bool
        Perturb placement and intrinsics a little, as real cameras are.
    offset_deg : float
        The rig turned about the vertical by this much towards the left camera: the
        cameras stand ``angle_deg / 2 + offset_deg`` and ``angle_deg / 2 - offset_deg``
        off the midline.

    Returns
    -------
    dict
        ``{"left": TruthCamera, "right": TruthCamera}``.
    """
    w, h = size
    cams = {}
    for name, sign in (("left", 1.0), ("right", -1.0)):
        j = rng.normal(size=8) if jitter else np.zeros(8)
        az = np.radians(sign * angle_deg / 2 + offset_deg + 1.0 * j[0])
        el = np.radians(elevation_deg + 1.0 * j[1])
        d = distance_mm * (1 + 0.02 * j[2])
        centre = d * np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
        target = np.array([3.0 * j[3], 3.0 * j[4], 0.0])
        R = look_at(centre, target, roll=np.radians(0.8 * j[5]))
        t = -R @ centre
        f = focal_px * (1 + 0.015 * j[6])
        K = np.array([[f, 0.0, (w - 1) / 2 + 6.0 * j[7]],
                      [0.0, f * (1 + 0.002 * j[6]), (h - 1) / 2 + 6.0 * j[0] * 0.5],
                      [0.0, 0.0, 1.0]])
        k1 = -distortion * (1 + 0.1 * j[1])
        dist = np.array([k1, 0.6 * distortion, 2e-4 * j[2], -2e-4 * j[3], 0.0])
        cams[name] = TruthCamera(name=name, K=K, dist=dist, R=R, t=t, size=(w, h))
    return cams


def project(points: np.ndarray, camera: TruthCamera, *, distort: bool = True) -> np.ndarray:
    """Project world points to pixels with ``cv2.projectPoints``.

    Parameters
    ----------
    points : (..., 3) ndarray
        World points, mm.
    camera : TruthCamera
    distort : bool
        Apply the lens distortion (what the camera records); False gives the
        undistorted pixels of ``P``.

    Returns
    -------
    (..., 2) ndarray
    """
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 3)
    rvec, _ = cv2.Rodrigues(camera.R)
    dist = camera.dist if distort else np.zeros(5)
    uv, _ = cv2.projectPoints(flat, rvec, camera.t.astype(np.float64), camera.K, dist)
    return uv.reshape(pts.shape[:-1] + (2,))


def depth(points: np.ndarray, camera: TruthCamera) -> np.ndarray:
    """Depth along the optical axis of world points, ``(...)`` mm."""
    return np.asarray(points) @ camera.R[2] + camera.t[2]
