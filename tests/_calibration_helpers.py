"""A synthetic stereo rig with a helmet, for calibration and triangulation tests.

Two cameras about 1 m from the head, 90 degrees apart, f = 1800 px, 720x576;
R1..R15 spread around the head (+/-100 mm, far from coplanar); fiducials
P1..P4, P2b around the mouth. Also used by ``benchmarks/bench_calibration.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.capture.cameras import Camera, rodrigues
from analysis.markers import FACE_MARKERS as FIDS
from analysis.markers import REFERENCE_POINTS as REFS


def helmet_points() -> np.ndarray:
    """(15, 3) R1..R15 in the head frame (mm): a headband, a crown arc, a front boom."""
    az = np.deg2rad([-100, -60, -25, 0, 25, 60, 100])
    band = np.stack([105 * np.sin(az), np.full(7, 70.0), 105 * np.cos(az)], axis=1)
    az2 = np.deg2rad([-50, -15, 15, 50])
    crown = np.stack([80 * np.sin(az2), np.full(4, 125.0), 80 * np.cos(az2)], axis=1)
    boom = np.array([[-60.0, 10, 130], [60, 10, 130], [-75, -40, 110], [75, -40, 110]])
    return np.vstack([band, crown, boom])


def fiducial_points() -> np.ndarray:
    """(5, 3) P1, P2, P3, P4, P2b at rest in the head frame (mm)."""
    return np.array([[0.0, -45, 98], [27, -55, 88], [0, -66, 96], [0, -100, 88], [-27, -55, 88]])


def look_at(center: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera R, t of a camera at `center` looking at `target`, image v down."""
    z = target - center
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ center


def make_cameras(*, distance: float = 1000.0, f: float = 1800.0, dist=None,
                 angle: float = 45.0) -> list[Camera]:
    """Two cameras at +/- `angle` degrees from the face's forward axis."""
    cams = []
    for name, sign in (("left", 1.0), ("right", -1.0)):
        a = np.deg2rad(sign * angle)
        center = distance * np.array([np.sin(a), 0.05, np.cos(a)])
        R, t = look_at(center, np.array([0.0, -10.0, 0.0]))
        K = np.array([[f, 0, 360.0], [0, f, 288.0], [0, 0, 1]])
        cams.append(Camera(name=name, K=K, dist=np.zeros(5) if dist is None else dist, R=R, t=t))
    return cams


@dataclass
class Motion:
    """Per-frame head poses and fiducial positions in the head frame."""

    R: np.ndarray        # (n_frames, 3, 3)
    t: np.ndarray        # (n_frames, 3)
    fiducials: np.ndarray  # (n_frames, 5, 3) head frame

    def world(self, head_points: np.ndarray) -> np.ndarray:
        """(n_frames, n, 3) world positions of head-frame points, fixed or per frame."""
        hp = np.broadcast_to(head_points, (len(self.R),) + np.shape(head_points)[-2:])
        return np.einsum("fij,fnj->fni", self.R, hp) + self.t[:, None, :]


