"""Which context-dependent viseme drives each phone (Sections 3.5-3.6 used backwards).

For every phone of a timeline the database viseme is chosen in two steps.

**The phoneme.** A phone the database holds stands for itself. Any other phone is
*substituted*, and the substitution is listed in the output (never dropped):

1. a label with eSpeak NG leftovers (``s#``, stress and length marks) is cleaned;
2. a phone of a viseme group (Section 3, :data:`analysis.visemes.tables.VISEME_GROUPS`)
   takes the first member of its group that the database holds ([b] and [m] -> [p],
   [d] [n] -> [t], [ɲ] -> [ʎ], [ĩ] -> [i], [ɛ] -> [e]...);
3. a vowel whose group the database lacks takes the vocalic viseme the paper assigns
   (:data:`analysis.visemes.tables.VOWEL_ASSIGNMENT`: [e] -> ⟨ɐ⟩, [ɛ] -> ⟨a⟩, [ɔ] -> ⟨ɐ⟩,
   [o] -> ⟨u⟩), a phone of another language a Portuguese stand-in (:data:`FOREIGN`);
4. what is still unknown gets no target (listed too): the trajectory joins its
   neighbours' targets across it.

**The context.** Among the visemes of that phoneme:

1. *exact*: the viseme whose contexts include the phone's (left, right) neighbours;
2. *nearest*: otherwise the viseme holding the context nearest to it, neighbours compared
   by their articulation: the distance in mm between their mean 12-D targets in the
   database (each the members-weighted mean of the visemes of the phoneme that stands for
   it, so phones of one viseme group, [b] and [p], are at distance 0; a word edge is the
   rest posture; a neighbour nothing stands for does not count). The context distance is ``LEFT_WEIGHT * d(left) + d(right)`` with
   :data:`LEFT_WEIGHT` 0.5: anticipation weighs more than perseveration (a rounded right
   neighbour splits most consonants in Table 2; the left one splits only [l] and [ʎ]).
   Ties go to the viseme with more members;
3. *largest*: when no context is within :data:`NEAREST_MAX_MM` (or the visemes list no
   contexts), the phoneme's viseme with the most members.

On the simulated corpus, leaving each word out of the database, the nearest context picks
the planted viseme for 94.5 % of the phones (the class rule it replaced, 0 for the same
phone, 1 the same group, 2 the same vowel class or place, 3 otherwise, for 90 %).

Neighbours are the adjacent phones of the same word (the corpus contexts are word
internal: a word's first phone has no left neighbour); without word boundaries, the
adjacent phones not separated by a pause.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from analysis.animation.timeline import Timeline, TimedPhone
from analysis.animation.visemedb import Viseme, VisemeSet
from analysis.visemes.tables import GROUP_OF, VISEME_GROUPS, VOWEL_ASSIGNMENT

__all__ = ["Substitution", "Choice", "Articulations", "choose_viseme", "choose_visemes",
           "stand_in", "NEAREST_MAX_MM", "LEFT_WEIGHT", "FOREIGN"]

NEAREST_MAX_MM = 12.0
"""The farthest context (mm, :func:`choose_viseme`) the *nearest* rule accepts: about the
distance between the articulations of [a] and [u] on the simulated speaker."""

LEFT_WEIGHT = 0.5
"""Weight of the left neighbour against the right one in the context distance."""

FOREIGN: dict[str, str] = {
    # English (eSpeak NG en / en-us) phones outside the Portuguese inventory
    "θ": "f", "ð": "t", "h": "ɐ", "ɹ": "ɾ", "ʔ": "t", "ɫ": "l", "r": "ɾ", "x": "ɣ",
    "æ": "a", "ɑ": "a", "ɒ": "ɔ", "ʌ": "ɐ", "ɜ": "ɐ", "ɚ": "ɐ", "ɝ": "ɐ", "ɪ̈": "ɪ",
    "y": "u", "ø": "o", "œ": "ɛ",
}
"""Phones of other languages and their Portuguese stand-ins (by lips and jaw)."""

_LEFTOVERS = re.compile(r"[#ˈˌː'%,=0-9/\-]")


@dataclass(frozen=True)
class Substitution:
    """A phone the database does not hold as such, and what drives it instead.

    Attributes
    ----------
    phone : str
        The phone as it came.
    start_s : float
        Its start, s (to find it in the output).
    used : str
        The database phoneme that stands for it (``""`` when none does).
    viseme : str
        The viseme used (``""`` when none could be found).
    reason : str
        In words, e.g. ``"viseme group p b m"``.
    """

    phone: str
    start_s: float
    used: str
    viseme: str
    reason: str


@dataclass(frozen=True)
class Choice:
    """The viseme for one phone: the viseme (None: rest), how, and the phoneme used."""

    viseme: Viseme | None
    how: str
    phoneme: str
    reason: str = ""


class Articulations:
    """Each neighbour's articulation in a database: the members-weighted mean target of the
    visemes of the phoneme that stands for it; a word edge (None) is the rest posture."""

    def __init__(self, db: VisemeSet):
        self.db = db
        self._cache: dict[str | None, np.ndarray | None] = {None: db.rest.reshape(12)}
        self._pairs: dict[tuple[str | None, str | None], float] = {}

    def __call__(self, phone: str | None) -> np.ndarray | None:
        if phone not in self._cache:
            used, _ = stand_in(phone, self.db)
            vs = [v for v in self.db.of_phoneme(used) if "/" not in v.name] if used else []
            vs = vs or (self.db.of_phoneme(used) if used else [])
            if vs:
                m = np.array([max(v.members, 1) for v in vs], dtype=float)
                self._cache[phone] = (np.array([v.target for v in vs]) * m[:, None]).sum(0) / m.sum()
            else:
                self._cache[phone] = None
        return self._cache[phone]

    def distance(self, a: str | None, b: str | None) -> float:
        """12-D distance (mm) between the articulations of two neighbours; 0 when either has
        none in the database (an unknown neighbour tells nothing, so it does not count)."""
        if a == b:
            return 0.0
        key = (a, b)
        d = self._pairs.get(key)
        if d is None:
            ta, tb = self(a), self(b)
            d = 0.0 if ta is None or tb is None else float(np.linalg.norm(ta - tb))
            self._pairs[key] = self._pairs[(b, a)] = d
        return d


def stand_in(phone: str, db: VisemeSet) -> tuple[str, str]:
    """The database phoneme that stands for `phone`, and why (``""`` when it is itself).

    Returns ``("", reason)`` when nothing in the database can stand for it.
    """
    have = db.phonemes
    if phone in have:
        return phone, ""
    reasons = []
    label = _LEFTOVERS.sub("", phone)
    if label != phone:
        reasons.append(f"label cleaned to [{label}]")
        if label in have:
            return label, reasons[0]
    for step in range(3):
        group = GROUP_OF.get(label)
        if group is not None:
            for member in VISEME_GROUPS[group]:
                if member in have:
                    return member, "; ".join(reasons + [f"viseme group {group}"])
            lead = VISEME_GROUPS[group][0]
            if lead in VOWEL_ASSIGNMENT:
                target = VOWEL_ASSIGNMENT[lead]
                hits = [v for v in db.visemes.values() if v.name == target]
                if hits:
                    return hits[0].phoneme, "; ".join(
                        reasons + [f"viseme group {group}", f"vowel [{lead}] assigned to ⟨{target}⟩"])
        if label in FOREIGN:
            reasons.append(f"[{label}] outside the inventory: stand-in [{FOREIGN[label]}]")
            label = FOREIGN[label]
            if label in have:
                return label, "; ".join(reasons)
            continue
        break
    return "", "; ".join(reasons + ["no viseme for it in the database: no target, the "
                                    "neighbours' targets are joined across it"])


def choose_viseme(phone: str, left: str | None, right: str | None, db: VisemeSet, *,
                  articulations: Articulations | None = None) -> Choice:
    """The viseme of one phone in its context (see the module docstring).

    Parameters
    ----------
    phone : str
        IPA label.
    left, right : str or None
        Neighbours within the word (None at its edges).
    db : VisemeSet
    articulations : Articulations, optional
        The neighbours' articulations in `db` (made when not given; pass one to reuse its
        cache over many phones).

    Returns
    -------
    Choice
        ``how`` is ``"exact"``, ``"nearest"`` or ``"largest"`` (``"none"`` with viseme
        None when nothing stands for the phone).
    """
    phoneme, reason = stand_in(phone, db)
    if not phoneme:
        return Choice(None, "none", "", reason)
    candidates = db.of_phoneme(phoneme)
    ctx = (left or None, right or None)
    for v in candidates:
        if ctx in v.contexts:
            return Choice(v, "exact", phoneme, reason)
    art = articulations if articulations is not None else Articulations(db)
    best, best_d = None, np.inf
    for v in candidates:
        for c in v.contexts:
            d = LEFT_WEIGHT * art.distance(ctx[0], c[0]) + art.distance(ctx[1], c[1])
            if d < best_d or (d == best_d and best is not None and v.members > best.members):
                best, best_d = v, d
    if best is not None and best_d <= NEAREST_MAX_MM:
        return Choice(best, "nearest", phoneme, reason)
    largest = max(candidates, key=lambda v: v.members)
    return Choice(largest, "largest", phoneme, reason)


def _neighbours(phones: list[TimedPhone], i: int) -> tuple[str | None, str | None]:
    me = phones[i]

    def near(j: int) -> str | None:
        if not 0 <= j < len(phones):
            return None
        other = phones[j]
        if other.is_pause:
            return None
        if me.word >= 0 or other.word >= 0:
            return other.phone if other.word == me.word else None
        return other.phone

    return near(i - 1), near(i + 1)


def choose_visemes(timeline: Timeline, db: VisemeSet
                   ) -> tuple[list[TimedPhone], list[Substitution]]:
    """The viseme and target instant of every phone of a timeline.

    The target instant is ``start_s + timing * (end_s - start_s)`` with the viseme's
    relative timing (Section 3.6). Pauses are at rest (``viseme "rest"``, target NaN);
    a phone nothing in the database stands for has no viseme (``""``, how ``"none"``,
    target NaN) and is listed.

    Returns
    -------
    phones : list of TimedPhone
        The timeline's phones with ``viseme``, ``target_s`` and ``how`` filled in.
    substitutions : list of Substitution
        Every phone driven by another phoneme's viseme, or left at rest.
    """
    out, subs = [], []
    phones = timeline.phones
    art = Articulations(db)
    for i, p in enumerate(phones):
        if p.is_pause:
            out.append(replace(p, viseme="rest", how="rest", target_s=float("nan")))
            continue
        left, right = _neighbours(phones, i)
        c = choose_viseme(p.phone, left, right, db, articulations=art)
        if c.viseme is None:
            out.append(replace(p, viseme="", how="none", target_s=float("nan")))
            subs.append(Substitution(p.phone, p.start_s, "", "", c.reason))
            continue
        out.append(replace(p, viseme=c.viseme.name, how=c.how,
                           target_s=p.start_s + c.viseme.timing * p.duration))
        if c.phoneme != p.phone:
            subs.append(Substitution(p.phone, p.start_s, c.phoneme, c.viseme.name, c.reason))
    return out, subs
