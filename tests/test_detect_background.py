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
