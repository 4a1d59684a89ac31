"""Frame features of speech for alignment: MFCC, log energy, spectral change.

A small vectorised MFCC: strided frames, Hamming window, power spectrum (real FFT), a mel
filter bank as one matrix product, log with a floor relative to the loudest frame (so the
digital silence of synthetic speech and the room noise of a recording both sit at the floor),
and a DCT-II.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from analysis.errors import WorkbenchError
from analysis.session.audio import resample
from analysis.speech.spectrogram import frame_view

__all__ = ["FeatureSettings", "mel_filterbank", "mfcc", "features", "spectral_change"]


@dataclass(frozen=True)
class FeatureSettings:
    """MFCC settings. Frame ``k`` is centred on sample ``k * hop`` (time ``k * hop_s``)."""

    sample_rate: int = 16000
    hop_s: float = 0.005
    window_s: float = 0.025
    n_mels: int = 30
    n_ceps: int = 13
    fmin: float = 60.0
    fmax: float = 7600.0
    floor_db: float = 60.0
    deltas: bool = True
    accelerations: bool = False
    """Also the deltas of the deltas (delta-deltas)."""


def mel_filterbank(n_mels: int, n_fft: int, sample_rate: float, fmin: float,
                   fmax: float) -> np.ndarray:
    """(n_fft // 2 + 1, n_mels) triangular mel filters (HTK mel scale), unit peak."""
    mel = lambda f: 2595.0 * np.log10(1.0 + np.asarray(f) / 700.0)
    hz = lambda m: 700.0 * (10.0 ** (np.asarray(m) / 2595.0) - 1.0)
    edges = hz(np.linspace(mel(fmin), mel(min(fmax, sample_rate / 2)), n_mels + 2))
    freqs = np.arange(n_fft // 2 + 1) * (sample_rate / n_fft)
    lo, mid, hi = edges[:-2], edges[1:-1], edges[2:]
    f = freqs[:, None]
    up = (f - lo) / (mid - lo)
    down = (hi - f) / (hi - mid)
    return np.clip(np.minimum(up, down), 0.0, None).astype(np.float32)


def _frames(x: np.ndarray, n_win: int, hop: int) -> np.ndarray:
    pad = np.zeros(n_win // 2, np.float32)
    padded = np.concatenate([pad, x, np.zeros(n_win - n_win // 2, np.float32)])
    return frame_view(padded, n_win, hop)[: len(x) // hop + 1]


def mfcc(samples: np.ndarray, settings: FeatureSettings = FeatureSettings()
         ) -> tuple[np.ndarray, np.ndarray]:
    """MFCCs and log energy of mono `samples` at ``settings.sample_rate``.

    Parameters
    ----------
    samples : (n,) float ndarray
    settings : FeatureSettings

    Returns
    -------
    ceps : (n_frames, n_ceps) float32 ndarray
        c0..c(n_ceps-1) of the log mel spectrum.
    log_energy : (n_frames,) float32 ndarray
        dB of each frame's power, floored at ``floor_db`` below the loudest frame.
    """
    s = settings
    x = np.asarray(samples, dtype=np.float32)
    if x.ndim != 1:
        raise WorkbenchError(f"features need mono samples, got shape {x.shape}")
    mel, energy = _mel_energy(x, s)
    top = float(mel.max()) if mel.size else 1.0
    floor = max(top, 1e-20) * 10.0 ** (-s.floor_db / 10.0)
    logmel = np.log(np.maximum(mel, floor))
    ceps = scipy.fft.dct(logmel, type=2, norm="ortho", axis=1)[:, : s.n_ceps]
    etop = float(energy.max()) if energy.size else 1.0
    log_energy = 10.0 * np.log10(np.maximum(energy, max(etop, 1e-20)
                                            * 10.0 ** (-s.floor_db / 10.0)))
    return ceps.astype(np.float32), log_energy.astype(np.float32)


CHUNK_FRAMES = 6000
"""Frames (30 s at a 5 ms hop) whose spectra are computed at once: memory stays that of a
chunk however long the recording."""


def _mel_energy(x: np.ndarray, s: FeatureSettings) -> tuple[np.ndarray, np.ndarray]:
    """(n_frames, n_mels) mel power and (n_frames,) power of the pre-emphasised frames,
    computed :data:`CHUNK_FRAMES` frames at a time (each chunk with a window of context on
    both sides, so the result is that of one pass)."""
    hop = int(round(s.hop_s * s.sample_rate))
    n_win = int(round(s.window_s * s.sample_rate))
    n_fft = 1 << int(np.ceil(np.log2(n_win)))
    x = np.append(x[:1], x[1:] - 0.97 * x[:-1])
    bank = mel_filterbank(s.n_mels, n_fft, s.sample_rate, s.fmin, s.fmax)
    window = np.hamming(n_win).astype(np.float32)
    n_frames = len(x) // hop + 1
    ctx = -(-n_win // hop) * hop                    # context: a window, in whole hops
    mel = np.empty((n_frames, s.n_mels), np.float32)
    energy = np.empty(n_frames, np.float32)
    for f0 in range(0, n_frames, CHUNK_FRAMES):
        f1 = min(f0 + CHUNK_FRAMES, n_frames)
        a = max(f0 * hop - ctx, 0)
        b = min(f1 * hop + ctx, len(x))
        frames = _frames(x[a:b], n_win, hop)[(f0 * hop - a) // hop:][: f1 - f0]
        spec = scipy.fft.rfft(frames * window, n=n_fft, axis=1)
        power = (spec.real ** 2 + spec.imag ** 2).astype(np.float32)
        energy[f0:f0 + len(power)] = power.sum(axis=1)
        mel[f0:f0 + len(power)] = power @ bank
    return mel, energy


def _deltas(x: np.ndarray, width: int = 2) -> np.ndarray:
    """Regression deltas over +-`width` frames (edges repeated)."""
    pad = np.pad(x, ((width, width), (0, 0)), mode="edge")
    n = len(x)
    num = sum(k * (pad[width + k:width + k + n] - pad[width - k:width - k + n])
              for k in range(1, width + 1))
    return num / (2 * sum(k * k for k in range(1, width + 1)))


def features(samples: np.ndarray, sample_rate: int,
             settings: FeatureSettings = FeatureSettings()) -> np.ndarray:
    """Alignment features: c1..c12, normalised log energy, and their deltas, each column
    mean- and variance-normalised over the utterance.

    Parameters
    ----------
    samples : (n,) ndarray
        Mono audio at `sample_rate` (resampled to ``settings.sample_rate``).

    Returns
    -------
    (n_frames, n_features) float32 ndarray
        Frame ``k`` centred at ``k * settings.hop_s`` seconds.
    """
    x = resample(samples, sample_rate, settings.sample_rate)
    ceps, log_e = mfcc(x, settings)
    e = (log_e - log_e.max()) / settings.floor_db
    base = np.column_stack([ceps[:, 1:], e])
    cols = [base, _deltas(base)] if settings.deltas else [base]
    if settings.accelerations:
        cols.append(_deltas(_deltas(base)))
    f = np.column_stack(cols)
    f = (f - f.mean(axis=0)) / (f.std(axis=0) + 1e-6)
    return f.astype(np.float32)


def spectral_change(feats: np.ndarray, *, width: int = 2) -> np.ndarray:
    """(n_frames,) distance between the mean features of the `width` frames after and the
    `width` frames before each frame boundary: high where the spectrum changes, so
    ``change[k]`` scores a boundary at frame ``k``'s centre."""
    n = len(feats)
    c = np.cumsum(np.vstack([np.zeros((1, feats.shape[1]), feats.dtype), feats]), axis=0)
    k = np.arange(n)
    a0, a1 = np.clip(k - width, 0, n), k
    b0, b1 = k, np.clip(k + width, 0, n)
    before = (c[a1] - c[a0]) / np.maximum(a1 - a0, 1)[:, None]
    after = (c[b1] - c[b0]) / np.maximum(b1 - b0, 1)[:, None]
    out = np.linalg.norm(after - before, axis=1)
    out[(a1 - a0) == 0] = 0.0
    out[(b1 - b0) == 0] = 0.0
    return out.astype(np.float32)
