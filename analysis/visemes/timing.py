"""Viseme timing (Section 3.6): the mean relative instant of a viseme's targets.

The relative instant of a target inside its phone is ``(target_s - start_s) /
(end_s - start_s)``: 0 at the acoustic onset, 1 at its end. Targets may come
before the onset (a bilabial closure precedes the burst; Section 3.4 extends the
search two frames back), so values below 0 are valid. The mean over a viseme's
members is its relative instant of realisation; the spread is their standard
deviation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.errors import WorkbenchError

__all__ = ["Timing", "relative_instants", "viseme_timing"]


@dataclass(frozen=True)
class Timing:
    """Relative instant of a viseme's target (Section 3.6).

    Attributes
    ----------
    relative : float
        Mean of the members' relative instants.
    std : float
        Their sample standard deviation (``ddof=1``; 0 for a single member).
    n : int
        Members.
    """

    relative: float
    std: float
    n: int

    def to_dict(self) -> dict:
        return {"relative": round(self.relative, 5), "std": round(self.std, 5), "n": self.n}


def relative_instants(target_s, start_s, end_s) -> np.ndarray:
    """``(target_s - start_s) / (end_s - start_s)`` elementwise (Section 3.6).

    Raises
    ------
    WorkbenchError
        When an interval does not have a positive length.

    Examples
    --------
    >>> relative_instants([0.13, 0.49], [0.1, 0.5], [0.2, 0.6]).round(3).tolist()
    [0.3, -0.1]
    """
    t, s, e = (np.asarray(v, dtype=float) for v in (target_s, start_s, end_s))
    if not (e - s > 0).all():
        raise WorkbenchError("a phone interval does not have a positive length")
    return (t - s) / (e - s)


def viseme_timing(relative) -> Timing:
    """Mean, spread and count of a viseme's relative instants.

    Examples
    --------
    >>> viseme_timing([0.2, 0.4])
    Timing(relative=0.30000000000000004, std=0.14142135623730953, n=2)
    """
    r = np.asarray(relative, dtype=float)
    if r.size == 0:
        raise WorkbenchError("a viseme without members has no timing")
    return Timing(relative=float(r.mean()), std=float(r.std(ddof=1)) if r.size > 1 else 0.0,
                  n=int(r.size))
