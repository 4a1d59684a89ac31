"""A painted dot seen nearly edge-on (a mouth corner 75-80 degrees off its normal from a
camera) is a sliver a couple of pixels wide, of fewer pixels than ``min_area``: it is kept
by its area face-on (its area over its moment ellipse's axis ratio), while a round glint or
speck as small is not."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture.detect import DetectionSettings, detect_dots, too_small
from analysis.simulate import render


def _image() -> np.ndarray:
    return np.full((64, 64), 45.0, np.float32)


@pytest.mark.parametrize("ratio", [0.2, 0.25, 0.3])
def test_a_dot_seen_72_to_78_degrees_off_its_normal_is_detected(ratio):
    # a 6.4 px dot (the simulated scenes' dots are 5-12 px wide) whose normal is
    # arccos(ratio) off the ray: a sliver of 8-11 px above the threshold after the blur
    image = _image()
    render.draw_dots(image, render.DotSet(centres=np.array([[32.3, 31.6]]),
                                          radius=np.array([3.2]), ratio=np.array([ratio]),
                                          minor_dir=np.array([[1.0, 0.0]]),
                                          value=np.array([236.0])))
    found = detect_dots(render.finish(image, blur_px=0.7, noise=None),
                        DetectionSettings()).centroids
    assert found.shape == (1, 2)
    assert np.linalg.norm(found[0] - [32.3, 31.6]) < 0.1


def test_a_round_glint_as_small_is_not():
    image = _image()
    render.draw_blobs(image, np.array([[32.3, 31.6]]), np.array([1.0]), np.array([0.9]),
                      np.zeros(1), np.array([140.0]))
    assert detect_dots(render.finish(image, blur_px=0.7, noise=None),
                       DetectionSettings()).centroids.shape == (0, 2)


def test_the_least_area_is_the_area_face_on():
    # axis ratio sqrt(1 - e^2): 1 for a disc, 0.31 at the largest eccentricity kept (0.95)
    area = np.array([11.0, 12.0, 5.0, 5.0, 3.0])
    ecc = np.array([0.0, 0.0, 0.5, 0.94, 0.95])
    assert too_small(area, ecc, 12.0).tolist() == [True, False, True, False, True]
