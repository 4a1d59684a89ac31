"""Triangulation's residuals a block of points at a time: the same values, the memory of a
block."""

import tracemalloc

import numpy as np

from analysis.capture import triangulation as tri

P = np.array([[[1000., 0, 0, 0], [0, 1000, 0, 0], [0, 0, 1, 1000]],
              [[0, 0, -1000., 0], [0, 1000, 0, 0], [1, 0, 0, 1000]]])


def _points(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = tri.project(rng.normal(0, 50, (n, 3)), P) + rng.normal(0, 0.5, (2, n, 2))
    obs[rng.random((2, n)) < 0.2] = np.nan
    return obs


def test_residuals_in_blocks_are_those_of_every_point_at_once():
    obs = _points(2 * tri._BLOCK + 5)
    got = tri.triangulate_with_residuals(obs, P)
    # the residuals of every point at once (as before the blocks)
    valid = np.all(np.isfinite(obs), axis=-1)
    n_views = valid.sum(axis=0)
    px = tri.reprojection_error(got.points, obs, P)
    mm = tri.ray_distance(got.points, obs, P)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms_px = np.sqrt(np.nansum(np.where(valid, px**2, np.nan), axis=0) / n_views)
        rms_mm = np.sqrt(np.nansum(np.where(valid, mm**2, np.nan), axis=0) / n_views)
    rms_px[n_views < 2] = np.nan
    rms_mm[n_views < 2] = np.nan
    assert got.residual_px.tobytes() == rms_px.tobytes()
    assert got.residual_mm.tobytes() == rms_mm.tobytes()
    assert np.array_equal(got.points, tri.triangulate(obs, P), equal_nan=True)
    assert np.isfinite(got.residual_mm).sum() == (n_views == 2).sum() > 0


def test_residuals_hold_the_temporaries_of_a_block_not_of_every_point():
    n = 24 * tri._BLOCK
    obs = _points(n)
    tracemalloc.start()
    try:
        start = tracemalloc.get_traced_memory()[0]
        got = tri.triangulate_with_residuals(obs, P)
        peak = tracemalloc.get_traced_memory()[1] - start
    finally:
        tracemalloc.stop()
    out = sum(a.nbytes for a in (got.points, got.residual_px, got.residual_mm, got.n_views))
    # the results, 48 bytes a point, and what is counted a point (the views that saw
    # it), beside a block's temporaries; every point's at once were 300 bytes a point
    # more (the rays' directions, the points from each camera, their cross products)
    assert peak < 2 * out, (peak / n, out / n)
