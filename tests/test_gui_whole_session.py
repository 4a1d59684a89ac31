"""A whole session driven through the window: the media of a short simulated recording (its
two videos, audio and helmet, without its session.json or labels.json) made a session with
File > New session, the markers labelled by clicking on the views, then every step run from
the checklist's buttons (calibrate, track, triangulate, align), the doubtful phone boundaries
dragged in the segmentation editor, then targets, cluster, database and the export, ending
with visemes.json on disk and every step of the checklist done."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from PySide6.QtCore import QPoint, QPointF, QTimer
from PySide6.QtWidgets import QApplication

from _gui_helpers import (click, drag, make_window, needs_espeak, view_to_widget, wait_for_layout,
                          wait_settled)

pytestmark = [pytest.mark.gui, pytest.mark.slow]

LONG = 240000   # ms: a step's job on a shared machine


def _simulated(tmp_path: Path) -> Path:
    folder = tmp_path / "sim"
    done = subprocess.run([sys.executable, "-m", "analysis", "simulate", str(folder), "--corpus",
                           "papa,tite,lulo", "--quiet"],
                          cwd=Path(__file__).resolve().parents[1], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return folder


def _new_session(qtbot, win, media: Path, folder: Path, sim: dict) -> None:
    """File > New session..., the dialog filled and its Create pressed."""
    from capture_app.dialogs.new_session import NewSessionDialog

    seen = []

    def fill():
        dialog = QApplication.activeModalWidget()
        if not isinstance(dialog, NewSessionDialog):
            QTimer.singleShot(50, fill)
            return
        seen.append(dialog)
        dialog.left.setText(str(media / "left.mp4"))
        dialog.right.setText(str(media / "right.mp4"))
        dialog.folder.setText(str(folder))
        dialog.audio.setText(str(media / "audio.wav"))
        dialog.helmet.setText(str(media / "helmet.json"))
        for view, cam in sim["cameras"].items():
            dialog.starts[view].setValue(cam["start_frame"])
        dialog.prompts.setPlainText(" ".join(sim["prompts"]))
        dialog.create_button.click()
        if dialog.isVisible():   # Create refused: say why rather than hang
            seen.append(dialog.error.text())
            dialog.reject()

    QTimer.singleShot(0, fill)
    win.act_new.trigger()
    assert len(seen) == 1, seen
    qtbot.waitUntil(lambda: win.session.is_open, timeout=60000)
    assert win.session.session.folder == folder.resolve()


def _label(qtbot, win, answers: dict) -> None:
    """Every marker of `answers` ({"frame", view: {marker: (u, v)}}) placed by a click on its
    view with the Label button of the checklist."""
    flow, panel = win.panels["workflow"], win.panels["tracking"]
    win.frames.set_frame(answers["frame"])
    qtbot.waitUntil(lambda: win.view.waiting is None
                    and win.view.shown_frame == answers["frame"], timeout=60000)
    # the panel's list of markers is filled a pass of the event loop after the opening
    qtbot.waitUntil(lambda: panel.marker_combo.count() > 0, timeout=60000)
    flow.buttons["label"].click()
    assert panel.label_button.isChecked() and win.ctx.label_tool.marker
    wait_for_layout(qtbot, win, timeout=10000)
    graphics = win.view.graphics
    for view in win.session.views:
        pane = win.view.panes[view]
        for marker, (u, v) in answers[view].items():
            panel.marker_combo.setCurrentText(marker)
            assert win.ctx.label_tool.marker == marker
            click(graphics, view_to_widget(pane, graphics, u, v))
    panel.label_button.setChecked(False)
    placed = win.session.labels().points
    for view in win.session.views:
        assert set(placed[view]) == set(answers[view]), view
        for marker, uv in answers[view].items():
            assert placed[view][marker] == pytest.approx(uv, abs=1.5), (view, marker)


def _correct_doubtful(qtbot, win, truth_phones: list) -> int:
    """Drag every doubtful phone boundary (the editor's 'Next doubtful') to the simulator's
    true boundary nearest to it; at least one boundary is dragged. Returns how many."""
    from capture_app import backend

    win.panels["workflow"].buttons["correct segmentation"].click()
    panel = win.panels["segmentation"]
    qtbot.waitExposed(panel.graphics)
    true_times = sorted({p[0] for p in truth_phones[1:]})
    graphics, vb = panel.graphics, panel.tiers.vb
    moved = 0
    for _ in range(50):
        seg = panel.doc.segmentation
        doubtful = seg.doubtful(backend.doubtful_level())
        if len(doubtful) == 0 and moved:
            break
        times = seg.boundaries("phones")
        if len(doubtful):
            panel.doubt_button.click()    # the cursor goes to one of them
            k = int(min(doubtful, key=lambda i: abs(times[i] - win.ctx.frames.time_s)))
        else:   # no doubtful boundary: the one furthest from the truth
            k = max(range(1, len(times) - 1),
                    key=lambda i: min(abs(times[i] - t) for t in true_times))
        t = float(times[k])
        goal = min(true_times, key=lambda x: abs(x - t))
        if abs(goal - t) < 0.004:   # already right: a nudge is the person's "looked at"
            goal = t + 0.004 if times[k + 1] - t > 0.01 else t - 0.004
        panel.set_view_range(t - 0.15, t + 0.15)
        qtbot.waitUntil(lambda: ("phones", k) in panel.tiers.lines
                        and panel.tiers.lines[("phones", k)].value() == pytest.approx(t),
                        timeout=10000)

        def at(x):
            return graphics.mapFromScene(vb.mapViewToScene(QPointF(x, 0.5)))

        # the editor in its place (its dock just shown), laid out: the line stays where it is
        wait_settled(qtbot, lambda: (graphics.viewport().size().toTuple(), at(t).toTuple(),
                                     at(goal).toTuple()))
        before = win.session.store.get_segmentation()
        drag(graphics, at(t) + QPoint(3, 0), at(goal) + QPoint(3, 0))
        qtbot.waitUntil(lambda: win.session.store.get_segmentation() != before, timeout=10000)
        now = panel.doc.segmentation.boundaries("phones")[k]
        assert now == pytest.approx(goal, abs=3 * 0.3 / vb.width()), (k, t, goal, now)
        moved += 1
    return moved


@needs_espeak
def test_from_a_new_session_to_an_exported_database(qtbot, tmp_path, monkeypatch):
    sim_folder = _simulated(tmp_path)
    sim = json.loads((sim_folder / "session.json").read_text(encoding="utf-8"))
    answers = json.loads((sim_folder / "labels.json").read_text(encoding="utf-8"))
    truth = json.loads((sim_folder / "truth.json").read_text(encoding="utf-8"))
    media = tmp_path / "media"
    media.mkdir()
    for name in ("left.mp4", "right.mp4", "audio.wav", "helmet.json"):
        shutil.copy(sim_folder / name, media / name)
    win = make_window(qtbot, tmp_path)
    flow = win.panels["workflow"]
    assert flow.state("session") == "to do"
    _new_session(qtbot, win, media, tmp_path / "new", sim)
    assert flow.state("label") == "to do"
    _label(qtbot, win, answers)

    jobs = lambda: not win.ctx.workers.active  # noqa: E731

    errors = lambda: [m.text for m in win.messages.messages if m.level == "error"]  # noqa: E731

    def finished(step):
        flow.refresh()
        return jobs() and (flow.state(step) == "done" or bool(errors()))

    def run(step):
        flow.buttons[step].click()
        qtbot.waitUntil(lambda: finished(step), timeout=LONG)
        assert not errors(), (step, errors())
        assert flow.state(step) == "done", (step, flow.states[step])

    for step in ("calibrate", "track", "triangulate", "segment"):
        run(step)
    # the aligner's confidences stored: the step counts the doubtful boundaries left
    from capture_app import backend
    stored = win.session.store.get_segmentation()
    assert stored.get("confidence")
    n = len(backend.segmentation_from_dict(stored, 0.0).doubtful(backend.doubtful_level()))
    assert flow.states["correct segmentation"] == (
        ("to do", f"{n} doubtful boundar{'y' if n == 1 else 'ies'} to look at ('Next doubtful' "
                  "in the Segmentation panel)") if n else ("done", "no doubtful boundary left"))
    # the doubtful ones (if any) and the one furthest from the truth dragged
    assert _correct_doubtful(qtbot, win, truth["segmentation"]["phones"]) >= 1
    flow.refresh()
    assert flow.state("correct segmentation") == "done", flow.states["correct segmentation"]
    win.panels["visemes"].runs.setValue(8)
    for step in ("targets", "visemes", "database"):
        run(step)
    out = tmp_path / "export"
    # the checklist's 'Export all...': the folder dialog answered with `out`
    from capture_app.panels import workflow
    monkeypatch.setattr(workflow.QFileDialog, "getExistingDirectory",
                        staticmethod(lambda *a, **k: str(out)))
    flow.buttons["export"].click()
    qtbot.waitUntil(lambda: finished("export"), timeout=LONG)
    assert not errors(), errors()
    db = json.loads((out / "visemes.json").read_text(encoding="utf-8"))
    assert db["visemes"] and {"calibration.json", "trajectories.csv", "targets.csv",
                              "visemes_table.csv", "segmentation.TextGrid"} <= \
        {p.name for p in out.iterdir()}
    flow.refresh()
    states = {step: flow.state(step) for step in flow.states}
    assert states == {step: "done" for step in states}, flow.states
