"""The segmentation editor on a short session of eSpeak speech: drag a boundary and undo it,
TextGrid import then export, split/merge/relabel in place, snapping, the view settings
remembered, the automatic alignment from its button, the screenshot command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtTest import QTest

from _gui_helpers import WAIT_MS, drag, make_window, wait_settled
from conftest import write_minimal_session

pytestmark = pytest.mark.gui

WORDS = [[0.40, 0.80, "papa"], [1.20, 1.60, "tite"]]
PHONES = [[0.40, 0.50, "p"], [0.50, 0.62, "a"], [0.62, 0.70, "p"], [0.70, 0.80, "ɐ"],
          [1.20, 1.30, "t"], [1.30, 1.42, "i"], [1.42, 1.50, "t"], [1.50, 1.60, "ɪ"]]


@pytest.fixture
def speech_session(tmp_path):
    """A session of 2 s whose audio is eSpeak saying 'papa' and 'tite' (no segmentation)."""
    from test_speech_align import synthetic_recording

    x, sr, _truth = synthetic_recording(["papa", "tite"])
    folder = write_minimal_session(tmp_path / "speech", n_frames=int(np.ceil(len(x) / sr * 50)))
    sf.write(folder / "audio.wav", x, sr)
    return folder


def _stored(win) -> dict | None:
    return win.session.store.get_segmentation()


def _open(qtbot, tmp_path, folder, segmentation=True):
    win = make_window(qtbot, tmp_path, folder)
    if segmentation:
        win.session.store.put_segmentation({"words": WORDS, "phones": PHONES})
        win.session.results_changed("segmentation")
    from capture_app.widgets.shown import shown

    panel = win.panels["segmentation"]
    win.docks["segmentation"].show()
    win.docks["segmentation"].raise_()
    qtbot.waitExposed(panel.graphics)
    qtbot.waitUntil(lambda: shown(panel), timeout=WAIT_MS)  # (its tab chosen: in its place)
    panel.set_view_range(0.0, 2.0)
    # drawn, and what its layout and a resize queued (a redraw) done: the tests count redraws
    wait_settled(qtbot, lambda: (panel.graphics.viewport().size().toTuple(), panel.view_range()),
                 ready=lambda: not panel.drawing_pending)
    return win, panel


def _phone_starts(win) -> list[float]:
    return [round(p[0], 4) for p in _stored(win)["phones"]]


def test_drag_a_boundary_then_undo(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session)
    before = _stored(win)
    k = 2  # the phones boundary between 'a' and... the start of 'a' at 0.50 s
    line = panel.tiers.lines[("phones", k)]
    assert line.value() == pytest.approx(0.50)
    graphics, vb = panel.graphics, panel.tiers.vb

    def at(t):
        return graphics.mapFromScene(vb.mapViewToScene(QPointF(t, 0.5)))

    # grabbed a few pixels beside the line (the generous grab area), dropped at 0.55 s
    start = at(0.50) + QPoint(4, 0)
    end = at(0.55) + QPoint(4, 0)
    drag(graphics, start, end)
    qtbot.waitUntil(lambda: _stored(win) != before, timeout=2000)
    moved = _stored(win)["phones"]
    assert moved[2][0] == pytest.approx(0.55, abs=2 * (2.0 / vb.width()))
    assert moved[1][1] == moved[2][0]                     # the tiling is kept
    assert win.undo.count() == 1 and "move phones boundary" in win.undo.undoText()
    win.undo_edit()
    assert _stored(win) == before
    assert panel.tiers.lines[("phones", k)].value() == pytest.approx(0.50)
    win.redo_edit()
    assert _stored(win)["phones"][2][0] == pytest.approx(moved[2][0])
    # a re-open shows the edit
    win.session.close()
    assert win.open_session(speech_session)
    assert panel.doc.segmentation.boundaries("phones")[2] == pytest.approx(moved[2][0])


def test_a_drop_redraws_only_the_moved_boundary(qtbot, tmp_path, speech_session):
    """A dropped boundary moves its line, its neighbours' bounds and the two labels beside it;
    the spectrogram is not computed again and the tiers are not rebuilt; an undo redraws."""
    win, panel = _open(qtbot, tmp_path, speech_session)
    tiers = panel.tiers
    computed, redraws = panel.spectrogram.computed, tiers.redraws
    assert tiers.texts[("phones", 2)].pos().x() == pytest.approx(0.56)
    assert panel.move_boundary("phones", 2, 0.55)
    assert panel.spectrogram.computed == computed and tiers.redraws == redraws
    assert _stored(win)["phones"][2][:2] == [pytest.approx(0.55), pytest.approx(0.62)]
    assert panel.doc.segmentation.boundaries("phones")[2] == pytest.approx(0.55)
    assert tiers.lines[("phones", 2)].value() == pytest.approx(0.55)
    assert tiers.texts[("phones", 1)].pos().x() == pytest.approx(0.475)    # p: 0.40-0.55
    assert tiers.texts[("phones", 2)].pos().x() == pytest.approx(0.585)    # a: 0.55-0.62
    assert tiers.lines[("phones", 1)].maxRange[1] == pytest.approx(0.55 - 1e-4)
    assert tiers.lines[("phones", 3)].maxRange[0] == pytest.approx(0.55 + 1e-4)
    assert not panel.doc.segmentation.can_undo          # the model keeps no history of its own
    # the checklist read the segmentation just saved (not parsed again from the project)
    assert win.panels["workflow"].states["segment"] == ("done", "8 phones")
    win.undo_edit()
    assert tiers.redraws == redraws + 1
    assert tiers.lines[("phones", 2)].value() == pytest.approx(0.50)
    assert tiers.texts[("phones", 2)].pos().x() == pytest.approx(0.56)
    assert panel.spectrogram.computed == computed


def test_a_drop_saves_only_what_changed_and_reads_the_checklist_once(qtbot, tmp_path,
                                                                     speech_session,
                                                                     monkeypatch):
    """A drop shares the unchanged rows with the store form before it and encodes only the
    new ones; the project then holds exactly that form (after undo and redo too), and the
    workflow checklist is read once per edit, not once more for the undo stack."""
    from analysis.session import json_rows
    from capture_app import backend

    monkeypatch.setattr(json_rows, "MIN_ROWS", 1)   # this session's tiers are short
    win, panel = _open(qtbot, tmp_path, speech_session)
    from capture_app.widgets.shown import shown

    win.docks["workflow"].raise_()  # the checklist shown (hidden, it is read when shown)
    qtbot.waitUntil(lambda: shown(win.panels["workflow"]), timeout=3000)
    assert panel.move_boundary("phones", 4, 0.71)    # the form is the editor's now (tiled)
    before = panel.doc.data()
    reads = []
    real = backend.workflow_state
    monkeypatch.setattr(backend, "workflow_state", lambda s: reads.append(1) or real(s))
    assert panel.move_boundary("phones", 4, 0.72)
    after = panel.doc.data()
    assert len(reads) == 1
    assert after == backend.segmentation_dict(panel.doc.segmentation)
    shared = [a is b for a, b in zip(before["phones"], after["phones"])]
    assert shared.count(False) == 2 and after["words"] is not before["words"]
    assert all(a is b for a, b in zip(before["words"], after["words"]))
    assert panel.doc._encoder.rows_encoded == 2
    for step in (win.undo_edit, win.redo_edit, win.undo_edit):
        reads.clear()
        step()
        assert len(reads) == 1
        assert _stored(win) == panel.doc.data() == backend.segmentation_dict(
            panel.doc.segmentation)
    assert _stored(win) == before and _stored(win)["phones"][3][1] == pytest.approx(0.71)


def test_refused_drag_changes_nothing(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session)
    before = _stored(win)
    assert not panel.move_boundary("phones", 2, 0.95)      # past its neighbour
    assert _stored(win) == before and win.undo.count() == 0
    assert "not done" in win.messages.messages[-1].text


def test_import_then_export_a_textgrid(qtbot, tmp_path, speech_session):
    from analysis.speech.segmentation import Segmentation
    from analysis.speech.textgrid import read_textgrid, write_textgrid

    win, panel = _open(qtbot, tmp_path, speech_session, segmentation=False)
    duration = panel.doc.duration
    src = write_textgrid(tmp_path / "in.TextGrid",
                         Segmentation(WORDS, PHONES, duration=duration))
    assert panel.import_file(src)
    assert [w[2] for w in _stored(win)["words"]] == ["", "papa", "", "tite", ""]
    out = tmp_path / "out.TextGrid"
    assert panel.export_textgrid(out)
    a, b = read_textgrid(src), read_textgrid(out)
    assert a.names == b.names == ["words", "phones"]
    for name in a.names:
        ea, eb = a.tier(name).entries, b.tier(name).entries
        assert [e[2] for e in ea] == [e[2] for e in eb]
        assert np.array([e[:2] for e in ea]) == pytest.approx(np.array([e[:2] for e in eb]),
                                                               abs=1e-9)
    # Audacity labels replace one tier, keeping the other
    labels = tmp_path / "phones.txt"
    assert panel.export_labels(labels, "phones")
    assert labels.read_text().splitlines()[0].split("\t")[2] == "p"
    win.undo_edit()                                    # the import is undone
    assert _stored(win) is None
    assert panel.import_file(labels)
    assert [p[2] for p in _stored(win)["phones"] if p[2]] == [p[2] for p in PHONES]
    assert not any(w[2] for w in _stored(win)["words"])
    bad = tmp_path / "bad.TextGrid"
    bad.write_text("not a textgrid")
    assert not panel.import_file(bad)
    assert "not imported" in win.messages.messages[-1].text


def test_split_merge_relabel_delete_insert(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session)
    panel.tiers.select("phones", 2)                    # 'a' 0.50-0.62
    win.frames.set_frame(28)                           # 0.56 s
    assert panel.split_at_cursor()
    assert _phone_starts(win)[2:4] == [0.5, 0.56]
    assert [p[2] for p in _stored(win)["phones"]][2:4] == ["a", "a"]
    panel.tiers.select("phones", 2)
    assert panel.merge_selected()
    assert _phone_starts(win)[2:4] == [0.5, 0.62]
    assert _stored(win)["phones"][2][2] == "aa"       # Praat's rule: the labels joined
    # relabel in place: double-click opens the editor on the interval
    editor = panel.edit_label("phones", 2)
    assert editor is not None and editor.isVisible() and editor.text() == "aa"
    editor.selectAll()
    QTest.keyClicks(editor, "a")
    QTest.keyClick(editor, Qt.Key.Key_Return)
    assert _stored(win)["phones"][2][2] == "a"
    # Escape leaves it as it was
    editor = panel.edit_label("phones", 2)
    QTest.keyClicks(editor, "zzz")
    QTest.keyClick(editor, Qt.Key.Key_Escape)
    assert _stored(win)["phones"][2][2] == "a"
    # delete 'tite' from the words; insert it back over a selection
    panel.tiers.select("words", 3)
    assert panel.delete_selected()
    assert [w[2] for w in _stored(win)["words"]] == ["", "papa", ""]
    panel.tiers.select("words", 2)
    panel.set_selection((1.2, 1.6))
    assert panel.insert_selection("tite")
    assert _stored(win)["words"][3][:2] == pytest.approx([1.2, 1.6])
    assert _stored(win)["words"][3][2] == "tite"
    n = win.undo.count()
    assert n == 5                                      # one command each
    for _ in range(n):
        win.undo_edit()
    assert _stored(win) == {"words": WORDS, "phones": PHONES}


def test_snap_to_zero_and_settings_remembered(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session)
    panel.snap.setChecked(True)
    panel.band.setCurrentIndex(1)
    panel.dyn_range.setValue(70)
    assert panel.spectrogram.narrow and panel.spectrogram.dynamic_range_db == 70
    assert panel.move_boundary("phones", 2, 0.5533)
    t = _stored(win)["phones"][2][0]
    x, sr = panel.doc.samples, panel.doc.sample_rate
    k = int(np.floor(t * sr))
    assert abs(t - 0.5533) <= 0.005
    assert np.signbit(x[k]) != np.signbit(x[k + 1])   # between two samples of opposite sign
    win.session.close()
    assert win.open_session(speech_session)
    assert panel.band.currentIndex() == 1 and panel.dyn_range.value() == 70
    assert panel.snap.isChecked()


def test_cursor_linked_both_ways(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session)
    panel.tiers.intervalClicked.emit("phones", 7, 1.35)   # a click on 'i' (1.30-1.42 s)
    assert win.frames.frame == 65
    assert panel.tiers.selected == ("phones", 7)
    panel.set_view_range(0.0, 0.5)
    win.frames.set_frame(80)                               # 1.6 s: the view follows
    x0, x1 = panel.view_range()
    assert x0 <= 1.6 <= x1 and x1 - x0 == pytest.approx(0.5)
    assert all(c.value() == pytest.approx(1.6) for c in panel.cursors)


def test_no_sound_is_said_once(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session)
    if panel.audio.available:
        pytest.skip("this machine has sound output")
    n = len(win.messages.messages)
    panel.tiers.select("words", 1)
    assert not panel.play_interval("words")
    assert panel.last_played == pytest.approx((0.4, 0.8))
    assert not panel.play_selection()
    said = [m.text for m in win.messages.messages[n:]]
    assert len(said) == 1 and "everything else works the same" in said[0]


def test_alignment_from_the_button(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session, segmentation=False)
    panel.align_all_button.click()
    assert panel.worker is not None and panel.cancel_button.isVisibleTo(panel)
    qtbot.waitUntil(lambda: panel.worker is None, timeout=180000)
    stored = _stored(win)
    assert stored is not None, [m.text for m in win.messages.messages[-3:]]
    assert [w[2] for w in stored["words"] if w[2]] == ["papa", "tite"]
    assert [p[2] for p in stored["phones"] if p[2]][:2] == ["p", "a"]
    assert stored.get("aligner")
    assert panel.doc.segmentation.aligner == stored["aligner"]
    # one word again: only its phones change
    panel.tiers.select("words", 3)
    others = [p for p in stored["phones"] if p[1] <= stored["words"][2][1] + 1e-6]
    panel.align_word_button.click()
    qtbot.waitUntil(lambda: panel.worker is None, timeout=180000)
    again = _stored(win)
    assert [p for p in again["phones"] if p[1] <= again["words"][2][1] + 1e-6] == others
    win.undo_edit()
    win.undo_edit()
    assert _stored(win) is None


def test_screenshot_of_the_panel(tmp_path, speech_session):
    from PySide6.QtGui import QImage

    from analysis.session.store import ProjectStore
    from capture_app.main import main

    store = ProjectStore(speech_session / "project.sqlite")
    store.put_segmentation({"words": WORDS, "phones": PHONES})
    store.close()
    out = tmp_path / "segmentation.png"
    assert main([str(speech_session), "--screenshot", str(out), "--panel", "segmentation",
                 "--settings", str(tmp_path / "s.ini")]) == 0
    img = QImage(str(out)).convertToFormat(QImage.Format.Format_RGB32)
    assert img.width() > 400 and img.height() > 200
    bgr = np.frombuffer(img.constBits(), np.uint8).reshape(
        img.height(), img.bytesPerLine() // 4, 4)[:, :img.width(), :3].astype(int)
    # drawn, not only laid out: the tiers' blue boundaries and the spectrogram's dark cells
    # (the audio is read in the background: the screenshot waits for the panel)
    assert np.all(np.abs(bgr - [191, 79, 31]) < 40, axis=2).sum() > 200
    assert (bgr.mean(axis=2) < 80).mean() > 0.01


def test_the_store_form_is_the_models():
    from analysis.speech.segmentation import Segmentation
    from capture_app import backend

    seg = Segmentation(WORDS, PHONES, duration=2.0, aligner="espeak-dtw",
                       confidence=[[0.5, 0.91234], [0.62, 0.2]])
    seg.move_boundary("phones", 3, 0.6)
    assert backend.segmentation_dict(seg) == seg.to_dict()
    plain = Segmentation(WORDS, [], duration=2.0)
    assert backend.segmentation_dict(plain) == plain.to_dict()


def test_next_doubtful_goes_round_the_doubtful_boundaries(qtbot, tmp_path, speech_session):
    win, panel = _open(qtbot, tmp_path, speech_session, segmentation=False)
    win.session.store.put_segmentation({"words": WORDS, "phones": PHONES, "aligner": "x",
                                        "confidence": [[0.5, 0.9], [0.62, 0.2], [1.3, 0.1]]})
    win.session.results_changed("segmentation")
    assert "2 doubtful" in panel.info.text() and "aligned by x" in panel.info.toolTip()
    assert panel.tiers.lines[("phones", 3)].doubtful                # 0.62 s: red
    assert not panel.tiers.lines[("phones", 2)].doubtful            # 0.50 s: sure
    win.frames.set_frame(0)
    assert panel.next_doubtful() == pytest.approx(0.62)
    assert panel.next_doubtful() == pytest.approx(1.30)
    assert panel.next_doubtful() == pytest.approx(0.62)             # round again
    assert panel.tiers.selected == ("phones", 3)


def test_read_only_session_refuses_edits(qtbot, tmp_path, speech_session):
    from analysis.session.store import ProjectStore

    store = ProjectStore(speech_session / "project.sqlite")
    store.put_segmentation({"words": WORDS, "phones": PHONES})
    store.close()
    win = make_window(qtbot, tmp_path)
    assert win.open_session(speech_session, readonly=True)
    panel = win.panels["segmentation"]
    assert not panel.move_boundary("phones", 2, 0.55)
    assert "not done" in win.messages.messages[-1].text
    assert panel.doc.segmentation.boundaries("phones")[2] == pytest.approx(0.5)
    assert win.undo.count() == 0
