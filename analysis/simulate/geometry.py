"""The simulated speaker: head shape, face markers, helmet and involuntary head motion.

Everything here is in the head frame of ``docs/formats.md`` (mm; x lateral,
positive towards the speaker's left; y up; z forward), with its origin at the
centre of the head between the ears. The head is a few ellipsoids (cranium and
face, jaw, nose), enough to shade a face-like image and to decide which points
a camera can see.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.animation.tmj import JawPose, midsagittal_radius
from analysis.markers import REFERENCE_POINTS
from analysis.session.manifest import load_helmet

RESOURCES = Path(__file__).resolve().parents[2] / "resources"
HELMET_PATH = RESOURCES / "helmet.json"


@dataclass(frozen=True)
class Ellipsoid:
    """An axis-aligned ellipsoid in the head frame (mm)."""

    centre: tuple[float, float, float]
    axes: tuple[float, float, float]
    albedo: float = 1.0
    moves: str = ""
    """"" (fixed to the head), "jaw" (rigid with the jaw), "upper" (with the upper lip P1),
    "lower" (with the jaw plus the lower lip's own motion)."""


# Cranium and face, nose, upper lip, lower jaw, lower lip and chin. Together they shape
# the face image; the cranium also hides face dots, all of them hide helmet points.
HEAD_SHAPES = (
    Ellipsoid((0.0, 10.0, 0.0), (75.0, 110.0, 95.0), 1.0),
    Ellipsoid((0.0, -4.0, 94.0), (11.0, 22.0, 15.0), 1.03),
    Ellipsoid((0.0, -31.0, 78.0), (28.0, 11.0, 16.0), 0.9, "upper"),
    Ellipsoid((0.0, -58.0, 32.0), (50.0, 28.0, 52.0), 0.97, "jaw"),
    Ellipsoid((0.0, -49.0, 78.0), (26.0, 10.0, 15.0), 0.9, "lower"),
    Ellipsoid((0.0, -70.0, 70.0), (24.0, 14.0, 16.0), 1.0, "jaw"),
)
CRANIUM = HEAD_SHAPES[:1]


@dataclass(frozen=True)
class FaceModel:
    """Rest geometry of the face markers and the temporomandibular joint (head frame, mm).

    Attributes
    ----------
    rest : (5, 3) ndarray
        P1, P2, P3, P4, P2b at rest (mouth closed, jaw at rest).
    normals : (5, 3) ndarray
        Unit outward skin normals at the markers, used for visibility and for the
        foreshortening of the painted dots.
    tmj_centre : (3,) ndarray
        Centre of the temporomandibular joint at rest, in the midsagittal plane
        (x = 0): C(t0) of Section 4.1.
    """

    rest: np.ndarray
    normals: np.ndarray
    tmj_centre: np.ndarray

    @property
    def r4(self) -> float:
        """Radius of the chin marker P4 about the TMJ centre (Eq. 4), mm."""
        return midsagittal_radius(self.rest[3], self.tmj_centre)

    @property
    def r3(self) -> float:
        """Radius of the lower-lip marker P3 about the TMJ centre (Eq. 6), mm."""
        return midsagittal_radius(self.rest[2], self.tmj_centre)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def default_face() -> FaceModel:
    """The simulated speaker's face markers at rest.

    P2, the mouth corner on the speaker's left (x > 0), faces about 35 degrees
    sideways; its mirror P2b on the right.
    """
    rest = np.array([
        [0.0, -31.0, 96.0],    # P1 upper lip
        [26.0, -40.0, 82.0],   # P2 left mouth corner
        [0.0, -48.0, 95.0],    # P3 lower lip
        [0.0, -74.0, 86.0],    # P4 chin
        [-26.0, -40.0, 82.0],  # P2b right mouth corner
    ])
    a = np.radians(35.0)
    normals = _unit(np.array([
        [0.0, 0.15, 1.0],
        [np.sin(a), 0.0, np.cos(a)],
        [0.0, -0.2, 1.0],
        [0.0, -0.45, 1.0],
        [-np.sin(a), 0.0, np.cos(a)],
    ]))
    return FaceModel(rest=rest, normals=normals, tmj_centre=np.array([0.0, -4.0, 10.0]))


def default_helmet(path: str | Path = HELMET_PATH) -> np.ndarray:
    """R1..R15 of the simulated helmet as a ``(15, 3)`` array, head frame, mm.

    Read by the one reader of ``helmet.json``
    (:func:`analysis.session.manifest.load_helmet`), which refuses a file that a session
    could not use.
    """
    points = load_helmet(Path(path))
    return np.array([points[name] for name in REFERENCE_POINTS], dtype=float)


def helmet_normals(helmet: np.ndarray) -> np.ndarray:
    """Outward directions of the helmet points (radial from the head's vertical axis), ``(15, 3)``."""
    d = helmet.copy()
    d[:, 1] = 0.25 * (helmet[:, 1] - 40.0)
    return _unit(d)


def rotation_matrix(angles: np.ndarray) -> np.ndarray:
    """Rotations from ``(..., 3)`` (pitch about x, yaw about y, roll about z) in radians.

    Returns ``(..., 3, 3)`` matrices ``Rz @ Ry @ Rx``.
    """
    angles = np.asarray(angles, dtype=float)
    cx, cy, cz = np.cos(angles[..., 0]), np.cos(angles[..., 1]), np.cos(angles[..., 2])
    sx, sy, sz = np.sin(angles[..., 0]), np.sin(angles[..., 1]), np.sin(angles[..., 2])
    R = np.empty(angles.shape[:-1] + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def head_motion(n_frames: int, fps: float, *, rotation_deg: float, translation_mm: float,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Smooth involuntary head motion: small rotations and translations.

    Each of the six degrees of freedom is a sum of three sinusoids between 0.05
    and 0.6 Hz with random phases, scaled so that its peak is about the given
    amplitude.

    Parameters
    ----------
    n_frames : int
    fps : float
    rotation_deg : float
        Peak rotation about each axis, degrees (0 for a still head).
    translation_mm : float
        Peak translation along each axis, mm.
    rng : numpy.random.Generator

    Returns
    -------
    angles : (n_frames, 3) ndarray
        Pitch, yaw, roll offsets in radians.
    shift : (n_frames, 3) ndarray
        Translation in mm.
    """
    t = np.arange(n_frames) / fps
    freqs = rng.uniform(0.05, 0.6, size=(6, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(6, 3))
    weights = rng.uniform(0.3, 1.0, size=(6, 3))
    waves = np.einsum("dk,dkn->nd", weights,
                      np.sin(2 * np.pi * freqs[:, :, None] * t[None, None, :] + phases[:, :, None]))
    waves /= weights.sum(axis=1)
    angles = np.radians(rotation_deg) * waves[:, :3]
    shift = translation_mm * waves[:, 3:]
    return angles, shift


def ray_ellipsoids(origins: np.ndarray, dirs: np.ndarray,
                   shapes: tuple[Ellipsoid, ...] = HEAD_SHAPES,
                   jaw: JawPose | None = None) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays with a set of ellipsoids.

    Parameters
    ----------
    origins : (..., 3) ndarray
        Ray origins in the ellipsoids' frame (broadcast against `dirs`).
    dirs : (..., 3) ndarray
        Ray directions (need not be unit).
    shapes : tuple of Ellipsoid
    jaw : JawPose, optional
        Moves the shapes marked to move (jaw, lips).

    Returns
    -------
    t : (...) ndarray
        Ray parameter of the nearest hit with ``t > 1e-6``, ``inf`` where the ray misses.
    index : (...) ndarray of int
        Which ellipsoid was hit (-1 for none).
    """
    origins = np.asarray(origins, dtype=np.float32)
    dirs = np.asarray(dirs, dtype=np.float32)
    shape = np.broadcast_shapes(origins.shape, dirs.shape)[:-1]
    best = np.full(shape, np.inf, dtype=np.float32)
    index = np.full(shape, -1, dtype=np.int8)
    for k, e in enumerate(shapes):
        inv2 = (1.0 / np.square(np.asarray(e.axes, dtype=np.float32))).astype(np.float32)
        oo, dd = origins, dirs
        if jaw is not None and e.moves:
            oo = jaw.to_rest(origins, e.moves)
            rot = jaw.rotation(e.moves)
            dd = dirs @ rot if rot is not None else dirs
        diff = oo - np.asarray(e.centre, dtype=np.float32)
        a = np.square(dd) @ inv2
        if diff.ndim == 1:
            b = dd @ (diff * inv2)
        else:
            b = (diff * dd) @ inv2
        c = np.square(diff) @ inv2 - 1.0
        disc = b * b - a * c
        sq = np.sqrt(np.maximum(disc, 0))
        t0 = (-b - sq) / a
        t1 = (-b + sq) / a
        t = np.where(t0 > 1e-6, t0, np.where(t1 > 1e-6, t1, np.inf))
        t = np.where(disc >= 0, t, np.inf)
        closer = t < best
        best = np.where(closer, t, best)
        index = np.where(closer, np.int8(k), index)
    return best, index


def ellipsoid_normals(points: np.ndarray, index: np.ndarray,
                      shapes: tuple[Ellipsoid, ...] = HEAD_SHAPES,
                      jaw: JawPose | None = None) -> np.ndarray:
    """Unit outward normals at surface points of the given ellipsoids, ``(..., 3)``."""
    points = np.asarray(points, dtype=np.float32)
    n = np.zeros_like(points)
    for k, e in enumerate(shapes):
        mask = index == k
        if not mask.any():
            continue
        inv2 = (1.0 / np.square(np.asarray(e.axes, dtype=np.float32))).astype(np.float32)
        p = points[mask]
        if jaw is not None and e.moves:
            local = jaw.to_rest(p, e.moves)
            rot = jaw.rotation(e.moves)
            g = (local - np.asarray(e.centre, np.float32)) * inv2
            n[mask] = g @ rot.T if rot is not None else g
        else:
            n[mask] = (p - np.asarray(e.centre, np.float32)) * inv2
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return n


def occluded(points: np.ndarray, camera_centres: np.ndarray, *, margin: float = 0.5,
             shapes: tuple[Ellipsoid, ...] = HEAD_SHAPES) -> np.ndarray:
    """Whether the head hides each point from a camera.

    Parameters
    ----------
    points : (n, 3) ndarray
        Points in the head frame, mm.
    camera_centres : (n, 3) or (3,) ndarray
        Camera centres in the head frame.
    margin : float
        Points within this many mm of the surface along the ray are not hidden by it
        (painted dots lie on the skin).

    Returns
    -------
    (n,) bool ndarray
    """
    d = np.asarray(camera_centres, dtype=float) - points
    length = np.linalg.norm(d, axis=-1)
    start = points + d * (margin / length)[..., None]
    t, _ = ray_ellipsoids(start, d, shapes)
    return t < 1.0
