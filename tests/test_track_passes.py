"""A view's linking and its later passes written to a track file a block of frames at a
time (analysis.capture.track_passes): the tracks the whole arrays give, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture.identify import recover_reference_points
from analysis.capture.track_file import TrackFile
from analysis.capture.track_passes import (ViewRows, close_gaps_rows, fill_gaps_rows,
                                           link_and_fill_rows, recover_reference_points_rows,
                                           unlink_off_the_helmet_rows)
from analysis.capture.tracking import TrackingSettings, close_gaps, link_and_fill
from analysis.markers import FILLED, MISSING, UNCERTAIN
from tests.test_tracking_memory import _moving_helmet


def _rows(uv: np.ndarray, flags: np.ndarray, lo: int = 3) -> ViewRows:
    """The arrays in rows lo.. of a track file with a few rows more on either side."""
    n, m = flags.shape
    table = TrackFile(n + lo + 2, m)
    table.write(lo, uv, flags)
    return ViewRows(table, lo, n)


def _helmet_scene(n: int, seed: int = 3):
    """The moving helmet of test_tracking_memory with its face markers moving, lost
    points, a face marker on a helmet point's dot, stray dots; its detections."""
    truth, ref, rng = _moving_helmet(n, seed)
    t = np.arange(n)
    truth[:, 15:, 1] += 6.0 * np.sin(t / 7.0)[:, None]          # the lips move
    dets = []
    for f in range(n):
        keep = rng.random(18) > 0.06                             # dots not detected
        if 100 <= f < 140:
            keep[9] = False
        if f % 50 == 20:                                         # a lip dot between two
            keep[17] = False
        d = truth[f, keep]
        near = truth[f, 17] + [[2.0, 0.0], [-2.5, 0.0]] if f % 50 == 20 else np.zeros((0, 2))
        dets.append(np.vstack([d, near, rng.uniform(0, 640, (4, 2))]))
    return truth, ref, dets


@pytest.mark.parametrize("rows", [7, 64])
def test_linking_into_a_track_file_gives_link_and_fills_tracks(rows):
    n = 600
    truth, ref, dets = _helmet_scene(n)
    s = TrackingSettings(close_gaps=8, close_run=3)
    start = 250
    anchors = {300: {16: tuple(truth[300, 16])}, 410: {2: (np.nan, np.nan)}}
    want_uv, want_fl = link_and_fill(dets, truth[start], s, start=start, anchors=anchors,
                                     reference3d=ref, dtype=np.float32)
    # the scene exercises every pass
    assert (want_fl & FILLED).any() and (want_fl & UNCERTAIN).any()
    assert (want_fl & MISSING).any()
    out = _rows(np.full((n, 18, 2), np.nan, np.float32), np.full((n, 18), MISSING, np.uint8))
    link_and_fill_rows(dets, truth[start], s, out, start=start, anchors=anchors,
                       reference3d=ref, rows=rows)
    got_uv, got_fl = out.read(0, n)
    np.testing.assert_array_equal(got_fl, want_fl)
    np.testing.assert_array_equal(got_uv, want_uv)
    # the rows around the view's are left alone
    assert np.isnan(out.table.uv[:3]).all() and (out.table.flags[n + 3:] == MISSING).all()


@pytest.mark.parametrize("rows", [5, 16, 200])
def test_gaps_closed_a_block_at_a_time_as_close_gaps_closes_them(rows):
    n, m = 400, 6
    t, k = np.arange(n)[:, None], np.arange(m)[None, :]
    truth = np.stack([50 + 12 * k + 0.8 * t, 80 + 0.3 * t * (k + 1) / m], axis=-1)
    dets = [truth[f].copy() for f in range(n)]
    uv, flags = truth.astype(np.float32), np.zeros((n, m), np.uint8)
    # gaps of neighbouring markers over common rows (one marker's chain sees the other's
    # positions), across block edges, before and after the labelled row, one too long
    gaps = [(0, 14, 17), (1, 15, 19), (2, 16, 16), (3, 60, 62), (4, 63, 66), (5, 198, 203),
            (1, 199, 201), (2, 300, 312), (0, 30, 31), (3, 31, 33)]
    for j, a, b in gaps:
        uv[a:b + 1, j] = np.nan
        flags[a:b + 1, j] = MISSING
    kw = dict(start=100, gate=8.0, ambiguity=1.5, max_gap=8, min_run=5, fixed={(61, 3)})
    want_uv, want_fl = uv.copy(), flags.copy()
    want = close_gaps(dets, want_uv, want_fl, **kw)
    assert want > 20 and (want_fl[300:313, 2] == MISSING).all()
    out = _rows(uv, flags)
    assert close_gaps_rows(dets, out, rows=rows, **kw) == want
    got_uv, got_fl = out.read(0, n)
    np.testing.assert_array_equal(got_fl, want_fl)
    np.testing.assert_array_equal(got_uv, want_uv)


