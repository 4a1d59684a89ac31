"""The appearance check a block of frames at a time (:func:`doubtful_looks_blocks`): the same
doubtful positions as the whole recording's check, read from a track file."""

import numpy as np
import pytest

from analysis.capture import appearance as ap
from analysis.capture.detect import compact_looks
from analysis.capture.track_file import TrackFile
from analysis.capture.tracking import FrameDots
from analysis.markers import FILLED, MANUAL, MISSING


def _recording(n: int, seed: int):
    """Three markers' dots (the last a helmet point, not judged) with noisy area and
    contrast, glints and large faint blobs in places, a marker hidden for a long stretch
    (its typical appearance interpolated across it and held past the ends), filled,
    missing and manual positions, and frames past the detections' end."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    m = 3
    uv = np.stack([np.column_stack([60 + 40 * j + 5 * np.sin(t / (13 + j)), 80 + 0 * t])
                   for j in range(m)], axis=1).astype(np.float32)
    area = 30 * np.exp(rng.normal(0, 0.1, (n, m))) * np.linspace(1, 1.5, n)[:, None]
    contrast = 120 * np.exp(rng.normal(0, 0.08, (n, m)))
    odd = rng.random((n, m)) < 0.01
    area[odd], contrast[odd] = 5.0, 250.0
    flags = np.zeros((n, m), np.uint8)
    hide = slice(n // 5, n // 5 + 2 * n // 5)                # longer than many windows
    flags[hide, 0] = MISSING
    uv[hide, 0] = np.nan
    flags[rng.random((n, m)) < 0.02] |= FILLED
    flags[odd & (rng.random((n, m)) < 0.3)] |= MANUAL
    dets = FrameDots()
    for f in range(n - 7):                                   # the camera stopped earlier
        pts = np.vstack([uv[f].astype(float), [[500.0, 500.0]]])
        pts[~np.isfinite(pts)] = 900.0
        dets.append((pts, compact_looks(np.r_[area[f], 30.0], np.r_[contrast[f], 100.0],
                                        np.full(m + 1, 230.0))))
    return uv, flags, dets, ("P1", "P3", "R1")


def _whole(uv, flags, dets, markers, fps):
    return ap.doubtful_looks(uv, flags, dets, markers, fps=fps)


def _blocks(uv, flags, dets, markers, fps, rows):
    out = np.zeros(flags.shape, bool)
    for c0, odd in ap.doubtful_looks_blocks(uv, flags, dets, markers, fps=fps, rows=rows):
        out[c0:c0 + odd.shape[0]] = odd
    return out


@pytest.mark.parametrize("n, fps, rows", [(5000, 50.0, 512), (5000, 50.0, 1000),
                                           (5000, 25.0, 777), (3001, 29.97, 150),
                                           (250, 50.0, 64), (5000, 50.0, 8192)])
def test_the_check_in_blocks_flags_what_the_whole_check_flags(n, fps, rows):
    uv, flags, dets, markers = _recording(n, seed=n + rows)
    whole = _whole(uv, flags, dets, markers, fps)
    assert whole[:, :2].any() and not whole[:, 2].any()
    np.testing.assert_array_equal(_blocks(uv, flags, dets, markers, fps, rows), whole)
    # the typical appearance's windows, read a block at a time, are the whole one's
    cols = ap.judged(markers, 3)
    area, contrast = ap.marker_looks(uv[:, cols], flags[:, cols], dets)
    want = ap.typical_windows(area, contrast, fps=fps)
    got = ap.windows_of_blocks(uv, flags, dets, cols, fps=fps, rows=rows)
    np.testing.assert_array_equal(got.centres, want.centres)
    for g, w in zip(got.area + got.contrast, want.area + want.contrast):
        np.testing.assert_array_equal(g, w)


def test_the_check_in_blocks_reads_a_track_file():
    uv, flags, dets, markers = _recording(4000, seed=3)
    with TrackFile(4000, 3, markers) as table:
        table.write(0, uv, flags)
        got = _blocks(table.uv, table.flags, dets, markers, 50.0, 1024)
    np.testing.assert_array_equal(got, _whole(uv, flags, dets, markers, 50.0))


def test_without_appearance_or_face_markers_nothing_is_doubtful():
    uv, flags, dets, markers = _recording(600, seed=5)
    bare = FrameDots.of([dets[f] for f in range(len(dets))])
    assert not _blocks(uv, flags, bare, markers, 50.0, 128).any()
    assert list(ap.doubtful_looks_blocks(uv, flags, dets, ("R1", "R2", "R3"))) == []
