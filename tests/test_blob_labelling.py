"""The detector's own connected-components labelling against OpenCV's, on random masks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from analysis.capture.detect import _label_pixels, measure_blobs


def _masks(seed: int, shape: tuple[int, int], density: float, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [((rng.random(shape) < density) * 255).astype(np.uint8) for _ in range(n)]


CASES = [(seed, shape, density) for seed in range(3)
         for shape, density in (((60, 80), 0.2), ((37, 53), 0.5), ((24, 24), 0.65),
                                ((1, 90), 0.5), ((70, 1), 0.5))]


@pytest.mark.parametrize("seed,shape,density", CASES)
def test_blobs_are_opencv_8_connected_components(seed, shape, density):
    masks = _masks(seed, shape, density, 3)
    masks.append(np.zeros(shape, np.uint8))                 # an empty image inside a batch
    lab, xs, ys, img, n = _label_pixels(masks)
    total = 0
    for k, mask in enumerate(masks):
        count, ref = cv2.connectedComponents(mask, connectivity=8)
        sel = img == k
        assert sel.sum() == np.count_nonzero(mask)          # every foreground pixel, once
        assert np.all(mask[ys[sel], xs[sel]] > 0)
        # the same partition: one OpenCV label per blob and one blob per OpenCV label
        pairs = set(zip(lab[sel].tolist(), ref[ys[sel], xs[sel]].tolist()))
        assert len(pairs) == len(set(lab[sel].tolist())) == count - 1
        # numbered in raster order of their first pixel, image after image
        order = np.lexsort((xs[sel], ys[sel]))
        seen = lab[sel][order]
        _, first = np.unique(seen, return_index=True)
        assert np.array_equal(seen[np.sort(first)], total + np.arange(count - 1))
        total += count - 1
    assert n == total


@pytest.mark.parametrize("seed,shape,density", CASES)
def test_4_connected_components_lie_inside_one_blob(seed, shape, density):
    # 8-connectivity joins diagonal neighbours: each 4-connected component of OpenCV
    # is inside one blob, and a blob is one or more of them
    mask = _masks(seed, shape, density, 1)[0]
    lab, xs, ys, _, n = _label_pixels([mask])
    count4, ref4 = cv2.connectedComponents(mask, connectivity=4)
    pairs = set(zip(ref4[ys, xs].tolist(), lab.tolist()))
    assert len(pairs) == count4 - 1                       # no 4-component split across blobs
    assert n <= count4 - 1
    if density >= 0.5 and min(shape) > 1:
        assert n < count4 - 1                             # diagonal joins happen


@pytest.mark.parametrize("seed", range(3))
def test_blob_areas_and_centres_are_opencv_stats(seed):
    masks = _masks(seed, (50, 70), 0.3, 2)
    blobs = measure_blobs(masks, masks)
    got = 0
    for k, mask in enumerate(masks):
        count, ref, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        on = blobs.image[blobs.labels] == k
        match = np.zeros(count - 1, np.int64)       # OpenCV label - 1 -> blob
        match[ref[blobs.rows[on], blobs.cols[on]] - 1] = blobs.labels[on]
        np.testing.assert_array_equal(blobs.area[match], stats[1:, cv2.CC_STAT_AREA])
        np.testing.assert_allclose(blobs.centre[match], cents[1:], atol=1e-9)
        left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
        right = left + stats[1:, cv2.CC_STAT_WIDTH] - 1
        bottom = top + stats[1:, cv2.CC_STAT_HEIGHT] - 1
        h, w = mask.shape
        touching = (left == 0) | (top == 0) | (right == w - 1) | (bottom == h - 1)
        np.testing.assert_array_equal(blobs.border[match], touching)
        got += count - 1
    assert blobs.area.size == got


def test_morphology_on_runs_is_opencv_closing_then_measure_blobs():
    # detect_batch closes each frame's mask on its rows' runs of pixels (_closed_blobs):
    # the same blobs, pixels and measures as cv2.dilate, cv2.erode and measure_blobs,
    # at the image border too (a full image, an empty one inside a batch, radii 0..3)
    import cv2

    from analysis.capture.detect import _closed_blobs, clean

    rng = np.random.default_rng(11)
    for trial in range(300):
        h, w = (int(x) for x in rng.integers(1, 40, 2))
        masks = [((rng.random((h, w)) < rng.uniform(0.01, 0.8)) * 255).astype(np.uint8)
                 for _ in range(int(rng.integers(1, 4)))]
        masks += [np.zeros((h, w), np.uint8)] if trial % 5 == 0 else []
        masks += [np.full((h, w), 255, np.uint8)] if trial % 7 == 0 else []
        grays = [rng.integers(0, 256, (h, w)).astype(np.uint8) for _ in masks]
        dilate, erode = (int(x) for x in rng.integers(0, 4, 2))
        want = measure_blobs([clean(m, dilate=dilate, erode=erode)[1] for m in masks], grays)
        got = _closed_blobs([cv2.findNonZero(m) for m in masks], grays, (h, w),
                            dilate=dilate, erode=erode)
        for name in ("labels", "cols", "rows", "image", "area", "centre", "mean", "peak",
                     "eccentricity", "fill", "circularity", "border"):
            a, b = getattr(want, name), getattr(got, name)
            assert a.dtype == b.dtype and a.shape == b.shape, (trial, name)
            np.testing.assert_array_equal(b, a, err_msg=f"{name}, case {trial}")
