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
2. *nearest*: otherwise the viseme holding the context nearest to it. The distance of
   two contexts is the sum over the two sides of the distance of the neighbours: 0 the
   same phone, 1 the same viseme group, 2 the same class (vowels: spread [i e ɛ ɪ j],
   open [a ɐ ə], rounded [u o ɔ ʊ w], with their nasals; consonants by place: labial
   [p b m f v], coronal [t d n s z l ɾ ʃ ʒ ʎ ɲ], dorsal [k g ŋ ɣ]), 3 otherwise (a word
   edge is near only to a word edge). A context at distance at most
   :data:`NEAREST_MAX` (3: one side as good as exact and the other anything, or both of
   the same class) is near enough; ties go to the viseme with more members;
3. *largest*: otherwise the phoneme's viseme with the most members.

Neighbours are the adjacent phones of the same word (the corpus contexts are word
internal: a word's first phone has no left neighbour); without word boundaries, the
adjacent phones not separated by a pause.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from analysis.animation.timeline import Timeline, TimedPhone
from analysis.animation.visemedb import Viseme, VisemeSet
from analysis.visemes.tables import GROUP_OF, VISEME_GROUPS, VOWEL_ASSIGNMENT

__all__ = ["Substitution", "Choice", "choose_viseme", "choose_visemes", "context_distance",
           "stand_in", "NEAREST_MAX", "FOREIGN", "CLASSES"]

NEAREST_MAX = 3
"""The largest context distance the *nearest* rule accepts (see the module docstring)."""

CLASSES: dict[str, frozenset[str]] = {
    "spread": frozenset("i ĩ e ẽ ɛ ɪ ɪ̃ j".split()),
    "open": frozenset("a ã ɐ ɐ̃ ə".split()),
    "rounded": frozenset("u ũ o õ ɔ ʊ ʊ̃ w".split()),
    "labial": frozenset("p b m f v".split()),
    "coronal": frozenset("t d n s z l ɾ ʃ ʒ tʃ dʒ ʎ ɲ".split()),
    "dorsal": frozenset("k g ŋ ɣ".split()),
}
"""Neighbour classes of the *nearest* rule: vowels by lip shape, consonants by place."""

_CLASS_OF = {p: c for c, members in CLASSES.items() for p in members}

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


def _side(a: str | None, b: str | None) -> int:
    if a == b:
        return 0
    if a is None or b is None:
        return 3
    ga, gb = GROUP_OF.get(a), GROUP_OF.get(b)
    if ga is not None and ga == gb:
        return 1
    ca, cb = _CLASS_OF.get(a), _CLASS_OF.get(b)
    if ca is not None and ca == cb:
        return 2
    return 3


def context_distance(a: tuple[str | None, str | None], b: tuple[str | None, str | None]) -> int:
    """Distance of two (left, right) contexts, 0-6 (see the module docstring).

    Examples
    --------
    >>> context_distance(("a", "u"), ("a", "u")), context_distance(("a", "ʊ"), ("a", "u"))
    (0, 2)
    >>> context_distance((None, "i"), ("a", "i"))
    3
    """
    return _side(a[0], b[0]) + _side(a[1], b[1])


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


def choose_viseme(phone: str, left: str | None, right: str | None, db: VisemeSet) -> Choice:
    """The viseme of one phone in its context (see the module docstring).

    Parameters
    ----------
    phone : str
        IPA label.
    left, right : str or None
        Neighbours within the word (None at its edges).
    db : VisemeSet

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
    best, best_d = None, None
    for v in candidates:
        if not v.contexts:
            continue
        d = min(context_distance(ctx, c) for c in v.contexts)
        if best is None or d < best_d or (d == best_d and v.members > best.members):
            best, best_d = v, d
    if best is not None and best_d == 0:
        return Choice(best, "exact", phoneme, reason)
    if best is not None and best_d <= NEAREST_MAX:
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
    for i, p in enumerate(phones):
        if p.is_pause:
            out.append(replace(p, viseme="rest", how="rest", target_s=float("nan")))
            continue
        left, right = _neighbours(phones, i)
        c = choose_viseme(p.phone, left, right, db)
        if c.viseme is None:
            out.append(replace(p, viseme="", how="none", target_s=float("nan")))
            subs.append(Substitution(p.phone, p.start_s, "", "", c.reason))
            continue
        out.append(replace(p, viseme=c.viseme.name, how=c.how,
                           target_s=p.start_s + c.viseme.timing * p.duration))
        if c.phoneme != p.phone:
            subs.append(Substitution(p.phone, p.start_s, c.phoneme, c.viseme.name, c.reason))
    return out, subs
