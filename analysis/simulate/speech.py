"""The simulated speaker's voice: every prompt spoken by eSpeak NG, with pauses between.

The phone timings of eSpeak NG's phoneme events (through
:mod:`analysis.speech.espeak`, mapped to IPA by :mod:`analysis.speech.inventory`)
are the ground-truth segmentation.
"""

from __future__ import annotations

import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from analysis.errors import WorkbenchError
from analysis.simulate.corpus import Word


@dataclass
class SpokenSession:
    """Audio and segmentation of a whole session.

    Attributes
    ----------
    samples : (n,) float32 ndarray
    sample_rate : int
    words : list of (start_s, end_s, word)
        Speech intervals of the words (no silences).
    phones : list of list of (start_s, end_s, ipa)
        Each word's phones, tiling its interval.
    rates, pitches : list of int
        eSpeak rate and pitch of each word.
    """

    samples: np.ndarray
    sample_rate: int
    words: list[tuple[float, float, str]]
    phones: list[list[tuple[float, float, str]]]
    rates: list[int]
    pitches: list[int]

    @property
    def duration(self) -> float:
        """Length of the audio, s."""
        return len(self.samples) / self.sample_rate

    def segmentation(self) -> dict:
        """``{"words": [[s, e, label], ...], "phones": [[s, e, ipa], ...]}`` tiling the audio,
        silences labelled ``""``."""
        words: list[list] = []
        phones: list[list] = []
        t = 0.0
        for (ws, we, label), ph in zip(self.words, self.phones):
            if ws > t:
                words.append([round(t, 6), round(ws, 6), ""])
                phones.append([round(t, 6), round(ws, 6), ""])
            words.append([round(ws, 6), round(we, 6), label])
            phones.extend([round(s, 6), round(e, 6), p] for s, e, p in ph)
            t = we
        if self.duration > t:
            words.append([round(t, 6), round(self.duration, 6), ""])
            phones.append([round(t, 6), round(self.duration, 6), ""])
        return {"words": words, "phones": phones}


def _synthesize_all(requests: list[tuple[str, str, int, int]]) -> list:
    """Synthesize ``(text, voice, rate, pitch)`` requests in order, in this process."""
    from analysis.speech.espeak import synthesize
    return [synthesize(text, voice=voice, rate=rate, pitch=pitch)
            for text, voice, rate, pitch in requests]


def synthesize_fresh(requests: list[tuple[str, str, int, int]]) -> list:
    """Synthesize in a new process, so that the result depends on the requests alone.

    eSpeak NG keeps state between calls (its pitch flutter runs on), so the same
    word comes out a few samples different after other words; a fresh process
    makes a session's speech reproducible from its seed.
    """
    ctx = multiprocessing.get_context("spawn")
    try:
        pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx)
    except OSError as exc:      # no semaphores here (a /dev/shm it cannot write, a sandbox)
        print(f"warning: multiprocessing cannot make its semaphores ({exc}): the speech is "
              "synthesized in this process instead of a fresh one (a word may come out a few "
              "samples different from a run where it can)", file=sys.stderr)
        return _synthesize_all(requests)
    with pool:
        return pool.submit(_synthesize_all, requests).result()


def _word_phones(word: Word, synth) -> list[tuple[float, float, str]]:
    """The synthesis' phones as the corpus' phones, relative to the synthesis start.

    Labels eSpeak emits that are no phone of the word (e.g. the palatalisation
    mark ``;`` after a tonic [i]) are merged into the phone before them.
    """
    spoken = [[p.start_s, p.end_s, p.ipa] for p in synth.phones if p.ipa]
    merged: list[list] = []
    for s, e, ipa in spoken:
        if merged and ipa not in word.phones and len(spoken) > len(word.phones):
            merged[-1][1] = e
        else:
            merged.append([s, e, ipa])
    labels = tuple(p[2] for p in merged)
    if labels != word.phones:
        raise WorkbenchError(f"eSpeak NG spoke {word.word!r} as [{' '.join(labels)}], not the "
                             f"corpus' [{' '.join(word.phones)}]")
    for a, b in zip(merged, merged[1:]):
        a[1] = b[0] = 0.5 * (a[1] + b[0])
    return [(s, e, ipa) for s, e, ipa in merged]


def speak_session(words: list[Word], *, voice: str, rate_wpm: float, rate_jitter: float,
                  pitch: float, pitch_jitter: float, pause_s: tuple[float, float], lead_s: float,
                  rng: np.random.Generator, noise_floor: float = 3e-4) -> SpokenSession:
    """Speak the prompts one by one and lay them out on the session clock.

    Parameters
    ----------
    words : list of Word
    voice : str
        eSpeak NG voice.
    rate_wpm, rate_jitter : float
        Mean rate and relative spread of each word's rate.
    pitch, pitch_jitter : float
        Mean pitch and spread (eSpeak 0-100).
    pause_s : (float, float)
        Range of the silent pause between consecutive words.
    lead_s : float
        Silence before the first word and after the last.
    rng : numpy.random.Generator
    noise_floor : float
        Standard deviation of the room noise added everywhere (full scale 1).

    Returns
    -------
    SpokenSession
    """
    chunks: list[tuple[float, np.ndarray]] = []
    out_words, out_phones, rates, pitches = [], [], [], []
    sr = None
    t = lead_s
    requests = []
    for w in words:
        rate = int(np.clip(round(rate_wpm * (1 + rate_jitter * rng.uniform(-1, 1))), 80, 450))
        pit = int(np.clip(round(pitch + pitch_jitter * rng.uniform(-1, 1)), 0, 100))
        requests.append((w.word, voice, rate, pit))
    syntheses = synthesize_fresh(requests)
    for i, (w, synth, (_, _, rate, pit)) in enumerate(zip(words, syntheses, requests)):
        if sr is None:
            sr = synth.sample_rate
        ph = _word_phones(w, synth)
        speech_start, speech_end = ph[0][0], ph[-1][1]
        a, b = int(round(speech_start * sr)), int(round(speech_end * sr))
        seg = synth.samples[a:b]
        t0 = round(t * sr) / sr
        chunks.append((t0, seg))
        out_words.append((t0, t0 + len(seg) / sr, w.word))
        out_phones.append([(t0 + s - speech_start, t0 + e - speech_start, p) for s, e, p in ph])
        out_phones[-1][-1] = (out_phones[-1][-1][0], out_words[-1][1], out_phones[-1][-1][2])
        rates.append(rate)
        pitches.append(pit)
        t = out_words[-1][1] + (rng.uniform(*pause_s) if i + 1 < len(words) else lead_s)
    sr = sr or 22050
    samples = (noise_floor * rng.standard_normal(int(np.ceil(t * sr)))).astype(np.float32)
    for t0, seg in chunks:
        k = int(round(t0 * sr))
        samples[k:k + len(seg)] += seg
    return SpokenSession(samples=samples, sample_rate=sr, words=out_words, phones=out_phones,
                         rates=rates, pitches=pitches)