def make_motion(n_frames: int, *, seed: int = 0, head_motion: bool = True,
                rot_deg: float = 6.0, trans_mm: float = 12.0) -> Motion:
    """Smooth head motion (or none) and speech-like fiducial motion."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 2 * np.pi, n_frames)
    phase = rng.uniform(0, 2 * np.pi, 6)
    if head_motion:
        rv = np.deg2rad(rot_deg) * np.stack([np.sin(s + phase[i]) for i in range(3)], axis=1)
        tt = trans_mm * np.stack([np.sin(0.7 * s + phase[3 + i]) for i in range(3)], axis=1)
    else:
        rv = np.zeros((n_frames, 3))
        tt = np.zeros((n_frames, 3))
    fid = np.repeat(fiducial_points()[None], n_frames, axis=0)
    opening = 8.0 * (0.5 - 0.5 * np.cos(3 * s))
    fid[:, 2, 1] -= 0.6 * opening
    fid[:, 3, 1] -= opening
    fid[:, 3, 2] -= 0.3 * opening
    fid[:, 1, 0] += 0.2 * opening
    fid[:, 4, 0] -= 0.2 * opening
    return Motion(R=rodrigues(rv), t=tt, fiducials=fid)


def observe(cameras: list[Camera], world: np.ndarray, sigma: float,
            rng: np.random.Generator) -> np.ndarray:
    """(n_views, ..., 2) distorted pixels with Gaussian noise of `sigma` px per coordinate."""
    uv = np.stack([c.project(world) for c in cameras])
    return uv + rng.normal(0.0, sigma, uv.shape)


CHESSBOARD = (9, 6)
CHESSBOARD_PAIRS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)


def chessboard_rig(folder) -> dict:
    """OpenCV's stereo chessboard pairs calibrated with OpenCV, in units of one square.

    Returns ``{"group": CameraGroup, "obs": (2, n_pairs, 54, 2) corners, "rms_left",
    "rms_stereo", "T"}`` (``cornerSubPix`` 5x5 as OpenCV's own calibration test).
    """
    import cv2
    from pathlib import Path

    from analysis.capture.cameras import CameraGroup

    folder = Path(folder)
    board = np.zeros((CHESSBOARD[0] * CHESSBOARD[1], 3), np.float32)
    board[:, :2] = np.mgrid[0:CHESSBOARD[0], 0:CHESSBOARD[1]].T.reshape(-1, 2)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1)
    corners = {"left": [], "right": []}
    for i in CHESSBOARD_PAIRS:
        for side in ("left", "right"):
            img = cv2.imread(str(folder / f"{side}{i:02d}.jpg"), cv2.IMREAD_GRAYSCALE)
            assert img is not None, f"{side}{i:02d}.jpg unreadable"
            found, c = cv2.findChessboardCorners(img, CHESSBOARD)
            assert found, f"no chessboard in {side}{i:02d}.jpg"
            corners[side].append(cv2.cornerSubPix(img, c, (5, 5), (-1, -1), crit))
    size = img.shape[::-1]
    left, right = corners["left"], corners["right"]
    obj = [board] * len(left)
    rms1, K1, d1, _, _ = cv2.calibrateCamera(obj, left, size, None, None)
    _, K2, d2, _, _ = cv2.calibrateCamera(obj, right, size, None, None)
    rms, K1, d1, K2, d2, R, T, _, _ = cv2.stereoCalibrate(
        obj, left, right, K1, d1, K2, d2, size, flags=cv2.CALIB_FIX_INTRINSIC)
    group = CameraGroup([Camera("left", K=K1, dist=d1.ravel(), size=size),
                         Camera("right", K=K2, dist=d2.ravel(), R=R, t=T.ravel(), size=size)])
    obs = np.stack([np.stack([c.reshape(-1, 2) for c in left]),
                    np.stack([c.reshape(-1, 2) for c in right])])
    return {"group": group, "obs": obs, "rms_left": rms1, "rms_stereo": rms, "T": T.ravel()}


def board_errors(points3d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour-distance errors (squares) and off-plane RMS per pair of triangulated corners.

    Parameters
    ----------
    points3d : (n_pairs, 54, 3) ndarray

    Returns
    -------
    step_error : (n_pairs, n_neighbour_pairs) ndarray
        ``| |c_i - c_j| - 1 |`` over horizontally and vertically adjacent corners.
    off_plane : (n_pairs,) ndarray
        RMS distance of the corners from their best plane.
    """
    n = len(points3d)
    grid = points3d.reshape(n, CHESSBOARD[1], CHESSBOARD[0], 3)
    steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=2), axis=-1).reshape(n, -1),
                            np.linalg.norm(np.diff(grid, axis=1), axis=-1).reshape(n, -1)], axis=1)
    centred = points3d - points3d.mean(axis=1, keepdims=True)
    off_plane = np.linalg.svd(centred, compute_uv=False)[:, 2] / np.sqrt(points3d.shape[1])
    return np.abs(steps - 1.0), off_plane
