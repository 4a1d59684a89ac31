"""Scoring a segmentation against a reference: boundary errors and shares within tolerances."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from analysis.errors import WorkbenchError
from analysis.speech.segmentation import Interval

__all__ = ["boundaries", "nearest_boundary_errors", "matched_boundary_errors", "shares"]


def _rows(intervals: Iterable) -> list[tuple[float, float, str]]:
    out = []
    for r in intervals:
        if isinstance(r, Interval):
            out.append((r.start, r.end, r.label))
        else:
            out.append((float(r[0]), float(r[1]), str(r[2])))
    return out


def boundaries(intervals: Iterable, *, decimals: int = 5) -> np.ndarray:
    """Sorted unique start and end times (seconds) of the labelled (non-silent, non-blank)
    intervals, rounded to `decimals` so touching edges count once."""
    times = {round(t, decimals) for a, b, lab in _rows(intervals) if lab.strip()
             for t in (a, b)}
    return np.array(sorted(times), dtype=np.float64)


def nearest_boundary_errors(reference: Iterable, hypothesis: Iterable) -> np.ndarray:
    """For each reference boundary, the distance (s) to the nearest hypothesis boundary.

    Works when the two label sequences differ (another transcription), as for an aligner
    that phonetises the text itself: (n_reference_boundaries,) ndarray.
    """
    ref, hyp = boundaries(reference), boundaries(hypothesis)
    if len(hyp) == 0:
        return np.full(len(ref), np.inf)
    return np.abs(ref[:, None] - hyp[None, :]).min(axis=1)


def matched_boundary_errors(reference: Sequence, hypothesis: Sequence) -> np.ndarray:
    """Signed errors (hypothesis - reference, s) of every phone start and of the last end,
    for two sequences of the same labelled phones (silences ignored).

    Raises
    ------
    WorkbenchError
        If the labels differ.
    """
    ref = [r for r in _rows(reference) if r[2].strip()]
    hyp = [r for r in _rows(hypothesis) if r[2].strip()]
    if [r[2] for r in ref] != [r[2] for r in hyp]:
        raise WorkbenchError("the segmentations hold different phones: "
                             f"{' '.join(r[2] for r in ref)} / {' '.join(r[2] for r in hyp)}")
    if not ref:
        return np.zeros(0)
    r = np.array([a for a, _, _ in ref] + [ref[-1][1]])
    h = np.array([a for a, _, _ in hyp] + [hyp[-1][1]])
    return h - r


def shares(errors_s: np.ndarray, tolerances_ms: Sequence[float] = (10, 20, 25)) -> dict:
    """Share of boundaries within each tolerance and the mean absolute error (ms).

    Returns
    -------
    dict
        ``{"n": count, "within_10ms": 0.93, ..., "mean_ms": 4.1}``.
    """
    e = np.abs(np.asarray(errors_s, dtype=np.float64)) * 1000.0
    out: dict = {"n": int(e.size)}
    for tol in tolerances_ms:
        out[f"within_{tol:g}ms"] = float(np.mean(e <= tol)) if e.size else float("nan")
    out["mean_ms"] = float(e.mean()) if e.size else float("nan")
    return out
