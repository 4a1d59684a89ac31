"""Sub-pixel centroids of painted dots over an uneven background, against the painted centres."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from analysis.capture.detect import DetectionSettings, detect_dots
from analysis.simulate.render import DotSet, draw_dots


def _painted(background: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    img = background.astype(np.float32).copy()
    n = len(centres)
    draw_dots(img, DotSet(centres=centres, radius=np.full(n, radius), ratio=np.ones(n),
                          minor_dir=np.tile([1.0, 0.0], (n, 1)), value=np.full(n, 236.0)))
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def _errors(img: np.ndarray, centres: np.ndarray, **options) -> np.ndarray:
    """Found minus painted centre of every painted dot, (n, 2)."""
    dots = detect_dots(img, DetectionSettings(min_area=5, **options))
    d = np.linalg.norm(centres[:, None] - dots.centroids[None], axis=2)
    assert d.min(axis=1).max() < 1.0, "a painted dot was not found"
    return dots.centroids[d.argmin(axis=1)] - centres


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


@pytest.fixture(scope="module")
def grid() -> np.ndarray:
    rng = np.random.default_rng(7)
    gx, gy = np.meshgrid(np.arange(30, 290, 40), np.arange(30, 210, 40))
    return np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.5, 0.5, (gx.size, 2))


def test_a_shading_gradient_pulls_the_centre_less(grid):
    # shaded skin: 2.5 and 1.5 grey levels per pixel across every dot (ramps within 40 px cells)
    yy, xx = np.mgrid[0:240, 0:320]
    background = 90 + 2.5 * (xx % 40 - 20) + 1.5 * (yy % 40 - 20)
    img = _painted(background, grid, 4.0)
    plain = _errors(img, grid, centroid_harmonics=0)
    own = _errors(img, grid, centroid_harmonics=1)
    # measured: bias (0.062, 0.043) px and 0.086 px RMS with one background level for the
    # dot; (-0.044, -0.021) and 0.064 with each pixel's own (the ring's gradient, taken
    # farther out, over-corrects the rim a little)
    assert np.all(plain.mean(axis=0) > 0.03)
    assert np.linalg.norm(own.mean(axis=0)) < 0.75 * np.linalg.norm(plain.mean(axis=0))
    assert _rms(own) < 0.85 * _rms(plain)


def test_a_dark_bar_ending_under_the_dot_does_not_pull_the_centre(grid):
    # a helmet bar that ends (or bends) at the dot: dark on one side of the ring only
    background = np.full((240, 320), 150.0, np.float32)
    for u, v in grid:
        cv2.line(background, (int(round(u)), int(round(v))), (int(round(u)) + 14, int(round(v))),
                 62.0, 5)
    img = _painted(background, grid, 4.0)
    plain = _errors(img, grid, centroid_harmonics=0)
    own = _errors(img, grid, centroid_harmonics=1)
    # measured: 0.21 px (towards the bar's far side) with one background level, 0.05 px
    assert plain[:, 0].mean() < -0.15
    assert _rms(own) < 0.1


def test_a_dot_on_a_flat_background_is_found_where_it_was_painted(grid):
    img = _painted(np.full((240, 320), 90.0), grid, 3.0)
    # measured 0.047 px: the level cut of the weights (centroid_level 0.5) locks a little
    # to the pixel grid; as with one background level
    assert _rms(_errors(img, grid, centroid_harmonics=1)) < 0.06
    own = _errors(img, grid, centroid_harmonics=1)
    assert np.allclose(own, _errors(img, grid, centroid_harmonics=0), atol=1e-3)
