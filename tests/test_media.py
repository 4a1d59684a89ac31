"""Media reading on real encoded files: frame accuracy, session mapping, fields, audio offset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.audio import estimate_lag, read_audio
from analysis.session.stereo import StereoMedia, estimate_start_frames
from analysis.session.video import VideoReader, probe_video, split_field
from _media_helpers import write_video


def _numbered_frames(n, shape=(48, 64)):
    """Frames whose mean grey level encodes their index (robust to compression)."""
    return [np.full(shape, (8 + 6 * k) % 248, np.uint8) for k in range(n)]


def test_pims_movie_decodes_like_pims(shared_data):
    folder = shared_data / "particles"
    reader = VideoReader(folder / "pims_bulk-water.mov")
    assert reader.info.n_frames == 480
    assert reader.shape == (424, 640)
    for k in (0, 1):
        expected = np.load(folder / f"pims_bulk-water_frame{k}.npy")
        assert np.array_equal(reader.frame(k), expected)


def test_pims_movie_random_access_matches_sequential(shared_data):
    reader = VideoReader(shared_data / "particles" / "pims_bulk-water.mov")
    seq = dict(reader.iter_gray(90, 140, prefetch=3))
    assert sorted(seq) == list(range(90, 140))
    for k in (130, 95, 139, 90, 111, 112):
        assert np.array_equal(reader.frame(k, gray=True), seq[k]), k


@pytest.mark.parametrize("codec,ext", [("mjpeg", "avi"), ("libx264", "mp4")])
def test_random_access_is_frame_accurate(tmp_path, codec, ext):
    path = write_video(tmp_path / f"v.{ext}", _numbered_frames(40), codec=codec)
    reader = VideoReader(path, cache_size=4)
    assert (reader.n_frames, reader.fps) == (40, 50.0)
    for k in (37, 2, 25, 13, 14, 0, 39, 24):
        assert round((reader.frame(k, gray=True).mean() - 8) / 6) == k


def test_outside_the_recording_is_a_clear_error(tmp_path):
    reader = VideoReader(write_video(tmp_path / "v.avi", _numbered_frames(5)))
    with pytest.raises(WorkbenchError, match=r"frame 5 is outside the recording \(0..4\)"):
        reader.frame(5)
    with pytest.raises(WorkbenchError, match="v.avi"):
        reader.frame(-1)


def test_unreadable_missing_and_truncated_files(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video" * 50)
    with pytest.raises(WorkbenchError, match="bad.mp4: not a readable video file"):
        probe_video(bad)
    with pytest.raises(WorkbenchError, match="not found"):
        VideoReader(tmp_path / "none.avi")
    rng = np.random.default_rng(0)
    path = write_video(tmp_path / "full.avi", [rng.integers(0, 255, (48, 64), np.uint8)
                                               for _ in range(20)])
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(WorkbenchError, match=r"cut.avi: video stream is truncated: the header "
                                             r"declares 20 frames but only \d+ are present"):
        VideoReader(cut)
    partial = VideoReader(cut, allow_truncated=True)
    assert 5 < partial.n_frames < 20
    got = []
    with pytest.raises(WorkbenchError, match=r"cut.avi: cannot decode frame \d+"):
        got.extend(k for k, _ in partial.iter_gray())  # the cut packet is the last one
    assert got == list(range(partial.n_frames - 1))


def test_stereo_media_maps_session_frames(minimal_session):
    session = load_session(minimal_session)  # left starts at 0, right at 2; 5 frames each
    with StereoMedia(session) as media:
        assert media.n_frames == 7
        assert media.frame_range("right") == (2, 7)
        assert media.video_index("right", 2) == 0
        both = media.frames(1)
        assert both["left"] is not None and both["right"] is None
        assert media.frame("left", 5) is None
        assert media.frame("right", 6, gray=True).shape == (48, 64)
        assert media.frame("right", 6, format="bgra").shape == (48, 64, 4)
        with pytest.raises(WorkbenchError, match="picture format"):
            media.frame("left", 5, format="yuv")
        # right.avi is shade 120 with a dot moving 3 px per video frame
        right = [g for _, g in media.iter_gray("right")]
        assert [k for k, _ in media.iter_gray("right", 0, 4)] == [2, 3]
        cols = [np.flatnonzero(g[24] > 200).mean() for g in right]
        assert np.allclose(np.diff(cols), 3, atol=0.5)
        samples, rate = media.audio()
        assert rate == 16000 and samples.ndim == 1


def test_different_frame_rates_are_refused(tmp_path, minimal_session):
    write_video(minimal_session / "right.avi", _numbered_frames(5, (48, 64)), fps=25.0)
    with pytest.raises(WorkbenchError, match="right.avi: camera 'right' runs at 25 fps but "
                                             "camera 'left' at 50 fps"):
        StereoMedia(load_session(minimal_session))


def test_split_field_keeps_rows_in_the_frame_grid():
    frame = np.zeros((8, 4), np.uint8)
    frame[0::2] = 100  # top field
    frame[1::2] = 200  # bottom field
    top, bottom = split_field(frame, 0), split_field(frame, 1)
    assert np.all(top == 100) and np.all(bottom == 200)
    ramp = np.repeat(np.arange(0, 80, 10, dtype=np.uint8)[:, None], 3, axis=1)
    assert np.array_equal(split_field(ramp, 0)[:7], ramp[:7])  # linear rows are rebuilt exactly
    assert np.array_equal(split_field(ramp, 1)[1:], ramp[1:])


def test_fields_double_the_rate(tmp_path):
    frames = []
    for k in range(6):
        f = np.zeros((48, 64), np.uint8)
        f[0::2] = 20 + 30 * k       # first field of frame k
        f[1::2] = 35 + 30 * k       # second field, half a frame later
        frames.append(f)
    path = write_video(tmp_path / "i.avi", frames, fps=25.0, quality=2)
    reader = VideoReader(path, fields="top")
    assert (reader.n_frames, reader.fps) == (12, 50.0)
    levels = [float(g[8:40, 8:56].mean()) for _, g in reader.iter_gray()]
    assert np.allclose(levels, 20 + 15 * np.arange(12), atol=1.5)
    assert abs(float(reader.frame(7, gray=True)[8:40].mean()) - (20 + 15 * 7)) < 3


def test_estimate_lag_recovers_a_known_delay():
    rng = np.random.default_rng(3)
    rate, fps = 8000, 50.0
    sound = rng.normal(0, 1, 3 * rate)
    delay = 0.0625  # the sound reaches `other` 62.5 ms = 3.125 frames later than `reference`
    d = int(delay * rate)
    reference = sound[d:]
    other = sound + 0.3 * rng.normal(0, 1, sound.size)
    est = estimate_lag(reference, other, rate, fps=fps)
    assert est.lag_s == pytest.approx(-delay, abs=1 / rate)
    assert est.frames == -3
    assert est.score > 0.8


def test_estimate_start_frames_from_tracks_inside_the_videos(tmp_path):
    rng = np.random.default_rng(5)
    rate, fps, n = 16000, 50.0, 60
    spf = rate // int(fps)
    world = rng.normal(0, 0.2, (n + 20) * spf)  # the room's sound, session frame 0 = sample 0
    starts = {"left": 0, "right": 7}
    for view, start in starts.items():
        track = world[start * spf:(start + n) * spf] + rng.normal(0, 0.02, n * spf)
        write_video(tmp_path / f"{view}.avi", _numbered_frames(n), fps=fps, audio=track, rate=rate)
    (tmp_path / "helmet.json").write_text(json.dumps(
        {"units": "mm", "points": {f"R{i}": [float(i), float(i * i % 7), 1.0] for i in range(1, 16)}}))
    (tmp_path / "session.json").write_text(json.dumps(
        {"version": 1, "fps": fps, "helmet": "helmet.json",
         "cameras": {v: {"video": f"{v}.avi", "start_frame": 0} for v in starts}}))
    est = estimate_start_frames(load_session(tmp_path), max_lag_s=1.0)
    assert {v: e.frames for v, e in est.items()} == starts
    samples, got_rate = read_audio(tmp_path / "right.avi")
    assert got_rate == rate and samples.size == n * spf


def test_estimate_start_frames_needs_sound(minimal_session):
    # minimal session: one silent WAV, videos without audio tracks
    with pytest.raises(WorkbenchError, match="no audio track"):
        estimate_start_frames(load_session(minimal_session))


def test_bgra_frames_match_rgb_frames(tmp_path):
    rng = np.random.default_rng(3)
    frames = [np.repeat(np.repeat(rng.integers(0, 255, (6, 8, 3), dtype=np.uint8), 8, 0), 8, 1)
              for _ in range(3)]
    reader = VideoReader(write_video(tmp_path / "c.avi", frames), cache_size=0)
    for k in (2, 0):
        rgb = reader.frame(k)
        bgra = reader.frame(k, format="bgra")
        assert bgra.shape == (48, 64, 4) and bgra.dtype == np.uint8
        assert bgra.flags["C_CONTIGUOUS"]
        assert np.all(bgra[..., 3] == 255)
        assert np.abs(bgra[..., 2::-1].astype(int) - rgb).max() <= 2
        assert np.array_equal(reader.frame(k, format="gray"), reader.frame(k, gray=True))
    with pytest.raises(WorkbenchError, match="picture format must be one of rgb, gray, bgra"):
        reader.frame(0, format="argb")


def test_bgra_fields_keep_the_frame_grid(tmp_path):
    frames = [np.dstack([np.tile(np.arange(48, dtype=np.uint8)[:, None] * 5, (1, 64))] * 3)]
    reader = VideoReader(write_video(tmp_path / "i.avi", frames), fields="top", cache_size=0)
    top = reader.frame(0, format="bgra")
    assert top.shape == (48, 64, 4)
    assert np.all(top[..., 3] == 255)
    assert np.abs(top[::2, :, 0].astype(int) - reader.frame(0)[::2, :, 2]).max() <= 2
