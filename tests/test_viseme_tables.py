"""The paper's viseme tables (analysis/visemes/tables.py): one home, read by the simulator and
the inventory."""

import pytest

from analysis.simulate.articulation import CONSONANT_VISEMES, PLANTED_LOST, viseme_of
from analysis.simulate.corpus import corpus_words
from analysis.speech import inventory
from analysis.visemes import tables
from analysis.visemes.tables import (OCR_LOST, PAPER_VISEMES, VOWEL_ASSIGNMENT, context_label,
                                     paper_contexts, paper_viseme_of, viseme_name)


def _corpus_contexts():
    for w in corpus_words():
        p = w.phones
        for i, ph in enumerate(p):
            yield w, i, ph, (p[i - 1] if i else None), (p[i + 1] if i + 1 < len(p) else None)


def test_every_consonant_has_its_twelve_contexts_less_the_lost():
    """Section 3: every consonant seen in 12 contexts; Table 2 lists them all but OCR_LOST."""
    seen: dict[str, set[str]] = {}
    for _, _, ph, left, right in _corpus_contexts():
        if ph in "ptkfsʃlʎɣɾ":
            seen.setdefault(tables.paper_phoneme(ph), set()).add(context_label(ph, left, right))
    for ph in "pftslʃʎkr":
        listed = [c for cs in PAPER_VISEMES[ph].values() for c in cs]
        assert len(listed) == len(set(listed)), ph
        assert set(listed) | set(OCR_LOST.get(ph, ())) == seen[ph], ph
        assert len(seen[ph]) == 12
    assert set(PAPER_VISEMES["t"]) == {"t1", "t2"} and PAPER_VISEMES["t"]["t2"] == ("ta", "ate")


def test_the_simulator_plants_the_papers_tables():
    """The planted consonant table is Table 2 plus the lost contexts; every phone's planted
    viseme is the paper's but for the non-extreme vowels (planted under their own names, near
    the viseme the paper assigns them) and the lost contexts."""
    paper = {ctx: v for ph in "pftslʃʎkr" for ctx, v in paper_contexts(ph).items()}
    assert CONSONANT_VISEMES == paper | PLANTED_LOST
    assert set(PLANTED_LOST) == set(OCR_LOST["ʎ"])
    n = 0
    for w, i, ph, left, right in _corpus_contexts():
        planted, ctx = viseme_of(w.phones, i)
        if ph in VOWEL_ASSIGNMENT:
            assert planted == ph and paper_viseme_of(ph, left, right) == VOWEL_ASSIGNMENT[ph]
        elif ctx in PLANTED_LOST:
            assert paper_viseme_of(ph, left, right) is None
        else:
            assert paper_viseme_of(ph, left, right) == planted, (w.word, i)
            n += 1
    assert n > 300


@pytest.mark.parametrize("phone, left, right, viseme", [
    ("i", "t", "ʃ", "i2"), ("i", "f", None, "i2"), ("i", "p", "t", "i1"), ("i", None, "p", "i1"),
    ("ɐ", "p", None, "ɐ"), ("a", "k", "p", "a"), ("ɔ", None, "ɐ", "ɐ"), ("ɛ", None, "ʊ", "a"),
    ("p", "u", "ɪ", "p2"), ("p", "u", "ɐ", "p1"), ("ɣ", None, "u", "r2"), ("ɾ", "i", "ɐ", "r1"),
    ("l", "i", "ʊ", "l4"), ("m", "a", "ɐ", None), ("θ", None, None, None),
])
def test_paper_viseme_of(phone, left, right, viseme):
    assert paper_viseme_of(phone, left, right) == viseme


def test_viseme_groups_have_one_home():
    assert inventory.VISEME_GROUPS is tables.VISEME_GROUPS
    for row in inventory.PT_BR:
        assert row.group == tables.GROUP_OF.get(row.parts[0], "")


def test_viseme_names():
    assert [viseme_name("k", j, 3) for j in (1, 2, 3)] == ["k1", "k2", "k3"]
    assert viseme_name("ʊ", 1, 1) == "ʊ"
    with pytest.raises(ValueError, match="outside"):
        viseme_name("p", 3, 2)
    names = {v for vs in PAPER_VISEMES.values() for v in vs}
    for ph, vs in PAPER_VISEMES.items():
        assert list(vs) == [viseme_name(ph, j, len(vs)) for j in range(1, len(vs) + 1)], ph
    assert set(VOWEL_ASSIGNMENT.values()) <= names
