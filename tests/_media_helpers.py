"""Real video files for the media, detection and tracking tests, written with PyAV."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_video(path: Path, frames, fps: float = 50.0, *, audio: np.ndarray | None = None,
                rate: int = 16000, codec: str = "mjpeg", quality: int | None = None) -> Path:
    """Encode `frames` ((h, w) or (h, w, 3) uint8, iterable) to `path`, with optional mono audio.

    `codec` "mjpeg" (all intra), "mpeg4" or "libx264" (keyframe every 12 frames, B-frames).
    """
    import av
    from fractions import Fraction

    frames = iter(frames)
    first = np.asarray(next(frames))
    h, w = first.shape[:2]
    with av.open(str(path), "w") as out:
        vs = out.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
        vs.width, vs.height = w, h
        vs.pix_fmt = "yuvj420p" if codec == "mjpeg" else "yuv420p"
        if codec != "mjpeg":
            vs.codec_context.gop_size = 12
            vs.codec_context.max_b_frames = 2
        if quality is not None:
            vs.codec_context.qmin = vs.codec_context.qmax = quality
        if audio is not None:
            aus = out.add_stream("pcm_s16le", rate=rate)
            aus.layout = "mono"
        for picture in _chain(first, frames):
            picture = np.asarray(picture, np.uint8)
            if picture.ndim == 2:
                picture = np.repeat(picture[:, :, None], 3, axis=2)
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(picture), format="rgb24")
            for packet in vs.encode(frame):
                out.mux(packet)
        for packet in vs.encode():
            out.mux(packet)
        if audio is not None:
            pcm = (np.clip(audio, -1, 1) * 32767).astype(np.int16)[None, :]
            aframe = av.AudioFrame.from_ndarray(pcm, format="s16", layout="mono")
            aframe.sample_rate = rate
            for packet in aus.encode(aframe):
                out.mux(packet)
            for packet in aus.encode():
                out.mux(packet)
    return Path(path)


def _chain(first, rest):
    yield first
    yield from rest
