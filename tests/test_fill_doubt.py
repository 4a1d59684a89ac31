"""A spline fill is a guess: it is doubtful wherever a check shows it may be wrong, such as
across a gap in which the motion turned more than a fill may bend (before calibration too)."""

import numpy as np

from analysis.capture.plausible import (bent_fills, doubtful_fill_runs, doubtful_in_one_view,
                                        turning_fills)
from analysis.capture.track_passes import ViewRows, fill_gaps_rows
from analysis.markers import FILLED, MISSING


def test_a_fill_across_a_gap_in_which_the_motion_turned_is_doubtful_in_one_view():
    # scene issue833's left P3 in frames 12-28: the lower lip falls 7-9 px a frame, stops,
    # is lost for 3 frames (in which it rose 15 px and fell back 5) and found 11 px above
    # where it stopped; the spline across bends under 2 px from the line between the ends
    u = [277.8, 277.89, 278.15, 280.03, 282.99, 285.74, 286.2, np.nan, np.nan, np.nan, 282.64,
         283.24, 282.98, 282.41, 281.65, 280.87, 280.17]
    v = [428.57, 427.85, 428.32, 434.25, 442.96, 450.18, 451.37, np.nan, np.nan, np.nan,
         440.61, 442.46, 442.04, 440.97, 439.46, 437.82, 436.24]
    uv = np.stack([u, v], axis=-1)[:, None].astype(np.float32)
    flags = np.where(np.isfinite(uv[..., 0]), 0, MISSING).astype(np.uint8)
    fill_gaps_rows(ViewRows.of(uv, flags), 5)
    filled = (flags & FILLED) != 0
    assert np.flatnonzero(filled[:, 0]).tolist() == [7, 8, 9]
    assert not bent_fills(uv, filled).any()
    assert np.flatnonzero(doubtful_in_one_view(uv, flags)[:, 0]).tolist() == [7, 8, 9]
    # the same gap in a steady motion (the lip falling on at its speed) is not doubtful
    steady = uv.copy()
    steady[10:, 0] = uv[6, 0] + (np.arange(10, 17)[:, None] - 6) * (uv[6, 0] - uv[5, 0])
    steady[7:10] = np.nan
    flags = np.where(np.isfinite(steady[..., 0]), 0, MISSING).astype(np.uint8)
    fill_gaps_rows(ViewRows.of(steady, flags), 5)
    assert not turning_fills(steady, (flags & FILLED) == 0, (flags & FILLED) != 0).any()
    assert not doubtful_in_one_view(steady, flags).any()


def test_a_filled_run_is_doubtful_whole_where_one_of_its_frames_is():
    filled = np.array([0, 1, 1, 1, 0, 1, 1, 0, 1], bool)[:, None]
    doubtful = np.array([0, 0, 1, 0, 1, 0, 0, 0, 0], bool)[:, None]
    assert np.flatnonzero(doubtful_fill_runs(filled, doubtful)[:, 0]).tolist() == [1, 2, 3]
