"""The visemes command: help everywhere, info, one-line errors with exit code 2."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys

import pytest

from analysis.cli import build_parser, main
from analysis.session.store import SCHEMA_VERSION, ProjectStore


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "analysis", *args], capture_output=True, text=True)


def test_help_lists_info():
    out = run_cli("--help")
    assert out.returncode == 0 and "info" in out.stdout


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    names = list(parser._subparsers._group_actions[0].choices)
    assert "info" in names
    for name in names:
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0
        assert "usage: visemes " + name in capsys.readouterr().out


def test_info_reports_session_and_results(minimal_session):
    out = run_cli("info", str(minimal_session))
    assert out.returncode == 0, out.stderr
    assert "left.avi (starts at session frame 0)" in out.stdout
    assert "right.avi (starts at session frame 2)" in out.stdout
    assert "nothing computed" in out.stdout
    with ProjectStore(minimal_session / "project.sqlite") as store:
        store.put_calibration("left", {"rms": 0.1})
    out = run_cli("info", str(minimal_session), "--json")
    info = json.loads(out.stdout)
    assert info["project"]["results"] == {"calibration": ["left"]}
    assert info["prompts"] == ["papa", "tite"]


@pytest.mark.parametrize("breakage, fragment", [
    ("missing", "session folder not found"),
    ("badkey", "session.json: unknown key 'colour'"),
    ("newer", f"project schema version {SCHEMA_VERSION + 5} is newer"),
])
def test_bad_input_is_one_line_exit_2(minimal_session, breakage, fragment):
    target = minimal_session
    if breakage == "missing":
        target = minimal_session / "nowhere"
    elif breakage == "badkey":
        data = json.loads((minimal_session / "session.json").read_text())
        data["colour"] = "blue"
        (minimal_session / "session.json").write_text(json.dumps(data))
    else:
        ProjectStore(minimal_session / "project.sqlite").close()
        con = sqlite3.connect(minimal_session / "project.sqlite")
        con.execute(f"PRAGMA user_version={SCHEMA_VERSION + 5}")
        con.close()
    out = run_cli("info", str(target))
    assert out.returncode == 2
    assert fragment in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert "Traceback" not in out.stderr


def test_info_counts_fields_of_interlaced_sessions(minimal_session):
    data = json.loads((minimal_session / "session.json").read_text())
    data["interlaced"] = True
    (minimal_session / "session.json").write_text(json.dumps(data))
    out = run_cli("info", str(minimal_session), "--json")
    info = json.loads(out.stdout)
    assert info["interlaced"] is True
    assert info["cameras"]["left"]["frames"] == 10          # 5 frames = 10 fields
    assert info["cameras"]["right"]["session_frames"] == [2, 11]


def test_unknown_step_is_bad_input(minimal_session):
    out = run_cli("pipeline", str(minimal_session), "--steps", "track,dance")
    assert out.returncode == 2
    assert "unknown step 'dance'" in out.stderr


def test_internal_error_is_one_line_exit_1_and_debug_shows_traceback(minimal_session, monkeypatch):
    # a bug inside a step (here: a step function that fails) is not blamed on the input
    import analysis.commands.info as info

    def broken(folder):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(info, "session_info", broken)
    assert main(["info", str(minimal_session)]) == 1
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "info", str(minimal_session)])


def test_info_gives_the_figures_of_each_result(minimal_session):
    import numpy as np

    with ProjectStore(minimal_session / "project.sqlite") as store:
        store.put_calibration("left", {"rms_px": 0.123, "heldout_rms_px": 0.25, "frame": 4})
        uv = np.zeros((7, 20, 2))
        store.put_tracks("left", uv, np.zeros((7, 20), np.uint8),
                         {"markers": [f"M{i}" for i in range(20)], "observed": 140, "filled": 3})
        store.put_segmentation({"words": [[0, 0.1, ""], [0.1, 0.5, "papa"]],
                                "phones": [[0, 0.1, ""], [0.1, 0.2, "p"], [0.2, 0.5, "a"]]})
        store.put_targets([{"phone": "p", "stationary": True}, {"phone": "a", "stationary": False}])
        store.put_arrays("trajectories", {"head": np.zeros((7, 20, 3))},
                         {"markers": [f"M{i}" for i in range(20)], "views": ["left"],
                          "inputs": "a digest of other tracks"})
    out = run_cli("info", str(minimal_session))
    assert out.returncode == 0, out.stderr
    assert "left RMS 0.12 px (held out 0.25), frame 4" in out.stdout
    assert "left 7 frames x 20 markers, 140 observed, 3 filled" in out.stdout
    assert "1 words, 2 phones" in out.stdout
    assert "2 phones, 1 at a stationary point, 1 at the least speed" in out.stdout
    assert "OUT OF DATE" in out.stdout


def test_info_says_when_old_trajectories_cannot_be_checked(minimal_session):
    import numpy as np

    with ProjectStore(minimal_session / "project.sqlite") as store:
        store.put_arrays("trajectories", {"head": np.zeros((7, 4, 3))}, {"markers": ["P1"] * 4})
    out = run_cli("info", str(minimal_session))
    assert out.returncode == 0, out.stderr
    assert "whether they are up to date is not known" in out.stdout
