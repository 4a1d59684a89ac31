"""The linker's compiled distances (``_link_kernels.match_distances``) are the array
version's to the bit, and its compiled assignment (``_link_kernels.linear_sum_assignment``)
is scipy's, ties included."""

import numpy as np
import scipy.optimize

from analysis.capture._link_kernels import linear_sum_assignment, match_distances


def _array_version(last, pred, followed, points):
    error = np.sqrt(np.add.reduce((pred[:, None, :] - points[None, :, :]) ** 2, axis=2))
    ab = pred - last
    ap = points[None, :, :] - last[:, None, :]
    along = np.add.reduce(ap * ab[:, None, :], axis=2) / \
        np.maximum(np.add.reduce(ab * ab, axis=1), 1e-300)[:, None]
    d = ap - np.clip(along, 0.0, 1.0)[:, :, None] * ab[:, None, :]
    segment = np.sqrt(np.add.reduce(d * d, axis=2))
    return error, np.where(followed[:, None], segment, error)


def test_the_compiled_distances_are_the_array_versions_to_the_bit():
    rng = np.random.default_rng(3)
    for m, n in [(1, 1), (4, 9), (20, 37), (3, 0)]:
        last = rng.uniform(0, 640, (m, 2))
        pred = last + rng.normal(0, 6, (m, 2))
        pred[0] = last[0]                       # a still marker: a segment of no length
        followed = rng.random(m) < 0.6
        points = np.concatenate([rng.uniform(0, 640, (n, 2)), last[:0]])
        error, dist = match_distances(last, pred, followed, points)
        ref_error, ref_dist = _array_version(last, pred, followed, points)
        assert error.tobytes() == ref_error.tobytes()
        assert dist.tobytes() == ref_dist.tobytes()


def test_a_followed_marker_matches_on_its_path_a_returning_one_on_its_prediction():
    last = np.array([[100.0, 100.0], [100.0, 100.0]])
    pred = np.array([[100.0, 110.0], [100.0, 110.0]])
    points = np.array([[100.0, 104.0], [103.0, 120.0]])
    error, dist = match_distances(last, pred, np.array([True, False]), points)
    assert np.allclose(error, [[6.0, np.hypot(3, 10)], [6.0, np.hypot(3, 10)]])
    assert np.allclose(dist, [[0.0, np.hypot(3, 10)], [6.0, np.hypot(3, 10)]])


def _tied_costs(rng: np.random.Generator, t: int) -> np.ndarray:
    """A cost matrix of the linker's shapes (up to 25 rows, at least as many columns), with
    ties: small integers, forbidden pairs (1e9), a dummy block, all equal."""
    nr = int(rng.integers(1, 26))
    nc = nr + int(rng.integers(0, 36))
    kind = t % 4
    if kind == 0:
        return rng.integers(0, 4, (nr, nc)).astype(float)
    if kind == 1:
        c = rng.integers(0, 3, (nr, nc)).astype(float)
        c[rng.random((nr, nc)) < 0.5] = 1e9
        return c
    if kind == 2:
        nd = nc - nr
        dist = rng.uniform(0, 20, (nr, nd))
        dist = np.where(rng.random((nr, nd)) < 0.3, np.round(dist), dist)
        c = np.full((nr, nc), 1e9)
        c[:, :nd] = np.where(dist <= 8.0, dist, 1e9)
        np.fill_diagonal(c[:, nd:], 21.0)
        return c
    return np.full((nr, nc), 7.0)


def test_the_compiled_assignment_is_scipys_ties_included():
    rng = np.random.default_rng(11)
    for t in range(3000):
        cost = _tied_costs(rng, t)
        rows, cols = scipy.optimize.linear_sum_assignment(cost)
        got_rows, got_cols = linear_sum_assignment(cost)
        assert np.array_equal(got_rows, rows) and np.array_equal(got_cols, cols), (t, cost)


def test_the_compiled_assignment_takes_the_least_cost():
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0]])
    rows, cols = linear_sum_assignment(cost)
    assert rows.tolist() == [0, 1] and cols.tolist() == [1, 0]
    assert linear_sum_assignment(np.zeros((0, 3)))[1].size == 0
