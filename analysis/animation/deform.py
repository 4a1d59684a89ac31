"""Face deformation per frame (Section 4.4): the jaw's rigid motion and the lips' spheroids.

A vertex at rest ``v`` goes to

    v' = Skin(v + dV),    Skin(u) = u + w (R (u - C) + C + T - u),

where ``w`` is its jaw weight, ``R`` the TMJ rotation about the x axis through the
centre at rest ``C`` (Eq. 2, angle from rest), ``T = (0, ty, tz)`` the translation of
the centre (Eq. 3), and ``dV`` the lip displacement of Eq. 9 for the vertex's region,
``R_i [D_i dP2 + (1 - D_i) dP_i]``. The displacements are taken before the jaw's motion
(in the jaw's own frame for the lower region): the upper region takes dP1, dP2 from
rest; the lower region dP3 and dP2 relative to the jaw, ``d`` such that the jaw carries
``P(t0) + d`` to ``P(t)`` (for P3 the lower lip's own behaviour, Section 4.2). So the
marker vertices land exactly on the markers and both regions follow the corners near
them. Lip vertices have jaw weight 0 (upper) or 1 (lower), never between. This is the order glTF applies morph targets and
skinning, so the export reproduces it exactly (:mod:`analysis.animation.gltf`).

Per frame the whole mesh is one ``(n, 12) @ (12, 3)`` product (:attr:`FaceWeights.basis`).
"""

from __future__ import annotations

import numpy as np

from analysis.animation.regions import FaceWeights
from analysis.animation.tmj import TMJMotion, rotation_x
from analysis.errors import WorkbenchError


def jaw_motion(tmj: TMJMotion | np.ndarray, n_frames: int | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame jaw rotation ``(n, 3, 3)`` and centre translation ``(n, 3)``.

    Parameters
    ----------
    tmj : TMJMotion or (n, 3) ndarray
        A :class:`TMJMotion`, or rows ``(angle from rest in radians, ty, tz)``.
    n_frames : int, optional
        Expected number of frames.
    """
    if isinstance(tmj, TMJMotion):
        arr = np.stack([tmj.rotation_angle, tmj.ty, tmj.tz], axis=-1)
    else:
        arr = np.asarray(tmj, dtype=float)
        if arr.ndim == 1:
            arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise WorkbenchError(f"the TMJ motion must be (n_frames, 3) (angle, ty, tz), got {arr.shape}")
    if n_frames is not None and len(arr) != n_frames:
        raise WorkbenchError(f"the TMJ motion has {len(arr)} frames, the markers {n_frames}")
    shift = np.zeros((len(arr), 3))
    shift[:, 1:] = arr[:, 1:]
    return rotation_x(arr[:, 0]), shift


def _as_frames(displacements: np.ndarray) -> tuple[np.ndarray, bool]:
    d = np.asarray(displacements, dtype=float)
    single = d.ndim == 2
    if single:
        d = d[None]
    if d.ndim != 3 or d.shape[1:] != (4, 3):
        raise WorkbenchError(f"marker displacements must be (n_frames, 4, 3) or (4, 3), got {d.shape}")
    return d, single


def source_displacements(weights: FaceWeights, displacements: np.ndarray,
                         rotations: np.ndarray, shifts: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The displacements that drive the two lip regions, before the jaw's motion.

    Parameters
    ----------
    weights : FaceWeights
    displacements : (n, 4, 3) ndarray
        P1..P4 from rest, mm.
    rotations : (n, 3, 3) ndarray
    shifts : (n, 3) ndarray
        From :func:`jaw_motion`.

    Returns
    -------
    upper : (n, 3, 3) ndarray
        P1, P2, P2b (:data:`~analysis.animation.regions.UPPER_SOURCES`) from rest; P2b's is
        P2's mirrored in x, ``(-dx, dy, dz)``.
    lower : (n, 3, 3) ndarray
        P3, P2, P2b (:data:`~analysis.animation.regions.LOWER_SOURCES`) relative to the
        jaw: ``R^T (P(t) - C - T) + C - P(t0)``, so the jaw carries ``P(t0) + d`` to P(t).
    """
    d = displacements
    mirrored = d[:, 1] * np.array([-1.0, 1.0, 1.0])
    upper = np.stack([d[:, 0], d[:, 1], mirrored], axis=1)
    rest = weights.marker_rest[[2, 1, 4]]                                       # P3, P2, P2b
    target = rest + np.stack([d[:, 2], d[:, 1], mirrored], axis=1)
    c = weights.centre
    lower = np.einsum("nji,nmj->nmi", rotations, target - (c + shifts)[:, None]) + c - rest
    return upper, lower


def frame_parameters(weights: FaceWeights, displacements: np.ndarray,
                     tmj: TMJMotion | np.ndarray) -> np.ndarray:
    """Per-frame coefficients ``(n, 12, 3)`` of :attr:`FaceWeights.basis`.

    ``v'(t) = basis @ params[t]`` for every vertex: rows are the identity (rest
    position), ``R - I`` for the jaw-weighted y and z, the upper sources' displacements,
    the lower sources' displacements rotated by the jaw, and the jaw's translation
    ``C - R C + T``.
    """
    d, _ = _as_frames(displacements)
    R, T = jaw_motion(tmj, len(d))
    upper, lower = source_displacements(weights, d, R, T)
    c = weights.centre
    P = np.zeros((len(d), 12, 3))
    P[:, 0:3] = np.eye(3)
    P[:, 3:5] = np.transpose(R - np.eye(3), (0, 2, 1))[:, 1:3]
    P[:, 5:8] = upper
    P[:, 8:11] = np.einsum("nij,nmj->nmi", R, lower)
    P[:, 11] = c - np.einsum("nij,j->ni", R, c) + T
    return P


def deform(weights: FaceWeights, displacements: np.ndarray, tmj: TMJMotion | np.ndarray,
           *, out: np.ndarray | None = None) -> np.ndarray:
    """Vertices of the face in each frame (Section 4.4, Eqs. 9-11).

    Parameters
    ----------
    weights : FaceWeights
        From :func:`analysis.animation.regions.face_weights` (computed once per mesh).
    displacements : (n_frames, 4, 3) or (4, 3) ndarray
        Displacements of P1..P4 from rest, head frame, mm (``Animation.displacements()``).
    tmj : TMJMotion or (n_frames, 3) ndarray
        The jaw per frame: ``(angle from rest, ty, tz)`` rows or a :class:`TMJMotion`.
    out : (n_frames, n_vertices, 3) float32 ndarray, optional
        Written in place when given.

    Returns
    -------
    (n_frames, n_vertices, 3) float32 ndarray, or (n_vertices, 3) for a single frame
        Head frame, mm.
    """
    d, single = _as_frames(displacements)
    P = frame_parameters(weights, d, tmj).astype(np.float32)
    out = np.matmul(weights.basis, P, out=out)
    return out[0] if single else out
