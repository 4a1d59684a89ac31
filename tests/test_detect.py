"""Marker detection: known sub-pixel dots in real encoded images, distractors, real data."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from analysis.capture.detect import DetectionSettings, detect_dots, threshold_stages, to_gray
from analysis.errors import WorkbenchError
from analysis.session.video import VideoReader
from _media_helpers import render_dots, write_video


def _grid(rng, shape=(240, 320), step=40):
    h, w = shape
    g = np.stack(np.meshgrid(np.arange(50, w - 40, step), np.arange(40, h - 60, step)), -1)
    g = g.reshape(-1, 2).astype(float)
    return g + rng.uniform(-0.5, 0.5, g.shape)


@pytest.mark.parametrize("radius", [3.0, 4.0, 6.0])
@pytest.mark.parametrize("noise,blur", [(0.0, 0.0), (4.0, 0.0), (4.0, 1.0)])
@pytest.mark.parametrize("level,rms,worst", [(0.0, 0.05, 0.1), (0.5, 0.07, 0.15)])
def test_subpixel_centroids_and_no_distractors(radius, noise, blur, level, rms, worst):
    # level 0 weighs every grey level above the background (best on a flat background);
    # the default 0.5 only the upper half (robust to edges and bars around the dot),
    # at the price of a little more noise
    rng = np.random.default_rng(int(radius * 10 + noise + blur))
    centres = _grid(rng)
    img = render_dots((240, 320), centres, radius, noise=noise, blur=blur, distractors=True)
    dots = detect_dots(img, DetectionSettings(centroid_level=level))
    assert len(dots) == len(centres)                      # no distractor kept, no dot lost
    dist, _ = cKDTree(dots.centroids).query(centres)
    assert np.sqrt(np.mean(dist ** 2)) < rms
    assert dist.max() < worst


def test_centroids_survive_lossy_video(tmp_path):
    rng = np.random.default_rng(7)
    truth = [_grid(rng) for _ in range(4)]
    frames = [render_dots((240, 320), c, 3.5, noise=3.0, blur=0.7, seed=k, distractors=True)
              for k, c in enumerate(truth)]
    reader = VideoReader(write_video(tmp_path / "dots.mp4", frames, codec="libx264"))
    errors = []
    for k, gray in reader.iter_gray():
        dots = detect_dots(gray, DetectionSettings(centroid_level=0.0))
        assert len(dots) == len(truth[k])
        dist, _ = cKDTree(dots.centroids).query(truth[k])
        errors.append(dist)
    assert np.sqrt(np.mean(np.concatenate(errors) ** 2)) < 0.1


def test_roi_restricts_and_keeps_full_image_coordinates():
    centres = np.array([[40.3, 50.7], [200.2, 120.6]])
    img = render_dots((240, 320), centres, 4.0)
    s = DetectionSettings(rois={"left": (150, 80, 100, 100)})
    everywhere = detect_dots(img, s)
    inside = detect_dots(img, s, view="left")
    assert len(everywhere) == 2 and len(inside) == 1
    assert np.allclose(inside.centroids[0], centres[1], atol=0.05)


def test_dark_dots_by_inversion_and_colour_input():
    centres = np.array([[30.25, 40.5], [90.75, 60.0]])
    bright = render_dots((120, 160), centres, 4.0)
    dark = 255 - bright
    rgb = np.repeat(dark[:, :, None], 3, axis=2)
    assert np.array_equal(to_gray(rgb), dark)
    dots = detect_dots(rgb, DetectionSettings(invert=True))
    dist, _ = cKDTree(dots.centroids).query(centres)
    assert len(dots) == 2 and dist.max() < 0.05


@pytest.mark.parametrize("mode", ["fixed", "otsu", "triangle", "local"])
def test_threshold_modes_find_the_dots(mode):
    centres = np.array([[30.4, 40.6], [90.1, 60.3], [130.7, 90.2]])
    img = render_dots((120, 160), centres, 4.0, noise=2.0)
    dots = detect_dots(img, DetectionSettings(threshold_mode=mode, threshold=20
                                              if mode == "local" else 40))
    dist, _ = cKDTree(dots.centroids).query(centres)
    assert len(dots) == 3 and dist.max() < 0.1


def test_threshold_stages_show_each_step():
    img = render_dots((120, 160), np.array([[40.0, 40.0], [100.0, 70.0]]), 4.0, distractors=True)
    st = threshold_stages(img, DetectionSettings(enhance="clahe", dilate=2, erode=2))
    names = list(st.images())
    assert names == ["gray", "enhanced", "background_removed", "binary", "dilated", "eroded",
                     "pruned"]
    assert all(a.shape == img.shape for a in st.images().values())
    # dilation grows the mask, erosion shrinks it, pruning removes the distractors
    assert st.dilated.sum() > st.binary.sum() and st.eroded.sum() < st.dilated.sum()
    assert st.pruned.sum() < st.eroded.sum()
    _, n = cv2.connectedComponents(st.pruned)[0], len(st.dots)
    assert n == 2 and cv2.connectedComponents(st.pruned)[0] == 3  # two dots + background


def test_bad_settings_are_refused():
    with pytest.raises(WorkbenchError, match="threshold_mode"):
        DetectionSettings(threshold_mode="magic")
    with pytest.raises(WorkbenchError, match="min_area"):
        DetectionSettings(min_area=50, max_area=10)
    with pytest.raises(WorkbenchError, match="unknown detection setting 'treshold'"):
        DetectionSettings.from_dict({"treshold": 3})
    s = DetectionSettings(threshold=55, rois={"left": (1, 2, 30, 40)})
    assert DetectionSettings.from_dict(s.to_dict()) == s


PARTICLES = dict(invert=True, threshold=6, min_contrast=3, min_area=2, max_area=200,
                 max_eccentricity=0.97, min_fill=0.2, centroid_radius=3.5, dilate=0, erode=0,
                 background_radius=6, centroid_smooth=1.0, centroid_background=4,
                 centroid_iterations=5, centroid_level=0.0, centroid_harmonics=0)
# trackpy's estimator (the reference): a plain centroid of the band-passed image


def test_trackpy_reference_positions(shared_data):
    folder = shared_data / "particles"
    img = cv2.imread(str(folder / "T76S3F00001.png"), cv2.IMREAD_UNCHANGED)
    reference = np.load(folder / "reproducibility_v0.4.npz")["arr_3"][:, ::-1]  # (y, x) -> (u, v)
    assert reference.shape == (344, 2)
    dots = detect_dots(img, DetectionSettings(**PARTICLES))
    dist, _ = cKDTree(dots.centroids).query(reference)
    found = np.mean(dist < 1.0)
    assert found >= 0.98          # measured 0.991
    assert np.median(dist[dist < 1.0]) <= 0.08   # measured 0.061 px


def test_opencv_blob_sample_keeps_only_round_blobs(shared_data):
    rgb = cv2.imread(str(shared_data / "blobs" / "detect_blob.png"))[:, :, ::-1]
    s = DetectionSettings(background="none", threshold=50, min_area=100, max_area=1e5,
                          max_eccentricity=0.5, min_fill=0.9, min_circularity=0.95,
                          min_contrast=0, dilate=0, erode=0, centroid_level=0.0)
    dots = detect_dots(rgb, s)
    # the five discs of the sample; squares, rectangles, ellipses, rings, the frame,
    # the cluster of overlapping discs and the dumbbell are pruned
    expected = np.array([[64.3, 68.2], [181.3, 60.6], [132.2, 156.9], [62.4, 238.1],
                         [216.7, 569.6]])
    assert len(dots) == 5
    dist, _ = cKDTree(dots.centroids).query(expected)
    assert dist.max() < 0.2
    # uniform discs: the intensity-weighted centre is the shape's centre
    mask = (to_gray(rgb) > 50).astype(np.uint8)
    n, labels, _, cents = cv2.connectedComponentsWithStats(mask)
    uniform = dots.centroids[np.hypot(*(dots.centroids - [216.7, 569.6]).T) > 1]
    d2, _ = cKDTree(cents[1:]).query(uniform)
    assert d2.max() < 0.1  # measured 0.07: the binary centre ignores the anti-aliased rim


def test_blob_labelling_matches_opencv_8_connectivity():
    from analysis.capture.detect import _label_pixels

    rng = np.random.default_rng(0)
    masks = [((rng.random((60, 80)) > 0.8) * 255).astype(np.uint8) for _ in range(5)]
    lab, xs, ys, img, n = _label_pixels(masks)
    total = 0
    for k, mask in enumerate(masks):
        count, ref = cv2.connectedComponents(mask, connectivity=8)
        sel = img == k
        pairs = set(zip(lab[sel].tolist(), ref[ys[sel], xs[sel]].tolist()))
        assert len(pairs) == len(set(lab[sel].tolist())) == count - 1   # the same partition
        total += count - 1
    assert n == total


@pytest.mark.parametrize("settings", [
    DetectionSettings(),
    DetectionSettings(background="none", threshold=120, dilate=0),
    DetectionSettings(background="tophat", threshold_mode="otsu", erode=0),
    DetectionSettings(threshold_mode="local", threshold=40, dilate=0, erode=0),
    DetectionSettings(dilate=2, erode=3, min_area=5),
])
def test_batch_detection_is_the_one_frame_detection(settings):
    # detect_batch writes each frame's steps into reused buffers: frames of a batch,
    # and a second batch of another size and region, give what detect_dots gives
    from analysis.capture.detect import detect_batch

    rng = np.random.default_rng(3)
    frames = [render_dots((240, 320), _grid(rng), 4.0, noise=3.0, distractors=True)
              for _ in range(5)]
    for batch, s in ((frames, settings),
                     (frames[:2], settings.updated(rois={"v": (30, 20, 200, 150)}))):
        got = detect_batch(batch, s, view="v")
        assert len(got) == len(batch)
        for image, dots in zip(batch, got):
            one = detect_dots(image, s, view="v")
            assert len(dots) > 0
            np.testing.assert_array_equal(dots.centroids, one.centroids)
            np.testing.assert_array_equal(dots.area, one.area)
