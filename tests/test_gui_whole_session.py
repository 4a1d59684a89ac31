"""A whole session driven through the window: a short simulated recording opened, then every
step run from the checklist's buttons (calibrate, track, triangulate, align, targets,
cluster, database) and the Export menu's export, ending with visemes.json on disk."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from _gui_helpers import make_window, needs_espeak

pytestmark = [pytest.mark.gui, pytest.mark.slow]


@needs_espeak
def test_from_a_new_session_to_an_exported_database(qtbot, tmp_path):
    folder = tmp_path / "sim"
    done = subprocess.run([sys.executable, "-m", "analysis", "simulate", str(folder), "--corpus",
                           "papa,tite,lulo", "--quiet"],
                          cwd=Path(__file__).resolve().parents[1], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    win = make_window(qtbot, tmp_path, folder)
    flow = win.panels["workflow"]
    jobs = lambda: not win.ctx.workers.active  # noqa: E731
    for step in ("track", "calibrate", "triangulate", "segment", "targets",
                 "visemes", "database"):
        if step == "visemes":
            win.panels["visemes"].runs.setValue(8)
        flow.buttons[step].click()
        qtbot.waitUntil(jobs, timeout=240000)
        errors = [m.text for m in win.messages.messages if m.level == "error"]
        assert not errors, (step, errors)
        flow.refresh()
        assert flow.state(step) == "done", (step, flow.states[step])
    out = tmp_path / "export"
    flow.export(out)
    qtbot.waitUntil(jobs, timeout=120000)
    db = json.loads((out / "visemes.json").read_text(encoding="utf-8"))
    assert db["visemes"] and {"calibration.json", "trajectories.csv", "targets.csv",
                              "visemes_table.csv"} <= {p.name for p in out.iterdir()}
