"""The paper's viseme tables (Tables 1 and 2) and the Brazilian Portuguese viseme groups.

One home for what the paper says about visemes, as data: the viseme groups of Section 3,
the context-dependent visemes it found (Table 1, vocalic; Table 2, consonantal, as read in
the cleaned tables of the paper folder, ``paper/tables.md``), and the assignment of the
non-extreme vowels to the nearest vocalic viseme (Section 3.5). The simulator plants these
visemes; the clustering step is checked against them; the inventory names the groups.

Contexts are written as the tables write them, ``[left]C[right]`` with the post-tonic
vowels [ɪ ɐ ʊ] as ``i e u``: ``"pi"`` is word-initial [p] before tonic [i], ``"ipe"`` is [p]
between tonic [i] and post-tonic [ɐ]. Table 1 distinguishes vocalic contexts by the left
neighbour only: ``"ti"`` is [i] after [t]. :data:`ALL` (``"*"``) stands for every context of
the phoneme not listed under another of its visemes.

Viseme names follow the paper: the phoneme and its number (``"p1"``, ``"p2"``...), or the
phoneme alone when it has one viseme (``"a"``, ``"ɐ"``); see :func:`viseme_name`.
"""

from __future__ import annotations

__all__ = [
    "ALL", "VISEME_GROUPS", "GROUP_OF", "PAPER_VISEMES", "PAPER_PHONEME", "POST_TONIC",
    "OCR_LOST", "VOWEL_ASSIGNMENT", "VOCALIC_VISEMES", "VOCALIC_PHONES", "paper_phoneme", "context_label",
    "paper_viseme_of", "paper_contexts", "viseme_name",
]

ALL = "*"
"""A context standing for every context not listed under another viseme of the phoneme."""

VISEME_GROUPS: dict[str, tuple[str, ...]] = {
    "p b m": ("p", "b", "m"),
    "f v": ("f", "v"),
    "t d n": ("t", "d", "n"),
    "s z": ("s", "z"),
    "l": ("l",),
    "ʃ ʒ": ("ʃ", "ʒ", "tʃ", "dʒ"),
    "ʎ ɲ": ("ʎ", "ɲ"),
    "k g": ("k", "g", "ŋ"),
    "ɾ": ("ɾ",),
    "ɣ": ("ɣ",),
    "i ĩ": ("i", "ĩ", "j"),
    "e ẽ": ("e", "ẽ", "ɛ"),
    "a ã": ("a", "ã", "ɐ̃"),
    "o õ": ("o", "õ", "ɔ"),
    "u ũ": ("u", "ũ", "w"),
    "ɪ": ("ɪ", "ɪ̃"),
    "ɐ": ("ɐ", "ə"),
    "ʊ": ("ʊ", "ʊ̃"),
}
"""Brazilian Portuguese viseme groups (paper Section 3), named by their members.

The paper's groups are consonants [p b m] [f v] [t d n] [s z] [l] [ʃ ʒ] [ʎ ɲ] [k g] [ɾ] [ɣ]
and vowels [i ĩ] [e ẽ] [a ã] [o õ] [u ũ]; the post-tonic vowels [ɪ] [ɐ] [ʊ] each have their
own viseme (Table 1). Outside the paper's grouping: [tʃ dʒ] (kept only where not before [i])
go with [ʃ ʒ]; [ŋ] with [k g]; the glides [j] [w] with [i] [u]; [ɛ] with [e] and [ɔ] with [o]
(the paper measured them against the extreme vowels: :data:`VOWEL_ASSIGNMENT`); [ɐ̃] with
[a ã]; the nasal post-tonic vowels with their oral ones; eSpeak's epenthetic schwa (``@-``,
in clusters such as "ritmo") with [ɐ].
"""

GROUP_OF: dict[str, str] = {ipa: name for name, members in VISEME_GROUPS.items()
                            for ipa in members}
"""IPA phone -> the name of its viseme group (:data:`VISEME_GROUPS`)."""


def _split(table: dict[str, str]) -> dict[str, tuple[str, ...]]:
    return {viseme: tuple(contexts.split()) for viseme, contexts in table.items()}


PAPER_VISEMES: dict[str, dict[str, tuple[str, ...]]] = {
    # Table 1: vocalic visemes
    "i": {"i1": (ALL,), "i2": ("ti", "fi")},
    "a": {"a": (ALL,)},
    "u": {"u": (ALL,)},
    "ɪ": {"ɪ": (ALL,)},
    "ɐ": {"ɐ": (ALL,)},
    "ʊ": {"ʊ": (ALL,)},
    # Table 2: consonantal visemes
    "p": _split({"p1": "pi pa ipi ipe ipu api ape apu upe", "p2": "pu upi upu"}),
    "f": _split({"f1": "fi fa ifi ife ifu afi afe", "f2": "fu afu ufi ufe ufu"}),
    "t": _split({"t1": "ti tu iti ite itu ati atu uti ute utu", "t2": "ta ate"}),
    "s": _split({"s1": "si sa isi ise asi ase", "s2": "su isu asu usi use usu"}),
    "l": _split({"l1": "li ili alu uli ule", "l2": "la ile ali ale", "l3": "lu",
                 "l4": "ilu ulu"}),
    "ʃ": _split({"ʃ1": "ʃi ʃa iʃi iʃe iʃu aʃi aʃe aʃu uʃi uʃe", "ʃ2": "ʃu uʃu"}),
    "ʎ": _split({"ʎ1": "ʎi ʎa iʎi iʎe aʎu aʎe", "ʎ2": "ʎu uʎu", "ʎ3": "iʎu"}),
    "k": _split({"k1": "ki iki ike aki uki uke", "k2": "ka ake", "k3": "ku iku aku uku"}),
    "r": _split({"r1": "ɣi ɣa iɾi iɾe aɾi aɾe uɾe", "r2": "ɣu iɾu aɾu uɾi uɾu"}),
}
"""The paper's context-dependent visemes: phoneme -> viseme -> the contexts it was found in.

Tables 1 and 2 as read in ``paper/tables.md``. Every consonant was seen in 12 contexts; the
OCR lost three of [ʎ] (:data:`OCR_LOST`), and [uʎu], which the OCR shows under both ⟨ʎ2⟩ and
⟨ʎ3⟩, is read as ⟨ʎ2⟩. The phoneme /r/ is word-initial [ɣ] and medial [ɾ]
(:data:`PAPER_PHONEME`).
"""

