"""Spectrogram: shapes, time/frequency axes, tone peaks, dynamic range, pre-emphasis."""

import numpy as np
import pytest
import soundfile as sf

from analysis.errors import Cancelled, WorkbenchError
from analysis.speech.spectrogram import NARROW_BAND, WIDE_BAND, spectrogram, to_image


@pytest.mark.parametrize("settings", [WIDE_BAND, NARROW_BAND, WIDE_BAND.with_(window="hann")])
@pytest.mark.parametrize("freq", [440.0, 1000.0, 3210.0])
def test_pure_tone_peaks_at_its_bin(settings, freq):
    sr = 16000
    x = 0.5 * np.sin(2 * np.pi * freq * np.arange(sr) / sr)
    spec = spectrogram(x, sr, settings.with_(pre_emphasis_db=0.0))
    hop = round(settings.step_s * sr)
    assert spec.power_db.shape == (sr // hop + 1, len(spec.freqs))
    assert spec.times[1] - spec.times[0] == pytest.approx(settings.step_s)
    assert spec.freqs[-1] <= settings.max_freq
    peak = spec.freqs[np.argmax(spec.power_db[len(spec.times) // 2])]
    assert abs(peak - freq) <= spec.freq_step / 2 + 1e-9


def test_narrow_band_resolves_harmonics_wide_band_does_not():
    sr = 16000
    t = np.arange(sr) / sr
    x = sum(np.sin(2 * np.pi * 120 * k * t) / k for k in range(1, 20))
    narrow, wide = spectrogram(x, sr, NARROW_BAND), spectrogram(x, sr, WIDE_BAND)
    assert narrow.freq_step < 20 < 50 < wide.freq_step
    row = narrow.power_db[len(narrow.times) // 2]
    at = lambda f: row[int(round(f / narrow.freq_step))]
    assert at(240) - at(300) > 15                 # harmonic vs the valley between harmonics


def test_time_axis_follows_a_burst():
    sr = 16000
    x = np.zeros(sr)
    x[8000:8160] = np.random.default_rng(1).standard_normal(160)
    spec = spectrogram(x, sr, WIDE_BAND, t0=2.0)
    loud = spec.times[spec.power_db.max(axis=1) > spec.power_db.max() - 20]
    assert 2.49 < loud.min() and loud.max() < 2.52


def test_image_dynamic_range_and_pre_emphasis():
    sr = 16000
    x = np.random.default_rng(2).standard_normal(sr)          # white noise: flat spectrum
    flat = spectrogram(x, sr, WIDE_BAND.with_(pre_emphasis_db=0.0))
    tilted = spectrogram(x, sr, WIDE_BAND)
    diff = (tilted.power_db - flat.power_db).mean(axis=0)
    k1, k4 = (int(f / flat.freq_step) for f in (1000, 4000))
    assert diff[k4] - diff[k1] == pytest.approx(12.0, abs=0.01)   # two octaves * 6 dB
    img = to_image(flat, dynamic_range_db=30)
    assert img.dtype == np.float32 and img.max() == 1.0 and img.min() >= 0.0
    below = flat.power_db < flat.power_db.max() - 30
    assert np.all(img[below] == 0.0)


def test_integer_samples_real_file_progress_and_errors(shared_data):
    x, sr = sf.read(shared_data / "speech-textgrid" / "praatio_bobby.wav", dtype="int16")
    x = x if x.ndim == 1 else x[:, 0]
    calls = []
    spec = spectrogram(x, sr, WIDE_BAND, block_frames=100,
                       progress=lambda d, n: calls.append((d, n)))
    assert calls[-1][0] == calls[-1][1] == len(spec.times)
    assert spec.times[-1] == pytest.approx(len(x) / sr, abs=WIDE_BAND.step_s)
    with pytest.raises(Cancelled):
        spectrogram(x, sr, WIDE_BAND, block_frames=100, progress=lambda d, n: False)
    with pytest.raises(WorkbenchError, match="mono"):
        spectrogram(np.zeros((10, 2)), sr)
