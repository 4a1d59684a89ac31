"""The linker's compiled distances (``_link_kernels.match_distances``) are the array
version's to the bit."""

import numpy as np

from analysis.capture._link_kernels import match_distances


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
