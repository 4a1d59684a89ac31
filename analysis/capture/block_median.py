"""The median of values read a block at a time, exactly as :func:`numpy.median` of them
all, holding a block and at most :data:`HELD` values.

The k-th value is found by its bits (a radix selection): a float's bits, taken as an
unsigned integer with the sign bit flipped (and every bit of a negative number), order as
the floats do; each pass over the blocks counts the candidates' next 16 bits, keeps the
16-bit digit where the k-th falls, until no more than :data:`HELD` candidates are left,
which are then gathered and partitioned. Four passes at most, two or three for values of
one scale.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

HELD = 1 << 16
"""Most candidates gathered in memory at once."""

_SIGN = np.uint64(1 << 63)


def _keys(v: np.ndarray) -> np.ndarray:
    u = np.ascontiguousarray(v, np.float64).view(np.uint64)
    return np.where(u & _SIGN, ~u, u | _SIGN)


def _kth(blocks: Callable[[], Iterable[np.ndarray]], k: int, count: int) -> float:
    """The `k`-th smallest (from 0) of the `count` values of `blocks()` (no NaN)."""
    prefix, shift, below = np.uint64(0), 64, 0

    def matching(keys: np.ndarray) -> np.ndarray:
        if shift == 64:
            return np.ones(keys.shape, bool)
        return (keys >> np.uint64(shift)) == (prefix >> np.uint64(shift))

    while count > HELD and shift > 0:
        shift -= 16
        hist = np.zeros(1 << 16, np.int64)
        for v in blocks():
            keys = _keys(v.ravel())
            if shift + 16 < 64:
                keys = keys[(keys >> np.uint64(shift + 16)) == (prefix >> np.uint64(shift + 16))]
            hist += np.bincount(((keys >> np.uint64(shift)) & np.uint64(0xFFFF)).astype(np.intp),
                                minlength=1 << 16)
        cum = np.cumsum(hist)
        d = int(np.searchsorted(cum, k - below, side="right"))
        below += int(cum[d - 1]) if d else 0
        count = int(hist[d])
        prefix = prefix | (np.uint64(d) << np.uint64(shift))
    got = []
    for v in blocks():
        v = np.asarray(v, np.float64).ravel()
        got.append(v[matching(_keys(v))])
        if shift == 0 and got[-1].size:
            return float(got[-1][0])                # every candidate is the same value
    vals = np.concatenate(got) if got else np.zeros(0)
    return float(np.partition(vals, k - below)[k - below])


def median_of_blocks(blocks: Callable[[], Iterable[np.ndarray]]) -> float:
    """``np.median`` of the values of every array `blocks()` yields (it is called once a
    pass); NaN when there are none, or when one of them is NaN (as ``np.median``).

    Examples
    --------
    >>> x = np.array([3.0, -1.0, 2.5, 7.0, 0.0, 2.5])
    >>> median_of_blocks(lambda: (x[:2], x[2:5], x[5:])) == np.median(x)
    True
    """
    count = 0
    for v in blocks():
        v = np.asarray(v)
        if np.isnan(v).any():
            return float("nan")
        count += v.size
    if count == 0:
        return float("nan")
    if count % 2:
        return _kth(blocks, count // 2, count)
    pair = np.array([_kth(blocks, count // 2 - 1, count), _kth(blocks, count // 2, count)])
    return float(np.mean(pair))
