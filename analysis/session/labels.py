"""Hand-placed 2D marker positions in one frame (``labels.json`` or the project).

``labels.json`` (``docs/formats.md``)::

    {"frame": 4, "left": {"R1": [u, v], ..., "P1": [u, v]}, "right": {...}}

The GUI writes the same information into the project's ``labels`` table; a
label stored in the project wins over the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from analysis.errors import ManifestError
from analysis.session.manifest import Session, finite_number, read_json


@dataclass
class Labels:
    """2D positions placed by a person, in one session frame per view.

    Attributes
    ----------
    frame : dict[str, int]
        Session frame of the labels of each view.
    points : dict[str, dict[str, tuple[float, float]]]
        ``points[view][marker] = (u, v)``, distorted pixels.
    """

    frame: dict[str, int] = field(default_factory=dict)
    points: dict[str, dict[str, tuple[float, float]]] = field(default_factory=dict)

    def array(self, view: str, markers: tuple[str, ...] | list[str]) -> np.ndarray:
        """``(len(markers), 2)`` positions in `view`, NaN for markers not labelled."""
        got = self.points.get(view, {})
        return np.array([got.get(m, (np.nan, np.nan)) for m in markers], dtype=float)

    def __bool__(self) -> bool:
        return any(self.points.values())


def read_labels_file(session: Session) -> Labels:
    """Read the session's ``labels.json``; empty :class:`Labels` if there is none."""
    path = session.labels_path
    if not path.is_file():
        return Labels()
    data = read_json(path)
    if not isinstance(data, dict):
        raise ManifestError("expected a JSON object", path=path)
    frame = data.get("frame")
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise ManifestError(f"key 'frame' must be a non-negative integer, got {frame!r}", path=path)
    labels = Labels()
    for view in session.views:
        if view not in data:
            continue
        entries = data[view]
        if not isinstance(entries, dict):
            raise ManifestError(f"key '{view}' must be an object of marker positions", path=path)
        pts: dict[str, tuple[float, float]] = {}
        for marker, uv in entries.items():
            if marker not in session.markers:
                raise ManifestError(f"'{view}.{marker}' is not a marker of this session", path=path)
            if uv is None:
                continue
            if (not isinstance(uv, (list, tuple)) or len(uv) != 2
                    or not all(finite_number(x) for x in uv)):
                raise ManifestError(f"'{view}.{marker}' must be [u, v], got {uv!r}", path=path)
            pts[marker] = (float(uv[0]), float(uv[1]))
        labels.points[view] = pts
        labels.frame[view] = frame
    unknown = sorted(set(data) - set(session.views) - {"frame", "source", "notes"})
    if unknown:
        raise ManifestError(f"key '{unknown[0]}' is not a view of this session "
                            f"(views: {', '.join(session.views)})", path=path)
    return labels


def load_labels(session: Session, store=None) -> Labels:
    """The labels to use: those in the project store where a view has any, else ``labels.json``.

    Parameters
    ----------
    session : Session
    store : ProjectStore, optional
    """
    labels = read_labels_file(session)
    if store is not None:
        for view in session.views:
            frame, pts = store.labels(view)
            if pts:
                labels.points[view] = dict(pts)
                labels.frame[view] = frame
    return labels
