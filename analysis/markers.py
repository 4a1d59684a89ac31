"""The marker set, the 12-D target layout and the quality flags of a tracked position.

One home for the names every step shares (paper Fig. 2 and Section 3):

- :data:`FACE_MARKERS`: the dots painted on the face, P1 upper lip, P2 mouth corner, P3 lower
  lip, P4 chin, and P2b, the other mouth corner (tracked, not part of the target);
- :data:`FIDUCIALS`: the four whose head-frame coordinates make the 12-D articulatory target;
- :data:`REFERENCE_POINTS`: the helmet's R1..R15, whose head-frame coordinates
  ``helmet.json`` gives;
- :data:`TARGET_COLUMNS` and :func:`target_index`: the layout of a 12-D target, x, y, z of
  P1, then of P2, P3, P4;
- :data:`TRACK_FLAGS`: the bits of a tracked position's quality.

Examples
--------
>>> TARGET_COLUMNS[:4]
('P1_x', 'P1_y', 'P1_z', 'P2_x')
>>> target_index("P3", "y"), target_component(10)
(7, ('P4', 'y'))
"""

from __future__ import annotations

__all__ = [
    "FACE_MARKERS", "FIDUCIALS", "REFERENCE_POINTS", "DEFAULT_MARKERS", "AXES", "TARGET_SIZE",
    "TARGET_COLUMNS", "target_index", "target_component", "TRACK_FLAGS", "MISSING", "FILLED",
    "MANUAL", "UNCERTAIN", "DOUBTFUL", "QUALITIES", "quality",
]

FACE_MARKERS: tuple[str, ...] = ("P1", "P2", "P3", "P4", "P2b")
"""The painted face dots: P1 upper lip, P2 and P2b the mouth corners, P3 lower lip, P4 chin."""

FIDUCIALS: tuple[str, ...] = ("P1", "P2", "P3", "P4")
"""The four fiducials of the articulatory target (Section 3.4, Fig. 2)."""

REFERENCE_POINTS: tuple[str, ...] = tuple(f"R{i}" for i in range(1, 16))
"""The helmet's reference points R1..R15."""

DEFAULT_MARKERS: tuple[str, ...] = FACE_MARKERS + REFERENCE_POINTS
"""The markers of a session whose ``session.json`` names none."""

AXES: tuple[str, ...] = ("x", "y", "z")
"""Head-frame coordinates: x lateral (towards the speaker's left), y up, z forward."""

TARGET_SIZE = len(FIDUCIALS) * len(AXES)
"""Length of an articulatory target vector (12)."""

TARGET_COLUMNS: tuple[str, ...] = tuple(f"{m}_{a}" for m in FIDUCIALS for a in AXES)
"""Names of a target's 12 values, in order: ``P1_x, P1_y, P1_z, ..., P4_z``."""


def target_index(marker: str, axis: str | int) -> int:
    """The position of a fiducial's coordinate in a 12-D target.

    Parameters
    ----------
    marker : str
        One of :data:`FIDUCIALS`.
    axis : str or int
        ``"x"``, ``"y"``, ``"z"`` or 0, 1, 2.

    Returns
    -------
    int
        ``3 * FIDUCIALS.index(marker) + axis``.

    Raises
    ------
    ValueError
        For a marker outside the target or an unknown axis.
    """
    if marker not in FIDUCIALS:
        raise ValueError(f"'{marker}' is not in the target (fiducials: {', '.join(FIDUCIALS)})")
    a = AXES.index(axis) if isinstance(axis, str) and axis in AXES else axis
    if not isinstance(a, int) or not 0 <= a < len(AXES):
        raise ValueError(f"unknown axis {axis!r} (axes: {', '.join(AXES)} or 0..2)")
    return len(AXES) * FIDUCIALS.index(marker) + a


def target_component(index: int) -> tuple[str, str]:
    """The (fiducial, axis) of position `index` of a 12-D target; the inverse of
    :func:`target_index`."""
    if not 0 <= index < TARGET_SIZE:
        raise ValueError(f"target index {index} outside 0..{TARGET_SIZE - 1}")
    return FIDUCIALS[index // len(AXES)], AXES[index % len(AXES)]


TRACK_FLAGS: dict[str, int] = {
    "missing": 1,      # not found: a gap (uv is NaN)
    "filled": 2,       # gap filled by interpolation, not observed
    "manual": 4,       # set by a person; re-tracking never overwrites it
    "uncertain": 8,    # found, but the assignment was ambiguous or far from prediction
    "doubtful": 16,    # fails a check: the other view disagrees, implausible face geometry or speed
}
"""Bits of the per-marker, per-frame track flags (a position's quality).

A position is *measured* (no bit but ``manual``), *filled* or *doubtful*
(:func:`quality`); ``doubtful`` is set by the stereo check
(:mod:`analysis.capture.stereo_check`): a large triangulation residual against the
other view, a jump, a face geometry no face has (the lower lip above the upper, a lip
marker outside the mouth region), a speed no lip reaches, a helmet point off the head
pose, a face marker on a helmet dot or away from where the other face markers put it
(:mod:`analysis.capture.face_relations`); and, before calibration too, by the checks of
one view (:func:`analysis.capture.plausible.doubtful_in_one_view`): a step away from
the path and back, brief or ambiguous re-sightings, fills that bend or lean on a
doubtful position.
"""

MISSING = TRACK_FLAGS["missing"]
FILLED = TRACK_FLAGS["filled"]
MANUAL = TRACK_FLAGS["manual"]
UNCERTAIN = TRACK_FLAGS["uncertain"]
DOUBTFUL = TRACK_FLAGS["doubtful"]

QUALITIES: tuple[str, ...] = ("missing", "measured", "filled", "doubtful")
"""What :func:`quality` says of a position, by code 0..3."""


def quality(flags):
    """The quality of each position: 0 missing, 1 measured, 2 filled, 3 doubtful (:data:`QUALITIES`).

    Parameters
    ----------
    flags : array_like of int
        Bits of :data:`TRACK_FLAGS`.

    Returns
    -------
    ndarray of uint8
        Same shape; ``doubtful`` wins over ``filled``, both over ``measured``.

    Examples
    --------
    >>> quality([0, MISSING, FILLED, DOUBTFUL, FILLED | DOUBTFUL, MANUAL]).tolist()
    [1, 0, 2, 3, 3, 1]
    """
    import numpy as np

    f = np.asarray(flags).astype(np.int64)
    q = np.where(f & MISSING, 0, np.where(f & DOUBTFUL, 3, np.where(f & FILLED, 2, 1)))
    return q.astype(np.uint8)
