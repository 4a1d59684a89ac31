"""Compiled kernel (numba) of the 2D linker of :mod:`analysis.capture.tracking`; imported only
by it.

:func:`match_distances` gives, in one call a frame, the two distance matrices the linker
matches on, with the arithmetic of the array version (the same products, sums and square
roots in the same order), so that its results are the array version's to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTIONS = dict(cache=True, boundscheck=False, nogil=True)


@njit(**_OPTIONS)
def match_distances(last, pred, followed, points):   # pragma: no cover (compiled)
    """``(error, dist)``, both ``(len(pred), len(points))`` float64: each point's distance to
    each marker's prediction, and the distance the marker matches on: to the segment from its
    last position to its prediction where `followed` (it was matched in the frame before),
    else to the prediction."""
    m, n = pred.shape[0], points.shape[0]
    error = np.empty((m, n))
    dist = np.empty((m, n))
    for i in range(m):
        ax, ay = last[i, 0], last[i, 1]
        bx, by = pred[i, 0] - ax, pred[i, 1] - ay
        ab2 = max(bx * bx + by * by, 1e-300)
        for k in range(n):
            ex, ey = pred[i, 0] - points[k, 0], pred[i, 1] - points[k, 1]
            e = np.sqrt(ex * ex + ey * ey)
            error[i, k] = e
            if followed[i]:
                px, py = points[k, 0] - ax, points[k, 1] - ay
                t = min(max((px * bx + py * by) / ab2, 0.0), 1.0)
                dx, dy = px - t * bx, py - t * by
                dist[i, k] = np.sqrt(dx * dx + dy * dy)
            else:
                dist[i, k] = e
    return error, dist
