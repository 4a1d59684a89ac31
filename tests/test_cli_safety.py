"""The command line under a new user's hands: bad arguments, files and folders (issue 15)."""

from __future__ import annotations

import json
import os
import stat

import pytest

from analysis.cli import main as cli


def test_track_checks_its_arguments_before_the_progress_bar(minimal_session, capsys):
    assert cli(["track", str(minimal_session), "--roi", "left:1,2,3"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "visemes track: error: --roi must be VIEW:X,Y,W,H, got 'left:1,2,3'"


def test_track_writes_no_progress_bar_into_a_log(minimal_session, capsys, monkeypatch):
    import analysis.capture.session_tracking as st

    calls = []

    def fake_track(session, store, *, progress, **kw):
        for k in range(500):
            calls.append(progress(k, 500))
        return {}

    monkeypatch.setattr(st, "track_session", fake_track)
    assert cli(["track", str(minimal_session)]) == 0
    assert len(calls) == 500 and all(calls)
    err = capsys.readouterr().err
    assert "tracking" not in err and "\r" not in err and len(err.splitlines()) <= 1
