"""A synthetic stereo rig with a helmet, for calibration and triangulation tests.

Two cameras about 1 m from the head, 90 degrees apart, f = 1800 px, 720x576;
R1..R15 spread around the head (+/-100 mm, far from coplanar); fiducials
P1..P4, P2b around the mouth. Also used by ``benchmarks/bench_calibration.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.capture.cameras import Camera, rodrigues

REFS = tuple(f"R{i}" for i in range(1, 16))
FIDS = ("P1", "P2", "P3", "P4", "P2b")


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
