"""The whole workflow in the window: the checklist's states after each step (from the project
and its digests), its buttons running the steps, the Export menu writing every file whose
result exists and saying the skipped ones in the window's terms, and the new panels in
``visemes-app --screenshot --panel``."""

from __future__ import annotations

import shutil

import pytest
from PySide6.QtGui import QImage

from _gui_helpers import make_window
from test_gui_visemes import planned  # noqa: F401  (the fixture)

pytestmark = pytest.mark.gui


@pytest.fixture
def win(qtbot, tmp_path, planned):  # noqa: F811
    folder = tmp_path / "s"
    shutil.copytree(planned[0], folder)
    return make_window(qtbot, tmp_path, folder)


def _states(panel):
    panel.refresh()
    return {step: panel.state(step) for step in ("calibrate", "track", "triangulate", "segment",
                                                 "targets", "visemes", "database")}


def test_checklist_states_after_each_step(qtbot, win, tmp_path):
    flow, store = win.panels["workflow"], win.session.store
    # the planned session: trajectories (imported), segmentation and targets, nothing after
    assert _states(flow) == {"calibrate": "to do", "track": "to do", "triangulate": "done",
                             "segment": "done", "targets": "done", "visemes": "to do",
                             "database": "to do"}
    win.panels["visemes"].runs.setValue(8)
    flow.buttons["visemes"].click()
    qtbot.waitUntil(lambda: win.panels["visemes"].worker is None, timeout=60000)
    assert flow.state("visemes") == "done" and flow.state("database") == "to do"
    flow.buttons["database"].click()
    qtbot.waitUntil(lambda: win.panels["visemes"].worker is None, timeout=60000)
    assert flow.state("database") == "done"
    # a decision makes the stored database out of date until it is built again
    vs = win.panels["visemes"].state["visemes"]
    name = next(n for n, v in vs.visemes.items() if len(v["members"]) > 1)
    assert win.panels["visemes"].decide("exclude", "exclude one",
                                        vs.visemes[name]["members"][0])
    assert flow.state("database") == "out of date"
    win.undo_edit()
    assert flow.state("database") == "done"
    # new targets: the clustering and the database out of date
    records = store.get_targets()
    records[0]["target"] = [v + 1.0 for v in records[0]["target"]]
    store.put_targets(records)
    win.session.results_changed("targets")
    assert flow.state("visemes") == "out of date" and flow.state("database") == "out of date"
    # a segmentation replaced: the targets out of date
    seg = store.get_segmentation()
    seg["phones"][1][1] = seg["phones"][1][1] + 0.001
    seg["phones"][2][0] = seg["phones"][1][1]
    store.put_segmentation(seg)
    win.session.results_changed("segmentation")
    assert flow.state("targets") == "out of date"


def test_export_menu_writes_what_exists_and_names_the_buttons(qtbot, win, tmp_path):
    import numpy as np

    flow, store = win.panels["workflow"], win.session.store
    arrays, meta = store.get_arrays("trajectories")   # as reconstruct writes them
    store.put_arrays("trajectories", {**arrays, "residual_mm": np.zeros(arrays["head"].shape[:2])},
                     meta)
    menus = [a.text() for a in win.menuBar().actions()]
    assert menus.index("E&xport") == menus.index("&Help") - 1
    win.panels["visemes"].runs.setValue(8)
    win.panels["visemes"].run_clustering()
    qtbot.waitUntil(lambda: win.panels["visemes"].worker is None, timeout=60000)
    out = tmp_path / "export"
    flow.export(out)
    qtbot.waitUntil(lambda: flow.worker is None, timeout=60000)
    said = " ".join(m.text for m in win.messages.messages)
    assert sorted(p.name for p in out.iterdir()) == ["segmentation.TextGrid", "targets.csv",
                                                    "trajectories.csv", "visemes.json",
                                                    "visemes_table.csv"], said
    said = " ".join(m.text for m in win.messages.messages)
    assert "skipped calibration.json, markers2d.csv: no tracks (press 'Track both views'" in said
    assert "`visemes" not in said
    assert flow.state("export") == "done"
    flow.refresh()
    assert flow.state("export") == "done"      # kept while the results stay as exported
    records = store.get_targets()
    records[0]["target"] = [v + 1.0 for v in records[0]["target"]]
    store.put_targets(records)
    win.session.results_changed("targets")
    assert flow.state("export") == "out of date"


