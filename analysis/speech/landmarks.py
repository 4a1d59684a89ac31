"""Boundaries snapped to spectral landmarks, with each phone-class pair's offset learned on the
recording itself.

An aligner's boundary between two classes of phones (a vowel and a stop, a fricative and a
vowel...) sits at a fairly constant offset from the recording's nearest spectral change peak,
the offset depending on the pair (where the models' frames straddle the change) more than on
the token. :func:`landmark_refine` measures that offset for every pair on the recording's
own boundaries (the median over its tokens), then places each boundary at its peak plus its
pair's offset: the pair's convention is kept, the token's scatter around it removed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["phone_class", "landmark_refine"]

_CLASSES = (
    ("vowel", set("aeiouɐəɛɔɪʊæɑʌɝɚœøyɒɜɤɯɨʉ")),
    ("stop", set("pbtdkgʔcɟq")),
    ("fricative", set("fvθðszʃʒhxɣχʁçɸβ")),
    ("nasal", set("mnŋɲɱ")),
    ("approximant", set("lɹɾrʎwjɫɻʋ")),
)


def phone_class(ipa: str) -> str:
    """Coarse manner class of an IPA phone label from its first letter: ``"vowel"``,
    ``"stop"`` (affricates too), ``"fricative"``, ``"nasal"``, ``"approximant"``,
    ``"silence"`` (``""``) or ``"other"``."""
    label = ipa.strip().lstrip("ˈˌ")
    if not label:
        return "silence"
    for name, letters in _CLASSES:
        if label[0] in letters:
            return name
    return "other"


def landmark_refine(times: np.ndarray, left: list[str], right: list[str], change: np.ndarray,
                    hop_s: float, *, half_width_s: float = 0.02, min_tokens: int = 3
                    ) -> np.ndarray:
    """Boundaries moved to their nearest spectral change peak plus their class pair's offset.

    Parameters
    ----------
    times : (k,) ndarray
        Boundary times (s), in order.
    left, right : list of str
        The phone labels on each side of each boundary (``""``: a pause).
    change : (n_frames,) ndarray
        :func:`analysis.speech.features.spectral_change` of the recording (frame ``i`` at
        ``i * hop_s``).
    hop_s : float
    half_width_s : float
        A boundary's peak is the largest change within this of it.
    min_tokens : int
        A class pair with fewer boundaries keeps them where they are.

    Returns
    -------
    (k,) ndarray
        The moved times, each at most `half_width_s` from where it was, in order.
    """
    t = np.asarray(times, dtype=np.float64)
    c = np.asarray(change, dtype=np.float64)
    if t.size == 0 or c.size == 0:
        return t.copy()
    w = max(int(round(half_width_s / hop_s)), 1)
    centre = np.clip(np.round(t / hop_s).astype(np.int64), 0, len(c) - 1)
    offsets = np.arange(-w, w + 1)
    idx = np.clip(centre[:, None] + offsets[None, :], 0, len(c) - 1)
    peak = idx[np.arange(len(t)), np.argmax(c[idx], axis=1)] * hop_s
    d = t - peak
    pairs = np.array([f"{phone_class(a)}|{phone_class(b)}" for a, b in zip(left, right)])
    out = t.copy()
    for pair in np.unique(pairs):
        members = np.flatnonzero(pairs == pair)
        if len(members) >= min_tokens:
            out[members] = peak[members] + np.median(d[members])
    out = np.clip(out, t - half_width_s, t + half_width_s)
    return np.maximum.accumulate(out)
