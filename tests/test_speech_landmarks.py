"""Boundaries snapped to spectral landmarks with class-pair offsets learnt on the recording."""

import numpy as np

from analysis.speech.landmarks import landmark_refine, phone_class


def test_phone_classes():
    assert [phone_class(p) for p in ("a", "ɐ̃", "p", "tʃ", "s", "m", "ɹ", "", "ˈa")] == [
        "vowel", "vowel", "stop", "stop", "fricative", "nasal", "approximant", "silence",
        "vowel"]


def test_each_pair_keeps_its_offset_and_loses_its_scatter():
    hop = 0.005
    change = np.zeros(400)
    peaks = np.array([40, 100, 160, 220, 280, 340])
    change[peaks] = 1.0
    # vowel|stop boundaries 10 ms after their peak give or take 5 ms; the fricative|vowel
    # pair has too few tokens and stays
    times = peaks * hop + np.array([0.005, 0.010, 0.015, 0.010, 0.004, -0.003])
    left = ["a", "e", "i", "o", "s", "f"]
    right = ["p", "t", "k", "p", "a", "i"]
    out = landmark_refine(times, left, right, change, hop, half_width_s=0.02, min_tokens=3)
    np.testing.assert_allclose(out[:4], peaks[:4] * hop + 0.010)
    np.testing.assert_allclose(out[4:], times[4:])
    assert np.all(np.abs(out - times) <= 0.02 + 1e-12) and np.all(np.diff(out) >= 0)
