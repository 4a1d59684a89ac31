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
:func:`analysis.animation.face.face_for`), one pass of a compiled kernel (numba,
:mod:`analysis.animation._deform_kernels`) over six contiguous vertex groups with the jaw
and two lip displacements each. A :class:`Deformer` step, and :func:`deform` given
contiguous float64 arrays, is one call of that kernel on the arrays as they come.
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
    """The compiled kernels (:mod:`analysis.animation._deform_kernels`, numba), or None
    where numba is not installed."""
    try:
        from analysis.animation import _deform_kernels
    except ImportError:                                   # pragma: no cover
        return None
    return _deform_kernels


_UNSET = object()
_F4 = np.dtype(np.float32)


def _row_stride(n: int) -> int:
    """Padded row length for ``n`` float32 vertices: a multiple of 16 whose byte length is
    576 past a multiple of 4096, so the kernel's nine rows (six read, three written) do not
    share 4 KiB offsets (4K aliasing stalls loads behind stores: a 47k-vertex frame took
    1.5x as long with rows 4 KiB apart)."""
    m = -(-n // 16) * 16
    return m + ((576 - 4 * m) % 4096) // 4


def _packed(weights: FaceWeights):
    """The compiled path's inputs for `weights`, computed once and kept on them: the
    kernels, the float64 constants (markers at rest, TMJ centre, group starts, vertex
    count) and the columns with padded rows; None without the compiled path (numba
    missing, vertices not sorted by group)."""
    try:
        return weights.__dict__["_deform_packed"]
    except KeyError:
        pass
    kernels = _compiled() if weights.sorted else None
    packed = None
    if kernels is not None:
        n = weights.n_vertices
        k = np.concatenate([np.asarray(weights.marker_rest, dtype=float).ravel(),
                            np.asarray(weights.centre, dtype=float),
                            weights.starts.astype(float)])
        cols = np.zeros((6, _row_stride(n)), dtype=np.float32)
        cols[:, :n] = weights.columns
        packed = (kernels.step, kernels.batch, k, cols, (3, n))
    weights.__dict__["_deform_packed"] = packed       # frozen: as functools.cached_property
    return packed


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
    packed = weights.__dict__.get("_deform_packed", _UNSET) if compiled else None
    if packed is _UNSET:
        packed = _packed(weights)
    if packed is not None and type(displacements) is np.ndarray and type(tmj) is np.ndarray:
        # arrays as they come: the kernels take only contiguous float64 in and float32 out
        # (TypeError otherwise) and check the shapes (ValueError); both go the long way
        step, batch, k, cols, frame = packed
        try:
            if displacements.ndim == 2:
                t = tmj if tmj.ndim == 1 or len(tmj) != 1 else tmj[0]
                if out is None:
                    buffer = np.empty(frame, _F4)
                    step(displacements, t, k, cols, buffer)
                    return buffer.T
                buffer = out[0] if len(out) == 1 else None
                step(displacements, t, k, cols, buffer)
                return buffer.T
            buffer = np.empty((len(displacements), *frame), _F4) if out is None else out
            batch(displacements, tmj, k, cols, buffer)
            return buffer.transpose(0, 2, 1)
        except (TypeError, ValueError):
            pass
    n = weights.n_vertices
    d, single = _as_frames(displacements)
    if out is None:
        out = np.empty((len(d), 3, n), dtype=np.float32)
    elif out.shape != (len(d), 3, n) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise WorkbenchError(f"out must be a contiguous float32 ({len(d)}, 3, {n}) array")
    rows = _tmj_rows(tmj, len(d))
    if packed is not None:
        packed[1](d, rows, packed[2], packed[3], out)
    else:
        P = frame_parameters(weights, d, rows).astype(np.float32)
        np.matmul(np.transpose(P, (0, 2, 1)), weights.basis, out=out)
    result = np.transpose(out, (0, 2, 1))
    return result[0] if single else result


class Deformer:
    """Frame after frame into one reused buffer: what a preview or a renderer calls.

    Same numbers as :func:`deform`, with the checks and allocations done once: a call
    is one call of the compiled kernel on the arrays it is given.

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
        n = weights.n_vertices
        packed = _packed(weights)
        if packed is not None:
            self._step, _, self._k, self._cols, _ = packed
            self._out = np.empty((3, self._cols.shape[1]), dtype=np.float32)
        else:
            self._step = self._k = self._cols = None
            self._out = np.empty((3, n), dtype=np.float32)
        self.vertices = self._out[:, :n].T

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
            self._step(displacement, tmj, self._k, self._cols, self._out)
            return self.vertices
        except (TypeError, ValueError):      # not contiguous float64 (4, 3) and (3,); no kernel
            pass
        try:
            d = np.ascontiguousarray(displacement, dtype=float).reshape(4, 3)
            t = np.ascontiguousarray(tmj, dtype=float).reshape(3)
        except ValueError:
            raise WorkbenchError("a frame takes displacements (4, 3) and the TMJ (angle, ty, tz)") from None
        if self._step is not None:
            self._step(d, t, self._k, self._cols, self._out)
        else:
            deform(self.weights, d[None], t[None], out=self._out[None], compiled=False)
        return self.vertices
