"""The median of values read a block at a time (analysis.capture.block_median): exactly
np.median of them all."""

from __future__ import annotations

import numpy as np
import pytest

import analysis.capture.block_median as bm


def _values(kind: int, n: int, rng) -> np.ndarray:
    if kind == 0:
        return rng.normal(0, 1, n)
    if kind == 1:
        return np.round(rng.normal(5, 2, n), 1)                 # many ties
    if kind == 2:
        return np.r_[np.zeros(n // 2), -np.ones(n - n // 2)] * rng.integers(0, 2, n)
    return np.r_[rng.normal(-100, 1e-3, max(n - 3, 0)), [np.inf, -np.inf, 1e300]][:n]


@pytest.mark.parametrize("kind", range(4))
@pytest.mark.parametrize("held", [16, 1 << 16])
def test_median_of_blocks_is_numpys(monkeypatch, kind, held):
    monkeypatch.setattr(bm, "HELD", held)          # 16: every bit level's pass is taken
    rng = np.random.default_rng(kind)
    for n in (1, 2, 7, 1000, 30001):
        x = _values(kind, n, rng)
        size = int(rng.integers(1, 5000))
        got = bm.median_of_blocks(lambda: (x[a:a + size] for a in range(0, n, size)))
        want = np.median(x)
        assert got == want or np.isnan(got) and np.isnan(want)   # inf and -inf: NaN


def test_median_of_no_values_or_a_nan_is_nan():
    assert np.isnan(bm.median_of_blocks(lambda: (np.zeros(0),)))
    assert np.isnan(bm.median_of_blocks(lambda: (np.ones(3), np.array([np.nan]))))
