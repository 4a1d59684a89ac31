"""The centroid refinement is one compiled call per image; dots given in any image order
(``image_index`` unsorted) get the refinement they get in image order, to the last bit."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture import detect as D
from test_detect_exact import _frames, _reference_refine


@pytest.mark.parametrize("iterations", [1, 3])
def test_dots_in_any_image_order_are_refined_as_in_image_order(iterations):
    frames = _frames(n=3)
    blobs = D.measure_blobs([(f > 120).astype(np.uint8) * 255 for f in frames], frames)
    keep = (blobs.area >= 3) & ~blobs.border
    centres, image = blobs.centre[keep], blobs.image[keep]
    radius = D.centroid_radii(blobs.area[keep])
    shuffle = np.random.default_rng(3).permutation(centres.shape[0])
    assert np.any(np.diff(image[shuffle]) < 0)
    got = D.refine_centroids(frames, centres[shuffle], radius[shuffle], iterations=iterations,
                             level=0.5, image_index=image[shuffle], harmonics=1)
    want = _reference_refine(frames, centres, radius, iterations=iterations, level=0.5,
                             image_index=image, harmonics=1)
    np.testing.assert_array_equal(got[0], want[0][shuffle])
    np.testing.assert_array_equal(got[1], want[1][shuffle])


def test_a_stack_with_images_without_dots():
    frames = _frames(n=3)
    blobs = D.measure_blobs([(frames[1] > 120).astype(np.uint8) * 255], [frames[1]])
    keep = blobs.area >= 3
    radius = D.centroid_radii(blobs.area[keep])
    which = np.ones(int(keep.sum()), np.int64)        # every dot in the middle image
    got = D.refine_centroids(np.stack(frames), blobs.centre[keep], radius, iterations=2,
                             level=0.5, image_index=which, harmonics=1)
    want = _reference_refine(frames, blobs.centre[keep], radius, iterations=2, level=0.5,
                             image_index=which, harmonics=1)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.float64])
def test_blob_levels_are_numpys_fancy_indexing(dtype):
    from analysis.capture._detect_kernels import levels_at

    rng = np.random.default_rng(5)
    full = (rng.random((40, 50)) * 255).astype(dtype)
    image = full[3:37, 5:44]                          # a view: rows not contiguous
    ys, xs = rng.integers(0, 34, 500), rng.integers(0, 39, 500)
    got = np.empty(500)
    levels_at(image, ys, xs, got)
    np.testing.assert_array_equal(got, image[ys, xs].astype(np.float64))


def test_points_above_background_as_the_sizes_change_in_one_thread():
    import cv2

    rng = np.random.default_rng(11)
    # heights of every remainder mod 4, widths past a block's edge, sizes repeated and
    # changed back (the blocks' maxima buffer is kept while the sizes stay)
    for h, w in [(553, 457), (556, 457), (554, 459), (555, 460), (553, 457), (40, 37)]:
        img = cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (0, 0), 2)
        img[rng.integers(0, h, 40), rng.integers(0, w, 40)] = 255
        img[h - 1, :] = 250                                 # the last, partial block row
        got = D.points_above_background(img, radius=10, level=30)
        want = cv2.findNonZero(D.threshold_above_background(img, radius=10, level=30))
        np.testing.assert_array_equal(got, want.reshape(-1, 2))


def test_closing_on_runs_of_tall_sparse_and_full_masks_is_opencvs():
    # rows without runs are skipped, and the result's room is made once an image
    import cv2

    rng = np.random.default_rng(2)
    h, w = 1500, 70
    sparse = np.zeros((h, w), np.uint8)
    sparse[rng.integers(0, h, 60), rng.integers(0, w, 60)] = 255
    sparse[700:705, 10:20] = 255
    masks = [sparse, np.full((h, w), 255, np.uint8),
             ((rng.random((h, w)) < 0.5) * 255).astype(np.uint8)]
    grays = [rng.integers(0, 256, (h, w)).astype(np.uint8) for _ in masks]
    for dilate, erode in ((1, 1), (2, 1), (0, 2), (3, 3)):
        want = D.measure_blobs([D.clean(m, dilate=dilate, erode=erode)[1] for m in masks], grays)
        got = D._closed_blobs([cv2.findNonZero(m) for m in masks], grays, (h, w),
                              dilate=dilate, erode=erode)
        for name in ("labels", "cols", "rows", "image", "area", "centre", "peak"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
