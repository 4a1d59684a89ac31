"""The helmet identities' check (:func:`nonrigid_reference_points`) reads a view's tracks a
block of frames at a time: the same answer, from arrays or a track file."""

import numpy as np
import pytest

from analysis.capture.identify import _frames_with_points, nonrigid_reference_points
from analysis.capture.track_file import TrackFile


def _helmet_tracks(n: int, seed: int):
    """Two fiducials then 15 helmet points seen by a turning camera, each helmet point
    lost in some frames; column 9 (a mouth dot taken for a helmet point) moves alone."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-80, 80, (15, 3))
    uv = []
    for k in range(n):
        a = 0.3 * np.sin(k / 40)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        Xc = X @ R.T + [0, 0, 1000 + k % 50]
        uv.append(1800 * Xc[:, :2] / Xc[:, 2:] + [360, 288])
    tracks = np.concatenate([np.full((n, 2, 2), np.nan), np.array(uv)], axis=1)
    tracks[rng.random((n, 17)) < 0.35] = np.nan
    tracks[:, 9] += np.column_stack([np.zeros(n), 6 * np.sin(np.arange(n) / 2)])
    ref = np.vstack([np.full((2, 3), np.nan), X])
    return tracks.astype(np.float32), ref


@pytest.mark.parametrize("n, rows", [(30, 7), (500, 64), (500, 1000), (3000, 512)])
def test_the_frames_are_those_of_the_whole_recording(n, rows):
    tracks, ref = _helmet_tracks(n, seed=n)
    cols = np.flatnonzero(np.isfinite(ref[:, 0]))
    frames = np.flatnonzero(np.isfinite(tracks[:, cols, 0]).sum(axis=1) > 8)
    assert frames.size > 40 or n == 30
    if frames.size > 40:
        frames = frames[np.linspace(0, frames.size - 1, 40).astype(int)]
    np.testing.assert_array_equal(_frames_with_points(tracks, cols, 8, 40, rows), frames)


def test_a_mouth_dot_is_found_from_a_track_file_read_in_blocks():
    tracks, ref = _helmet_tracks(3000, seed=2)
    assert np.flatnonzero(nonrigid_reference_points(tracks, ref)).tolist() == [9]
    with TrackFile(3000, 17) as table:
        table.write(0, tracks, np.zeros((3000, 17), np.uint8))
        got = nonrigid_reference_points(table.uv, ref, rows=100)
    assert np.flatnonzero(got).tolist() == [9]
    still = tracks.copy()
    still[:, 9] -= np.column_stack([np.zeros(3000), 6 * np.sin(np.arange(3000) / 2)])
    assert not nonrigid_reference_points(still, ref, rows=333).any()
