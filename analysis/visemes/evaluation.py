"""Scoring found articulatory targets against planted ones (truth.json "realisations")."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["TargetScore", "score_targets"]


@dataclass(frozen=True)
class TargetScore:
    """How close found targets are to the planted ones.

    Attributes
    ----------
    n_planted, n_matched : int
        Realisations, and those with a found target of the same phone whose
        interval starts within `max_start_s` of theirs.
    within_1, within_2 : float
        Share of the planted realisations whose found ``target_s`` is within 1 and
        2 frames of the planted instant (unmatched ones count as misses).
    median_dt_s : float
        Median |found - planted| instant over the matched, s.
    median_dist_mm : float
        Median 12-D Euclidean distance between found and planted targets, mm.
    deciding_match : float
        Share of the matched whose deciding marker and axis are the planted
        realisation's coordinate of greatest displacement in the same window
        (``truth_deciding``); NaN when not given.
    dt_s : (n_matched,) ndarray
        Signed found - planted instants, s.
    """

    n_planted: int
    n_matched: int
    within_1: float
    within_2: float
    median_dt_s: float
    median_dist_mm: float
    deciding_match: float
    dt_s: np.ndarray


def score_targets(found: Sequence[dict[str, Any]], planted: Sequence[dict[str, Any]], fps: float,
                  *, truth_deciding: Sequence[tuple[str, str] | None] | None = None,
                  max_start_s: float = 0.1) -> TargetScore:
    """Compare target records (``store.get_targets()``) with truth.json "realisations".

    Each planted realisation is matched to the found target of the same phone whose
    ``start_s`` is nearest its own (within `max_start_s`), so that a segmentation
    found automatically, with boundaries of its own, can be scored too.

    Parameters
    ----------
    found : sequence of dict
        Records with ``phone``, ``start_s``, ``target_s``, ``target`` (12), ``marker``, ``axis``.
    planted : sequence of dict
        Realisations with ``phone``, ``start_s``, ``target_s``, ``target`` (12).
    fps : float
        Frame rate (the tolerances are 1 and 2 frames).
    truth_deciding : sequence of (marker, axis) or None, optional
        Per planted realisation, the deciding coordinate found on the truth
        trajectories with the truth segmentation.
    max_start_s : float
        Largest start difference for a match, s.

    Returns
    -------
    TargetScore
    """
    by_phone: dict[str, list[dict]] = {}
    for r in found:
        by_phone.setdefault(r["phone"], []).append(r)
    dt, dist, decided = [], [], []
    for i, p in enumerate(planted):
        cands = by_phone.get(p["phone"], [])
        if not cands:
            continue
        gap = np.abs(np.array([c["start_s"] for c in cands]) - p["start_s"])
        j = int(np.argmin(gap))
        if gap[j] > max_start_s:
            continue
        c = cands[j]
        dt.append(c["target_s"] - p["target_s"])
        dist.append(float(np.linalg.norm(np.subtract(c["target"], p["target"]))))
        if truth_deciding is not None and truth_deciding[i] is not None:
            decided.append((c["marker"], c["axis"]) == tuple(truth_deciding[i]))
    dt_arr = np.array(dt)
    n = max(len(planted), 1)
    frame = 1.0 / fps
    return TargetScore(
        n_planted=len(planted), n_matched=len(dt),
        within_1=float(np.sum(np.abs(dt_arr) <= frame + 1e-9) / n),
        within_2=float(np.sum(np.abs(dt_arr) <= 2 * frame + 1e-9) / n),
        median_dt_s=float(np.median(np.abs(dt_arr))) if dt else float("nan"),
        median_dist_mm=float(np.median(dist)) if dist else float("nan"),
        deciding_match=float(np.mean(decided)) if decided else float("nan"),
        dt_s=dt_arr)
