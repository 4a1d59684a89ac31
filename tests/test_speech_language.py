"""The session's language: session.json, the new-session dialog, align/segment use it, and a
voice that does not fit the speech is warned about."""

import json

import numpy as np
import pytest

from analysis.cli import main as visemes
from analysis.session.manifest import load_session
from analysis.session.store import open_store
from analysis.speech.language import check_voice, voice_scores
from tests.test_speech_align import sentence_recording


def test_english_aligned_as_portuguese_is_warned_about(tmp_path, shared_data, capsys):
    wav = shared_data / "speech-textgrid" / "praatio_bobby.wav"
    out = tmp_path / "bobby.TextGrid"
    assert visemes(["align", str(wav), "bobby ripped the ledger", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: the speech fits eSpeak NG voice en" in err and "better than pt-br" in err
    assert "--voice en" in err and out.exists()
    assert visemes(["align", str(wav), "bobby ripped the ledger", "-o", str(out),
                    "--voice", "en-us"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_portuguese_fits_its_own_voice_best():
    x, sr, _, _ = sentence_recording(["o rato roeu a roupa do rei de roma"])
    scores = voice_scores(x, sr, "o rato roeu a roupa do rei de roma", ["pt-br", "en-us"])
    assert scores["pt-br"] < scores["en-us"]
    assert check_voice(x, sr, "o rato roeu a roupa do rei de roma", "pt-br") is None
    warning = check_voice(x, sr, "o rato roeu a roupa do rei de roma", "en-us")
    assert warning is not None and "better than en-us" in warning


def test_segment_uses_the_session_language(tmp_path, capsys):
    from analysis.simulate import simulate_session
    from analysis.simulate.options import SimulationOptions

    folder = simulate_session(tmp_path / "sim", corpus="papa,tite", seed=3,
                              options=SimulationOptions(image_size=(96, 80)))
    manifest = json.loads((folder / "session.json").read_text(encoding="utf-8"))
    manifest.pop("voice", None)
    (folder / "session.json").write_text(json.dumps(manifest), encoding="utf-8")
    assert load_session(folder).language is None
    assert visemes(["segment", str(folder)]) == 0
    assert "names no language: aligned with eSpeak NG voice pt-br" in capsys.readouterr().err
    manifest["language"] = "en-us"                      # the wrong language, on purpose
    (folder / "session.json").write_text(json.dumps(manifest), encoding="utf-8")
    assert load_session(folder).language == "en-us"
    assert visemes(["segment", str(folder)]) == 0
    captured = capsys.readouterr()
    assert "aligned with eSpeak NG voice en-us" in captured.out
    assert "better than en-us" in captured.err            # and the audio says so
    with open_store(load_session(folder)) as store:
        assert any("voice en-us" in msg for _, step, msg in store.history() if step == "segment")
    manifest["language"] = 7
    (folder / "session.json").write_text(json.dumps(manifest), encoding="utf-8")
    assert visemes(["info", str(folder)]) == 2
    assert "language" in capsys.readouterr().err


def test_new_session_dialog_writes_the_language(qtbot, tmp_path, minimal_session):
    from capture_app.dialogs.new_session import NewSessionDialog

    def dialog(folder, language):
        d = NewSessionDialog()
        qtbot.addWidget(d)
        d.folder.setText(str(folder))
        d.left.setText(str(minimal_session / "left.avi"))
        d.right.setText(str(minimal_session / "right.avi"))
        d.audio.setText(str(minimal_session / "audio.wav"))
        d.helmet.setText(str(minimal_session / "helmet.json"))
        d.language.setCurrentText(language)
        d.create()
        return d

    assert dialog(tmp_path / "pt", "pt-br").language.currentText() == "pt-br"
    assert load_session(tmp_path / "pt").language == "pt-br"
    d = dialog(tmp_path / "en", "en-us")
    assert d.created is not None and load_session(tmp_path / "en").language == "en-us"
    bad = dialog(tmp_path / "xx", "klingon")
    assert bad.created is None and "no voice 'klingon'" in bad.error.text()
    assert not (tmp_path / "xx" / "session.json").exists()
