"""Segmentation model: tiling, edits with undo/redo, checks, store round trip."""

import numpy as np
import pytest

from analysis.errors import WorkbenchError
from analysis.session.store import ProjectStore
from analysis.speech.segmentation import Segmentation, load_segmentation, save_segmentation


def papa(duration=1.0):
    return Segmentation([[0.1, 0.5, "papa"]],
                        [[0.1, 0.2, "p"], [0.2, 0.3, "a"], [0.3, 0.4, "p"], [0.4, 0.5, "ɐ"]],
                        duration=duration)


def test_tiers_tile_the_audio_with_silence():
    seg = papa()
    for tier in ("words", "phones"):
        b = seg.boundaries(tier)
        assert b[0] == 0 and b[-1] == 1.0 and np.all(np.diff(b) > 0)
    assert seg.labels("words") == ["", "papa", ""]
    assert seg.labels("phones") == ["", "p", "a", "p", "ɐ", ""]
    assert seg.problems() == []
    assert Segmentation.from_dict(seg.to_dict()) == seg


@pytest.mark.parametrize("phones, message", [
    ([[0.1, 0.3, "p"], [0.2, 0.4, "a"]], "overlaps"),
    ([[0.3, 0.2, "p"]], "before it starts"),
    ([[0.1, "x", "p"]], "expected"),
    ([[0.1, 0.2, 5]], "not text"),
])
def test_bad_intervals_are_refused(phones, message):
    with pytest.raises(WorkbenchError, match=message):
        Segmentation([], phones)


def test_move_boundary_undo_redo():
    seg = papa()
    changes = []
    seg.connect(changes.append)
    seg.move_boundary("phones", 3, 0.33)
    assert seg.phones[2].end == 0.33 and seg.phones[3].start == 0.33
    assert changes == ["phones"]
    with pytest.raises(WorkbenchError, match="between"):
        seg.move_boundary("phones", 3, 0.19)
    seg.undo()
    assert seg.phones[3].start == 0.3
    seg.redo()
    assert seg.phones[3].start == 0.33
    assert not seg.can_redo and seg.can_undo


def test_word_edge_moves_its_phone_edge():
    seg = papa()
    seg.move_boundary("words", 1, 0.12)
    assert seg.words[1].start == 0.12 and seg.phones[1].start == 0.12
    assert seg.problems() == []
    seg.move_boundary("words", 2, 0.45, linked=False)
    assert seg.problems() == ["phone 'ɐ' at 0.400-0.500 s crosses the word boundary at "
                              "0.450 s"]
    seg.undo()
    seg.undo()
    assert seg == papa()


def test_split_merge_relabel_insert_delete():
    seg = papa()
    seg.split("phones", 2, 0.25, left="a", right="ã")
    assert seg.labels("phones")[1:5] == ["p", "a", "ã", "p"]
    seg.merge("phones", 2)
    assert seg.labels("phones")[1:4] == ["p", "aã", "p"]
    seg.relabel("phones", 2, "a")
    assert seg == papa()
    i = seg.insert("phones", 0.6, 0.7, "m")
    assert seg.phones[i] == type(seg.phones[i])(0.6, 0.7, "m")
    assert "outside every word" in seg.problems()[0]
    seg.delete("phones", i)
    assert seg.labels("phones") == ["", "p", "a", "p", "ɐ", ""]
    with pytest.raises(WorkbenchError, match="crosses"):
        seg.insert("phones", 0.15, 0.25, "x")
    n = 0
    while seg.can_undo:
        seg.undo()
        n += 1
    assert n == 5 and seg == papa()
    while seg.can_redo:
        seg.redo()
    assert seg.labels("phones") == ["", "p", "a", "p", "ɐ", ""]


def test_checks_report_unknown_labels_and_empty_words():
    seg = Segmentation([[0.0, 0.2, "pa"], [0.3, 0.5, "ta"]], [[0.0, 0.1, "p"], [0.1, 0.2, "θ"]])
    found = seg.problems()
    assert any("'ta'" in f and "no phones" in f for f in found)
    assert any("'θ'" in f for f in found)
    assert seg.problems(language="en") == [p for p in found if "no phones" in p]
    with pytest.raises(WorkbenchError):
        seg.check()


def test_store_round_trip(tmp_path):
    seg = papa()
    seg.split("phones", 2, 0.21)
    with ProjectStore(tmp_path / "project.sqlite") as store:
        save_segmentation(store, seg)
    with ProjectStore(tmp_path / "project.sqlite") as store:
        back = load_segmentation(store)
        assert load_segmentation(store, name="other") is None
    assert back == seg and back.to_dict() == seg.to_dict()


