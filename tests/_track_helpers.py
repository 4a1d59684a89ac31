"""Random tracks for the tests of the one-view checks and the track file; detections with
looks for the stereo check's."""

from __future__ import annotations

import numpy as np

from analysis.markers import FILLED, MISSING, UNCERTAIN


def random_tracks(seed: int, n: int = 3000, m: int = 12
                  ) -> tuple[np.ndarray, np.ndarray, np.random.Generator]:
    """`m` markers' random walks over `n` frames (float64), 5 % missing, 3 % filled,
    5 % uncertain, 1 % jumps of about 20 px; with the generator, for more."""
    rng = np.random.default_rng(seed)
    uv = 100 + np.cumsum(rng.normal(0, 0.7, (n, m, 2)), axis=0)
    flags = np.zeros((n, m), np.uint8)
    gone = rng.random((n, m)) < 0.05
    uv[gone] = np.nan
    flags[gone] = MISSING
    flags[(rng.random((n, m)) < 0.03) & ~gone] = FILLED
    flags[(rng.random((n, m)) < 0.05) & ~gone] |= UNCERTAIN
    jumps = (rng.random((n, m)) < 0.01) & ~gone
    uv[jumps] += rng.normal(0, 20, (int(jumps.sum()), 2))
    return uv, flags, rng


def looking_dets(uv: dict, areas) -> dict:
    """Per view, every finite position of ``uv[view]`` (n, m, 2) as a detected dot
    (:class:`~analysis.capture.tracking.FrameDots`), its area ``areas(view, frame)[column]``,
    contrast 200 and peak 255; NaN positions are not detected."""
    from analysis.capture.detect import LOOK_DTYPE
    from analysis.capture.tracking import FrameDots
    dets = {}
    for v, u in uv.items():
        dots = FrameDots()
        for f in range(len(u)):
            looks = np.zeros(u.shape[1], LOOK_DTYPE)
            looks["area"] = areas(v, f)
            looks["contrast"], looks["peak"] = 200, 255
            seen = np.isfinite(u[f][:, 0])
            dots.append((u[f][seen], looks[seen]))
        dets[v] = dots
    return dets
