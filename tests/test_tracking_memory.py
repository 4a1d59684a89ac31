"""Tracking's checks and summary in pieces, so that memory stays flat in the recording's
length: the same answers as over the whole arrays at once."""

from __future__ import annotations

import numpy as np

from analysis.capture.plausible import doubtful_in_one_view
from analysis.capture.session_tracking import _one_view_checks, _shared_dots
from analysis.capture.tracking import Tracks
from analysis.markers import DOUBTFUL, FILLED, MISSING
from tests._track_helpers import random_tracks


def _tracks(seed: int, n: int = 3000, m: int = 12):
    uv, flags, _ = random_tracks(seed, n, m)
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


# -- detections spooled to the project, positions fitted a block of frames at a time ----

def _frames_of_dots(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(0, 300, (int(rng.integers(0, 9)), 2)) for _ in range(n)]


def test_spooled_detections_are_read_back_as_detected_and_held_a_chunk_at_a_time(tmp_path):
    from analysis.capture.track_checkpoint import MOST_CHUNKS, DotSpool, chunk_kinds, saved_frames
    from analysis.session.store import ProjectStore

    frames = _frames_of_dots(1000)
    with ProjectStore(tmp_path / "p.sqlite") as store:
        spool = DotSpool(store, "left", "fp1", every=16)
        most = 0
        for a in range(0, len(frames), 16):               # as detect_all: a batch at a time
            spool.extend(frames[a:a + 16])
            spool.checkpoint()
            most = max(most, len(spool) - spool.saved)
        # the frames not saved yet, and the chunks, at most MOST_CHUNKS * every frames
        assert len(spool) == 1000 and spool.saved > 0 and most <= MOST_CHUNKS * 16
        assert len(chunk_kinds(store, "left")) > 5
        assert spool.n_dots == sum(f.shape[0] for f in frames)
        for i in list(range(1000)) + list(range(999, -1, -1)):   # forwards, then backwards
            np.testing.assert_array_equal(spool[i], frames[i])
        assert len(spool._cache) <= 2
        saved = spool.saved
        # a later run with the same fingerprint takes the saved chunks up
        again = DotSpool(store, "left", "fp1", every=16)
        assert len(again) == saved == saved_frames(store, "left")
        np.testing.assert_array_equal(again[saved - 1], frames[saved - 1])
        # another fingerprint (other settings): nothing is taken up, the old chunks go
        other = DotSpool(store, "left", "fp2", every=16)
        assert len(other) == 0 and saved_frames(store, "left") == 0


