"""Per-boundary confidence of an automatic alignment.

Two signs that a boundary may be wrong, each turned into a factor 0..1, multiplied:

- the ensemble disagrees: the warps at several speaking rates (and voices) put the boundary
  at different places; the factor is ``exp(-spread / spread_scale_s)``;
- the warp is poor there: the frame distance along the warp near the boundary is above the
  warp's median; the factor is ``exp(-max(local - 1, 0) / cost_scale)``;

and, when a second aligner (the speaker-trained HMM) re-aligns, the two aligners disagree:
``exp(-|t_1 - t_2| / agree_scale_s)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["warp_confidence", "agreement_confidence"]


def warp_confidence(spread_s: np.ndarray, local_cost: np.ndarray, *,
                    spread_scale_s: float = 0.025, cost_scale: float = 1.0) -> np.ndarray:
    """Confidence 0..1 of DTW boundaries from the ensemble's spread (s) and the relative local
    warp cost (1: the warp's median), both (n,)."""
    spread = np.asarray(spread_s, dtype=np.float64)
    local = np.asarray(local_cost, dtype=np.float64)
    return np.exp(-spread / spread_scale_s) * np.exp(-np.maximum(local - 1.0, 0.0) / cost_scale)


def agreement_confidence(times_a: np.ndarray, times_b: np.ndarray, *,
                         agree_scale_s: float = 0.04) -> np.ndarray:
    """Confidence 0..1 from how far two aligners put the same boundaries apart (both (n,),
    seconds)."""
    d = np.abs(np.asarray(times_a, dtype=np.float64) - np.asarray(times_b, dtype=np.float64))
    return np.exp(-d / agree_scale_s)
