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

Per frame the whole mesh is one ``(3, 12) @ (12, n)`` product (:attr:`FaceWeights.basis`),
or, for a mesh whose vertices are sorted by what moves them (the meshes of
:func:`analysis.animation.face.face_for`), one pass of a compiled kernel (numba) over
six contiguous vertex groups with the jaw and two lip displacements each.
"""

from __future__ import annotations

from functools import lru_cache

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
    arr = _tmj_rows(tmj, n_frames)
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
    return np.ascontiguousarray(d), single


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


@lru_cache(maxsize=1)
def _compiled():
    """The compiled kernel (numba), or None where numba is not installed.

    Per frame it computes the jaw's rotation and translation and the lip displacements
    of the six vertex groups (:attr:`FaceWeights.group`) from the marker displacements,
    then every vertex in one pass: ``v + w (R v + C - R C + T - v) + k_own a + k_corner b``
    with ``(a, b)`` its group's displacements (P1 and P2 or P2b from rest in the upper
    region; in the lower region P3 and P2 or P2b minus where the jaw alone takes them,
    ``P(t) - J(P(t0))``, which is the jaw's rotation of their pre-skin displacement).
    """
    try:
        from numba import njit
    except ImportError:                                   # pragma: no cover
        return None

    @njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
    def kernel(cols, starts, disp, tmj, rest, centre, out):   # pragma: no cover (compiled)
        lips = np.zeros((6, 2, 3), dtype=np.float32)
        for f in range(tmj.shape[0]):
            c64, s64 = np.cos(tmj[f, 0]), np.sin(tmj[f, 0])
            cy64 = centre[1] - (c64 * centre[1] - s64 * centre[2]) + tmj[f, 1]
            cz64 = centre[2] - (s64 * centre[1] + c64 * centre[2]) + tmj[f, 2]
            cs, sn, cy, cz = np.float32(c64), np.float32(s64), np.float32(cy64), np.float32(cz64)
            for j in range(3):
                sign = -1.0 if j == 0 else 1.0
                lips[2, 0, j] = disp[f, 0, j]                 # upper left: P1, P2
                lips[2, 1, j] = disp[f, 1, j]
                lips[3, 0, j] = disp[f, 0, j]                 # upper right: P1, P2b
                lips[3, 1, j] = sign * disp[f, 1, j]
            for g, m, k, sign in ((4, 2, 0, 1.0), (4, 1, 1, 1.0), (5, 2, 0, 1.0), (5, 4, 1, -1.0)):
                src = 1 if m == 4 else m                      # P2b follows P2 mirrored
                px, py, pz = rest[m, 0], rest[m, 1], rest[m, 2]
                lips[g, k, 0] = sign * disp[f, src, 0]
                lips[g, k, 1] = py + disp[f, src, 1] - (c64 * py - s64 * pz + cy64)
                lips[g, k, 2] = pz + disp[f, src, 2] - (s64 * py + c64 * pz + cz64)
            for g in range(6):
                ax, ay, az = lips[g, 0, 0], lips[g, 0, 1], lips[g, 0, 2]
                bx, by, bz = lips[g, 1, 0], lips[g, 1, 1], lips[g, 1, 2]
                lo, hi = starts[g], starts[g + 1]
                # slices with loops from 0: numba then knows no index is negative and the
                # loop vectorises
                X, Y, Z = cols[0, lo:hi], cols[1, lo:hi], cols[2, lo:hi]
                W, K0, K1 = cols[3, lo:hi], cols[4, lo:hi], cols[5, lo:hi]
                OX, OY, OZ = out[f, 0, lo:hi], out[f, 1, lo:hi], out[f, 2, lo:hi]
                for i in range(X.shape[0]):
                    x, y, z, w, p, q = X[i], Y[i], Z[i], W[i], K0[i], K1[i]
                    OX[i] = x + p * ax + q * bx
                    OY[i] = y + w * (cs * y - sn * z + cy - y) + p * ay + q * by
                    OZ[i] = z + w * (sn * y + cs * z + cz - z) + p * az + q * bz

    return kernel


def _tmj_rows(tmj: TMJMotion | np.ndarray, n_frames: int | None) -> np.ndarray:
    if isinstance(tmj, TMJMotion):
        rows = np.stack([tmj.rotation_angle, tmj.ty, tmj.tz], axis=-1)
    else:
        rows = np.asarray(tmj, dtype=float)
        rows = rows[None] if rows.ndim == 1 else rows
    if rows.ndim != 2 or rows.shape[1] != 3:
        raise WorkbenchError(f"the TMJ motion must be (n_frames, 3) (angle, ty, tz), got {rows.shape}")
    if n_frames is not None and len(rows) != n_frames:
        raise WorkbenchError(f"the TMJ motion has {len(rows)} frames, the markers {n_frames}")
    return np.ascontiguousarray(rows, dtype=np.float64)


def deform(weights: FaceWeights, displacements: np.ndarray, tmj: TMJMotion | np.ndarray,
           *, out: np.ndarray | None = None, compiled: bool = True) -> np.ndarray:
    """Vertices of the face in each frame (Section 4.4, Eqs. 9-11).

    Parameters
    ----------
    weights : FaceWeights
        From :func:`analysis.animation.regions.face_weights` (computed once per mesh).
    displacements : (n_frames, 4, 3) or (4, 3) ndarray
        Displacements of P1..P4 from rest, head frame, mm (``Animation.displacements()``).
    tmj : TMJMotion or (n_frames, 3) ndarray
        The jaw per frame: ``(angle from rest, ty, tz)`` rows or a :class:`TMJMotion`.
    out : (n_frames, 3, n_vertices) float32 ndarray, optional
        A buffer to write into (coordinates first); the result is its transposed view.
    compiled : bool
        Use the compiled kernel when the weights' vertices are sorted by group (meshes
        from :func:`analysis.animation.face.face_for` are) and numba is installed;
        otherwise, or when False, one matrix product per frame
        (``params^T @ basis``, :func:`frame_parameters`). Both give the same numbers.

    Returns
    -------
    (n_frames, n_vertices, 3) float32 ndarray, or (n_vertices, 3) for a single frame
        Head frame, mm (a view of a coordinates-first buffer).
    """
    d, single = _as_frames(displacements)
    n = weights.n_vertices
    if out is None:
        out = np.empty((len(d), 3, n), dtype=np.float32)
    elif out.shape != (len(d), 3, n) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise WorkbenchError(f"out must be a contiguous float32 ({len(d)}, 3, {n}) array")
    kernel = _compiled() if compiled and weights.sorted else None
    if kernel is not None:
        rows = _tmj_rows(tmj, len(d))
        kernel(weights.columns, weights.starts, d, rows, weights.marker_rest, weights.centre, out)
    else:
        P = frame_parameters(weights, d, tmj).astype(np.float32)
        np.matmul(np.transpose(P, (0, 2, 1)), weights.basis, out=out)
    result = np.transpose(out, (0, 2, 1))
    return result[0] if single else result


class Deformer:
    """Frame after frame into one reused buffer: what a preview or a renderer calls.

    Same numbers as :func:`deform`, with the checks and allocations done once.

    Parameters
    ----------
    weights : FaceWeights

    Attributes
    ----------
    vertices : (n_vertices, 3) float32 ndarray
        The last frame, a view of the buffer, updated in place by each call.

    Examples
    --------
    >>> step = Deformer(weights)                                  # doctest: +SKIP
    >>> for d, jaw in zip(animation.displacements(), tmj_rows):   # doctest: +SKIP
    ...     draw(step(d, jaw))
    """

    def __init__(self, weights: FaceWeights):
        self.weights = weights
        self._out = np.empty((1, 3, weights.n_vertices), dtype=np.float32)
        self._disp = np.zeros((1, 4, 3))
        self._tmj = np.zeros((1, 3))
        self._kernel = _compiled() if weights.sorted else None
        self._args = (weights.columns, weights.starts, self._disp, self._tmj,
                      np.ascontiguousarray(weights.marker_rest, dtype=float),
                      np.ascontiguousarray(weights.centre, dtype=float), self._out)
        self.vertices = self._out[0].T

    def __call__(self, displacement: np.ndarray, tmj: np.ndarray) -> np.ndarray:
        """One frame.

        Parameters
        ----------
        displacement : (4, 3) ndarray
            P1..P4 from rest, mm.
        tmj : (3,) ndarray
            Angle from rest (radians), ty, tz (mm).

        Returns
        -------
        (n_vertices, 3) float32 ndarray
            :attr:`vertices`, overwritten by the next call.
        """
        try:
            self._disp[0] = displacement
            self._tmj[0] = tmj
        except ValueError:
            raise WorkbenchError("a frame takes displacements (4, 3) and the TMJ (angle, ty, tz)") from None
        if self._kernel is not None:
            self._kernel(*self._args)
        else:
            deform(self.weights, self._disp, self._tmj, out=self._out, compiled=False)
        return self.vertices
