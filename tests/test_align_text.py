"""visemes align takes the text however its words are separated (issue 15)."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from analysis.cli import main as visemes
from analysis.speech.align import phrase_text
from analysis.speech.textgrid import read_textgrid

WORDS = ["tite", "quica", "susso", "lala", "tuto", "lila"]


def test_words_said_one_by_one_are_joined_by_commas():
    pauses = np.array([[0.1 + i, 0.5 + i] for i in range(6)])
    assert phrase_text("tite quica\nsusso\tlala  tuto lila", pauses) == \
        "tite, quica, susso, lala, tuto, lila"
    assert phrase_text("tite; quica. susso", pauses[:3]) == "tite, quica, susso"
    one_breath = np.array([[0.1, 2.5]])
    assert phrase_text("o gato subiu no telhado", one_breath) == "o gato subiu no telhado"
    assert phrase_text("guarda-chuva", pauses) == "guarda-chuva"


@pytest.fixture(scope="module")
def prompts_wav(tmp_path_factory):
    """The prompts said one by one with pauses, as the sample session's speaker does."""
    from analysis.speech.espeak import synthesize

    pieces, rate = [], None
    for word in WORDS:
        syn = synthesize(word, voice="pt-br", rate=150)
        rate = syn.sample_rate
        pieces += [np.zeros(int(0.45 * rate), np.float32), syn.samples.astype(np.float32)]
    pieces.append(np.zeros(int(0.45 * rate), np.float32))
    path = tmp_path_factory.mktemp("align") / "prompts.wav"
    sf.write(path, np.concatenate(pieces), rate)
    return path


@pytest.mark.parametrize("sep", [" ", "\n", ", ", "  \t"])
def test_align_takes_plain_words_as_text(prompts_wav, tmp_path, capsys, sep):
    out = tmp_path / "out.TextGrid"
    assert visemes(["align", str(prompts_wav), sep.join(WORDS), "-o", str(out), "--voice",
                    "pt-br"]) == 0, capsys.readouterr().err
    words = [e[2] for e in read_textgrid(out).tier("words").entries if e[2]]
    assert words == WORDS
