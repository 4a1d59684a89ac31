"""Spectrograms for segmenting speech: wide-band and narrow-band, as Praat draws them.

Frames are a strided view of the samples (no copy), windowed and transformed with a real FFT
in single precision, block by block so a whole session fits in memory and the work can report
progress. Pre-emphasis and dynamic range follow Praat's spectrogram view: a tilt of so many dB
per octave around 1 kHz, and a floor so many dB below the maximum.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.fft

from analysis.errors import WorkbenchError
from analysis.progress import Progress, report

__all__ = ["SpectrogramSettings", "Spectrogram", "WIDE_BAND", "NARROW_BAND", "spectrogram",
           "to_image", "frame_view"]


@dataclass(frozen=True)
class SpectrogramSettings:
    """How to compute and show a spectrogram.

    Attributes
    ----------
    window_s : float
        Effective window length in seconds (Praat's "window length"): 0.005 wide-band
        (formants, boundaries), 0.03 narrow-band (harmonics).
    step_s : float
        Time between frames.
    max_freq : float
        Highest frequency kept, Hz (capped at Nyquist).
    window : {"gaussian", "hann"}
        Gaussian is Praat's: physically twice `window_s` long. Hann is `window_s` long.
    dynamic_range_db : float
        Levels more than this below the maximum are drawn white (:func:`to_image`).
    pre_emphasis_db : float
        dB per octave added above 1 kHz (and taken below), as in Praat's view.
    """

    window_s: float = 0.005
    step_s: float = 0.002
    max_freq: float = 5000.0
    window: str = "gaussian"
    dynamic_range_db: float = 50.0
    pre_emphasis_db: float = 6.0

    def with_(self, **changes) -> "SpectrogramSettings":
        """A copy with some settings changed."""
        return replace(self, **changes)


WIDE_BAND = SpectrogramSettings()
NARROW_BAND = SpectrogramSettings(window_s=0.03, step_s=0.005)


@dataclass
class Spectrogram:
    """Power spectrogram in dB.

    Attributes
    ----------
    power_db : (n_frames, n_freqs) float32 ndarray
        10 log10 of the power (pre-emphasis applied), samples taken as -1..1 full scale.
    times : (n_frames,) ndarray
        Centre of each frame, seconds from the start of the samples (plus `t0`).
    freqs : (n_freqs,) ndarray
        Hz, from 0 in steps of ``sample_rate / n_fft``.
    settings : SpectrogramSettings
    """

    power_db: np.ndarray
    times: np.ndarray
    freqs: np.ndarray
    settings: SpectrogramSettings

    @property
    def freq_step(self) -> float:
        """Hz between frequency bins."""
        return float(self.freqs[1] - self.freqs[0]) if len(self.freqs) > 1 else 0.0


def _window(settings: SpectrogramSettings, sr: float) -> np.ndarray:
    if settings.window == "gaussian":
        n = max(int(round(2 * settings.window_s * sr)), 2)
        x = (np.arange(n) + 0.5) / n - 0.5
        edge = np.exp(-12.0)
        w = (np.exp(-48.0 * x * x) - edge) / (1.0 - edge)
    elif settings.window == "hann":
        n = max(int(round(settings.window_s * sr)), 2)
        w = np.hanning(n + 2)[1:-1]
    else:
        raise WorkbenchError(f"unknown spectrogram window {settings.window!r} "
                             "(gaussian or hann)")
    return (w / np.sqrt(np.sum(w * w))).astype(np.float32)


def frame_view(samples: np.ndarray, length: int, hop: int) -> np.ndarray:
    """(n_frames, length) read-only strided view of `samples` (n,), frames `hop` apart."""
    if len(samples) < length:
        return np.zeros((0, length), samples.dtype)
    return np.lib.stride_tricks.sliding_window_view(samples, length)[::hop]


def spectrogram(samples: np.ndarray, sample_rate: float,
                settings: SpectrogramSettings = WIDE_BAND, *, t0: float = 0.0,
                block_frames: int = 4096,
                progress: Progress = None) -> Spectrogram:
    """Short-time power spectrum of mono `samples`.

    Parameters
    ----------
    samples : (n,) ndarray
        Mono audio (any float or integer dtype; integers are scaled to -1..1).
    sample_rate : float
        Hz.
    settings : SpectrogramSettings
        :data:`WIDE_BAND` (5 ms) or :data:`NARROW_BAND` (30 ms), or your own.
    t0 : float
        Time of ``samples[0]``, added to `times`.
    block_frames : int
        Frames transformed per block (memory bound).
    progress : callable, optional
        ``progress(done, total)`` after each block; returning False cancels
        (:class:`analysis.errors.Cancelled`).

    Returns
    -------
    Spectrogram
        ``power_db`` (n_frames, n_freqs); a frame centred at ``times[k]``. The FFT length is
        the next power of two at or above the window length, so the frequency step is
        ``sample_rate / n_fft``.
    """
    x = np.asarray(samples)
    if x.ndim != 1:
        raise WorkbenchError(f"spectrogram needs mono samples, got shape {x.shape}")
    if not sample_rate > 0:
        raise WorkbenchError(f"sample rate must be positive, got {sample_rate}")
    if np.issubdtype(x.dtype, np.integer):
        x = x.astype(np.float32) / float(np.iinfo(x.dtype).max + 1)
    else:
        x = x.astype(np.float32, copy=False)
    w = _window(settings, sample_rate)
    n_win = len(w)
    hop = max(int(round(settings.step_s * sample_rate)), 1)
    n_fft = 1 << int(np.ceil(np.log2(n_win)))
    max_freq = min(settings.max_freq, sample_rate / 2)
    n_freqs = int(np.floor(max_freq * n_fft / sample_rate)) + 1
    freqs = np.arange(n_freqs) * (sample_rate / n_fft)
    # pad half a window each side so the first frame is centred on sample 0
    padded = np.concatenate([np.zeros(n_win // 2, np.float32), x,
                             np.zeros(n_win - n_win // 2, np.float32)])
    frames = frame_view(padded, n_win, hop)
    n_frames = len(frames) if len(x) else 0
    frames = frames[:n_frames]
    out = np.empty((n_frames, n_freqs), np.float32)
    tilt = np.zeros(n_freqs, np.float32)
    if settings.pre_emphasis_db:
        with np.errstate(divide="ignore"):
            tilt[1:] = settings.pre_emphasis_db * np.log2(freqs[1:] / 1000.0)
        tilt[0] = tilt[1] if n_freqs > 1 else 0.0
    total = max(n_frames, 1)
    for a in range(0, n_frames, block_frames):
        b = min(a + block_frames, n_frames)
        spec = scipy.fft.rfft(frames[a:b] * w, n=n_fft, axis=1)[:, :n_freqs]
        power = spec.real * spec.real + spec.imag * spec.imag
        np.log10(power + 1e-20, out=out[a:b])
        out[a:b] *= 10.0
        out[a:b] += tilt
        report(progress, b, total, what="spectrogram cancelled")
    times = t0 + np.arange(n_frames) * (hop / sample_rate)
    return Spectrogram(out, times, freqs, settings)


def to_image(spec: Spectrogram, *, dynamic_range_db: float | None = None,
             max_db: float | None = None) -> np.ndarray:
    """Grey levels for display: (n_frames, n_freqs) float32 in 0..1, 1 at `max_db` (default:
    the maximum of `spec`), 0 at `dynamic_range_db` below it and under (Praat's view)."""
    rng = spec.settings.dynamic_range_db if dynamic_range_db is None else dynamic_range_db
    if not rng > 0:
        raise WorkbenchError(f"dynamic range must be positive, got {rng}")
    top = float(spec.power_db.max()) if max_db is None and spec.power_db.size else (max_db or 0.0)
    img = (spec.power_db - (top - rng)) / rng
    return np.clip(img, 0.0, 1.0, out=img)
