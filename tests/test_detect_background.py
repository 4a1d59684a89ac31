"""The box background at reduced resolution against the full-size box mean, and the fused
threshold against background removal followed by the fixed threshold."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from analysis.capture import detect as D
from _media_helpers import render_dots


def _scene(shape=(203, 257), seed=0):
    """Dots on shaded skin beside a dark background, with a bright bar and noise; odd sizes
    (partial blocks at the bottom and right edges)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    centres = np.column_stack([rng.uniform(15, w - 15, 25), rng.uniform(15, h - 15, 25)])
    img = render_dots(shape, centres, rng.uniform(2.5, 5.0, 25), noise=2.0, blur=0.7,
                      seed=seed).astype(np.float64)
    yy, xx = np.mgrid[0:h, 0:w]
    img += 60 * np.exp(-(((xx - w / 2) / (0.3 * w)) ** 2 + ((yy - h / 2) / (0.35 * h)) ** 2))
    img[:, : w // 5] *= 0.4                                      # a dark side
    img[70:75, :] += 50                                          # a bright bar
    return np.clip(img, 0, 255).astype(np.uint8), centres


@pytest.mark.parametrize("radius", [10, 12, 7])
def test_reduced_box_mean_is_the_box_mean_within_a_few_levels(radius):
    img, _ = _scene()
    k = 2 * radius + 1
    exact = cv2.blur(img, (k, k)).astype(int)
    got = D.box_mean(img, radius=radius).astype(int)
    assert got.shape == img.shape
    inner = (slice(radius, -radius), slice(radius, -radius))
    diff = np.abs(got - exact)[inner]
    # measured: median 0, 99th percentile 2-3 levels, the largest 5-7 (at the dark side's
    # edge, where the box mean changes by 5 levels a pixel)
    assert np.median(diff) == 0 and np.percentile(diff, 99) <= 4
    assert diff.max() <= 10


@pytest.mark.parametrize("radius", [3, 6])
def test_small_boxes_are_exact(radius):
    img, _ = _scene()
    k = 2 * radius + 1
    np.testing.assert_array_equal(D.box_mean(img, radius=radius), cv2.blur(img, (k, k)))


def test_offset_is_added_before_the_interpolation_saturated():
    img, _ = _scene()
    mean = D.box_mean(img, radius=10).astype(int).copy()
    shifted = D.box_mean(img, radius=10, offset=60).astype(int)
    assert shifted.shape == img.shape and shifted.max() <= 255
    low = mean + 60 <= 250           # away from saturation: exactly the mean plus 60
    np.testing.assert_array_equal(shifted[low], mean[low] + 60)


def test_fused_threshold_is_background_removal_then_the_threshold():
    img, _ = _scene(seed=3)
    fused = D.threshold_above_background(img, radius=10, level=60)
    flat = D.remove_background(img, mode="box", radius=10)
    two_steps, level = D.threshold(flat, mode="fixed", level=60)
    assert level == 60
    np.testing.assert_array_equal(fused, two_steps)


@pytest.mark.parametrize("seed", [5, 6])
def test_the_mask_and_dots_are_those_of_the_full_size_box(seed):
    img, _ = _scene(seed=seed)
    s = D.DetectionSettings(min_contrast=40)
    exact_mask = cv2.threshold(cv2.subtract(img, cv2.blur(img, (21, 21))), 60, 255,
                               cv2.THRESH_BINARY)[1]
    mask = D.threshold_above_background(img, radius=10, level=60)
    # the masks differ only in a few rim pixels
    assert np.count_nonzero(mask != exact_mask) <= 0.02 * np.count_nonzero(exact_mask)
    # the dots of the full-size box's mask, through the same pruning and centroids
    eroded = D.clean(exact_mask, dilate=s.dilate, erode=s.erode)[1]
    want = D._measure([dict(eroded=eroded, base=img, offset=(0, 0))], s)[0][0]
    got = D.detect_dots(img, s)
    # a blob under min_area px, kept by its area face-on (an eccentric one), is borderline:
    # the few rim levels the two backgrounds differ by decide it (seed 6: a 10 px dot in the
    # dark side and a 7 px piece of the bright bar in the full-size box's mask only)
    small = [dots.area < s.min_area for dots in (got, want)]
    assert small[0].sum() <= 2 and small[1].sum() <= 2
    got, want = got.subset(~small[0]), want.subset(~small[1])
    assert len(got) == len(want) >= 15
    d = np.linalg.norm(got.centroids[:, None] - want.centroids[None], axis=2).min(axis=1)
    # measured: 60-75 % identical, the others at most 0.02 px apart (the centroid
    # window's start, the mask's centre, moved by a rim pixel)
    assert d.max() < 0.03 and np.mean(d == 0) > 0.5


def test_the_preview_shows_the_detectors_mask():
    img, _ = _scene(seed=2)
    st = D.threshold_stages(img, D.DetectionSettings())
    again = D.threshold_above_background(img, radius=10, level=60)
    np.testing.assert_array_equal(st.binary, again)
    assert st.background_removed.shape == img.shape


def test_opencv_interpolates_up_in_the_fixed_point_the_points_kernel_uses():
    # points_above_background recomputes cv2.resize's INTER_LINEAR (uint8, f times up) at
    # a few pixels: its weights (_linear_weights) and its fixed-point rounding must be
    # OpenCV's to the bit, edges included
    rng = np.random.default_rng(4)
    for f in (2, 3, 4, 5):
        for rows, cols in ((3, 3), (57, 33), (139, 115)):
            low = rng.integers(0, 256, (rows, cols), dtype=np.uint8)
            want = cv2.resize(low, (cols * f, rows * f), interpolation=cv2.INTER_LINEAR)
            xofs, alpha = D._linear_weights(cols, f)
            yofs, beta = D._linear_weights(rows, f)
            along = low.astype(np.int64)[:, xofs] * alpha            # (rows, W, 2)
            s = along.sum(axis=2) >> 4
            got = (((s[yofs[:, 0]] * beta[:, :1]) >> 16) + ((s[yofs[:, 1]] * beta[:, 1:]) >> 16)
                   + 2) >> 2
            np.testing.assert_array_equal(got, want)


def _images():
    """Scenes of odd sizes (partial blocks), a frame of a multiple of 4, noise, a smooth
    image, dark dots inverted and a flat one."""
    rng = np.random.default_rng(8)
    yield _scene()[0]
    yield _scene((160, 200), seed=1)[0]
    yield _scene((97, 61), seed=2)[0]
    yield rng.integers(0, 256, (64, 90), dtype=np.uint8)
    yield cv2.GaussianBlur(rng.integers(0, 256, (121, 143), dtype=np.uint8), (0, 0), 3)
    yield cv2.bitwise_not(_scene((150, 181), seed=4)[0])
    yield np.full((40, 48), 120, np.uint8)


@pytest.mark.parametrize("radius", [10, 11, 7, 12, 3])
def test_the_points_above_the_background_are_the_fused_masks_pixels(radius):
    # the tracker's path (detect_batch) takes the foreground pixels without the full-size
    # threshold map: exactly cv2.findNonZero of the fused mask, every level
    for img in _images():
        for level in (0, 25, 60, 200):
            mask = D.threshold_above_background(img, radius=radius, level=level)
            want = cv2.findNonZero(mask)
            got = D.points_above_background(img, radius=radius, level=level)
            if want is None:
                assert got is None
                continue
            assert got.dtype == np.int32
            np.testing.assert_array_equal(got, want.reshape(-1, 2))


def test_the_points_of_a_region_of_interest_and_a_strip():
    # a view into a larger frame (rows not contiguous) and images too small to reduce
    img, _ = _scene((240, 320), seed=7)
    for crop in (img[13:213, 37:290], img[5:12, :], img[:, 100:106]):
        want = cv2.findNonZero(D.threshold_above_background(crop, radius=10, level=40))
        got = D.points_above_background(crop, radius=10, level=40)
        assert (got is None) == (want is None)
        if got is not None:
            np.testing.assert_array_equal(got, want.reshape(-1, 2))
