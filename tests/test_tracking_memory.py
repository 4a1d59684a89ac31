"""Tracking's checks and summary in pieces, so that memory stays flat in the recording's
length: the same answers as over the whole arrays at once."""

from __future__ import annotations

import numpy as np

from analysis.capture.plausible import doubtful_in_one_view
from analysis.capture.session_tracking import _one_view_checks, _shared_dots
from analysis.capture.tracking import Tracks
from analysis.markers import DOUBTFUL, FILLED, MISSING, UNCERTAIN


def _tracks(seed: int, n: int = 3000, m: int = 12):
    rng = np.random.default_rng(seed)
    uv = 100 + np.cumsum(rng.normal(0, 0.7, (n, m, 2)), axis=0)
    flags = np.zeros((n, m), np.uint8)
    gone = rng.random((n, m)) < 0.05
    uv[gone] = np.nan
    flags[gone] = MISSING
    flags[(rng.random((n, m)) < 0.03) & ~gone] = FILLED
    flags[(rng.random((n, m)) < 0.05) & ~gone] |= UNCERTAIN
    jumps = (rng.random((n, m)) < 0.01) & ~gone
    uv[jumps] += rng.normal(0, 20, (int(jumps.sum()), 2))
    return uv, flags


def test_one_view_checks_a_marker_at_a_time_flag_what_the_whole_check_flags():
    uv, flags = _tracks(1)
    want = doubtful_in_one_view(uv, flags)
    assert want.sum() > 20                                  # the check finds something
    tr = Tracks(uv=uv, flags=flags.copy(), markers=tuple(f"M{j}" for j in range(12)))
    _one_view_checks({"left": tr})
    np.testing.assert_array_equal((tr.flags & DOUBTFUL) != 0, want)
    np.testing.assert_array_equal(tr.flags & ~np.uint8(DOUBTFUL), flags)


def test_shared_dots_counted_in_blocks_as_all_at_once():
    uv, _ = _tracks(2, n=2500, m=8)
    uv[100:400, 3] = uv[100:400, 5] + 0.5                   # two markers on one dot
    d = np.linalg.norm(uv[:, :, None] - uv[:, None], axis=-1)
    want = int(np.triu(np.nan_to_num(d, nan=np.inf) < 1.0, k=1).sum())
    assert want >= 300
    assert _shared_dots(uv) == want
    assert _shared_dots(uv, block=7) == want
