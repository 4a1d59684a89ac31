"""Writing simulated camera frames as lossy H.264 video (PyAV)."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from analysis.errors import WorkbenchError


class VideoEncoder:
    """An H.264 (libx264, yuv420p) video file written frame by frame.

    Parameters
    ----------
    path : str or Path
        Output file (``.mp4``).
    fps : float
    size : (int, int)
        Width and height.
    crf : int
        Constant rate factor (quality; lower is better).
    gop : int
        Keyframe interval in frames (short, so random access stays quick).
    audio : (samples, sample_rate), optional
        A mono float32 sound track (-1..1) starting with the first frame, written as AAC.
    interlaced : bool
        Frames are woven from two fields, top field first; coded as interlaced.
    """

    def __init__(self, path: str | Path, *, fps: float, size: tuple[int, int], crf: int = 18,
                 gop: int = 25, audio: tuple[np.ndarray, int] | None = None,
                 interlaced: bool = False):
        self.path = Path(path)
        self.size = size
        try:
            self._container = av.open(str(self.path), mode="w")
            rate = Fraction(fps).limit_denominator(1001)
            codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
            self._stream = self._container.add_stream(codec, rate=rate)
            self._stream.width, self._stream.height = size
            self._stream.pix_fmt = "yuv420p"
            self._stream.codec_context.gop_size = gop
            if codec == "libx264":
                self._stream.options = {"crf": str(int(crf)), "preset": "veryfast",
                                        "tune": "film", "bf": "0"}
                if interlaced:
                    self._stream.options.update({"flags": "+ildct+ilme", "x264-params": "tff=1"})
            else:
                self._stream.codec_context.bit_rate = 8_000_000
            self._audio = audio
            if audio is not None:
                self._astream = self._container.add_stream("aac", rate=int(audio[1]))
                self._astream.layout = "mono"
        except (av.error.FFmpegError, ValueError) as exc:
            raise WorkbenchError(f"cannot write video: {exc}", path=self.path) from None
        self.frames = 0

    def write(self, yuv: np.ndarray) -> None:
        """Append one ``(h * 3 // 2, w)`` uint8 yuv420p frame."""
        frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder, write the sound track if any, and close the file."""
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        if self._audio is not None:
            samples, rate = self._audio
            samples = np.clip(np.asarray(samples, dtype=np.float32), -1, 1)
            step = 1024
            for i in range(0, len(samples), step):
                chunk = samples[i:i + step]
                frame = av.AudioFrame.from_ndarray(chunk[None, :], format="fltp", layout="mono")
                frame.sample_rate = int(rate)
                frame.pts = i
                for packet in self._astream.encode(frame):
                    self._container.mux(packet)
            for packet in self._astream.encode(None):
                self._container.mux(packet)
        self._container.close()

    def __enter__(self) -> "VideoEncoder":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            try:
                self._container.close()
            except Exception:
                pass
