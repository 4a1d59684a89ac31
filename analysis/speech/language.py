"""Does the recording sound like the eSpeak NG voice it is aligned with?

The warp cost of :func:`~analysis.speech.align.align_utterance` (mean cosine distance of the
features along the warp) is lower when the synthetic speech is in the recording's language:
on the three real English recordings of ``shared/data/speech-textgrid`` it is 0.33-0.45 with
``en-us`` and 0.45-0.53 with ``pt-br``, the English voice lower on every file. An absolute
level alone does not tell (one file's right voice scores like another's wrong one), so
:func:`check_voice` compares the voice used with a few others on the same speech.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from analysis.errors import WorkbenchError
from analysis.speech.threads import single_blas_thread

__all__ = ["OTHER_VOICES", "POOR_SCORE", "MARGIN", "voice_scores", "check_voice"]

OTHER_VOICES = ("pt-br", "en-us", "es", "fr", "de")
"""Voices :func:`check_voice` tries beside the one used."""
POOR_SCORE = 0.5
"""A warp cost above this is a poor alignment whatever the other voices score."""
MARGIN = 0.03
"""Another voice fitting better by more than this warp cost is worth a warning."""
SAMPLE_S = 6.0
"""Speech (seconds, from the start) on which the voices are compared."""


def _sample(x: np.ndarray, sr: int, text: str, voice: str) -> tuple[np.ndarray, str]:
    """The first few seconds of speech of a long recording and their words."""
    from analysis.speech.align import speech_regions
    from analysis.speech.long_audio import MAX_PIECE_S, plan_pieces, word_durations

    regions = speech_regions(x, sr)
    if len(regions) == 0 or regions[-1, 1] - regions[0, 0] <= MAX_PIECE_S:
        return x, text
    words, durations = word_durations(text, voice)
    pieces = plan_pieces(x, sr, words, durations)
    last = 0
    while last + 1 < len(pieces) and pieces[last + 1].end - pieces[0].start <= SAMPLE_S:
        last += 1
    a = max(pieces[0].start - 0.2, 0.0)
    b = pieces[last].end + 0.2
    return (x[int(a * sr):int(np.ceil(b * sr))],
            " ".join(words[pieces[0].first:pieces[last].stop]))


@single_blas_thread
def voice_scores(samples: np.ndarray, sample_rate: int, text: str,
                 voices: Sequence[str], *, sample_voice: str = "pt-br") -> dict[str, float]:
    """Warp cost of aligning `text` with each of `voices` (lower: the speech fits better).

    For a long recording only the first :data:`SAMPLE_S` seconds of speech are used (cut at
    pauses with `sample_voice`'s word durations). A voice that cannot align is left out.

    Returns
    -------
    dict
        Voice name to the median warp cost of its ensemble.
    """
    from analysis.speech.align import AlignSettings, align_utterance

    x = np.asarray(samples, dtype=np.float32)
    if x.ndim == 2:
        x = x.mean(axis=1)
    x, text = _sample(x, int(sample_rate), text, sample_voice)
    one = AlignSettings(rate_factors=(1.0,))
    out = {}
    for v in dict.fromkeys(voices):
        try:
            out[v] = float(np.median(align_utterance(x, sample_rate, text, voice=v,
                                                     settings=one).costs))
        except WorkbenchError:
            continue
    return out


def check_voice(samples: np.ndarray, sample_rate: int, text: str, voice: str, *,
                others: Sequence[str] = OTHER_VOICES, compare: bool = True) -> str | None:
    """A warning when the recording does not sound like `voice`, else None.

    Parameters
    ----------
    samples, sample_rate, text
        The recording and what was said.
    voice : str
        The eSpeak NG voice the alignment used.
    others : sequence of str
        Voices to compare it with.
    compare : bool
        Compare with `others` always (True), or only when `voice` scores poorly.

    Returns
    -------
    str or None
        E.g. "the speech fits eSpeak NG voice en-us better than pt-br (warp cost 0.37 vs
        0.45): is it en-us? (align with --voice en-us)".
    """
    own = voice_scores(samples, sample_rate, text, [voice], sample_voice=voice).get(voice)
    if own is None:
        return None
    poor = own > POOR_SCORE
    if not (compare or poor):
        return None
    scores = voice_scores(samples, sample_rate, text, [v for v in others if v != voice],
                          sample_voice=voice)
    best = min(scores, key=scores.get) if scores else None
    if best is not None and scores[best] < own - MARGIN:
        return (f"the speech fits eSpeak NG voice {best} better than {voice} (warp cost "
                f"{scores[best]:.2f} vs {own:.2f}): is it {best}? (align with --voice "
                f"{best})")
    if poor:
        return (f"the alignment with eSpeak NG voice {voice} fits poorly (warp cost "
                f"{own:.2f}, above {POOR_SCORE:g}): check the text and the language")
    return None
