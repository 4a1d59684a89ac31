"""Recordings of any length: split at pauses, align piece by piece, stitch.

A long recording is cut at its pauses (speech/silence detection): every pause of at least
``min_pause_s`` is taken to fall between two words. A dynamic programme (:func:`assign_words`)
then gives each speech piece a run of consecutive words of the text, the run whose eSpeak NG
duration (scaled to the speaker's rate) best matches the piece; pieces may share a run (a
pause inside a phrase) or be left out as noise. Each run is aligned on its own with
:func:`analysis.speech.align.align_utterance` and the results are stitched. Memory is that of
the longest piece (at most :data:`MAX_PIECE_S` of speech), not of the recording.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from analysis.errors import WorkbenchError
from analysis.progress import Progress, report
from analysis.speech.espeak import synthesize
from analysis.speech.segmentation import Segmentation
from analysis.speech.threads import single_blas_thread

__all__ = ["MAX_PIECE_S", "word_durations", "assign_words", "plan_pieces", "align_long",
           "Piece"]

MAX_PIECE_S = 8.0
"""Longest speech aligned in one piece by :func:`align_long` (seconds)."""


@dataclass(frozen=True)
class Piece:
    """A stretch of the recording and the words said in it.

    Attributes
    ----------
    start, end : float
        Speech extent, seconds.
    first, stop : int
        Words ``first..stop-1`` of the text.
    """

    start: float
    end: float
    first: int
    stop: int


def word_durations(text: str, voice: str) -> tuple[list[str], np.ndarray]:
    """The whitespace-separated words of `text` and their eSpeak NG durations (s, rate 175).

    One synthesis of the whole text; each eSpeak word is credited to the written word that
    holds its spelling (a written word eSpeak says as several, "12", gets their sum).
    """
    tokens = [(m.start(), m.group()) for m in re.finditer(r"\S+", text)]
    if not tokens:
        raise WorkbenchError("align needs the text that was spoken")
    starts = np.array([a for a, _ in tokens])
    dur = np.zeros(len(tokens))
    syn = synthesize(text, voice=voice)
    cursor = 0
    for w in syn.words:
        at = text.find(w.text, cursor) if w.text else -1
        if at < 0:
            continue
        cursor = at + len(w.text)
        k = int(np.searchsorted(starts, at, side="right")) - 1
        dur[max(k, 0)] += w.end_s - w.start_s
    return [t for _, t in tokens], np.maximum(dur, 0.02)


def assign_words(pieces: np.ndarray, expected: np.ndarray, *, max_merge: int = 3,
                 max_words: int = 80, sigma: float = 0.3, skip_cost_per_s: float = 16.0,
                 gap_s: float = 0.2) -> list[tuple[int, int, int, int]]:
    """Give runs of consecutive words to runs of consecutive speech pieces.

    Dynamic programme over (pieces used, words used): a group of 1..`max_merge` pieces takes
    1..`max_words` words at cost ``(log(speech / expected_sum) / s)^2 / 2`` (`speech`: the
    pieces' durations without the pauses between them) with ``s = max(0.1, sigma /
    sqrt(n_words))`` (the sum of many words' durations varies less) plus ``(pause /
    gap_s)^2`` for each pause inside the group (a long pause inside a word is unlikely); a piece may take no word (noise) at `skip_cost_per_s` times its
    duration.
    Vectorised over the words and run lengths.

    Parameters
    ----------
    pieces : (P, 2) ndarray
        Start and end seconds of the speech pieces.
    expected : (N,) ndarray
        Expected duration of each word at the speaker's rate (s).

    Returns
    -------
    list of (first_piece, stop_piece, first_word, stop_word)
        The groups in order, covering all N words.

    Raises
    ------
    WorkbenchError
        When the words cannot be spread over the pieces (more groups than words allow).
    """
    n_p, n_w = len(pieces), len(expected)
    csum = np.concatenate([[0.0], np.cumsum(expected)])
    lengths = np.arange(1, min(max_words, n_w) + 1)
    s = np.maximum(0.1, sigma / np.sqrt(lengths))
    cost = np.full((n_p + 1, n_w + 1), np.inf)
    cost[0, 0] = 0.0
    back = np.full((n_p + 1, n_w + 1, 2), -1, np.int64)
    starts_n = np.arange(n_w + 1)
    length = pieces[:, 1] - pieces[:, 0]
    inner = np.concatenate([[0.0], np.cumsum(((pieces[1:, 0] - pieces[:-1, 1]) / gap_s) ** 2)])
    for p in range(n_p):
        row = cost[p]
        if not np.isfinite(row).any():
            continue
        skip = skip_cost_per_s * length[p]               # a piece of noise
        better = row + skip < cost[p + 1]
        cost[p + 1, better] = row[better] + skip
        back[p + 1, better] = np.column_stack([np.full(better.sum(), p), starts_n[better]])
        for q in range(p + 1, min(p + max_merge, n_p) + 1):
            span = float(np.sum(length[p:q]))
            start = starts_n[:, None] - lengths[None, :]           # (n_w + 1, L) by end
            ok = start >= 0
            st = np.maximum(start, 0)
            e_sum = csum[starts_n][:, None] - csum[st]
            c = (row[st] + 0.5 * (np.log(span / np.maximum(e_sum, 1e-3)) / s) ** 2
                 + inner[q - 1] - inner[p])
            c[~ok] = np.inf
            k = np.argmin(c, axis=1)
            best = c[starts_n, k]
            improve = best < cost[q]
            cost[q, improve] = best[improve]
            back[q, improve, 0] = p
            back[q, improve, 1] = st[starts_n, k][improve]
    if not np.isfinite(cost[n_p, n_w]):
        raise WorkbenchError(f"the {n_w} words of the text cannot be spread over the "
                             f"{n_p} stretches of speech found")
    out = []
    q, m = n_p, n_w
    while q > 0:
        p, n = (int(v) for v in back[q, m])
        if n < m:
            out.append((p, q, n, m))
        q, m = p, n
    return out[::-1]


def plan_pieces(samples: np.ndarray, sample_rate: int, words: Sequence[str],
                durations: np.ndarray, *, min_pause_s: float = 0.15,
                max_piece_s: float = MAX_PIECE_S) -> list[Piece]:
    """Cut a recording at its pauses and say which words each piece holds.

    Pieces longer than `max_piece_s` are cut again at shorter pauses (down to 30 ms).

    Returns
    -------
    list of Piece
        In time order, covering all the words.

    Raises
    ------
    WorkbenchError
        When no speech is found, the text is far too long or short for it (see
        :data:`analysis.speech.align.PLAUSIBLE_RATES`), or some speech runs on longer than
        `max_piece_s` without a pause of 30 ms.
    """
    from analysis.speech.align import PLAUSIBLE_RATES, speech_regions

    regions = speech_regions(samples, sample_rate, min_silence_s=min_pause_s)
    if len(regions) == 0:
        raise WorkbenchError("no speech found in the recording (all silence?)")
    speech_s = float(np.sum(regions[:, 1] - regions[:, 0]))
    needed = 175.0 * float(np.sum(durations)) / max(speech_s, 1e-3)
    if not PLAUSIBLE_RATES[0] <= needed <= PLAUSIBLE_RATES[1]:
        raise WorkbenchError(
            f"the text takes {np.sum(durations):.2f} s to say at eSpeak NG's normal rate but "
            f"the speech found lasts {speech_s:.2f} s (it would be said at {needed:.0f} words "
            "per minute): is it the text of this recording?")
    scale = speech_s / float(np.sum(durations))
    for _ in range(2):
        groups = assign_words(regions, durations * scale)
        ratios = [np.sum(regions[p:q, 1] - regions[p:q, 0]) / np.sum(durations[n:m])
                  for p, q, n, m in groups]
        scale = float(np.median(ratios))
    rate = int(round(sample_rate))
    out: list[Piece] = []
    for p, q, n, m in groups:
        a, b = float(regions[p, 0]), float(regions[q - 1, 1])
        if b - a > max_piece_s and m - n > 1:
            if min_pause_s / 2 < 0.03:
                raise WorkbenchError(f"{b - a:.1f} s of speech from {a:.1f} s without a pause "
                                     f"of 30 ms: too long to align in one piece")
            lo, hi = int(a * rate), int(np.ceil(b * rate))
            inner = plan_pieces(samples[lo:hi], sample_rate, words[n:m], durations[n:m],
                                min_pause_s=min_pause_s / 2, max_piece_s=max_piece_s)
            out += [Piece(lo / rate + i.start, lo / rate + i.end, n + i.first, n + i.stop)
                    for i in inner]
        else:
            out.append(Piece(a, b, n, m))
    return out


@single_blas_thread
def align_long(samples: np.ndarray, sample_rate: int, text: str, *, voice: str = "pt-br",
               settings=None, progress: Progress = None,
               offset_s: float = 0.0, duration: float | None = None) -> Segmentation:
    """Align a recording of any length to its text (see the module docstring).

    Parameters
    ----------
    samples : (n,) float ndarray
        Mono recording.
    sample_rate : int
    text : str
        Everything said, in order.
    voice : str
        eSpeak NG voice.
    settings : AlignSettings, optional
    progress : callable, optional
        ``progress(done_pieces, total_pieces)``; returning False cancels.
    offset_s, duration : float
        Clock of the output (as for :func:`analysis.speech.align.align_utterance`).

    Returns
    -------
    Segmentation

    Raises
    ------
    Cancelled
        When `progress` returns False.
    WorkbenchError
        As :func:`plan_pieces`.
    """
    from analysis.speech.align import FIRST_PASS, AlignSettings, align_utterance

    s = settings or AlignSettings()
    x = np.asarray(samples, dtype=np.float32)
    sr = int(sample_rate)
    words, durations = word_durations(text, voice)
    pieces = plan_pieces(x, sr, words, durations)
    total = len(x) / sr
    edges = np.concatenate([[0.0], [0.5 * (u.end + v.start) for u, v in
                                    zip(pieces[:-1], pieces[1:])], [total]])
    word_rows: list[list] = []
    phone_rows: list[list] = []
    conf: list[np.ndarray] = []
    costs: list[float] = []
    for k, piece in enumerate(pieces):
        a = max(piece.start - s.pad_s - 0.05, edges[k])
        b = min(piece.end + s.pad_s + 0.05, edges[k + 1])
        chunk = x[int(a * sr):int(np.ceil(b * sr))]
        result = align_utterance(chunk, sr, " ".join(words[piece.first:piece.stop]),
                                 voice=voice, settings=s, offset_s=a + offset_s,
                                 duration=b + offset_s)
        word_rows += [[w.start, w.end, w.label] for w in result.segmentation.words if w.label]
        phone_rows += [[p.start, p.end, p.label] for p in result.segmentation.phones
                       if p.label]
        conf.append(result.segmentation.confidence_points())
        costs.append(result.segmentation.warp_cost)
        report(progress, k + 1, len(pieces), what="alignment cancelled")
    return Segmentation(word_rows, phone_rows,
                        duration=total + offset_s if duration is None else duration,
                        aligner=FIRST_PASS, confidence=np.concatenate(conf),
                        warp_cost=float(np.median(costs)))
