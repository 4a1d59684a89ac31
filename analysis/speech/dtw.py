"""Dynamic time warping: vectorised cost matrix, dynamic programme (compiled with numba where
installed, else over anti-diagonals with numpy), warp maps."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.spatial.distance import cdist

from analysis.errors import WorkbenchError

__all__ = ["cost_matrix", "dtw", "warp_times"]

_UP, _LEFT, _DIAG = 0, 1, 2


def cost_matrix(a: np.ndarray, b: np.ndarray, *, metric: str = "euclidean") -> np.ndarray:
    """(n_a, n_b) local distances between the frames of `a` (n_a, d) and `b` (n_b, d)."""
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise WorkbenchError(f"feature shapes {a.shape} and {b.shape} do not match")
    return cdist(a, b, metric=metric).astype(np.float64)


def dtw(cost: np.ndarray, *, diagonal_weight: float = 2.0,
        band: int | None = None) -> tuple[np.ndarray, float]:
    """Minimum-cost monotone path from (0, 0) to (n-1, m-1) through `cost`.

    Steps (1, 0) and (0, 1) add the local cost once, (1, 1) adds it `diagonal_weight` times
    (2: the symmetric form, no preference for diagonals). The dynamic programme runs over
    anti-diagonals, each one a few numpy operations.

    Parameters
    ----------
    cost : (n, m) ndarray
        Local distances, e.g. from :func:`cost_matrix`.
    diagonal_weight : float
    band : int, optional
        Sakoe-Chiba band half-width in frames around the straight line from corner to corner
        (None: no band).

    Returns
    -------
    path : (k, 2) int ndarray
        Pairs (i, j), both non-decreasing, from (0, 0) to (n-1, m-1).
    total : float
        Accumulated cost divided by n + m.
    """
    n, m = cost.shape
    if n == 0 or m == 0:
        raise WorkbenchError("cannot align an empty sequence")
    c = np.asarray(cost, dtype=np.float64)
    if band is not None:
        i = np.arange(n)[:, None]
        j = np.arange(m)[None, :]
        line = i * (m - 1) / max(n - 1, 1)
        c = np.where(np.abs(j - line) <= band, c, np.inf)
    kernel = _compiled_dtw()
    if kernel is not None:
        path, total = kernel(np.ascontiguousarray(c), float(diagonal_weight))
        if not np.isfinite(total):
            raise WorkbenchError("no warp path inside the band")
        return path, float(total / (n + m))
    return _dtw_numpy(c, diagonal_weight)


@lru_cache(maxsize=1)
def _compiled_dtw():
    """The compiled dynamic programme (numba), or None where numba is not installed. Same
    steps and ties as :func:`_dtw_numpy` (a diagonal wins a tie, then a step along j)."""
    try:
        from numba import njit
    except ImportError:                                   # pragma: no cover
        return None

    @njit(cache=True, nogil=True)
    def kernel(c, w):                                     # pragma: no cover
        n, m = c.shape
        acc = np.full((n + 1, m + 1), np.inf)
        move = np.zeros((n + 1, m + 1), np.int8)
        acc[0, 0] = 0.0
        for i in range(1, n + 1):
            for j in range(1, m + 1):
                loc = c[i - 1, j - 1]
                up = acc[i - 1, j] + loc
                left = acc[i, j - 1] + loc
                diag = acc[i - 1, j - 1] + w * loc
                best = min(min(up, left), diag)
                acc[i, j] = best
                if diag == best:
                    move[i, j] = 2
                elif left == best:
                    move[i, j] = 1
                else:
                    move[i, j] = 0
        path = np.empty((n + m, 2), np.int64)
        k = 0
        i, j = n, m
        while i > 0 and j > 0:
            path[k, 0] = i - 1
            path[k, 1] = j - 1
            k += 1
            step = move[i, j]
            if step == 0:
                i -= 1
            elif step == 1:
                j -= 1
            else:
                i -= 1
                j -= 1
        return path[:k][::-1].copy(), acc[n, m]

    return kernel


def _dtw_numpy(c: np.ndarray, diagonal_weight: float) -> tuple[np.ndarray, float]:
    """:func:`dtw` with numpy only: the programme over anti-diagonals."""
    n, m = c.shape
    # skewed layout: row d = i + j (1-based i, j) of the accumulated cost, column i, so each
    # anti-diagonal and both of its predecessors are contiguous slices
    n_d = n + m + 1
    d_idx, i_idx = np.meshgrid(np.arange(n_d), np.arange(n + 1), indexing="ij")
    j_idx = d_idx - i_idx
    valid = (i_idx >= 1) & (j_idx >= 1) & (j_idx <= m)
    local = np.full((n_d, n + 1), np.inf)
    local[valid] = c[i_idx[valid] - 1, j_idx[valid] - 1]
    acc = np.full((n_d, n + 1), np.inf)
    acc[0, 0] = 0.0
    move = np.zeros((n_d, n + 1), np.int8)
    for d in range(2, n_d):
        lo, hi = max(1, d - m), min(n, d - 1)
        loc = local[d, lo:hi + 1]
        up = acc[d - 1, lo - 1:hi] + loc
        left = acc[d - 1, lo:hi + 1] + loc
        diag = acc[d - 2, lo - 1:hi] + diagonal_weight * loc
        best = np.minimum(np.minimum(up, left), diag)
        acc[d, lo:hi + 1] = best
        move[d, lo:hi + 1] = np.where(diag == best, _DIAG, np.where(left == best, _LEFT, _UP))
    total = acc[n + m, n]
    if not np.isfinite(total):
        raise WorkbenchError("no warp path inside the band")
    path = []
    i, j = n, m
    while i > 0 and j > 0:
        path.append((i - 1, j - 1))
        step = move[i + j, i]
        if step == _UP:
            i -= 1
        elif step == _LEFT:
            j -= 1
        else:
            i -= 1
            j -= 1
    path.reverse()
    return np.array(path, dtype=np.int64), float(total / (n + m))


def warp_times(path: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Map positions along the second sequence (fractional frame indices, (k,)) to the first
    through a warp `path` (p, 2): each frame j of the second is matched to the mean i of the
    path points at j, and positions between frames are interpolated linearly."""
    i, j = path[:, 0].astype(np.float64), path[:, 1]
    m = int(j.max()) + 1
    counts = np.bincount(j, minlength=m)
    mean_i = np.bincount(j, weights=i, minlength=m) / np.maximum(counts, 1)
    return np.interp(np.asarray(positions, dtype=np.float64), np.arange(m), mean_i)
