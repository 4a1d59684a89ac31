"""Track quality carried into the trajectories; steps whose result is empty fail in words."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture.reconstruct import export_trajectories, reconstruct_session
from analysis.capture.session_calibration import calibrate_session
from analysis.errors import WorkbenchError
from analysis.markers import DOUBTFUL, TRACK_FLAGS
from analysis.session.store import open_store
from test_calibration_session import _make


def test_doubtful_tracks_and_stereo_failures_are_doubtful_in_the_trajectories(tmp_path):
    session, _ = _make(tmp_path)
    with open_store(session) as store:
        calibrate_session(session, store)
        uv, flags, meta = store.get_tracks("left")
        flags[5, 0] |= DOUBTFUL                        # the tracker doubted P1 in frame 5
        uv[12, 2] += (0.0, 12.0)                       # P3 on a wrong dot in frame 12
        store.put_tracks("left", uv, flags, meta)
        reconstruct_session(session, store)
        arrays, tmeta = store.get_arrays("trajectories")
    names = tmeta["markers"]
    f, q = arrays["flags"], arrays["quality"]
    assert f[5, names.index("P1")] & DOUBTFUL and q[5, names.index("P1")] == 3
    assert f[12, names.index("P3")] & DOUBTFUL
    assert q[7, names.index("P4")] == 0                # lost in one view: missing
    measured = q == 1
    assert measured.mean() > 0.95                      # the rest stays measured


def test_no_head_pose_in_any_frame_fails_saying_what_to_try(tmp_path):
    session, _ = _make(tmp_path)
    with open_store(session) as store:
        calibrate_session(session, store)
        uv, flags, meta = store.get_tracks("right")
        names = meta["markers"]
        keep = [names.index(n) for n in ("R1", "R2")]
        refs = [j for j, n in enumerate(names) if n.startswith("R") and j not in keep]
        uv[:, refs] = np.nan
        flags[:, refs] = TRACK_FLAGS["missing"]
        store.put_tracks("right", uv, flags, meta)
        with pytest.raises(WorkbenchError, match=r"no head pose in any of the 30 frames.*Try"):
            reconstruct_session(session, store)


def test_export_refuses_to_write_an_empty_trajectories_csv(tmp_path):
    session, _ = _make(tmp_path)
    with open_store(session) as store:
        calibrate_session(session, store)
        reconstruct_session(session, store)
        arrays, meta = store.get_arrays("trajectories")
        arrays = dict(arrays, head=np.full_like(arrays["head"], np.nan))
        store.put_arrays("trajectories", arrays, meta)
        with pytest.raises(WorkbenchError, match="nothing to write into trajectories.csv"):
            export_trajectories(session, store, tmp_path / "out")
    assert not (tmp_path / "out" / "trajectories.csv").exists()


def test_summary_counts_doubtful_runs_and_shared_dots_and_says_so(tmp_path):
    from analysis.capture.session_tracking import tracking_summary

    session, _ = _make(tmp_path)
    with open_store(session) as store:
        uv, flags, meta = store.get_tracks("left")
        flags[10:14, 2] |= DOUBTFUL
        flags[20, 1] |= DOUBTFUL
        uv[25, 0] = uv[25, 2]                           # P1 on P3's dot
        store.put_tracks("left", uv, flags, dict(meta, stereo_checked=True))
        uv, flags, meta = store.get_tracks("right")
        store.put_tracks("right", uv, flags, dict(meta, stereo_checked=True))
        summary = tracking_summary(session, store)
    assert summary.doubtful_runs == 2 and summary.doubtful == 5
    assert summary.suspected_swaps == 1
    assert summary.tracked_share["right"] == pytest.approx(1 - 1 / (4 * 30))   # P4 lost once
    lines = summary.lines()
    assert lines[-1].startswith("WARNING") and "2 doubtful runs" in lines[-1]
    assert "share a dot" in lines[-1]


def test_summary_of_clean_tracks_before_calibration_says_what_was_not_checked(tmp_path):
    from analysis.capture.session_tracking import tracking_summary

    session, _ = _make(tmp_path)
    with open_store(session) as store:
        lines = tracking_summary(session, store).lines()
    assert not any(line.startswith("WARNING") for line in lines)
    assert any("calibrate, then track again" in line for line in lines)


def test_tracking_that_finds_no_marker_fails_naming_them(tmp_path):
    from analysis.capture.session_tracking import Tracks, _refuse_empty

    session, _ = _make(tmp_path)
    empty = Tracks(uv=np.full((5, 2, 2), np.nan), flags=np.ones((5, 2), np.uint8))
    with pytest.raises(WorkbenchError, match=r"none of the 2 markers.*never found: P1, R1.*Try"):
        _refuse_empty(session, {"left": empty, "right": empty}, ("P1", "R1"))
