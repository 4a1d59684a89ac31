"""The animated face of an :class:`~analysis.animation.synthesis.Animation`, in one call.

:func:`face_for` prepares the mesh for a speaker (opened, refined, fitted to the rest
markers) and its weights; :func:`animate` deforms it for every frame of an animation.
The exports (:func:`analysis.animation.gltf.export_glb`,
:func:`analysis.animation.render.export_mp4`) build on these.
"""

from __future__ import annotations

import numpy as np

from analysis.animation.deform import deform
from analysis.animation.face_mesh import (FaceMesh, _five_markers, fit_to_markers, permute,
                                          prepare_face)
from analysis.animation.regions import FaceWeights, face_weights, permuted
from analysis.errors import WorkbenchError


def rest_markers(animation) -> np.ndarray:
    """P1, P2, P3, P4, P2b at rest ``(5, 3)``: P2b is P2 mirrored in the plane through the
    TMJ centre (``x = cx``), as ``Animation.mirrored_corner`` does per frame."""
    return _five_markers(np.asarray(animation.rest, dtype=float)[:4],
                         mirror_x=float(animation.tmj.centre[0]))


def face_for(rest: np.ndarray, tmj_centre: np.ndarray, *, mesh: FaceMesh | None = None,
             levels: int = 2, band: float = 6.0) -> tuple[FaceMesh, FaceWeights]:
    """The face mesh fitted to a speaker and its weights (computed once).

    Parameters
    ----------
    rest : (4, 3) or (5, 3) ndarray
        Markers at rest (P1..P4, optionally P2b), head frame, mm.
    tmj_centre : (3,) ndarray
        ``C(t0)``.
    mesh : FaceMesh, optional
        An opened mesh (:func:`~analysis.animation.face_mesh.open_mouth`, refined or not)
        to fit instead of the canonical one; it is fitted as it is, not refined again.
    levels : int
        Subdivision levels around the mouth of the canonical mesh.
    band : float
        Cheek band of the jaw weight, mm (:func:`~analysis.animation.regions.face_weights`).

    Returns
    -------
    mesh : FaceMesh
        Its vertices sorted by what moves them (``weights.group``), so that
        :func:`~analysis.animation.deform.deform` runs its compiled path.
    weights : FaceWeights
    """
    c = np.asarray(tmj_centre, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise WorkbenchError(f"the TMJ centre must be a finite point (3,), got {c!r}")
    rest = _five_markers(rest, mirror_x=float(c[0]))
    fitted = prepare_face(rest, levels=levels) if mesh is None else fit_to_markers(mesh, rest)
    weights = face_weights(fitted, c, band=band)
    order = np.argsort(weights.group, kind="stable")
    return permute(fitted, order), permuted(weights, order)


def animate(animation, *, mesh: FaceMesh | None = None, levels: int = 2
            ) -> tuple[FaceMesh, FaceWeights, np.ndarray]:
    """Deform the face for every frame of `animation` (Section 4.4).

    Parameters
    ----------
    animation : Animation
        Its ``rest``, ``displacements()`` and ``tmj`` are used.
    mesh : FaceMesh, optional
        See :func:`face_for`.
    levels : int

    Returns
    -------
    mesh : FaceMesh
    weights : FaceWeights
    frames : (n_frames, n_vertices, 3) float32 ndarray
        Head frame, mm.
    """
    fitted, weights = face_for(rest_markers(animation), animation.tmj.centre, mesh=mesh,
                               levels=levels)
    return fitted, weights, deform(weights, animation.displacements(), animation.tmj)


def _register_exports() -> None:
    from analysis.animation.export_formats import FORMATS, AnimationFormat, register_format

    for fmt in (AnimationFormat(".glb", "the animated face, glTF 2.0 binary (skin + morph targets)",
                                "analysis.animation.gltf:export_glb"),
                AnimationFormat(".mp4", "the rendered face with the audio, H.264 + AAC",
                                "analysis.animation.render:export_mp4")):
        if fmt.suffix not in FORMATS:
            register_format(fmt)


_register_exports()
