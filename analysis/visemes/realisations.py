"""Phone realisations with stable identities: their place in the corpus.

A realisation is one phone of one spoken word, with its articulatory target
(Section 3.4). Its identity is its place, never its row number in a list of
targets: the index of its word's prompt (the spoken words aligned to the session's
prompts by their labels, so that a word the segmentation lost shifts no other;
:func:`prompt_places`) and the phone's index inside that word, written ``"12.3"``
(the fourth phone of the thirteenth prompt), prefixed by the session's id when
several sessions are pooled (``"day1/12.3"``). Finding the targets again
gives the same identities, so the clustering and a person's decisions, which name
realisations by identity, survive it; :func:`targets_digest` tells when the
targets behind a clustering changed.
"""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Realisation", "realisation_id", "realisations_from_targets", "targets_digest",
           "prompt_places"]


@dataclass(frozen=True)
class Realisation:
    """One phone realisation and its articulatory target.

    Attributes
    ----------
    id : str
        ``"<word_index>.<phone_index>"``, prefixed by ``"<session>/"`` when pooled.
    session : str or None
    word_index, phone_index : int
        The word's place: its prompt's index when the prompts are known, else its place
        among the session's spoken words (-1 for a word matched to no prompt); the phone's
        place in the word.
    word, phone : str
    left, right : str or None
        The neighbour phones within the word (None at its edges).
    start_s, end_s, target_s : float
        The acoustic interval and the target's instant, s.
    target : (12,) ndarray
        x, y, z of P1..P4 in the head frame at `target_s`, mm.
    doubtful : tuple of str
        The fiducials whose positions near the target were not measured (filled over a
        gap, or uncertain): the target's ``filled``; empty for a measured one.
    """

    id: str
    session: str | None
    word_index: int
    phone_index: int
    word: str
    phone: str
    left: str | None
    right: str | None
    start_s: float
    end_s: float
    target_s: float
    target: np.ndarray
    doubtful: tuple[str, ...] = ()

    @property
    def relative_instant(self) -> float:
        """``(target_s - start_s) / (end_s - start_s)`` (Section 3.6); < 0 before the onset."""
        return (self.target_s - self.start_s) / (self.end_s - self.start_s)


def realisation_id(word_index: int, phone_index: int, session: str | None = None) -> str:
    """The identity of a realisation.

    Examples
    --------
    >>> realisation_id(12, 3), realisation_id(0, 1, "day2")
    ('12.3', 'day2/0.1')
    """
    rid = f"{int(word_index)}.{int(phone_index)}"
    return rid if session is None else f"{session}/{rid}"


def _phone_starts(segmentation: dict[str, Any] | None) -> dict[int, list[float]]:
    """Per spoken word index, the starts of its phones (midpoint inside the word), in order."""
    out: dict[int, list[float]] = {}
    if not segmentation:
        return out
    words = [(float(w[0]), float(w[1])) for w in segmentation.get("words", [])
             if str(w[2]).strip()]
    phones = sorted((float(p[0]), float(p[1])) for p in segmentation.get("phones", [])
                    if str(p[2]).strip())
    if not words:
        return out
    starts = np.array([w[0] for w in words])
    for s, e in phones:
        mid = (s + e) / 2
        j = int(np.searchsorted(starts, mid, side="right")) - 1
        if j >= 0 and mid < words[j][1]:
            out.setdefault(j, []).append(s)
    return out


def prompt_places(words: Sequence[str], prompts: Sequence[str]) -> dict[int, int]:
    """The prompt each spoken word is, by aligning the two label sequences.

    A word the segmentation lost, or one spoken twice, shifts the spoken words' indices
    but not their prompts': the identities follow the prompts.

    Parameters
    ----------
    words : sequence of str
        The spoken words' labels, in order (the segmentation's word tier, pauses left out).
    prompts : sequence of str
        The session's prompts, in order.

    Returns
    -------
    dict
        Spoken word index -> prompt index, for the words matched to a prompt.

    Examples
    --------
    >>> prompt_places(["úe", "caque"], ["pipa", "sasse", "úe", "caque"])
    {0: 2, 1: 3}
    """
    from difflib import SequenceMatcher

    norm = [str(w).strip().lower() for w in words]
    want = [str(p).strip().lower() for p in prompts]
    out: dict[int, int] = {}
    for a, b, n in SequenceMatcher(None, norm, want, autojunk=False).get_matching_blocks():
        for k in range(n):
            out[a + k] = b + k
    return out


