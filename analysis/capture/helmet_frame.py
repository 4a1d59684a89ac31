"""The head frame identification works in, from the helmet's own geometry.

Identification without labels (:mod:`analysis.capture.identify`) searches camera
placements about the head and looks for the mouth where a typical one lies, both in the
head frame (x towards the speaker's left, y up, z forward, origin between the ears). A
``helmet.json`` measured from another corner, in another axis order or handedness, is
first mapped onto that frame (:func:`head_frame`), so that the same helmet moved rigidly
identifies the same markers on the same dots:

1. a ``face`` entry in ``helmet.json`` (the face markers at rest in the helmet's frame)
   is fitted to the typical mouth;
2. else a helmet whose layout is the nominal one (``resources/helmet.json``, each point
   within a few mm) is fitted to it, point by point by name: any rotation, mirror
   image and translation;
3. else the file's frame is taken as it is, which must then be the head frame.

The stereo check's decisions that take a direction of the head (the lower lip above the
upper lip, a mouth corner's mirror place across the midsagittal plane x = 0, the face's
layout) are made in that frame too (:func:`helmet_in_head_frame`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis.capture.headframe import kabsch

NOMINAL_HELMET = Path(__file__).resolve().parents[2] / "resources" / "helmet.json"
"""The nominal helmet's layout, R1..R15 in the head frame (the simulator's)."""

LAYOUT_MATCH_MM = 20.0
"""Largest RMS distance (mm) of a helmet's points from the nominal layout's, fitted by a
rigid motion, for its layout to count as the nominal one (the simulator moves each point
by up to 6 mm a coordinate: about 10 mm RMS)."""

TYPICAL_MOUTH_MM = np.array([[0.0, -31.0, 96.0], [26.0, -40.0, 82.0], [0.0, -48.0, 95.0],
                             [0.0, -74.0, 86.0], [-26.0, -40.0, 82.0]])
"""P1, P2, P3, P4, P2b (the order of FACE_MARKERS) of a typical face at rest in the head
frame (x towards the speaker's left, y up, z forward), mm: where the mouth search starts
once the helmet is identified."""

OUTLIER_FACTOR = 3.0
OUTLIER_MM = 5.0
"""A helmet point farther than ``max(OUTLIER_MM, OUTLIER_FACTOR * median)`` from its
nominal place after a first layout fit does not place the frame of
:func:`helmet_in_head_frame` (the median: of the helmet's points' distances)."""

FACE_FIELD = "face"
"""The ``helmet.json`` entry that places the mouth for a helmet of another layout."""


@dataclass(frozen=True)
class HeadFrame:
    """How ``helmet.json``'s coordinates map onto the head frame: ``head = R @ file + t``.

    Attributes
    ----------
    R : (3, 3) ndarray
        Orthogonal; its determinant is -1 for a file in a mirrored (left-handed) frame.
    t : (3,) ndarray
        mm.
    source : str
        ``"face"`` (the file's face entry), ``"layout"`` (fitted to the nominal layout) or
        ``"file"`` (the file's frame, taken as the head frame).
    layout_rms_mm : float
        RMS distance of the helmet from the nominal layout after the best rigid fit.
    """

    R: np.ndarray
    t: np.ndarray
    source: str
    layout_rms_mm: float

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """Points of the file's frame in the head frame, ``(n, 3)``."""
        return np.asarray(xyz, float) @ self.R.T + self.t

    def note(self) -> str:
        """What a person should know about this frame when identification fails ('' when the
        helmet's own geometry placed it)."""
        if self.source != "file":
            return ""
        return (f"the helmet's layout is not the nominal one ({self.layout_rms_mm:.0f} mm RMS "
                f"from it) and helmet.json has no '{FACE_FIELD}' entry, so its own frame was "
                f"taken as the head frame (x to the speaker's left, y up, z forward, the upper "
                f"lip near (0, -31, 96) mm); if it is not, add '{FACE_FIELD}': {{\"P1\": [x, y, "
                f"z], \"P2\": [...], \"P4\": [...]}} (the upper lip, the speaker's left mouth "
                f"corner and the chin at rest, mm, in the helmet's frame) to helmet.json")


def rigid_fit(source: np.ndarray, target: np.ndarray, *, mirror: bool = True
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """The rigid motion taking `source` points onto `target` points, least squares.

    Parameters
    ----------
    source, target : (n, 3) ndarray
        Paired points.
    mirror : bool
        Allow a mirror image (an orthogonal matrix of determinant -1), when it fits better.

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray
        ``target ~ source @ R.T + t``.
    rms : float
        Of the fit's residuals.
    """
    a, b = np.asarray(source, float), np.asarray(target, float)
    best = None
    for flip in (np.ones(3), np.array([-1.0, 1.0, 1.0]))[:2 if mirror else 1]:
        R, t = kabsch(a * flip, b)  # a mirror image: the best rotation of the flipped points
        R = R * flip
        rms = float(np.sqrt(np.mean(np.sum((a @ R.T + t - b) ** 2, axis=1))))
        if best is None or rms < best[2] - 1e-9:
            best = (R, t, rms)
    return best


@lru_cache(maxsize=1)
def _nominal() -> np.ndarray:
    from analysis.markers import REFERENCE_POINTS
    from analysis.session.manifest import load_helmet

    points = load_helmet(NOMINAL_HELMET)
    return np.array([points[n] for n in REFERENCE_POINTS])


def head_frame(helmet: np.ndarray, face: dict[str, np.ndarray] | None = None) -> HeadFrame:
    """The head frame of a helmet given in any frame.

    Parameters
    ----------
    helmet : (15, 3) ndarray
        R1..R15 as ``helmet.json`` gives them, mm.
    face : dict, optional
        ``{face marker: (3,)}``, the file's ``face`` entry (at least P1, P4 and a mouth
        corner): fitted to :data:`TYPICAL_MOUTH_MM` by a proper rotation and translation.

    Returns
    -------
    HeadFrame

    Examples
    --------
    >>> import numpy as np
    >>> moved = _nominal()[:, [2, 0, 1]] * [1, -1, 1] + [40.0, -300.0, 12.0]
    >>> frame = head_frame(moved)
    >>> frame.source, bool(np.allclose(frame.apply(moved), _nominal()))
    ('layout', True)
    """
    from analysis.markers import FACE_MARKERS

    helmet = np.asarray(helmet, float)
    R, t, rms = rigid_fit(helmet, _nominal())
    if face:
        names = [n for n in FACE_MARKERS if n in face]
        Rf, tf, _ = rigid_fit(np.array([face[n] for n in names]),
                              TYPICAL_MOUTH_MM[[FACE_MARKERS.index(n) for n in names]],
                              mirror=False)
        return HeadFrame(R=Rf, t=tf, source="face", layout_rms_mm=rms)
    if rms <= LAYOUT_MATCH_MM:
        return HeadFrame(R=R, t=t, source="layout", layout_rms_mm=rms)
    return HeadFrame(R=np.eye(3), t=np.zeros(3), source="file", layout_rms_mm=rms)


def session_head_frame(session) -> HeadFrame:
    """:func:`head_frame` of a session's ``helmet.json`` (its ``face`` entry too)."""
    from analysis.session.manifest import load_helmet_face

    path = getattr(session, "helmet_path", None)
    face = load_helmet_face(path) if path is not None else {}
    return head_frame(session.helmet_array(), face)


def helmet_in_head_frame(helmet: Mapping[str, Sequence[float]],
                         face: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """``helmet.json``'s points ``{name: (3,)}`` in the head frame (:func:`head_frame`), so
    that what is up, forward or the midsagittal plane to the checks given them is the
    head's, whatever rigid frame the file gives its points in.

    Without a `face` entry, the helmet is fitted to the nominal layout without the points
    farther from their nominal places than :data:`OUTLIER_FACTOR` times the median (at
    least :data:`OUTLIER_MM`) after a first fit: a point placed elsewhere on this helmet
    neither turns its frame nor makes its layout another one.
    A helmet without all of R1..R15, or whose head frame is a mirror image of the file's
    (which no rigid motion fits to calibrated views either), is returned as given.

    Examples
    --------
    >>> import numpy as np
    >>> from analysis.markers import REFERENCE_POINTS
    >>> moved = dict(zip(REFERENCE_POINTS, _nominal()[:, [2, 0, 1]] + [40.0, -300.0, 12.0]))
    >>> back = helmet_in_head_frame(moved)
    >>> bool(np.allclose([back[n] for n in REFERENCE_POINTS], _nominal()))
    True
    """
    from analysis.markers import REFERENCE_POINTS

    points = {name: np.asarray(p, float) for name, p in helmet.items()}
    if not all(name in points for name in REFERENCE_POINTS):
        return points
    xyz = np.array([points[n] for n in REFERENCE_POINTS])
    frame = head_frame(xyz, face)
    R, t = frame.R, frame.t
    if frame.source != "face":
        fit_R, fit_t, _ = rigid_fit(xyz, _nominal())
        off = np.linalg.norm(xyz @ fit_R.T + fit_t - _nominal(), axis=1)
        keep = off <= max(OUTLIER_MM, OUTLIER_FACTOR * float(np.median(off)))
        fit_R, fit_t, rms = rigid_fit(xyz[keep], _nominal()[keep])
        if rms <= LAYOUT_MATCH_MM:
            R, t = fit_R, fit_t
    if np.linalg.det(R) < 0:
        return points
    return {name: R @ p + t for name, p in points.items()}
