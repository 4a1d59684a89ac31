"""A view's tracks held in a file while a session is tracked, and stored and read back a
chunk at a time: the same answers as the arrays held whole."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from analysis.capture.track_file import StoredTracks, TrackFile
from analysis.markers import DOUBTFUL, MISSING
from tests._track_helpers import random_tracks


def _tracks(seed: int, n: int, m: int):
    uv, flags, rng = random_tracks(seed, n, m)
    uv = uv.astype(np.float32)
    gone = flags == MISSING
    doubt = (rng.random((n, m)) < 0.02) & ~gone
    doubt[200:260, 1] = True                            # a run across chunk borders
    flags[doubt] |= DOUBTFUL
    return uv, flags


def _file_of(uv, flags, lo=0, n=None) -> TrackFile:
    table = TrackFile(n or uv.shape[0], uv.shape[1], tuple(f"M{j}" for j in range(uv.shape[1])))
    table.write(lo, uv, flags)
    return table


def test_a_track_file_reads_and_writes_as_the_arrays_it_stands_for():
    rng = np.random.default_rng(0)
    uv, flags = _tracks(1, 500, 7)
    want_uv = np.full((530, 7, 2), np.nan, np.float32)
    want_fl = np.full((530, 7), MISSING, np.uint8)
    want_uv[20:520], want_fl[20:520] = uv, flags
    with _file_of(uv, flags, lo=20, n=530) as table:          # rows not recorded: missing
        assert table.uv.shape == (530, 7, 2) and table.flags.shape == (530, 7)
        for key in (slice(None), slice(5, 50), slice(520, 600), (slice(None), 2),
                    (slice(10, 20), slice(1, 4)), (slice(None), np.array([0, 5, 3])),
                    (slice(None), -1)):
            assert np.array_equal(table.uv[key], want_uv[key], equal_nan=True)
            assert np.array_equal(table.flags[key], want_fl[key])
            new = rng.normal(size=want_uv[key].shape)          # float64, cast as numpy casts
            table.uv[key] = new
            want_uv[key] = new
            table.flags[key] = want_fl[key] ^ 3
            want_fl[key] ^= 3
            assert np.array_equal(table.uv[:], want_uv, equal_nan=True)
            assert np.array_equal(table.flags[:], want_fl)
        assert [a for a, _, _ in table.blocks(rows=200)] == [0, 200, 400]
        with pytest.raises(IndexError):
            table.uv[::2]


def test_tracks_stored_from_a_file_are_those_stored_whole_and_read_back_by_chunk(tmp_path):
    from analysis.session.store import ProjectStore

    uv, flags = _tracks(2, 1000, 5)
    with ProjectStore(tmp_path / "a.sqlite") as whole, ProjectStore(tmp_path / "b.sqlite") as \
            filed, _file_of(uv, flags) as table:
        for store in (whole, filed):
            store.put_correction("left", 333, "M2", 1.5, 2.5)
            store.put_correction("left", 700, "M4", np.nan, np.nan)
        for chunk in (300, 1000, 4096):
            whole.put_tracks("left", uv, flags, {"markers": table.markers}, chunk=chunk)
            filed.put_track_rows("left", 1000, lambda a, b: (table.uv[a:b], table.flags[a:b]),
                                 {"markers": table.markers}, chunk=chunk)
            rows = [s._conn.execute("SELECT name, data FROM arrays WHERE kind='tracks/left' "
                                    "ORDER BY name").fetchall() for s in (whole, filed)]
            assert rows[0] == rows[1]                               # the same bytes
            for corrected in (True, False):
                got_uv, got_fl, _ = filed.get_tracks("left", corrected=corrected,
                                                     dtype=np.float32)
                parts = list(filed.iter_tracks("left", corrected=corrected, dtype=np.float32))
                assert [a for a, _, _ in parts] == list(range(0, 1000, min(chunk, 1000)))
                assert np.array_equal(np.concatenate([u for _, u, _ in parts]), got_uv,
                                      equal_nan=True)
                assert np.array_equal(np.concatenate([f for _, _, f in parts]), got_fl)
                assert (got_uv[333, 2].tolist() == [1.5, 2.5]) == corrected
        assert filed.track_meta("left") == {"markers": list(table.markers)}
        assert filed.track_meta("right") is None
        assert list(filed.iter_tracks("right")) == []
        got = StoredTracks(filed, "left", table.markers, 1000)
        assert np.array_equal(got.uv, uv, equal_nan=True) and np.array_equal(got.flags, flags)
    # the store closed: the stored tracks are read from the file on their own
    assert np.array_equal(got.flags, flags)
    assert got.tracked_share() == float(np.isfinite(uv[..., 0]).mean())


def test_one_view_checks_on_a_track_file_flag_what_they_flag_on_arrays(monkeypatch):
    import analysis.capture.session_tracking as st
    from analysis.capture.tracking import Tracks

    uv, flags = _tracks(3, 3000, 12)
    flags &= np.uint8(~DOUBTFUL & 0xFF)
    monkeypatch.setattr(st, "_CHECK_CELLS", 5 * 3000)      # a few markers a call, as an hour
    tr = Tracks(uv=uv.copy(), flags=flags.copy(), markers=tuple(f"M{j}" for j in range(12)))
    st._one_view_checks({"left": tr})
    assert (tr.flags & DOUBTFUL).any()
    with _file_of(uv, flags) as table:
        st._one_view_checks({"left": table})
        assert np.array_equal(table.flags[:], tr.flags)
        assert np.array_equal(table.uv[:], uv, equal_nan=True)


def test_stereo_check_on_track_files_gives_what_it_gives_on_arrays():
    from test_stereo_blocks import FPS, _scene

    from analysis.capture.stereo_blocks import check_stereo_blocks
    from analysis.markers import DEFAULT_MARKERS

    uv, flags, group, helmet, dets = _scene()
    for block, overlap in ((100, 40), (8192, 512)):               # in blocks; whole
        want_uv = {v: a.astype(np.float32) for v, a in uv.items()}
        want_fl = {v: a.copy() for v, a in flags.items()}
        want = check_stereo_blocks(want_uv, want_fl, group, DEFAULT_MARKERS, helmet, fps=FPS,
                                   dets=dets, block=block, overlap=overlap, residuals=False)
        files = {v: _file_of(uv[v].astype(np.float32), flags[v]) for v in uv}
        got = check_stereo_blocks({v: f.uv for v, f in files.items()},
                                  {v: f.flags for v, f in files.items()}, group,
                                  DEFAULT_MARKERS, helmet, fps=FPS, dets=dets, block=block,
                                  overlap=overlap, residuals=False)
        assert want.refound["left"] > 0 and (want_fl["left"] & DOUBTFUL).any()
        for v, f in files.items():
            assert np.array_equal(f.flags[:], want_fl[v])
            assert np.array_equal(f.uv[:], want_uv[v], equal_nan=True)
            f.close()
        assert got.reasons == want.reasons and got.refound == want.refound
        assert got.relinked == want.relinked


def _summary_whole(store, views):
    """tracking_summary's figures from each view's tracks read whole (as it was)."""
    from analysis.capture.session_tracking import _shared_dots
    from analysis.capture.tracking import flag_runs
    from analysis.markers import FIDUCIALS

    share, runs, doubtful, swaps = {}, 0, 0, 0
    for view in views:
        uv, flags, meta = store.get_tracks(view, corrected=True, dtype=np.float32)
        names = list(meta["markers"])
        fid = [names.index(m) for m in FIDUCIALS if m in names]
        has = np.isfinite(uv[..., 0])[:, fid]
        frames = np.arange(has.shape[0])[:, None]
        first = np.where(has, frames, has.shape[0]).min(axis=0)
        last = np.where(has, frames, -1).max(axis=0)
        span = (frames >= first) & (frames <= last)
        share[view] = float(has[span].mean()) if span.any() else 0.0
        doubtful += int(((flags & DOUBTFUL) != 0).sum())
        runs += len(flag_runs(flags, names, names=("doubtful",)))
        swaps += _shared_dots(uv)
    return share, runs, doubtful, swaps


def test_tracking_summary_read_by_chunk_is_that_of_the_whole_tracks(tmp_path):
    from analysis.capture.session_tracking import tracking_summary
    from analysis.session.store import ProjectStore

    names = ("P1", "P2", "P3", "P4", "P2b", "R1", "R2")
    with ProjectStore(tmp_path / "p.sqlite") as store:
        for k, view in enumerate(("left", "right")):
            uv, flags = _tracks(4 + k, 1200, len(names))
            uv[:150, 0] = np.nan                                # P1 first seen at 150
            uv[900:, 2] = np.nan                                # P3 last seen at 899
            uv[:, 3] = np.nan                                   # P4 never seen
            uv[400:480, 4] = uv[400:480, 1] + 0.3               # P2b on P2's dot
            store.put_tracks(view, uv, flags, {"markers": list(names), "stereo_checked": True},
                             chunk=256)
        store.put_correction("left", 600, "P1", np.nan, np.nan)
        store.put_correction("right", 5, "P1", 10.0, 10.0)
        got = tracking_summary(SimpleNamespace(views=("left", "right")), store)
        share, runs, doubtful, swaps = _summary_whole(store, ("left", "right"))
    assert got.tracked_share == share and 0.5 < share["left"] < 1.0
    assert (got.doubtful_runs, got.doubtful, got.suspected_swaps) == (runs, doubtful, swaps)
    assert swaps >= 160 and runs > 10 and got.stereo_checked