PAPER_PHONEME: dict[str, str] = {"ɣ": "r", "ɾ": "r"}
"""Corpus IPA phones that the tables list under another phoneme's name."""

POST_TONIC: dict[str, str] = {"ɪ": "i", "ɐ": "e", "ʊ": "u"}
"""How the tables write a post-tonic right neighbour in a context."""

OCR_LOST: dict[str, tuple[str, ...]] = {"ʎ": ("aʎi", "uʎi", "uʎe")}
"""Contexts of the corpus whose viseme the OCR of Table 2 lost."""

VOWEL_ASSIGNMENT: dict[str, str] = {"e": "ɐ", "ɛ": "a", "ɔ": "ɐ", "o": "u"}
"""Non-extreme vowels, seen in few contexts, assigned to the nearest vocalic viseme (3.5)."""

VOCALIC_VISEMES: tuple[str, ...] = ("i1", "i2", "a", "u", "ɪ", "ɐ", "ʊ")
"""The visemes of Table 1."""

VOCALIC_PHONES = frozenset(p for p, vs in PAPER_VISEMES.items() if set(vs) <= set(VOCALIC_VISEMES))
"""The phonemes of Table 1."""


def paper_phoneme(phone: str) -> str:
    """The key of `phone` in :data:`PAPER_VISEMES` (``"r"`` for [ɣ] and [ɾ]).

    Examples
    --------
    >>> paper_phoneme("ɾ"), paper_phoneme("p")
    ('r', 'p')
    """
    return PAPER_PHONEME.get(phone, phone)


def context_label(phone: str, left: str | None, right: str | None) -> str:
    """The context of a phone as the tables write it.

    Parameters
    ----------
    phone : str
        IPA label.
    left, right : str or None
        The neighbour phones within the word (None or ``""`` at the word's edges).

    Returns
    -------
    str
        ``left + phone + right`` with a post-tonic right neighbour written ``i e u``.

    Examples
    --------
    >>> context_label("p", "a", "ɐ"), context_label("p", None, "a")
    ('ape', 'pa')
    """
    right = right or ""
    return (left or "") + phone + POST_TONIC.get(right, right)


def paper_viseme_of(phone: str, left: str | None, right: str | None) -> str | None:
    """The viseme the paper's tables give a phone in a context.

    Parameters
    ----------
    phone : str
        IPA label.
    left, right : str or None
        The neighbour phones within the word (None or ``""`` at the word's edges).

    Returns
    -------
    str or None
        The viseme name (``"p1"``, ``"i2"``, ``"ɐ"``...); a non-extreme vowel gets the viseme
        it is assigned to (:data:`VOWEL_ASSIGNMENT`). None for a phone the tables do not
        cover or a context they do not list (:data:`OCR_LOST`).

    Examples
    --------
    >>> paper_viseme_of("p", "u", "ɪ"), paper_viseme_of("i", "t", "ʃ"), paper_viseme_of("o", "s", None)
    ('p2', 'i2', 'u')
    >>> paper_viseme_of("ʎ", "a", "ɪ") is None
    True
    """
    if phone in VOWEL_ASSIGNMENT:
        return VOWEL_ASSIGNMENT[phone]
    visemes = PAPER_VISEMES.get(paper_phoneme(phone))
    if visemes is None:
        return None
    if phone in VOCALIC_PHONES:
        ctx = (left or "") + phone
    else:
        ctx = context_label(phone, left, right)
    default = None
    for viseme, contexts in visemes.items():
        if ctx in contexts:
            return viseme
        if ALL in contexts:
            default = viseme
    return default


def paper_contexts(phone: str) -> dict[str, str]:
    """The contexts Table 2 lists for a consonant, each with its viseme.

    Parameters
    ----------
    phone : str
        A consonant of the tables (``"ɣ"`` and ``"ɾ"`` both give /r/'s contexts).

    Returns
    -------
    dict
        Context label -> viseme name; empty for a phone without listed contexts.

    Examples
    --------
    >>> paper_contexts("t")["ate"]
    't2'
    """
    key = paper_phoneme(phone)
    if key in VOCALIC_PHONES:
        return {}
    return {ctx: viseme for viseme, contexts in PAPER_VISEMES.get(key, {}).items()
            for ctx in contexts}


def viseme_name(phone: str, index: int, count: int) -> str:
    """The paper's name for viseme `index` (from 1) of a phoneme with `count` visemes.

    Examples
    --------
    >>> viseme_name("p", 2, 2), viseme_name("a", 1, 1)
    ('p2', 'a')
    """
    if not 1 <= index <= count:
        raise ValueError(f"viseme index {index} outside 1..{count}")
    return phone if count == 1 else f"{phone}{index}"