def test_messages_name_the_windows_buttons():
    from capture_app import backend
    assert backend.in_window_terms("no phone segmentation: run `visemes segment` first") == \
        "no phone segmentation: press 'Align all' (Segmentation panel) first"
    assert backend.in_window_terms("the clustering is out of date: run `visemes cluster` "
                                   "again") == ("the clustering is out of date: press 'Cluster' "
                                                "(Visemes panel) again")
    assert backend.in_window_terms("see `visemes info`") == "see `visemes info`"


@pytest.mark.parametrize("panel", ["visemes", "face", "workflow"])
def test_screenshot_of_the_new_panels(panel, planned, tmp_path):  # noqa: F811
    import subprocess
    import sys
    from pathlib import Path

    folder = tmp_path / "s"
    shutil.copytree(planned[0], folder)
    png = tmp_path / f"{panel}.png"
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-m", "capture_app.main", str(folder), "--screenshot",
                           str(png), "--panel", panel, "--settings", str(tmp_path / "s.ini")],
                          cwd=root, capture_output=True, text=True, timeout=600,
                          env={**__import__("os").environ, "QT_QPA_PLATFORM": "offscreen"})
    assert done.returncode == 0, done.stderr
    image = QImage(str(png))
    assert image.width() > 200 and image.height() > 150


def test_labels_of_labels_json_count_as_placed(qtbot, tmp_path, minimal_session):
    """A session labelled in labels.json (not in the window) has its markers placed."""
    import json

    (minimal_session / "labels.json").write_text(json.dumps({"frame": 2,
                                                             "left": {"P1": [5.0, 5.0]}}))
    win = make_window(qtbot, tmp_path, minimal_session)
    assert win.panels["workflow"].states["label"] == ("done", "1 of 2 views labelled")


def test_correct_segmentation_counts_the_doubtful_boundaries_left(qtbot, win):
    """With the aligner's confidences stored, 'Correct the segmentation' is to do while
    doubtful boundaries are left and done once each is corrected (moved in the editor)."""
    flow, store, panel = win.panels["workflow"], win.session.store, win.panels["segmentation"]
    seg = store.get_segmentation()
    times = [p[1] for p in seg["phones"][:-1]]
    # two doubtful boundaries (0.2, 0.3), the others sure
    seg["confidence"] = [[t, 0.2 if k == 1 else 0.3 if k == 3 else 0.9]
                         for k, t in enumerate(times)]
    store.put_segmentation(seg)
    win.session.results_changed("segmentation")
    flow.refresh()
    assert flow.states["correct segmentation"][0] == "to do"
    assert flow.states["correct segmentation"][1].startswith("2 doubtful boundaries to look at")
    for k, left in ((2, "1 doubtful boundary"), (4, None)):   # boundary k ends phone k - 1
        t = panel.doc.segmentation.boundaries("phones")[k]
        lo, hi = seg["phones"][k - 1][0], seg["phones"][k][1]
        assert panel.move_boundary("phones", k, t + 0.25 * (hi - t) if hi > t else (lo + t) / 2)
        flow.refresh()
        if left:
            assert flow.states["correct segmentation"][1].startswith(left)
    assert flow.states["correct segmentation"] == ("done", "no doubtful boundary left")
    win.undo_edit()
    assert flow.state("correct segmentation") == "to do"


def test_a_doubtful_boundary_that_is_right_is_accepted_with_a(qtbot, win):
    """'Next doubtful' then A: the boundary stays where it is, stops counting as doubtful,
    and the step is done; undo brings the doubt back."""
    flow, store, panel = win.panels["workflow"], win.session.store, win.panels["segmentation"]
    seg = store.get_segmentation()
    times = [p[1] for p in seg["phones"][:-1]]
    seg["confidence"] = [[t, 0.2 if k == 1 else 0.9] for k, t in enumerate(times)]
    store.put_segmentation(seg)
    win.session.results_changed("segmentation")
    flow.refresh()
    assert flow.states["correct segmentation"][1].startswith("1 doubtful boundary")
    before = panel.doc.segmentation.boundaries("phones").copy()
    t = panel.next_doubtful()
    assert t is not None and abs(t - times[1]) < 1e-6
    assert panel.accept_boundary()
    assert list(panel.doc.segmentation.boundaries("phones")) == list(before)
    flow.refresh()
    assert flow.states["correct segmentation"] == ("done", "no doubtful boundary left")
    assert store.get_segmentation()["confidence"][1] == [times[1], 1.0]
    win.undo_edit()
    flow.refresh()
    assert flow.state("correct segmentation") == "to do"
