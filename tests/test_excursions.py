"""plausible.excursions: a track that steps away from its path and back is doubtful, also in
a short run between gaps, where the excursion's own two steps are half of the moves."""

import numpy as np

from analysis.capture.plausible import excursions


def _track(n=120, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    uv = np.stack([300 + 3 * np.sin(t / 9.0), 200 + 2 * np.cos(t / 7.0)], -1)
    return (uv + rng.normal(0, 0.05, uv.shape))[:, None, :]


def test_an_excursion_in_a_long_run_is_doubtful():
    uv = _track()
    uv[50:52, 0] += (7.0, -3.0)                     # a glint taken for two frames
    seen = np.ones(uv.shape[:2], bool)
    assert np.flatnonzero(excursions(uv, seen)[:, 0]).tolist() == [50, 51]


def test_an_excursion_in_a_short_run_between_gaps_is_doubtful():
    # the marker seen in frames 60-64 only (a mouth corner turning in and out of view), on
    # another dot 7.5 px off in 62-63: the window's four moves are 0.2, 7.5, 1, 7
    uv = _track()
    seen = np.zeros(uv.shape[:2], bool)
    seen[:40] = seen[60:65] = seen[90:] = True
    uv[62:64, 0] += (-7.2, 1.8)
    uv[63, 0] += (0.9, -0.3)
    got = excursions(np.where(seen[..., None], uv, np.nan), seen)
    assert np.flatnonzero(got[:, 0]).tolist() == [62, 63]
    # the same short run on its own dot is not
    clean = _track()
    assert not excursions(np.where(seen[..., None], clean, np.nan), seen).any()



def test_a_wrong_dot_right_after_a_short_gap_is_doubtful():
    # lost for two frames, found again on another dot 7.6 px off, back on its path the frame
    # after (a mouth corner seen edge-on, a sliver beside it): the step away is in the gap
    uv = _track()
    seen = np.ones(uv.shape[:2], bool)
    seen[65:67] = False
    uv[67, 0] += (-6.8, 3.4)
    got = excursions(np.where(seen[..., None], uv, np.nan), seen)
    assert np.flatnonzero(got[:, 0]).tolist() == [67]
    # a marker found again where it moved to, and moving on from there, is not
    moved = _track()
    moved[67:, 0] += (-6.8, 3.4)
    assert not excursions(np.where(seen[..., None], moved, np.nan), seen).any()


def test_a_step_into_the_last_frame_before_the_marker_is_lost_is_doubtful():
    # a mouth corner turning out of view: its own dot gone, the last frame before it is lost
    # on another dot 10 px off (fresh ordinary seed 767's left P2b)
    uv = _track()
    seen = np.ones(uv.shape[:2], bool)
    seen[71:90] = False
    uv[70, 0] += (10.2, 0.6)
    got = excursions(np.where(seen[..., None], uv, np.nan), seen)
    assert np.flatnonzero(got[:, 0]).tolist() == [70]
    # the marker lost after moving on its path is not, nor one back after a one-frame gap
    assert not excursions(np.where(seen[..., None], _track(), np.nan), seen).any()
    blip = seen.copy()
    blip[71:90] = True
    blip[71] = False
    moved = _track()
    moved[70:, 0] += (10.2, 0.6)
    assert not excursions(np.where(blip[..., None], moved, np.nan), blip).any()


def test_a_sighting_between_short_gaps_off_the_path_is_doubtful():
    # fresh ordinary seed 807's left P2b, its own dot undetected for a few frames: on a dot
    # 7.4 px off in one frame between gaps of 1 and 2 frames (both steps hidden in the
    # gaps), and 10.8 px off after a gap of 2 frames, then lost
    uv = _track()
    seen = np.ones(uv.shape[:2], bool)
    seen[[29, 31, 32]] = False
    uv[30, 0] += (6.6, -3.3)
    seen[[61, 62]] = False
    seen[64:80] = False
    uv[63, 0] += (10.9, -0.5)
    got = excursions(np.where(seen[..., None], uv, np.nan), seen)
    assert np.flatnonzero(got[:, 0]).tolist() == [30, 63]
    # ... but not a sighting on the path, between the same gaps
    assert not excursions(np.where(seen[..., None], _track(), np.nan), seen).any()
