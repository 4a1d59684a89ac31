"""Scoring a segmentation against a reference: boundary errors and shares within tolerances."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from analysis.errors import WorkbenchError
from analysis.speech.segmentation import Interval

__all__ = ["boundaries", "nearest_boundary_errors", "matched_boundary_errors",
           "sequence_boundary_errors", "shares"]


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
        ``{"n": count, "within_10ms": 0.93, ..., "mean_ms": 4.1, "missed": 0}``: the mean
        is over the finite errors, `missed` counts the infinite ones (unmatched phones).
    """
    e = np.abs(np.asarray(errors_s, dtype=np.float64)) * 1000.0
    out: dict = {"n": int(e.size)}
    for tol in tolerances_ms:
        out[f"within_{tol:g}ms"] = float(np.mean(e <= tol)) if e.size else float("nan")
    finite = e[np.isfinite(e)]
    out["mean_ms"] = float(finite.mean()) if finite.size else float("nan")
    out["missed"] = int(e.size - finite.size)
    return out


def _normalise(label: str) -> str:
    return (label.strip().replace("ː", "").replace("ˈ", "").replace("ˌ", "")
            .replace("r", "ɹ").replace("ɚ", "ɝ"))


def sequence_boundary_errors(reference: Iterable, hypothesis: Iterable) -> np.ndarray:
    """Errors (hypothesis - reference, s) of the phone starts (and the last end) of the
    reference, each matched to a hypothesis phone by an edit-distance alignment of the two
    label sequences (same label after normalisation: cost 0; substitution, insertion,
    deletion: 1). A reference phone deleted by the alignment gets an infinite error.

    For references and hypotheses with different transcriptions; labels are compared after
    dropping length and stress marks and writing r as ɹ (IPA labels are expected on both
    sides).

    Returns
    -------
    (n_reference_phones + 1,) ndarray
    """
    ref = [r for r in _rows(reference) if r[2].strip()]
    hyp = [r for r in _rows(hypothesis) if r[2].strip()]
    if not ref:
        return np.zeros(0)
    a = [_normalise(r[2]) for r in ref]
    b = [_normalise(h[2]) for h in hyp]
    n, m = len(a), len(b)
    sub = (np.array(a)[:, None] != np.array(b)[None, :]).astype(np.float64) if m else \
        np.zeros((n, 0))
    d = np.zeros((n + 1, m + 1))
    d[:, 0] = np.arange(n + 1)
    d[0, :] = np.arange(m + 1)
    for i in range(1, n + 1):
        row = np.minimum(d[i - 1, 1:] + 1, d[i - 1, :-1] + sub[i - 1])
        # insertions run along the row: a running minimum of (row - j) + j
        d[i, 1:] = np.minimum.accumulate(np.concatenate([[d[i, 0]], row]) -
                                         np.arange(m + 1))[1:] + np.arange(1, m + 1)
    match = [-1] * n
    i, j = n, m
    while i > 0 and j > 0:
        if d[i, j] == d[i - 1, j - 1] + sub[i - 1, j - 1]:
            match[i - 1] = j - 1
            i, j = i - 1, j - 1
        elif d[i, j] == d[i - 1, j] + 1:
            i -= 1
        else:
            j -= 1
    err = np.array([hyp[k][0] - r[0] if k >= 0 else np.inf for r, k in zip(ref, match)]
                   + [hyp[match[-1]][1] - ref[-1][1] if match[-1] >= 0 else np.inf])
    return err