def _moving_helmet(n: int, seed: int = 3):
    """Fifteen helmet points 1 m from a camera while the head turns, three face markers."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-60, 60, (15, 3))
    a = 0.004 * np.arange(n)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 1, 1], R[:, 2, 0], R[:, 2, 2] = c, s, 1, -s, c
    shift = np.stack([0.3 * np.arange(n), 0 * a, 1000 + 0 * a], axis=1)
    Y = np.einsum("fij,nj->fni", R, X) + shift[:, None]
    helmet = 1800.0 * Y[..., :2] / Y[..., 2:3] + [320.0, 240.0]
    face = helmet[:, :3] + [[[150.0, 40.0], [170.0, 60.0], [190.0, 40.0]]]
    uv = np.concatenate([helmet, face], axis=1)
    ref = np.vstack([X, np.full((3, 3), np.nan)])
    return uv, ref, rng


def test_helmet_checks_in_blocks_of_frames_give_the_whole_arrays_answers():
    from analysis.capture.identify import recover_reference_points
    from analysis.capture.track_passes import ViewRows, unlink_off_the_helmet_rows

    def unlink_off_the_helmet(uv, flags, ref, block):
        uv, flags = uv.copy(), flags.copy()
        return uv, flags, unlink_off_the_helmet_rows(ViewRows.of(uv, flags), ref, rows=block)

    n = 500
    truth, ref, rng = _moving_helmet(n)
    uv = truth.copy()
    lost = np.zeros((n, 18), bool)
    lost[:, :15] = rng.random((n, 15)) < 0.08
    uv[lost] = np.nan                                            # helmet points lost
    uv[100:140, 9] = np.nan
    uv[105:110, 15] = uv[125:130, 15] = np.nan                   # a face marker lost its dot,
    uv[110:125, 15] = truth[110:125, 9]                          # took that one's meanwhile
    uv[200:230, 4] += [12.0, -9.0]                               # a helmet point on a wrong dot
    flags = np.where(np.isfinite(uv[..., 0]), 0, MISSING).astype(np.uint8)
    want_uv, want_fl, want_n = unlink_off_the_helmet(uv, flags, ref, n)     # one block
    assert want_n >= 35 and np.isnan(want_uv[110:125, 15]).all()
    for block in (7, 64, 113):                                   # runs across block edges
        got_uv, got_fl, got_n = unlink_off_the_helmet(uv, flags, ref, block=block)
        np.testing.assert_array_equal(got_uv, want_uv)
        np.testing.assert_array_equal(got_fl, want_fl)
        assert got_n == want_n
    dets = [np.vstack([t[:15], rng.uniform(0, 640, (3, 2))]) for t in truth]
    want_uv, want_fl = recover_reference_points(want_uv, want_fl, dets, ref)
    assert (want_fl[:, :15] == 0).sum() > (flags[:, :15] == 0).sum() + 100   # recovered
    for block in (5, 97):
        got_uv, got_fl = recover_reference_points(*unlink_off_the_helmet(uv, flags, ref, n)[:2],
                                                  dets, ref, block=block)
        np.testing.assert_array_equal(got_uv, want_uv)
        np.testing.assert_array_equal(got_fl, want_fl)


def test_streamed_tracking_gives_the_tracks_of_detections_held_whole(tmp_path):
    """track_session (detections saved in chunks and read back, tracks kept as float32)
    against the whole-recording way: every frame's detections in memory, then
    link_and_fill and the one-view checks on float64 tracks."""
    from _media_helpers import moving_markers, write_dot_session

    from analysis.capture.session_tracking import gates_for_rate, load_tracking_settings, \
        track_session
    from analysis.capture.tracking import FrameDots, detect_all, detection_region, link_and_fill
    from analysis.session.labels import load_labels
    from analysis.session.manifest import load_session
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    n = 150
    paths = {"left": moving_markers(n, seed=5), "right": moving_markers(n, seed=6)}
    hide = np.ones((n, 6), bool)
    hide[40:43, 1] = hide[90:120, 4] = False                     # a filled gap, a long one
    folder = write_dot_session(tmp_path / "dots", paths, visible={"left": hide, "right": hide},
                               start_frames=(0, 2), label_frame=3)
    session = load_session(folder)
    with open_store(session) as store:
        got = track_session(session, store, checkpoint_every=16)
        stored = {v: store.get_tracks(v, corrected=False) for v in session.views}
        s = gates_for_rate(load_tracking_settings(store), session.fps)
        labels = load_labels(session, store)
    markers = tuple(session.markers)
    ref3d = np.array([session.helmet.get(m, (np.nan,) * 3) for m in markers], dtype=float)
    with StereoMedia(session) as media:
        for view in session.views:
            lo, hi = media.frame_range(view)
            first = labels.array(view, markers)
            det, key = detection_region(s, first, {}, view)
            dets = detect_all((g for _, g in media.iter_gray(view, lo, hi)), det, view=key,
                              out=FrameDots())
            uv, flags = link_and_fill(dets, first, s, start=labels.frame[view] - lo,
                                      reference3d=ref3d)
            whole = Tracks(uv=np.full((n, 6, 2), np.nan), flags=np.full((n, 6), MISSING, np.uint8))
            whole.uv[lo:hi], whole.flags[lo:hi] = uv, flags
            _one_view_checks({view: whole})
            assert (whole.flags & FILLED).any() and (whole.flags & MISSING)[lo:].any()
            np.testing.assert_array_equal(stored[view][1], whole.flags)
            np.testing.assert_array_equal(got[view].flags, whole.flags)
            assert got[view].uv.dtype == np.float32
            np.testing.assert_allclose(stored[view][0], whole.uv, rtol=0, atol=3.1e-5)
            np.testing.assert_array_equal(stored[view][0], got[view].uv)


class _CountingDots:
    """Detections per frame that record the order frames are asked for in."""

    def __init__(self, frames):
        self.frames, self.asked = frames, []

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        self.asked.append(int(i))
        return self.frames[i]


def test_close_gaps_reads_the_detections_in_frame_order_once_for_all_markers():
    from analysis.capture.tracking import close_gaps

    n, m = 400, 6
    t, k = np.arange(n)[:, None], np.arange(m)[None, :]
    truth = np.stack([50 + 30 * k + 0.8 * t, 80 + 0.3 * t * (k + 1) / m], axis=-1)  # (n, m, 2)
    dets = [truth[f].copy() for f in range(n)]
    uv, flags = truth.copy(), np.zeros((n, m), np.uint8)
    gaps = [(0, 40, 43), (1, 41, 45), (3, 200, 202), (5, 300, 306), (2, 350, 352)]
    for j, a, b in gaps:
        uv[a:b + 1, j] = np.nan
        flags[a:b + 1, j] = MISSING
    spool = _CountingDots(dets)
    taken = close_gaps(spool, uv, flags, start=0, gate=8.0, ambiguity=1.5, max_gap=8, min_run=5)
    assert taken == sum(b - a + 1 for _, a, b in gaps)
    np.testing.assert_allclose(uv, truth)
    assert not (flags & MISSING).any()
    # each frame asked for once, in order: a spool's chunks are each read once
    assert spool.asked == sorted(set(spool.asked))
    assert set(spool.asked) == {f for _, a, b in gaps for f in range(a, b + 1)}


def test_video_index_holds_no_python_object_per_frame_and_numbers_frames_in_order(tmp_path):
    """A reader's index is arrays: the time stamps of 3000 frames in B-frame order
    (libx264) map to their indices in display order, and opening it keeps well under the
    ~140 bytes a frame a dict of time stamps would."""
    import tracemalloc

    from _media_helpers import write_video

    from analysis.session.video import VideoReader

    n = 3000
    rng = np.random.default_rng(0)
    shades = rng.integers(0, 256, n).astype(np.uint8)
    path = write_video(tmp_path / "v.mp4", (np.full((16, 16), s, np.uint8) for s in shades),
                       codec="libx264")
    tracemalloc.start()
    try:
        reader = VideoReader(path)
        kept, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert reader.n_frames == n
    assert kept < 40 * n
    got = [(i, int(g.mean())) for i, g in reader.iter_gray(0, n)]
    assert [i for i, _ in got] == list(range(n))
    assert np.abs(np.array([v for _, v in got]) - shades.astype(int)).max() <= 8
    reader.close()


def test_gaps_filled_a_block_at_a_time_are_the_whole_recordings_spline_in_float32():
    from analysis.capture.track_passes import ViewRows, fill_gaps_rows

    def fill_gaps(uv, flags, max_gap, **kw):
        uv, flags = uv.copy(), flags.copy()
        fill_gaps_rows(ViewRows.of(uv, flags), max_gap, rows=uv.shape[0], **kw)
        return uv, flags

    rng = np.random.default_rng(7)
    n, m = 20000, 3
    t = np.arange(n)[:, None]
    uv = np.stack([300 + 40 * np.sin(t * rng.uniform(0.02, 0.2, m)),
                   200 + 30 * np.cos(t * rng.uniform(0.02, 0.2, m))], -1).astype(np.float32)
    gone = rng.random((n, m)) < 0.3
    uv[gone] = np.nan
    flags = np.where(gone, MISSING, 0).astype(np.uint8)
    # one spline through every observation of a marker: the whole recording's
    whole, whole_flags = fill_gaps(uv, flags, 4, neighbours=n, block=n)
    for block in (1, 7, 500):
        got, got_flags = fill_gaps(uv, flags, 4, block=block)
        np.testing.assert_array_equal(got_flags, whole_flags)
        np.testing.assert_array_equal(got, whole)
    filled = (whole_flags & FILLED) != 0
    assert filled.sum() > 1000 and np.isfinite(whole[filled]).all()
    assert not np.isfinite(uv[filled]).any()                # it filled what was missing


def test_appearance_check_a_block_of_frames_at_a_time_flags_what_the_whole_check_flags(
        monkeypatch):
    import analysis.capture.session_tracking as st
    from analysis.capture.appearance import doubtful_looks
    from analysis.capture.detect import LOOK_DTYPE
    from analysis.capture.tracking import FrameDots
    from analysis.markers import FACE_MARKERS

    rng = np.random.default_rng(5)
    names = ("R1", "R2") + tuple(FACE_MARKERS) + ("R3",)
    n, m = 2000, len(names)
    uv = (rng.uniform(20, 300, (1, m, 2)) + np.cumsum(rng.normal(0, 0.2, (n, m, 2)), axis=0)
          ).astype(np.float32)
    flags = np.zeros((n, m), np.uint8)
    flags[rng.random((n, m)) < 0.02] = FILLED
    dets = FrameDots()
    for f in range(n):
        look = np.zeros(m, LOOK_DTYPE)
        look["area"] = rng.normal(30, 2, m).clip(1)
        look["contrast"] = rng.normal(80, 4, m).clip(1)
        odd = rng.random(m) < 0.01                          # a glint on the marker's place
        look["area"][odd] *= 4
        dets.append((uv[f].astype(float), look))
    want = doubtful_looks(uv, flags, dets, names)
    assert want.sum() > 20 and not want[:, [0, 1, m - 1]].any()   # faces only, found some
    monkeypatch.setattr("analysis.capture.appearance.BLOCK_ROWS", 333)   # as an hour's
    tr = Tracks(uv=uv, flags=flags.copy(), markers=names)
    monkeypatch.setattr("analysis.capture.plausible.doubtful_in_one_view",
                        lambda uv, flags: np.zeros(flags.shape, bool))
    st._one_view_checks({"left": tr}, {"left": dets})
    np.testing.assert_array_equal((tr.flags & DOUBTFUL) != 0, want)
    np.testing.assert_array_equal(tr.flags & ~np.uint8(DOUBTFUL), flags)


def test_no_video_reader_is_held_past_the_detection(tmp_path, monkeypatch):
    """Once every frame is detected the readers are dropped: a closed reader still holds
    its video's index (9 bytes a frame), which the checks and the store's write would
    otherwise carry (3 MB for an hour's two views)."""
    import gc

    from _media_helpers import moving_markers, write_dot_session

    import analysis.capture.session_tracking as st
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.session.video import VideoReader

    n = 60
    paths = {"left": moving_markers(n, seed=5), "right": moving_markers(n, seed=6)}
    folder = write_dot_session(tmp_path / "dots", paths, label_frame=3)
    alive = []
    checks = st._one_view_checks

    def counted(*a, **k):
        gc.collect()
        alive.append(sum(isinstance(o, VideoReader) for o in gc.get_objects()))
        return checks(*a, **k)

    monkeypatch.setattr(st, "_one_view_checks", counted)
    session = load_session(folder)
    with open_store(session) as store:
        got = st.track_session(session, store)
    assert alive == [0]
    assert all(np.isfinite(got[v].uv).any() for v in session.views)
