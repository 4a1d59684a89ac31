"""Phonetic inventory: one table mapping IPA, SAMPA and eSpeak NG symbols, and viseme groups.

The Brazilian Portuguese table follows Section 3 of the paper: the consonant viseme groups
[p b m] [f v] [t d n] [s z] [l] [ʃ ʒ] [ʎ ɲ] [k g] [ɾ] [ɣ], the vocalic groups [i ĩ] [e ẽ]
[a ã] [o õ] [u ũ], and the post-tonic vowels [ɪ] [ɐ] [ʊ] (Table 1 gives each its own viseme).
The groups' one home is :data:`analysis.visemes.tables.VISEME_GROUPS`.

eSpeak NG (voice ``pt-br``) writes some segments differently from the corpus. The rules
applied by :func:`espeak_to_ipa` are:

- ``tS`` / ``dZ`` before [i ĩ ɪ j] are the palatalised [t] / [d]: written ``t`` / ``d``;
- ``y`` (and ``I``) is the post-tonic [ɪ], ``&`` is [ɐ], ``U`` is [ʊ];
- ``*`` is the tap [ɾ] (``r``, eSpeak's coda r, too); ``x`` (word-initial r, also medial rr)
  is [ɣ];
- ``l`` followed by ``j`` is [ʎ] (eSpeak gives the ``l`` no duration); ``n^`` is [ɲ];
- a diphthong is one eSpeak event (``aI``, ``EU``...): it is written as two IPA phones, the
  vowel then the post-tonic off-glide ([a ɪ], [ɛ ʊ]); a glide ``w`` / ``j`` after an oral
  vowel and not before one (``sou`` is ``s o w``) is that off-glide too, [ʊ] / [ɪ];
- symbols starting with ``_`` are pauses: the empty label ``""`` (silence);
- ``;`` (eSpeak's palatalisation mark, e.g. after the tonic [i] of ``ía``) is part of the
  phone before it.

Unknown symbols are reported (:class:`UnknownLabelError`, or returned by
:func:`unknown_espeak`), never dropped.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from analysis.errors import WorkbenchError
from analysis.visemes.tables import GROUP_OF, VISEME_GROUPS

__all__ = [
    "Phoneme", "PT_BR", "EN", "VISEME_GROUPS", "SILENCE", "UnknownLabelError",
    "table", "language_of", "parse_espeak", "espeak_to_ipa", "unknown_espeak",
    "viseme_group", "is_vowel", "unknown_ipa", "ipa_to_sampa", "sampa_to_ipa", "arpabet_to_ipa",
]

SILENCE = ""
"""Label of a pause (silence) interval."""

_STRESS = str.maketrans("", "", "'%,=")


@dataclass(frozen=True)
class Phoneme:
    """One row of the inventory.

    Attributes
    ----------
    ipa : str
        IPA label as written in files and the GUI. A diphthong row holds two labels separated
        by a space (``"a ɪ"``): it is written as two phones.
    sampa : str
        X-SAMPA spelling (space-separated for a diphthong row).
    espeak : tuple of str
        eSpeak NG phoneme mnemonics for this segment; a multi-symbol spelling is written with
        spaces (``"l j"`` for [ʎ]).
    group : str
        Viseme group: its members' IPA joined by spaces (``"p b m"``); empty where the
        language has no groups.
    kind : str
        ``"consonant"``, ``"vowel"``, ``"glide"`` or ``"diphthong"``.
    arpabet : str
        ARPAbet spelling (English rows only).
    """

    ipa: str
    sampa: str
    espeak: tuple[str, ...]
    group: str
    kind: str
    arpabet: str = ""

    @property
    def parts(self) -> tuple[str, ...]:
        """The IPA phones this row is written as (two for a diphthong)."""
        return tuple(self.ipa.split(" "))


def _rows(spec: str, kind: str, group_of: dict[str, str] | None = None,
          english: bool = False) -> tuple[Phoneme, ...]:
    rows = []
    for line in spec.strip().splitlines():
        cells = [c.strip() for c in line.split("|")]
        if english:
            ipa, sampa, espeak, arpabet = cells
            group = ""
        else:
            ipa, sampa, espeak = cells
            arpabet = ""
            group = (group_of or {}).get(ipa.split(" ")[0], "")
        rows.append(Phoneme(ipa, sampa, tuple(espeak.split(",")), group, kind, arpabet))
    return tuple(rows)


# ipa | X-SAMPA | eSpeak NG mnemonics (comma-separated alternatives; spaces: a sequence)
_PT_CONSONANTS = """
p  | p  | p
b  | b  | b
m  | m  | m
f  | f  | f
v  | v  | v
t  | t  | t
d  | d  | d
n  | n  | n
s  | s  | s
z  | z  | z
l  | l  | l
ʃ  | S  | S
ʒ  | Z  | Z
tʃ | tS | tS
dʒ | dZ | dZ
ʎ  | L  | l j,L
ɲ  | J  | n^,J
k  | k  | k
g  | g  | g
ŋ  | N  | N
ɾ  | 4  | *,r
ɣ  | G  | x,R
"""
_PT_GLIDES = """
j  | j  | j
w  | w  | w
"""
_PT_VOWELS = """
i  | i  | i,i;
ĩ  | i~ | i~
e  | e  | e
ẽ  | e~ | e~
ɛ  | E  | E
a  | a  | a
ã  | a~ | a~
ɐ̃  | 6~ | &~
o  | o  | o
õ  | o~ | o~
ɔ  | O  | O
u  | u  | u
ũ  | u~ | u~
ɪ  | I  | y,I
ɪ̃  | I~ | y~,I~
ɐ  | 6  | &
ə  | @  | @,@-
ʊ  | U  | U
ʊ̃  | U~ | U~
"""
_PT_DIPHTHONGS = """
a ɪ | a I | aI
a ʊ | a U | aU
e ɪ | e I | eI
e ʊ | e U | eU
ɛ ɪ | E I | EI
ɛ ʊ | E U | EU
o ɪ | o I | oI
o ʊ | o U | ow,oU
ɔ ɪ | O I | OI
ɔ ʊ | O U | Ow,OU
u ɪ | u I | uI
i ʊ | i U | iU
ɐ̃ ʊ̃ | 6~ U~ | &U~
ɐ̃ ɪ̃ | 6~ I~ | &I~
ẽ ɪ̃ | e~ I~ | eI~
õ ɪ̃ | o~ I~ | oI~
"""

PT_BR: tuple[Phoneme, ...] = (
    _rows(_PT_CONSONANTS, "consonant", GROUP_OF) + _rows(_PT_GLIDES, "glide", GROUP_OF)
    + _rows(_PT_VOWELS, "vowel", GROUP_OF) + _rows(_PT_DIPHTHONGS, "diphthong", GROUP_OF))
"""The Brazilian Portuguese inventory: the one IPA / SAMPA / eSpeak NG table."""

# ipa | X-SAMPA | eSpeak NG (en, en-us) | ARPAbet. r-coloured vowels are vowel + ɹ (ARPAbet
# writes them so); English diphthongs stay one phone (ARPAbet AY, AW, EY, OW, OY).
_EN = """
p  | p  | p | P
b  | b  | b | B
t  | t  | t,t2 | T
d  | d  | d,d2 | D
ɾ  | 4  | t#,d# | DX
k  | k  | k | K
g  | g  | g | G
ʔ  | ?  | ? | Q
f  | f  | f | F
v  | v  | v | V
θ  | T  | T | TH
ð  | D  | D | DH
s  | s  | s | S
z  | z  | z | Z
ʃ  | S  | S | SH
ʒ  | Z  | Z | ZH
h  | h  | h | HH
tʃ | tS | tS | CH
dʒ | dZ | dZ | JH
m  | m  | m | M
n  | n  | n,n- | N
ŋ  | N  | N | NG
l  | l  | l,l/2,L | L
ɹ  | r\\ | r,r- | R
w  | w  | w,W | W
j  | j  | j | Y
æ  | { | a,aa | AE
ə  | @ | @,@2,@5,a#,@- | AH
ʌ  | V | V | AH
ɑ  | A | A:,0,A,aa | AA
ɔ  | O | O:,O,0:,O2 | AO
ɛ  | E | E,e,E2,E3 | EH
ɪ  | I | I,I#,I2,i | IH
i  | i | i: | IY
ʊ  | U | U | UH
u  | u | u:,u | UW
ɝ  | 3` | 3:,3 | ER
aɪ | aI | aI | AY
aʊ | aU | aU | AW
eɪ | eI | eI | EY
oʊ | oU | oU,o | OW
ɔɪ | OI | OI | OY
"""
_EN_RHOTIC = """
ɑ ɹ | A r\\ | A@ | AA R
ɔ ɹ | O r\\ | O@,o@ | AO R
ɛ ɹ | E r\\ | e@ | EH R
ɪ ɹ | I r\\ | i@,i@3 | IH R
ʊ ɹ | U r\\ | U@ | UH R
aɪ ɹ | aI r\\ | aI@,aI3 | AY R
aʊ ɹ | aU r\\ | aU@ | AW R
ə l | @ l | @L | AH L
"""

EN: tuple[Phoneme, ...] = (_rows(_EN, "phone", english=True)
                           + _rows(_EN_RHOTIC, "diphthong", english=True))
"""English (eSpeak NG ``en``/``en-us``) symbols, for aligning English recordings."""

_TABLES = {"pt-br": PT_BR, "en": EN}


class UnknownLabelError(WorkbenchError):
    """Labels that the inventory does not know. ``.labels`` lists them in order of appearance."""

    def __init__(self, labels: Sequence[str], what: str = "label", *, path=None, line=None):
        self.labels = list(dict.fromkeys(labels))
        shown = " ".join(repr(s) for s in self.labels)
        super().__init__(f"unknown {what}{'s' if len(self.labels) != 1 else ''}: {shown}",
                         path=path, line=line)


def language_of(voice: str) -> str:
    """The inventory for an eSpeak NG voice name: ``"pt-br"`` for Portuguese, ``"en"`` for
    English voices (``en``, ``en-us``, ``en-gb-x-rp``...).

    Raises
    ------
    WorkbenchError
        For a voice of another language (no table for it).
    """
    v = voice.lower().replace("_", "-")
    if v.startswith("pt"):
        return "pt-br"
    if v.startswith("en"):
        return "en"
    raise WorkbenchError(f"no phoneme inventory for voice {voice!r} (have pt-br and en)")


def table(language: str = "pt-br") -> tuple[Phoneme, ...]:
    """The inventory table of `language` (``"pt-br"`` or ``"en"``)."""
    try:
        return _TABLES[language]
    except KeyError:
        raise WorkbenchError(f"unknown inventory {language!r} (have pt-br and en)") from None


def _espeak_index(language: str) -> tuple[dict[tuple[str, ...], Phoneme], int]:
    cached = _ESPEAK_INDEX.get(language)
    if cached is None:
        index = {}
        for row in table(language):
            for spelling in row.espeak:
                index[tuple(spelling.split(" "))] = row
        cached = (index, max(len(k) for k in index))
        _ESPEAK_INDEX[language] = cached
    return cached


_ESPEAK_INDEX: dict[str, tuple[dict[tuple[str, ...], Phoneme], int]] = {}
_PALATAL_CONTEXT = {"i", "ĩ", "ɪ", "ɪ̃", "j"}
_DEPALATALISE = {"tʃ": "t", "dʒ": "d"}
_MODIFIERS = {";"}
_OFFGLIDE = {"w": "ʊ", "j": "ɪ"}
_ORAL_VOWELS = {"i", "e", "ɛ", "a", "o", "ɔ", "u"}


def parse_espeak(symbols: Sequence[str], *, language: str = "pt-br",
                 corpus: bool = True) -> tuple[list[tuple[int, int, tuple[str, ...]]], list[str]]:
    """Group eSpeak NG symbols into IPA phones.

    Parameters
    ----------
    symbols : sequence of str
        eSpeak NG phoneme mnemonics in order (stress marks are ignored); pauses start with
        ``_``.
    language : {"pt-br", "en"}
        Inventory to use.
    corpus : bool
        Apply the corpus spelling rules (pt-br: palatalised [t d] before [i] written t, d).

    Returns
    -------
    spans : list of (start, stop, ipa)
        ``symbols[start:stop]`` is written as the IPA phones ``ipa`` (one, or two for a
        diphthong; ``("",)`` for a pause; the symbol itself for an unknown one).
    unknown : list of str
        Symbols not in the table, in order, repeats kept.
    """
    index, longest = _espeak_index(language)
    clean = [s.translate(_STRESS) for s in symbols]
    spans: list[tuple[int, int, tuple[str, ...]]] = []
    unknown: list[str] = []
    i = 0
    while i < len(clean):
        s = clean[i]
        if s.startswith("_") or s == "":
            spans.append((i, i + 1, (SILENCE,)))
            i += 1
            continue
        if s in _MODIFIERS and spans and spans[-1][2] != (SILENCE,):
            a, _, ipa = spans[-1]
            spans[-1] = (a, i + 1, ipa)
            i += 1
            continue
        for n in range(min(longest, len(clean) - i), 0, -1):
            row = index.get(tuple(clean[i:i + n]))
            if row is not None:
                spans.append((i, i + n, row.parts))
                i += n
                break
        else:
            unknown.append(s)
            spans.append((i, i + 1, (s,)))
            i += 1
    if corpus and language == "pt-br":
        flat = [p for _, _, ipa in spans for p in ipa]
        k = 0
        for j, (a, b, ipa) in enumerate(spans):
            before = flat[k - 1] if k > 0 else SILENCE
            after = flat[k + len(ipa)] if k + len(ipa) < len(flat) else SILENCE
            if len(ipa) == 1 and ipa[0] in _DEPALATALISE and after in _PALATAL_CONTEXT:
                spans[j] = (a, b, (_DEPALATALISE[ipa[0]],))
            elif len(ipa) == 1 and ipa[0] in _OFFGLIDE and before in _ORAL_VOWELS \
                    and after not in _ORAL_VOWELS:
                spans[j] = (a, b, (_OFFGLIDE[ipa[0]],))
            k += len(ipa)
    return spans, unknown


def espeak_to_ipa(symbols: Sequence[str], *, language: str = "pt-br", corpus: bool = True,
                  strict: bool = True) -> list[str]:
    """IPA phones for a sequence of eSpeak NG symbols.

    Parameters
    ----------
    symbols : sequence of str
        eSpeak NG mnemonics, e.g. ``["p", "a", "p", "&"]``.
    language : {"pt-br", "en"}
    corpus : bool
        Apply the corpus spelling rules (see the module docstring).
    strict : bool
        Raise on unknown symbols; when False, unknown symbols are passed through unchanged
        (use :func:`unknown_espeak` to list them).

    Returns
    -------
    list of str
        IPA labels, ``""`` for pauses.

    Raises
    ------
    UnknownLabelError
        If `strict` and a symbol is not in the table.

    Examples
    --------
    >>> espeak_to_ipa(["p", "a", "p", "&"])
    ['p', 'a', 'p', 'ɐ']
    >>> espeak_to_ipa(["tS", "i", "tS", "y"])
    ['t', 'i', 't', 'ɪ']
    >>> espeak_to_ipa(["p", "a", "l", "j", "&"])
    ['p', 'a', 'ʎ', 'ɐ']
    >>> espeak_to_ipa(["p", "aI"])
    ['p', 'a', 'ɪ']
    """
    spans, unknown = parse_espeak(symbols, language=language, corpus=corpus)
    if unknown and strict:
        raise UnknownLabelError(unknown, "eSpeak NG symbol")
    return [p for _, _, ipa in spans for p in ipa]


def unknown_espeak(symbols: Iterable[str], *, language: str = "pt-br") -> list[str]:
    """eSpeak NG symbols that the `language` table does not know (each once, in order)."""
    _, unknown = parse_espeak(list(symbols), language=language)
    return list(dict.fromkeys(unknown))


def _ipa_rows(language: str) -> dict[str, Phoneme]:
    rows = {}
    for row in table(language):
        if len(row.parts) == 1:
            rows.setdefault(row.ipa, row)
    return rows


def viseme_group(ipa: str) -> str:
    """The Brazilian Portuguese viseme group of an IPA phone, named by its members.

    Parameters
    ----------
    ipa : str
        One IPA label (``""`` for silence gives ``""``).

    Returns
    -------
    str
        E.g. ``"p b m"`` for ``"b"``, ``"ɐ"`` for ``"ɐ"``.

    Raises
    ------
    UnknownLabelError
        For a label outside the inventory.

    Examples
    --------
    >>> viseme_group("m"), viseme_group("ĩ"), viseme_group("ʎ")
    ('p b m', 'i ĩ', 'ʎ ɲ')
    """
    if ipa == SILENCE:
        return SILENCE
    try:
        return GROUP_OF[ipa]
    except KeyError:
        raise UnknownLabelError([ipa], "phone") from None


def is_vowel(ipa: str, *, language: str = "pt-br") -> bool:
    """True for a vowel (or diphthong part) of `language`; False for consonants, glides,
    silence and unknown labels."""
    row = _ipa_rows(language).get(ipa)
    if row is None:
        return False
    if language == "en":
        return row.arpabet in _EN_VOWELS
    return row.kind == "vowel"


_EN_VOWELS = {"AE", "AH", "AA", "AO", "EH", "IH", "IY", "UH", "UW", "ER", "AY", "AW", "EY",
              "OW", "OY"}


def unknown_ipa(labels: Iterable[str], *, language: str = "pt-br") -> list[str]:
    """Labels (IPA) outside the `language` inventory, each once, in order; ``""`` is silence
    and always known."""
    known = _ipa_rows(language)
    return list(dict.fromkeys(lab for lab in labels if lab != SILENCE and lab not in known))


def ipa_to_sampa(labels: Sequence[str], *, language: str = "pt-br") -> list[str]:
    """X-SAMPA spellings of IPA labels. Raises :class:`UnknownLabelError` for unknown ones."""
    rows = _ipa_rows(language)
    bad = [lab for lab in labels if lab != SILENCE and lab not in rows]
    if bad:
        raise UnknownLabelError(bad, "phone")
    return [rows[lab].sampa if lab != SILENCE else SILENCE for lab in labels]


def sampa_to_ipa(labels: Sequence[str], *, language: str = "pt-br") -> list[str]:
    """IPA for X-SAMPA labels. Raises :class:`UnknownLabelError` for unknown ones."""
    rows = {}
    for row in table(language):
        if len(row.parts) == 1:
            rows.setdefault(row.sampa, row.ipa)
    bad = [lab for lab in labels if lab != SILENCE and lab not in rows]
    if bad:
        raise UnknownLabelError(bad, "SAMPA label")
    return [rows[lab] if lab != SILENCE else SILENCE for lab in labels]


def arpabet_to_ipa(labels: Sequence[str]) -> list[str]:
    """IPA for ARPAbet labels (stress digits ignored: ``AA1`` is ``AA``). Raises
    :class:`UnknownLabelError` for unknown ones.

    Examples
    --------
    >>> arpabet_to_ipa(["B", "AA1", "B", "IY0"])
    ['b', 'ɑ', 'b', 'i']
    """
    rows = {}
    for row in EN:
        if len(row.parts) == 1:
            rows.setdefault(row.arpabet, row.ipa)
    stripped = [lab.upper().rstrip("012") for lab in labels]
    bad = [lab for lab, s in zip(labels, stripped) if s and s not in rows]
    if bad:
        raise UnknownLabelError(bad, "ARPAbet label")
    return [rows[s] if s else SILENCE for s in stripped]
