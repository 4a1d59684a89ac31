"""Scoring tracks against a simulated session's truth (``truth.json`` image positions)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from analysis.markers import FILLED, MISSING

__all__ = ["score_tracks"]


def score_tracks(uv: np.ndarray, flags: np.ndarray, truth_uv: np.ndarray,
                 truth_markers: Sequence[str], markers: Sequence[str], *,
                 match_px: float = 2.0) -> dict[str, float]:
    """Compare tracks with the true image positions of the markers.

    A position observed (not flagged missing or filled) within `match_px` of
    its own marker's truth is right; one within `match_px` of another
    marker's truth is a swap; any other observed position, where the truth is
    invisible or far, is a false position (a distractor or a misplaced marker).

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
        Tracked (u, v), NaN where missing.
    flags : (n_frames, n_markers) uint8 ndarray
        Bits of :data:`analysis.markers.TRACK_FLAGS`.
    truth_uv : (n_truth_frames, n_truth_markers, 2) ndarray
        True (u, v), NaN where the marker is not visible.
    truth_markers : sequence of str
        Names of the columns of `truth_uv`.
    markers : sequence of str
        Names of the columns of `uv` (each one of `truth_markers`).
    match_px : float
        Largest distance of a right position, pixels.

    Returns
    -------
    dict
        ``visible`` (marker-frames), ``rms_px`` and ``max_px`` of the right
        positions (``rms_fiducials_px`` over P markers, ``rms_helmet_px`` over the
        others), ``tracked_share`` (right or filled, of the visible),
        ``observed_share`` (right, of the visible), ``swaps``, ``wrong`` (observed
        farther than `match_px` from a visible truth), ``false_positions`` and
        ``filled_rms_px``; NaN where there is nothing to measure. Frames beyond
        the shorter of `uv` and `truth_uv` are not scored.

    Examples
    --------
    >>> truth = np.array([[[10.0, 10.0], [30.0, 10.0]]])
    >>> uv = np.array([[[10.5, 10.0], [10.0, 10.4]]])       # the second sits on the first
    >>> s = score_tracks(uv, np.zeros((1, 2), np.uint8), truth, ["P1", "P2"], ["P1", "P2"])
    >>> s["rms_px"], s["swaps"], s["observed_share"]
    (0.5, 1, 0.5)
    """
    order = [list(truth_markers).index(m) for m in markers]
    t = truth_uv[:, order]
    n = min(t.shape[0], uv.shape[0])
    t, uv, flags = t[:n], uv[:n], flags[:n]
    vis = np.isfinite(t[..., 0])
    have = np.isfinite(uv[..., 0])
    observed = have & ((flags & (MISSING | FILLED)) == 0)
    filled = have & ((flags & FILLED) != 0)
    err = np.linalg.norm(uv - t, axis=2)
    right = observed & vis & (err <= match_px)
    # distance of each position to every marker's truth in the same frame
    d_all = np.linalg.norm(uv[:, :, None, :] - t[:, None, :, :], axis=3)
    d_all = np.where(np.isfinite(d_all), d_all, np.inf)
    own = np.eye(len(markers), dtype=bool)[None]
    near_other = (np.where(own, np.inf, d_all).min(axis=2) <= match_px)
    swaps = observed & ~right & near_other
    false = observed & ~right & ~near_other
    e = err[right]
    is_p = np.array([m.startswith("P") for m in markers])
    ep, er = err[right & is_p[None]], err[right & ~is_p[None]]
    fe = err[filled & vis]
    return {
        "visible": int(vis.sum()),
        "rms_px": float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan"),
        "max_px": float(e.max()) if e.size else float("nan"),
        "rms_fiducials_px": float(np.sqrt(np.mean(ep ** 2))) if ep.size else float("nan"),
        "rms_helmet_px": float(np.sqrt(np.mean(er ** 2))) if er.size else float("nan"),
        "tracked_share": float(((right | (filled & vis)) & vis).sum() / max(vis.sum(), 1)),
        "observed_share": float(right.sum() / max(vis.sum(), 1)),
        "swaps": int(swaps.sum()),
        "wrong": int((observed & vis & (err > match_px)).sum()),
        "false_positions": int(false.sum()),
        "filled_rms_px": float(np.sqrt(np.mean(fe ** 2))) if fe.size else float("nan"),
    }
