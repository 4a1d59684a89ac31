"""Importing a hand-made TextGrid into a session: tier names, bad values, stale results."""

from __future__ import annotations

import pytest

from analysis.cli import main as cli
from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.store import open_store
from analysis.speech.textgrid import (TextGrid, Tier, import_segmentation, read_textgrid,
                                      write_textgrid)

WORDS = [(0.0, 0.04, "papa"), (0.04, 0.1, "")]
PHONES = [(0.0, 0.01, "p"), (0.01, 0.02, "a"), (0.02, 0.03, "p"), (0.03, 0.04, "ɐ"),
          (0.04, 0.1, "")]


def _grid(path, phones_name="phones"):
    return write_textgrid(path, TextGrid(0.0, 0.1, [Tier("words", "interval", 0.0, 0.1, WORDS),
                                                   Tier(phones_name, "interval", 0.0, 0.1,
                                                        PHONES)]))


def test_a_phone_tier_of_another_name_is_refused_naming_the_tiers(tmp_path):
    path = _grid(tmp_path / "fones.TextGrid", "fones")
    with pytest.raises(WorkbenchError, match=r"no phones tier .*'words', 'fones'.*--phones-tier"):
        import_segmentation(path)
    seg = import_segmentation(path, phones_tier="fones")
    assert [p.label for p in seg.phones if p.label] == ["p", "a", "p", "ɐ"]
    words_only = import_segmentation(path, phones_tier="")
    assert [w.label for w in words_only.words if w.label] == ["papa"] and not any(
        p.label for p in words_only.phones)
    with pytest.raises(WorkbenchError, match=r"fones.TextGrid: the TextGrid has no tier 'phon'"):
        import_segmentation(path, phones_tier="phon")


def test_a_value_that_is_not_a_number_is_said_with_its_line(tmp_path):
    path = _grid(tmp_path / "g.TextGrid")
    text = path.read_text(encoding="utf-8")
    head, rest = text.split("xmax = ", 1)
    value, tail = rest.split("\n", 1)
    path.write_text(head + "xmax = banana\n" + tail, encoding="utf-8")
    line = (head + "xmax").count("\n") + 1
    with pytest.raises(WorkbenchError) as exc:
        read_textgrid(path)
    assert "'banana' (not a number)" in str(exc.value) and "ends before" not in str(exc.value)
    assert exc.value.line == line


def test_cli_import_names_the_tiers_and_marks_the_targets_out_of_date(minimal_session,
                                                                      tmp_path, capsys):
    fones = _grid(tmp_path / "fones.TextGrid", "fones")
    assert cli(["segment", str(minimal_session), "--from-textgrid", str(fones)]) == 2
    assert "--phones-tier" in capsys.readouterr().err
    assert cli(["segment", str(minimal_session), "--from-textgrid", str(fones),
                "--phones-tier", "fones"]) == 0
    assert "1 words, 4 phones" in capsys.readouterr().out
    session = load_session(minimal_session)
    with open_store(session) as store:     # targets found on this segmentation
        store.put_targets([{"word": "papa", "phone": p, "start_s": a, "end_s": b,
                            "stationary": True} for a, b, p in PHONES if p])
    assert cli(["info", str(minimal_session)]) == 0
    assert "OUT OF DATE" not in capsys.readouterr().out
    shifted = tmp_path / "other.TextGrid"
    write_textgrid(shifted, TextGrid(0.0, 0.1, [
        Tier("words", "interval", 0.0, 0.1, WORDS),
        Tier("phones", "interval", 0.0, 0.1, [(0.0, 0.015, "p"), (0.015, 0.02, "a")] + PHONES[2:])]))
    assert cli(["segment", str(minimal_session), "--from-textgrid", str(shifted)]) == 0
    assert "run `visemes targets` again" in capsys.readouterr().err
    assert cli(["info", str(minimal_session)]) == 0
    out = capsys.readouterr().out
    assert "OUT OF DATE: the segmentation was replaced since" in out