@pytest.mark.parametrize("rows", [7, 64, 113])
def test_helmet_checks_a_block_at_a_time_give_the_whole_arrays_answers(rows):
    n = 500
    truth, ref, rng = _moving_helmet(n)
    uv = truth.copy()
    lost = np.zeros((n, 18), bool)
    lost[:, :15] = rng.random((n, 15)) < 0.08
    uv[lost] = np.nan
    uv[100:140, 9] = np.nan
    uv[105:110, 15] = uv[125:130, 15] = np.nan                   # a face marker lost its dot,
    uv[110:125, 15] = truth[110:125, 9]                          # took that one's meanwhile
    uv[60:64, 16] = truth[60:64, 9]                              # passes over it in a long run
    uv[200:230, 4] += [12.0, -9.0]                               # a helmet point on a wrong dot
    uv = uv.astype(np.float32)
    flags = np.where(np.isfinite(uv[..., 0]), 0, MISSING).astype(np.uint8)
    want_uv, want_fl = uv.copy(), flags.copy()                     # the whole arrays at once
    want_n = unlink_off_the_helmet_rows(ViewRows.of(want_uv, want_fl), ref, rows=n)
    assert want_n >= 35 and np.isnan(want_uv[110:125, 15]).all()
    assert np.isfinite(want_uv[60:64, 16]).all()
    out = _rows(uv, flags)
    assert unlink_off_the_helmet_rows(out, ref, rows=rows) == want_n
    got_uv, got_fl = out.read(0, n)
    np.testing.assert_array_equal(got_fl, want_fl)
    np.testing.assert_array_equal(got_uv, want_uv)
    dets = [np.vstack([t[:15], rng.uniform(0, 640, (3, 2))]) for t in truth]
    want_uv, want_fl = recover_reference_points(want_uv, want_fl, dets, ref)
    assert (want_fl[:, :15] == 0).sum() > (got_fl[:, :15] == 0).sum() + 100
    recover_reference_points_rows(out, dets, ref, rows=rows)
    got_uv, got_fl = out.read(0, n)
    np.testing.assert_array_equal(got_fl, want_fl)
    np.testing.assert_array_equal(got_uv, want_uv)


@pytest.mark.parametrize("rows, block", [(100, 7), (1000, 500), (333, 4096)])
def test_gaps_filled_a_column_block_at_a_time_as_fill_gaps_fills_them(rows, block):
    rng = np.random.default_rng(7)
    n, m = 6000, 4
    t = np.arange(n)[:, None]
    uv = np.stack([300 + 40 * np.sin(t * rng.uniform(0.02, 0.2, m)),
                   200 + 30 * np.cos(t * rng.uniform(0.02, 0.2, m))], -1).astype(np.float32)
    gone = rng.random((n, m)) < 0.3
    gone[1000:3000, 1] = True                                    # a long gap
    gone[:, 2] = True
    gone[[10, 13], 2] = False                                    # two observations
    gone[:, 3] = False                                           # none missing
    uv[gone] = np.nan
    flags = np.where(gone, MISSING, 0).astype(np.uint8)
    want_uv, want_fl = uv.copy(), flags.copy()                     # the whole arrays at once
    fill_gaps_rows(ViewRows.of(want_uv, want_fl), 4, block=block, rows=n)
    assert ((want_fl[:, 2] & FILLED) != 0).sum() == 2
    out = _rows(uv, flags)
    fill_gaps_rows(out, 4, block=block, rows=rows)
    got_uv, got_fl = out.read(0, n)
    np.testing.assert_array_equal(got_fl, want_fl)
    np.testing.assert_array_equal(got_uv, want_uv)


def test_one_view_checks_in_blocks_see_a_long_fill_across_a_blocks_edge_whole(monkeypatch):
    import analysis.capture.session_tracking as st
    from analysis.capture.plausible import doubtful_in_one_view
    from analysis.capture.tracking import Tracks
    from analysis.markers import DOUBTFUL

    n, m = 2000, 3
    t = np.arange(n)[:, None]
    uv = np.stack([200 + 0.2 * t + 0 * np.arange(m), 150 + 10 * np.sin(t / 40.0) + 20 *
                   np.arange(m)], -1)
    flags = np.zeros((n, m), np.uint8)
    flags[1150:1291, 1] = FILLED                    # a fill across frame 1200, bent in the
    uv[1150:1291, 1] = np.linspace(uv[1149, 1], uv[1291, 1], 141)   # middle, past frame
    uv[1215:1225, 1, 1] += 5.0                      # 1232 (a block's edge and its reach)
    want = doubtful_in_one_view(uv, flags)
    assert want[1150:1291, 1].all() and want.sum() == 141
    monkeypatch.setattr(st, "_CHECK_CELLS", 400 * m)            # blocks of 400 frames
    tr = Tracks(uv=uv, flags=flags.copy())
    st._one_view_checks({"left": tr})
    np.testing.assert_array_equal((tr.flags & DOUBTFUL) != 0, want)
