"""TextGrid (long, short, encodings, malformed files) and Audacity label files."""

import shutil
import subprocess

import pytest

from analysis.errors import WorkbenchError
from analysis.speech.segmentation import Segmentation
from analysis.speech.textgrid import (Tier, TextGrid, import_segmentation,
                                      read_audacity_labels, read_textgrid,
                                      textgrid_to_segmentation, write_audacity_labels,
                                      write_textgrid)


def sample_grid():
    return TextGrid(0.0, 1.25, [
        Tier("words", "interval", 0.0, 1.25,
             [(0.0, 0.1, ""), (0.1, 0.6123456789012345, "palha"), (0.6123456789012345, 1.25, "")]),
        Tier("phones", "interval", 0.0, 1.25,
             [(0.0, 0.1, ""), (0.1, 0.2, "p"), (0.2, 0.35, "a"), (0.35, 0.5, "ʎ"),
              (0.5, 0.6123456789012345, "ɐ"), (0.6123456789012345, 1.25, "")]),
        Tier("notes", "point", 0.0, 1.25, [(0.3, 'say "hi"'), (0.9, "  spaced  ")]),
    ])


@pytest.mark.parametrize("form", ["long", "short"])
def test_round_trip_keeps_every_label_and_time(tmp_path, form):
    tg = sample_grid()
    path = write_textgrid(tmp_path / "a.TextGrid", tg, form=form)
    text = path.read_text(encoding="utf-8")
    assert ("intervals [" in text) == (form == "long")
    assert read_textgrid(path) == tg


@pytest.mark.parametrize("encoding, bom", [("utf-8", b"\xef\xbb\xbf"), ("utf-8", b""),
                                           ("utf-16", b""), ("utf-16-le", b""),
                                           ("utf-16-be", b"")])
def test_encodings(tmp_path, encoding, bom):
    src = write_textgrid(tmp_path / "a.TextGrid", sample_grid()).read_text(encoding="utf-8")
    path = tmp_path / "b.TextGrid"
    path.write_bytes(bom + src.replace("\n", "\r\n").encode(encoding))
    assert read_textgrid(path) == sample_grid()


def test_real_praatio_files(shared_data):
    folder = shared_data / "speech-textgrid"
    mary = read_textgrid(folder / "praatio_mary.TextGrid")
    assert mary.names == ["phone", "word", "pitch"]
    assert [e[2] for e in mary.tier("phone").entries if e[2]][:4] == ["m", "ə", "r", "i"]
    damon = read_textgrid(folder / "praatio_damon_set_test.TextGrid")
    seg = textgrid_to_segmentation(damon)
    assert [w.label for w in seg.words if w.label] == ["damon", "fried", "the", "omelet"]
    assert seg.duration == pytest.approx(0.9166213152)


MALFORMED = [
    # (what to break, replacement, expected message part)
    ("xmax = 0.2 ", "xmax = 0.2x ", "not a number"),
    ('text = "a" ', "text = ", "expected the text of interval 2"),
    ("intervals: size = 4 ", "intervals: size = 5 ", "ends before the start of interval 5"),
    ("intervals: size = 4 ", "intervals: size = 3 ", "unexpected"),
    ("xmin = 0.35 \n            xmax = 0.5 ", "xmin = 0.35 \n            xmax = 0.3 ",
     r"ends \(0.3 s\) before it starts"),
]


@pytest.mark.parametrize("old, new, message", MALFORMED)
def test_malformed_file_names_the_line_and_imports_nothing(tmp_path, old, new, message):
    tg = TextGrid(0.0, 1.0, [Tier("phones", "interval", 0.0, 1.0,
                                  [(0.0, 0.2, ""), (0.2, 0.35, "a"), (0.35, 0.5, "b"),
                                   (0.5, 1.0, "")])])
    path = write_textgrid(tmp_path / "a.TextGrid", tg)
    text = path.read_text(encoding="utf-8")
    assert old in text, text
    broken = text.replace(old, new, 1)
    path.write_text(broken, encoding="utf-8")
    with pytest.raises(WorkbenchError, match=message) as err:
        read_textgrid(path)
    assert err.value.path == path and err.value.line is not None
    if "size" not in old:
        first_diff = next(i for i, (a, b) in enumerate(zip(text.split("\n"),
                                                             broken.split("\n"))) if a != b)
        assert abs(err.value.line - (first_diff + 1)) <= 2


