"""Phoneme inventory: the IPA / SAMPA / eSpeak table, corpus spelling rules, unknown labels."""

import pytest

from analysis.speech import inventory
from analysis.speech.inventory import (UnknownLabelError, arpabet_to_ipa, espeak_to_ipa,
                                       ipa_to_sampa, sampa_to_ipa, unknown_espeak, unknown_ipa,
                                       viseme_group)


@pytest.mark.parametrize("symbols, expected", [
    (["p", "a", "p", "&"], ["p", "a", "p", "ɐ"]),
    (["tS", "i", "tS", "y"], ["t", "i", "t", "ɪ"]),          # palatalised t before i
    (["d", "e", "dZ", "i"], ["d", "e", "d", "i"]),
    (["p", "a", "l", "j", "&"], ["p", "a", "ʎ", "ɐ"]),       # l then j is one [ʎ]
    (["l", "j", "a", "l", "j", "u"], ["ʎ", "a", "ʎ", "u"]),
    (["x", "a", "*", "i"], ["ɣ", "a", "ɾ", "i"]),            # word-initial r, tap
    (["S", "a", "S", "u"], ["ʃ", "a", "ʃ", "u"]),
    (["f", "a", "f", "y"], ["f", "a", "f", "ɪ"]),
    (["p", "aI"], ["p", "a", "ɪ"]),                           # a diphthong is two phones
    (["p", "EU"], ["p", "ɛ", "ʊ"]),
    (["s", "o", "w"], ["s", "o", "ʊ"]),                       # off-glide after a vowel
    (["w", "u"], ["w", "u"]),                                 # on-glide stays a glide
    (["b", "&~", "n^", "U"], ["b", "ɐ̃", "ɲ", "ʊ"]),
    (["_", "p", "a", "_:"], ["", "p", "a", ""]),              # pauses are silence
    (["'p", ",a"], ["p", "a"]),                               # stress marks ignored
    (["i", ";", "&"], ["i", "ɐ"]),                            # ; belongs to the phone before
])
def test_espeak_to_ipa_pt_br(symbols, expected):
    assert espeak_to_ipa(symbols) == expected


def test_tS_not_before_i_stays_an_affricate():
    assert espeak_to_ipa(["tS", "a", "U"]) == ["tʃ", "a", "ʊ"]
    assert espeak_to_ipa(["tS", "i"], corpus=False) == ["tʃ", "i"]


def test_unknown_espeak_symbols_are_reported_not_dropped():
    with pytest.raises(UnknownLabelError) as err:
        espeak_to_ipa(["p", "a", "Q9", "p", "zz"])
    assert err.value.labels == ["Q9", "zz"]
    assert "Q9" in str(err.value)
    kept = espeak_to_ipa(["p", "Q9", "a"], strict=False)
    assert kept == ["p", "Q9", "a"]
    assert unknown_espeak(["p", "Q9", "a", "Q9"]) == ["Q9"]


def test_viseme_groups_of_the_paper():
    groups = {g: set(m) for g, m in inventory.VISEME_GROUPS.items()}
    for members in ("p b m", "f v", "t d n", "s z", "l", "ʃ ʒ", "ʎ ɲ", "k g", "ɾ", "ɣ",
                    "i ĩ", "e ẽ", "a ã", "o õ", "u ũ", "ɪ", "ɐ", "ʊ"):
        assert members in groups
        for ipa in members.split():
            assert viseme_group(ipa) == members
    assert viseme_group("") == ""
    with pytest.raises(UnknownLabelError):
        viseme_group("θ")


def test_every_table_row_has_a_group_and_unique_spellings():
    seen_espeak = {}
    for row in inventory.PT_BR:
        assert row.group, row
        for part in row.parts:
            viseme_group(part)
        for spelling in row.espeak:
            assert spelling not in seen_espeak, (spelling, row, seen_espeak.get(spelling))
            seen_espeak[spelling] = row


def test_sampa_round_trip_and_unknown_ipa():
    ipa = ["p", "a", "ʎ", "ɐ", "ɣ", "ɾ", "ĩ", "ʃ", "ʊ"]
    sampa = ipa_to_sampa(ipa)
    assert sampa == ["p", "a", "L", "6", "G", "4", "i~", "S", "U"]
    assert sampa_to_ipa(sampa) == ipa
    assert unknown_ipa(["p", "", "θ", "a", "θ", "x"]) == ["θ", "x"]
    with pytest.raises(UnknownLabelError):
        ipa_to_sampa(["p", "θ"])


def test_english_symbols():
    assert espeak_to_ipa(["b", "0", "b", "i", "r", "I", "p", "t"], language="en") == \
        ["b", "ɑ", "b", "ɪ", "ɹ", "ɪ", "p", "t"]
    assert espeak_to_ipa(["k", "A@"], language="en") == ["k", "ɑ", "ɹ"]
    assert arpabet_to_ipa(["B", "AA1", "B", "IY0", "R", "IH1", "P", "T", "DH", "AH0", "JH",
                           "ER0", ""]) == \
        ["b", "ɑ", "b", "i", "ɹ", "ɪ", "p", "t", "ð", "ə", "dʒ", "ɝ", ""]
    assert inventory.language_of("en-us") == "en"
    assert inventory.language_of("pt-br") == "pt-br"
    with pytest.raises(inventory.WorkbenchError):
        inventory.language_of("de")
