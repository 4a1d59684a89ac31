"""The linker follows a marker that slows down or stops (tracking._link_one_way)."""

from __future__ import annotations

import numpy as np

from analysis.capture.tracking import TrackingSettings, link
from analysis.markers import MISSING


def test_a_marker_that_stops_dead_is_followed():
    # speeding up by 0.1 px a frame to 4 px a frame (prediction errors of 0.1 px: its own
    # gate is its least, 3 px), then still: the dot is 4 px from the prediction, but on the
    # path from the last position to it
    n = 90
    speed = np.minimum(0.1 * np.arange(n), 4.0)
    speed[70:] = 0.0
    path = np.zeros((n, 1, 2))
    path[:, 0, 0] = 50.0 + np.cumsum(speed)
    path[:, 0, 1] = 100.0
    dets = [path[f].copy() for f in range(n)]
    uv, flags = link(dets, path[0], TrackingSettings(close_gaps=0))
    assert not (flags[:, 0] & MISSING).any()
    assert np.abs(uv - path).max() < 1e-9

