"""Audio: reading samples (of audio files or the audio inside videos), resampling, and
the delay between two recordings of one sound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.errors import WorkbenchError


def read_audio(path: str | Path, *, mono: bool = True) -> tuple[np.ndarray, int]:
    """Samples of an audio file, or of the audio stream inside a video file.

    Parameters
    ----------
    path : str or Path
    mono : bool
        Average the channels.

    Returns
    -------
    samples : (n,) float32 ndarray, or (n, channels) when not `mono`
        In [-1, 1].
    rate : int
        Samples per second.

    Raises
    ------
    WorkbenchError
        Naming the file when it is missing, unreadable or holds no audio.
    """
    import soundfile as sf

    path = Path(path)
    if not path.is_file():
        raise WorkbenchError("audio file not found", path=path)
    try:
        data, rate = sf.read(str(path), dtype="float32", always_2d=True)
    except (sf.LibsndfileError, RuntimeError, TypeError):
        data, rate = _read_audio_av(path)
    if data.shape[0] == 0:
        raise WorkbenchError("audio stream holds no samples", path=path)
    return (data.mean(axis=1) if mono else data), int(rate)


def _read_audio_av(path: Path) -> tuple[np.ndarray, int]:
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise WorkbenchError(f"not a readable audio file ({exc})", path=path) from None
    try:
        if not container.streams.audio:
            raise WorkbenchError("holds no audio stream", path=path)
        stream = container.streams.audio[0]
        rate = int(stream.codec_context.sample_rate or stream.rate)
        resampler = av.AudioResampler(format="flt", layout="mono", rate=rate)
        chunks = []
        try:
            for frame in container.decode(stream):
                for out in resampler.resample(frame):
                    chunks.append(out.to_ndarray().reshape(-1))
            for out in resampler.resample(None):
                chunks.append(out.to_ndarray().reshape(-1))
        except av.error.FFmpegError as exc:
            raise WorkbenchError(f"audio stream is damaged ({exc})", path=path) from None
    finally:
        container.close()
    data = np.concatenate(chunks) if chunks else np.zeros(0, np.float32)
    return data.astype(np.float32)[:, None], rate


def has_audio(path: str | Path) -> bool:
    """Whether a media file carries an audio stream (False for an unreadable file)."""
    import av

    try:
        with av.open(str(path)) as container:
            return bool(container.streams.audio)
    except (av.error.FFmpegError, OSError):
        return False


@dataclass(frozen=True)
class OffsetEstimate:
    """Delay between two recordings of the same sound.

    Attributes
    ----------
    lag_s : float
        ``t_reference - t_other``: how much later a sound occurs in the
        reference than in the other recording, in seconds (sub-sample, by a
        parabola through the correlation peak).
    frames : int
        `lag_s` in frames, rounded: the other camera's ``start_frame`` minus
        the reference's.
    score : float
        Normalised correlation at the peak (about 1 for the same signal, near 0
        for unrelated ones).
    """

    lag_s: float
    frames: int
    score: float


def estimate_lag(reference: np.ndarray, other: np.ndarray, rate: int, *, fps: float,
                 max_lag_s: float | None = None) -> OffsetEstimate:
    """Delay between two recordings of one sound, by cross-correlation.

    Parameters
    ----------
    reference, other : (n,) ndarray
        Mono samples at the same `rate`.
    rate : int
        Samples per second.
    fps : float
        Frame rate used to express the lag in frames.
    max_lag_s : float, optional
        Search only lags up to this magnitude.

    Returns
    -------
    OffsetEstimate
    """
    from scipy import signal

    a = np.asarray(reference, dtype=np.float64).ravel()
    b = np.asarray(other, dtype=np.float64).ravel()
    if a.size < 2 or b.size < 2:
        raise WorkbenchError("audio too short to estimate an offset")
    a = a - a.mean()
    b = b - b.mean()
    norm = math.sqrt(float(a @ a) * float(b @ b))
    if norm == 0:
        raise WorkbenchError("audio is silent: cannot estimate the offset; set it by hand")
    corr = signal.correlate(a, b, mode="full", method="fft") / norm
    lags = signal.correlation_lags(a.size, b.size, mode="full")
    if max_lag_s is not None:
        keep = np.abs(lags) <= max_lag_s * rate
        corr, lags = corr[keep], lags[keep]
    i = int(np.argmax(corr))
    shift = 0.0
    if 0 < i < corr.size - 1:
        y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            shift = 0.5 * (y0 - y2) / denom
    lag_s = (lags[i] + shift) / rate
    return OffsetEstimate(lag_s=float(lag_s), frames=int(round(lag_s * fps)), score=float(corr[i]))


def resample(samples: np.ndarray, rate: int, target: int) -> np.ndarray:
    """Polyphase resampling of mono `samples` from `rate` to `target` Hz.

    Parameters
    ----------
    samples : (n,) ndarray
    rate, target : int
        Sample rates, Hz.

    Returns
    -------
    (m,) float32 ndarray
        About ``n * target / rate`` samples; `samples` as float32 when the rates are equal.

    Examples
    --------
    >>> resample(np.zeros(8000), 8000, 16000).shape
    (16000,)
    """
    x = np.asarray(samples, dtype=np.float32)
    if int(rate) == int(target):
        return x
    from scipy import signal

    g = math.gcd(int(rate), int(target))
    return signal.resample_poly(x, int(target) // g, int(rate) // g).astype(np.float32)


def sound_source(session) -> Path:
    """The file a session's sound comes from: its audio file, else the first camera's video.

    Raises
    ------
    WorkbenchError
        When the session has neither (an imported session without sound).
    """
    source = session.audio
    if source is None:
        source = next((c.video for c in session.cameras.values()), None)
    if source is None:
        raise WorkbenchError("the session has no audio", path=session.folder)
    return Path(source)