def test_replace_tier_is_undoable_and_emits():
    seg = papa()
    seen = []
    seg.connect(seen.append)
    seg.replace("phones", [[0.1, 0.3, "p"], [0.3, 0.5, "a"]], description="align")
    assert seg.labels("phones") == ["", "p", "a", ""] and seg.undo_text() == "align"
    seg.undo()
    assert seg == papa() and seen == ["phones", "all"]
    seg.disconnect(seen.append)
    seg.redo()
    assert seg.labels("phones") == ["", "p", "a", ""] and len(seen) == 2
    with pytest.raises(WorkbenchError, match="no tier"):
        seg.relabel("syllables", 0, "x")


def test_from_truth_json_form_with_rounded_times():
    data = {"words": [[0.0, 0.5, ""], [0.5, 0.812345, "papa"], [0.812345, 1.2, ""]],
            "phones": [[0.0, 0.5, ""], [0.5, 0.6, "p"], [0.6, 0.7, "a"], [0.7, 0.75, "p"],
                       [0.75, 0.812345, "ɐ"], [0.812345, 1.2, ""]]}
    seg = Segmentation.from_dict(data)
    assert seg.to_dict() == data and seg.problems() == []
    assert [p.label for p in seg.phones_of_word(1)] == ["p", "a", "p", "ɐ"]
    assert seg.index_at("phones", 0.65) == 2


def test_saving_keeps_the_replaced_segmentation(tmp_path):
    with ProjectStore(tmp_path / "project.sqlite") as store:
        save_segmentation(store, papa())
        save_segmentation(store, papa())                     # unchanged: nothing kept
        assert store.get_segmentation("previous") is None
        edited = papa()
        edited.move_boundary("phones", 2, 0.22)
        save_segmentation(store, edited, log="hand corrections")
        assert load_segmentation(store, name="previous") == papa()
        assert load_segmentation(store) == edited
        assert any(step == "segment" and "hand" in msg for _, step, msg in store.history())


def test_boundary_near():
    seg = papa()
    assert seg.boundary_near("phones", 0.305, 0.01) == 3
    assert seg.boundary_near("phones", 0.35, 0.01) is None
    assert seg.boundary_near("phones", 0.0, 0.05) is None        # the audio's ends never move
    assert seg.boundary_near("words", 0.49, 0.02) == 2


def test_aligner_and_confidence_are_kept_beside_the_tiers(tmp_path):
    seg = Segmentation(papa().words, papa().phones, duration=1.0, aligner="espeak-dtw",
                       confidence=[[0.2, 0.9], [0.1, 0.8], [0.3, 0.2], [0.4, 0.45]])
    # boundaries 0.0, 0.1, ..., 0.5, 1.0: the ends never have one, 0.5 was not given
    np.testing.assert_allclose(seg.confidence(), [np.nan, 0.8, 0.9, 0.2, 0.45, np.nan, np.nan])
    assert list(seg.doubtful()) == [3, 4]                 # least confident first
    data = seg.to_dict()
    assert data["aligner"] == "espeak-dtw" and len(data["confidence"]) == 4
    with ProjectStore(tmp_path / "project.sqlite") as store:
        save_segmentation(store, seg)
        back = load_segmentation(store)
    assert back.aligner == "espeak-dtw" and back == seg
    np.testing.assert_allclose(back.confidence(), seg.confidence())
    # a boundary a person moved is no longer the aligner's
    back.move_boundary("phones", 3, 0.33)
    assert np.isnan(back.confidence()[3]) and list(back.doubtful()) == [4]
    assert back.copy().aligner == "espeak-dtw"
    # hand-made segmentations have neither record: the store form is unchanged
    assert set(papa().to_dict()) == {"words", "phones"} and papa().aligner is None
    assert np.all(np.isnan(papa().confidence()))
    with pytest.raises(WorkbenchError, match="0..1"):
        Segmentation([], [], duration=1.0, confidence=[[0.5, 1.5]])


def test_info_counts_the_doubtful_boundaries(minimal_session, capsys):
    from analysis.cli import main

    seg = Segmentation(papa().words, papa().phones, duration=1.0, aligner="espeak-dtw",
                       confidence=[[0.2, 0.9], [0.1, 0.8], [0.3, 0.2], [0.4, 0.45]])
    with ProjectStore(minimal_session / "project.sqlite") as store:
        save_segmentation(store, seg)
    assert main(["info", str(minimal_session)]) == 0
    out = capsys.readouterr().out
    assert "1 words, 4 phones, aligned by espeak-dtw: 2 doubtful boundaries" in out
