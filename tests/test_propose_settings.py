"""Detection settings proposed from labelled dots; why a detection found nothing."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from analysis.capture.detect import DetectionSettings, detect_dots
from analysis.capture.propose_settings import propose_detection_settings, why_no_dots
from analysis.errors import WorkbenchError

PARTICLES = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "particles"


def _frame(centres, *, rng, contrast=14.0, base=110.0, sigma=1.6, dark=False, shape=(240, 320)):
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    img = base + 10 * xx / w                           # a gentle gradient
    sign = -1.0 if dark else 1.0
    for u, v in centres:
        img = img + sign * contrast * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma ** 2))
    img = img + rng.normal(0, 1.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _centres(rng, n=20):
    g = np.stack(np.meshgrid(np.linspace(40, 280, 5), np.linspace(40, 200, 4)), -1).reshape(-1, 2)
    return g[:n] + rng.uniform(-5, 5, (n, 2))


def _found(got, truth, tol=1.0):
    d = np.linalg.norm(truth[:, None] - got[None], axis=2)
    return int((d.min(axis=1) <= tol).sum()) if got.size else 0


@pytest.mark.parametrize("dark", [False, True])
def test_low_contrast_dots_found_with_proposed_settings(dark):
    rng = np.random.default_rng(1)
    truth = _centres(rng)
    img = _frame(truth, rng=rng, dark=dark)
    assert len(detect_dots(img)) == 0                  # the defaults find nothing here
    labels = {"left": {f"M{i}": tuple(p + rng.uniform(-0.7, 0.7, 2)) for i, p in enumerate(truth)}}
    settings, report = propose_detection_settings({"left": img}, labels)
    assert settings.invert is dark
    assert report.found["left"] == 20 and report.extra["left"] <= 1
    # another frame of the same recording: the dots moved, the settings still hold
    moved = truth + rng.uniform(-4, 4, truth.shape)
    got = detect_dots(_frame(moved, rng=rng, dark=dark), settings).centroids
    assert _found(got, moved) == 20 and got.shape[0] <= 21
    assert "20 of 20 labelled dots found" in report.lines()[0]


def test_why_no_dots_names_the_threshold_and_the_span():
    rng = np.random.default_rng(2)
    img = _frame(_centres(rng), rng=rng)
    why = why_no_dots(img)
    assert why.startswith("no region above the threshold 60; the image spans")
    lo, hi = int(img.min()), int(img.max())
    assert f"spans {lo}-{hi}" in why
    # a threshold low enough, but dots smaller than the least area
    small = why_no_dots(img, DetectionSettings(threshold=5, min_area=200, max_area=400))
    assert "none kept" in small and "smaller than 200 px" in small
    assert why_no_dots(img, DetectionSettings(threshold=5, min_contrast=5)).endswith("dots found")


def test_no_labels_is_a_clear_error():
    with pytest.raises(WorkbenchError, match="place the markers"):
        propose_detection_settings({"left": np.zeros((10, 10), np.uint8)}, {"left": {}})


def _particle_labels(gray):
    """An independent localiser (local maxima of a band-passed image, the 344 of largest
    mass, as trackpy's reference finds 344), standing in for a person's labels."""
    from scipy import ndimage as ndi
    from skimage.feature import peak_local_max

    inv = 255 - gray.astype(float)
    bp = ndi.gaussian_filter(inv, 1.0) - ndi.uniform_filter(inv, 9)
    pk = peak_local_max(bp, min_distance=4, exclude_border=6)
    yy, xx = np.mgrid[-4:5, -4:5]
    disc = (yy ** 2 + xx ** 2) <= 16
    mass = np.array([(bp[y - 4:y + 5, x - 4:x + 5].clip(0) * disc).sum() for y, x in pk])
    return pk[np.argsort(-mass)[:344], ::-1].astype(float)


def test_real_low_contrast_particles():
    path = PARTICLES / "T76S3F00001.png"
    if not path.is_file():
        pytest.skip(f"{path} absent")
    import cv2

    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert len(detect_dots(gray)) == 0
    assert why_no_dots(gray).startswith(
        f"no region above the threshold 60; the image spans {gray.min()}-{gray.max()}")
    pts = _particle_labels(gray)
    settings, report = propose_detection_settings(
        {"cam": gray}, {"cam": {f"p{i}": tuple(p) for i, p in enumerate(pts)}})
    assert settings.invert
    assert report.found["cam"] >= 0.95 * 344
    assert report.extra["cam"] <= 0.6 * 344


def dim_session(folder: Path, *, n: int = 20, start_frames=(0, 0)) -> Path:
    """A two-camera session of six moving dots at a fifth of their contrast (the image
    spans about 95-145), labelled in frame 0 (labels.json): the defaults find none."""
    import av

    from _media_helpers import moving_markers, write_dot_session, write_video

    paths = {"left": moving_markers(n, seed=7), "right": moving_markers(n, seed=8)}
    folder = write_dot_session(folder, paths, start_frames=start_frames)
    for view in ("left", "right"):
        src = folder / f"{view}.avi"
        with av.open(str(src)) as f:
            frames = [fr.to_ndarray(format="gray") for fr in f.decode(video=0)]
        dim = [(g.astype(float) * 0.2 + 95).astype(np.uint8) for g in frames]
        src.unlink()
        write_video(src, dim, codec="mjpeg", quality=2)
    return folder


def test_cli_track_settings_from_labels_on_low_contrast_video(tmp_path, capsys):
    """Dots at a fifth of their contrast: the defaults find none; --settings-from-labels
    finds every marker in every frame."""
    from analysis.cli import main
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    folder = dim_session(tmp_path / "dim")
    assert main(["track", str(folder), "--quiet", "--restart"]) == 2
    err = capsys.readouterr().err
    assert "never found: R1, R2, R3, R4, R5, R6" in err
    assert "In left's labelled frame: no region above the threshold 60; the image spans" in err
    assert "--settings-from-labels" in err
    assert main(["track", str(folder), "--quiet", "--restart", "--settings-from-labels",
                 "--save-settings"]) == 0
    text = capsys.readouterr().out
    assert "left: 6 of 6 labelled dots found, 0 other dots near them (before: 0 found" in text
    assert "left: 6 markers over 20 frames: 120 positions observed, 0 filled, 0 missing" in text
    with open_store(load_session(folder)) as store:
        saved = store.get_document("settings", "tracking")["detection"]
    assert saved["threshold"] < 60 and saved["min_contrast"] < 80


def test_changed_settings_name_each_change_with_its_unit():
    from analysis.capture.propose_settings import changed_settings

    old = DetectionSettings()
    new = DetectionSettings(threshold=8.5, invert=True, min_area=3.0, dilate=0)
    assert [c.text() for c in changed_settings(old, new)] == [
        "dark dots (invert): no -> yes", "threshold (grey levels): 60 -> 8.5",
        "dilation radius (px): 1 -> 0", "min area (px): 12 -> 3"]
    assert changed_settings(new, new) == []


def test_why_few_dots_says_what_pruned_the_others():
    # two large dots and eighteen under the least area: the large ones are found, and the
    # sentence says the others were too small (a rig too far for the settings)
    rng = np.random.default_rng(3)
    centres = _centres(rng)
    img = _frame(centres[2:], rng=rng).astype(float)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    for u, v in centres[:2]:
        img += 14.0 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 3.5 ** 2))
    img = np.clip(img, 0, 255).astype(np.uint8)
    s = DetectionSettings(threshold=5, min_area=30, max_area=400, min_contrast=5)
    assert len(detect_dots(img, s)) == 2               # the large ones: 40-42 px, the others 10-15
    why = why_no_dots(img, s)
    assert why.startswith("2 dots found; of the 20 regions above the threshold 5: ")
    assert "18 smaller than 30 px" in why and "the image spans" in why
    assert why_no_dots(img, replace(s, min_area=8)) == "20 dots found"
