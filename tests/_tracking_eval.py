"""Scoring tracks against a simulated session's truth (used by tests and benchmarks)."""

from __future__ import annotations

import numpy as np

from analysis.markers import FILLED, MISSING


def score_tracks(uv: np.ndarray, flags: np.ndarray, truth_uv: np.ndarray, truth_markers,
                 markers, *, match_px: float = 2.0) -> dict:
    """Compare tracks (n_frames, n_markers, 2) with the truth image positions.

    A position within `match_px` of its own marker's truth is right; one
    within `match_px` of another marker's truth is a swap; any other position
    reported where the truth is invisible or far is a false position
    (a distractor or a misplaced marker).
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
