"""The video reader's frame cache and decode-ahead give the pixels a direct decode gives."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from analysis.session.video import VideoReader
from _media_helpers import write_video


def _textured_frames(n, shape=(48, 64), seed=0):
    """Frames that differ from each other everywhere (noise over a moving ramp)."""
    rng = np.random.default_rng(seed)
    ramp = np.add.outer(np.arange(shape[0]), np.arange(shape[1])).astype(float)
    return [np.clip((ramp + 7 * k) % 200 + rng.integers(0, 40, shape), 0, 255).astype(np.uint8)
            for k in range(n)]


@pytest.fixture(scope="module")
def h264(tmp_path_factory):
    """40 frames of H.264 (a keyframe every 12, B-frames), and every frame decoded alone."""
    path = write_video(tmp_path_factory.mktemp("v") / "v.mp4", _textured_frames(40),
                       codec="libx264")
    truth = {fmt: [VideoReader(path, cache_size=0).frame(k, format=fmt) for k in range(40)]
             for fmt in ("bgra", "gray")}
    return path, truth


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cached_and_decoded_ahead_pictures_are_those_of_a_direct_decode(h264, seed):
    path, truth = h264
    rng = np.random.default_rng(seed)
    reader = VideoReader(path, cache_size=8)
    try:
        for _ in range(60):
            k = int(rng.integers(0, 40))
            fmt = ("bgra", "gray")[int(rng.integers(0, 2))]
            action = rng.integers(0, 3)
            if action == 0:
                got = reader.frame(k, format=fmt)
            elif action == 1:  # decode a stride ahead, then read what is there
                step = int(rng.choice([-3, -1, 1, 2, 4]))
                ahead = [i for i in range(k, k + 4 * step, step) if 0 <= i < 40]
                done = threading.Event()
                reader.decode_ahead(ahead, format=fmt,
                                    ready=lambda i, last=ahead[-1]: i == last and done.set())
                assert done.wait(30)
                for i in ahead:
                    assert np.array_equal(reader.peek(i, format=fmt), truth[fmt][i]), (i, fmt)
                got = reader.frame(k, format=fmt)
            else:
                got = reader.peek(k, format=fmt)
                if got is None:
                    continue
            assert np.array_equal(got, truth[fmt][k]), (k, fmt)
    finally:
        reader.close()


def test_peek_never_decodes_and_a_newer_request_replaces_an_older_one(h264):
    path, truth = h264
    reader = VideoReader(path, cache_size=32)
    try:
        assert reader.peek(5, format="bgra") is None
        got: list[int] = []
        done = threading.Event()
        reader.decode_ahead(range(0, 16), format="bgra")   # replaced (at most one picture later)
        reader.decode_ahead([30, 32, 34], format="bgra",
                            ready=lambda i: (got.append(i), i == 34 and done.set()))
        assert done.wait(30)
        assert got == [30, 32, 34]
        # decoded on the way but not asked for: not converted, not kept
        assert reader.peek(31, format="bgra") is None and reader.peek(33, format="bgra") is None
        assert np.array_equal(reader.peek(32, format="bgra"), truth["bgra"][32])
        # at most half the cache is asked for
        small = VideoReader(path, cache_size=4)
        done.clear()
        small.decode_ahead(range(10), format="gray", ready=lambda i: i == 1 and done.set())
        assert done.wait(30)
        small.close()
        assert small.peek(1, format="gray") is None  # closed: the cache is emptied
    finally:
        reader.close()


def test_fields_are_decoded_ahead_too(tmp_path):
    path = write_video(tmp_path / "v.avi", _textured_frames(6))
    direct = VideoReader(path, fields="top", cache_size=0)
    reader = VideoReader(path, fields="top", cache_size=8)
    done = threading.Event()
    reader.decode_ahead([3, 4, 5], format="gray", ready=lambda i: i == 5 and done.set())
    assert done.wait(30)
    for i in (3, 4, 5):
        assert np.array_equal(reader.peek(i, format="gray"), direct.frame(i, format="gray"))
    assert reader.peek(0, format="gray") is None
    reader.close()
