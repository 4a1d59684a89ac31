"""Per-boundary confidence of an automatic alignment.

Two signs that a boundary may be wrong, each turned into a factor 0..1, multiplied:

- the ensemble disagrees: the warps at several speaking rates (and voices) put the boundary
  at different places; the factor is ``exp(-spread / spread_scale_s)``;
- the warp is poor there: the frame distance along the warp near the boundary is above the
  warp's median; the factor is ``exp(-max(local - 1, 0) / cost_scale)``;

and, when a second aligner (the speaker-trained HMM) re-aligns, the two aligners disagree:
``exp(-|t_1 - t_2| / agree_scale_s)``. An optional third (:func:`change_confidence`, off
by default in :class:`analysis.speech.hmm.HmmSettings`): the boundary sits where the spectrum
hardly changes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["warp_confidence", "agreement_confidence", "change_confidence"]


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


def change_confidence(change: np.ndarray, frames: np.ndarray, *, ratio: float = 0.5
                      ) -> np.ndarray:
    """Confidence 0..1 of boundaries from the spectral change where they are placed.

    A boundary between two phones sits where the spectrum changes; one placed where it is
    steady is likely misplaced, whatever the aligners agree on. The change at each boundary
    (the most of :func:`analysis.speech.features.spectral_change` within a frame of it) is
    taken relative to its median over all the boundaries given (the recording's typical
    boundary), and the factor is ``min(1, r / ratio) ** 2``.

    Parameters
    ----------
    change : (n_frames,) ndarray
        Spectral change of the recording's frames.
    frames : (k,) ndarray
        Boundary positions in (fractional) frames.
    ratio : float
        Relative change below which the confidence falls.

    Returns
    -------
    (k,) ndarray
    """
    c = np.asarray(change, dtype=np.float64)
    k = np.clip(np.round(np.asarray(frames, dtype=np.float64)).astype(np.int64), 0, len(c) - 1)
    local = np.max(np.stack([c[np.clip(k + d, 0, len(c) - 1)] for d in (-1, 0, 1)]), axis=0)
    typical = float(np.median(local)) if local.size else 0.0
    if typical <= 0:
        return np.ones(len(k))
    return np.minimum(local / (ratio * typical), 1.0) ** 2