def test_truncated_and_wrong_files(tmp_path):
    path = write_textgrid(tmp_path / "a.TextGrid", sample_grid(), form="short")
    lines = path.read_text(encoding="utf-8").split("\n")
    path.write_text("\n".join(lines[:20]), encoding="utf-8")
    with pytest.raises(WorkbenchError, match="ends before") as err:
        read_textgrid(path)
    assert err.value.line == 20
    path.write_text('File type = "ooTextFile"\nObject class = "Pitch 1"\n', encoding="utf-8")
    with pytest.raises(WorkbenchError, match="not a TextGrid") as err:
        read_textgrid(path)
    assert err.value.line == 2
    with pytest.raises(WorkbenchError, match="cannot read"):
        read_textgrid(tmp_path / "missing.TextGrid")
    for junk in ("hello world, not a TextGrid\n", "", "0 1 2\n"):
        path.write_text(junk, encoding="utf-8")
        with pytest.raises(WorkbenchError, match='does not begin with File type = "ooTextFile"'
                           ) as err:
            read_textgrid(path)
        assert err.value.line == 1 and err.value.path == path


def test_segmentation_through_textgrid(tmp_path):
    seg = Segmentation([[0.1, 0.5, "papa"]], [[0.1, 0.2, "p"], [0.2, 0.3, "a"],
                                              [0.3, 0.4, "p"], [0.4, 0.5, "ɐ"]], duration=0.7)
    path = write_textgrid(tmp_path / "s.TextGrid", seg, form="short")
    assert read_textgrid(path).names == ["words", "phones"]
    assert import_segmentation(path) == seg


@pytest.mark.skipif(shutil.which("praat") is None, reason="praat not installed")
def test_praat_reads_what_we_write(tmp_path):
    path = write_textgrid(tmp_path / "a.TextGrid", sample_grid(), form="long")
    script = tmp_path / "r.praat"
    script.write_text('form R\n    sentence path x\nendform\nRead from file: path$\n'
                      'n = Get number of intervals: 2\nl$ = Get label of interval: 2, 4\n'
                      'writeInfoLine: n, " ", l$\n', encoding="utf-8")
    out = subprocess.run(["praat", "--run", str(script), str(path)], capture_output=True,
                         text=True, timeout=30)
    assert out.stdout.strip() == "6 ʎ"


def test_audacity_labels(tmp_path):
    rows = [[0.1, 0.2, "p"], [0.2, 0.35, "a"], [0.5, 0.5, "click"], [0.6, 0.9, "palha ok"]]
    path = write_audacity_labels(tmp_path / "phones.txt", rows + [[0.9, 1.0, ""]])
    assert path.read_text().count("\n") == 4
    back = read_audacity_labels(path)
    assert [[i.start, i.end, i.label] for i in back] == rows
    # Audacity's spectral-selection lines are skipped
    path.write_text("0.1\t0.2\tp\n\\\t100.0\t4000.0\n0.2\t0.35\ta\n")
    assert [i.label for i in read_audacity_labels(path)] == ["p", "a"]
    path.write_text("0.1\t0.2\tp\n0.3\toops\ta\n")
    with pytest.raises(WorkbenchError) as err:
        read_audacity_labels(path)
    assert err.value.line == 2
    path.write_text("0.4\t0.2\tp\n")
    with pytest.raises(WorkbenchError, match="before it starts"):
        read_audacity_labels(path)
    words = write_audacity_labels(tmp_path / "take_words.txt", [[0.1, 0.5, "papa"]])
    assert [w.label for w in import_segmentation(words, duration=1.0).words] == ["", "papa", ""]


def test_reader_agrees_with_praatio_on_real_files(shared_data, tmp_path):
    from praatio import textgrid as ptg

    for path in sorted((shared_data / "speech-textgrid").glob("*.TextGrid")):
        ours = read_textgrid(path)
        for form in ("long", "short"):
            copy = write_textgrid(tmp_path / f"{form}.TextGrid", ours, form=form)
            theirs = ptg.openTextgrid(str(copy), includeEmptyIntervals=True)
            assert theirs.tierNames == tuple(ours.names) or list(theirs.tierNames) == ours.names
            for tier in ours.tiers:
                entries = [tuple(e) for e in theirs.getTier(tier.name).entries]
                assert entries == [tuple(e) for e in tier.entries], (path.name, tier.name)