def realisations_from_targets(records: Sequence[dict[str, Any]],
                              segmentation: dict[str, Any] | None = None, *,
                              session: str | None = None,
                              prompts: Sequence[str] | None = None) -> list[Realisation]:
    """Realisations with identities from target records (``store.get_targets()``).

    Parameters
    ----------
    records : sequence of dict
        Target records (:meth:`analysis.visemes.targets.Target.to_dict`).
    segmentation : dict, optional
        The segmentation the targets were found on (``words``, ``phones``): a phone's
        index is its place among its word's phones there, so a phone left without a
        target does not shift the others. Without it, the place among the word's
        targets.
    session : str, optional
        Prefix of the identities when several sessions are pooled.
    prompts : sequence of str, optional
        The session's prompts: a word's index is then its prompt's
        (:func:`prompt_places`), and a word matched to no prompt is named ``"x<k>"`` by
        its place ``k`` among the spoken words (``"x7.2"``).

    Returns
    -------
    list of Realisation
        In the records' order; phones outside every word (``word_index`` -1) are left out.
    """
    starts = _phone_starts(segmentation)
    place: dict[int, int] | None = None
    if prompts:
        labels = ([str(w[2]) for w in segmentation.get("words", []) if str(w[2]).strip()]
                  if segmentation else [])
        if not labels:
            spoken: dict[int, str] = {}
            for r in records:
                spoken.setdefault(int(r["word_index"]), str(r["word"]))
            labels = [spoken.get(k, "") for k in range(max(spoken, default=-1) + 1)]
        place = prompt_places(labels, prompts)
    by_word: dict[int, list[float]] = defaultdict(list)
    for r in records:
        by_word[int(r["word_index"])].append(float(r["start_s"]))
    out = []
    for r in records:
        w = int(r["word_index"])
        if w < 0:
            continue
        s = float(r["start_s"])
        places = starts.get(w)
        if places:
            j = int(np.argmin(np.abs(np.asarray(places) - s)))
            if abs(places[j] - s) > 1e-6:
                places = None
        if not places:
            places, j = sorted(by_word[w]), sorted(by_word[w]).index(s)
        if place is None:
            rid, word_index = realisation_id(w, j, session), w
        elif w in place:
            rid, word_index = realisation_id(place[w], j, session), place[w]
        else:
            rid = f"x{w}.{j}" if session is None else f"{session}/x{w}.{j}"
            word_index = -1
        out.append(Realisation(
            id=rid, session=session, word_index=word_index, phone_index=j,
            word=str(r["word"]), phone=str(r["phone"]), left=r.get("left"), right=r.get("right"),
            start_s=s, end_s=float(r["end_s"]), target_s=float(r["target_s"]),
            target=np.asarray(r["target"], dtype=float),
            doubtful=tuple(r.get("filled") or ())))
    return out


def targets_digest(realisations: Sequence[Realisation], extra: Any = None) -> str:
    """A digest of the realisations a clustering used (identities, contexts, times, targets).

    Equal digests mean the same inputs; `extra` (JSON-serialisable, e.g. the
    clustering settings) is digested too.
    """
    rows = sorted([r.id, r.phone, r.left, r.right, round(r.start_s, 6), round(r.end_s, 6),
                   round(r.target_s, 6), [round(float(v), 4) for v in r.target],
                   list(r.doubtful)]
                  for r in realisations)
    h = hashlib.sha1(json.dumps(rows, ensure_ascii=False).encode())
    if extra is not None:
        h.update(json.dumps(extra, sort_keys=True, ensure_ascii=False, default=str).encode())
    return h.hexdigest()
