"""The window on a small simulated session: tracking, calibration, triangulation, plots."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyqtgraph as pg
import pytest

from _gui_helpers import drag, make_window, view_to_widget, wait_drawn, wait_for_layout
from analysis.markers import TRACK_FLAGS
from analysis.session.store import ProjectStore

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """A one-word simulated session (two 720x576 H.264 videos, eSpeak NG audio, labels)."""
    sim = pytest.importorskip("analysis.simulate.session")
    return sim.simulate_session(tmp_path_factory.mktemp("sim") / "papa", corpus=["papa"], seed=0)


@pytest.fixture
def session(simulated, tmp_path):
    folder = tmp_path / "papa"
    shutil.copytree(simulated, folder)
    return folder


def _run(qtbot, panel, button, timeout=60000):
    button.click()
    assert panel.worker is not None
    qtbot.waitUntil(lambda: panel.worker is None, timeout=timeout)


def test_track_calibrate_triangulate_and_plot(qtbot, tmp_path, session):
    win = make_window(qtbot, tmp_path, session)
    tracking = win.panels["tracking"]
    _run(qtbot, tracking, tracking.track_button)
    assert win.messages.messages[-1].text == "tracking: done", win.messages.messages[-1].text
    assert tracking.progress.value() == tracking.progress.maximum() > 60
    with ProjectStore(session / "project.sqlite", readonly=True) as store:
        for view in ("left", "right"):
            uv, flags, meta = store.get_tracks(view)
            assert uv.shape == (win.frames.n_frames, 20, 2)
    truth = json.loads((session / "truth.json").read_text())
    frame = 20
    win.frames.set_frame(frame)
    wait_drawn(qtbot, win)
    pts, names = win.view.panes["right"].layer_points("tracks")
    seen = {n: p for n, p in zip(names, pts)}
    want = truth["image"]["right"]["P4"][frame]
    assert want is not None and np.hypot(*(seen["P4"] - want)) < 1.5

    cal = win.panels["calibration"]
    _run(qtbot, cal, cal.calibrate_button)
    assert "calibrated: left" in cal.summary.text(), win.messages.messages[-1].text
    used = [cal.table.item(i, 0).text() for i in range(15)]
    assert sum(t not in ("", "not used") for t in used) >= 6
    assert float(cal.table.item(15, 0).text()) < 2.0  # RMS row, left px
    _run(qtbot, cal, cal.reconstruct_button)
    assert win.messages.messages[-1].text == "triangulation: done", win.messages.messages[-1].text
    # the views now show the reprojection of the triangulated points with residuals
    proj, names = win.view.panes["left"].layer_points("reproj")
    assert "P1" in names and np.isfinite(proj).any()
    # the helmet model leaves out the points this camera never sees (behind the head)
    helmet, hnames = win.view.panes["left"].layer_points("helmet")
    drawn = {n for n, p in zip(hnames or [f"R{i}" for i in range(1, 16)], helmet)
             if np.isfinite(p).all()}
    hidden = {m for m in (f"R{i}" for i in range(1, 16))
              if all(p is None for p in truth["image"]["left"][m])}
    assert hidden and len(drawn) == 15 - len(hidden)
    assert not hidden & drawn
    # a correction after triangulating: the captions say the 3D points are out of date
    # until the next triangulation
    assert "triangulate again" not in win.view.panes["left"].title.text()
    win.session.put_correction("left", frame, "P1", *(seen["P4"] + 3.0))
    assert all("triangulate again" in p.title.text() for p in win.view.panes.values())
    _run(qtbot, cal, cal.reconstruct_button)
    win.frames.set_frame(frame + 1)
    wait_drawn(qtbot, win)
    assert not any("triangulate again" in p.title.text() for p in win.view.panes.values())
    # trajectories: curves of P1..P4, phone boundaries and labels once segmented
    with ProjectStore(session / "project.sqlite") as store:
        store.put_segmentation(truth["segmentation"])
    win.session.results_changed("segmentation")
    plots = win.panels["trajectories"]
    texts = [t for i in plots._items for t in getattr(i, "texts", ())]
    assert [p[2] for p in truth["segmentation"]["phones"] if p[2].strip()] == texts
    assert "66 frames" in plots.info.text() or "frames at 50 fps" in plots.info.text()
    # articulatory targets as dots on the curves (here the simulator's planted ones)
    with ProjectStore(session / "project.sqlite") as store:
        store.put_targets([{"target_s": r["target_s"], "target": r["target"], "phone": r["phone"]}
                           for r in truth["realisations"]])
    win.session.results_changed("targets")
    dots = [i for i in plots._items if isinstance(i, pg.ScatterPlotItem)]
    assert sum(len(d.data) for d in dots) == 3 * 4 * len(truth["realisations"])
    assert f"{len(truth['realisations'])} targets" in plots.info.text()
    # the cursor follows the timeline and moves it back
    win.frames.set_frame(40)
    qtbot.waitUntil(lambda: abs(plots.cursors[0].value() - 40 / 50) < 1e-9, timeout=2000)
    plots.cursors[1].setValue(0.5)
    assert win.frames.frame == 25
    # a click on a plot moves the video there
    from PySide6.QtCore import QPointF

    from _gui_helpers import click
    vb = plots.plots[2].vb
    y = sum(vb.viewRange()[1]) / 2
    pos = plots.graphics.mapFromScene(vb.mapViewToScene(QPointF(0.3, y)))
    click(plots.graphics, pos)
    assert win.frames.frame == 15
    win.screenshot(tmp_path / "after_pipeline.png")


def test_cancel_tracking_keeps_only_partial_tracks(qtbot, tmp_path, session):
    win = make_window(qtbot, tmp_path, session)
    tracking = win.panels["tracking"]
    tracking.track_button.click()
    tracking.cancel_button.click()
    qtbot.waitUntil(lambda: tracking.worker is None, timeout=60000)
    assert win.messages.messages[-1].text == "tracking: cancelled"
    with ProjectStore(session / "project.sqlite", readonly=True) as store:
        got = store.get_tracks("left")
    # what was tracked before the cancel is kept for a resume, never passed off as complete
    assert got is None or got[2]["partial"]


def test_correct_a_tracked_marker(qtbot, tmp_path, session):
    win = make_window(qtbot, tmp_path, session)
    tracking = win.panels["tracking"]
    _run(qtbot, tracking, tracking.track_button)
    win.frames.set_frame(10)
    wait_drawn(qtbot, win)
    pane, graphics = win.view.panes["right"], win.view.graphics
    pts, names = pane.layer_points("tracks")
    j = names.index("P3")
    target = pts[j] + (6.0, -4.0)
    wait_for_layout(qtbot, win)
    drag(graphics, view_to_widget(pane, graphics, *pts[j]), view_to_widget(pane, graphics, *target))
    with ProjectStore(session / "project.sqlite", readonly=True) as store:
        (corr,) = store.corrections("right")
        uv, flags, meta = store.get_tracks("right")
    k = meta["markers"].index("P3")
    assert (corr.frame, corr.marker) == (10, "P3")
    assert np.hypot(*(uv[10, k] - target)) < 1.5 and flags[10, k] & TRACK_FLAGS["manual"]
    # a killed window loses nothing: a fresh window on the same folder sees the edit
    win.close()
    win2 = make_window(qtbot, tmp_path, session)
    win2.frames.set_frame(10)
    wait_drawn(qtbot, win2)
    pts2, names2 = win2.view.panes["right"].layer_points("manual")
    assert names2 == ("P3",) and np.hypot(*(pts2[0] - target)) < 1.5


def test_detect_reference_points_then_calibrate(qtbot, tmp_path, session):
    (session / "labels.json").unlink()
    win = make_window(qtbot, tmp_path, session)
    cal = win.panels["calibration"]
    cal.frame_spin.setValue(10)
    _run(qtbot, cal, cal.detect_button)
    assert "from automatic detection" in win.messages.messages[-2].text, win.messages.messages[-2:]
    with ProjectStore(session / "project.sqlite", readonly=True) as store:
        for view in ("left", "right"):
            frame, pts = store.labels(view)
            assert frame == 10 and len(pts) >= 6
    truth = json.loads((session / "truth.json").read_text())
    frame, pts = win.session.store.labels("right")
    errors = [np.hypot(*np.subtract(uv, truth["image"]["right"][name][10])) for name, uv in pts.items()
              if truth["image"]["right"][name][10] is not None]
    assert np.median(errors) < 1.5
    _run(qtbot, cal, cal.calibrate_button)
    if "calibrated" not in cal.summary.text():
        # a wrongly identified point is named in the window; leave it out and calibrate again
        import re

        text = win.messages.messages[-1].text
        found = re.search(r"camera '(\w+)'.*reference point (R\d+)", text)
        assert win.messages.messages[-1].level == "error" and found, text
        win.session.remove_label(found.group(1), found.group(2))
        assert found.group(2) not in win.session.store.labels(found.group(1))[1]
        _run(qtbot, cal, cal.calibrate_button)
    assert "calibrated: left (frame 10" in cal.summary.text(), [m.text[:90] for m in win.messages.messages]


def test_estimate_offsets_from_the_cameras_sound(qtbot, tmp_path):
    sim = pytest.importorskip("analysis.simulate.session")
    from analysis.session.manifest import load_session
    from analysis.simulate.options import SimulationOptions

    folder = sim.simulate_session(tmp_path / "sound", corpus=["papa"], seed=1,
                                  options=SimulationOptions(audio_in_video=True))
    win = make_window(qtbot, tmp_path, folder)
    win.timeline.offsets["right"].setValue(0)
    assert load_session(folder).cameras["right"].start_frame == 0
    win.estimate_offsets()
    qtbot.waitUntil(lambda: win.messages.messages[-1].text.startswith("offset estimation: ")
                    and not win.messages.messages[-1].text.endswith("started"), timeout=30000)
    assert "offsets from audio" in win.messages.messages[-2].text, win.messages.messages[-2:]
    assert load_session(folder).cameras["right"].start_frame == 3
    assert win.timeline.offsets["right"].value() == 3
    # the new-session dialog estimates the same offsets from the files, writing nothing
    from capture_app.dialogs.new_session import NewSessionDialog

    dialog = NewSessionDialog()
    qtbot.addWidget(dialog)
    new = tmp_path / "new"
    dialog.folder.setText(str(new))
    dialog.left.setText(str(folder / "left.mp4"))
    dialog.right.setText(str(folder / "right.mp4"))
    dialog.audio.setText(str(folder / "audio.wav"))
    dialog.helmet.setText(str(folder / "helmet.json"))
    assert dialog.fps.value() == 50.0
    dialog.estimate_offsets()
    assert (dialog.starts["left"].value(), dialog.starts["right"].value()) == (0, 3), \
        dialog.error.text()
    assert not (new / "session.json").exists()
    dialog.create()
    assert load_session(new).cameras["right"].start_frame == 3


def test_closing_during_tracking_is_clean(qtbot, tmp_path, session):
    win = make_window(qtbot, tmp_path, session)
    tracking = win.panels["tracking"]
    tracking.track_button.click()
    worker = tracking.worker
    win.close()
    assert worker.done.is_set() and not win.session.is_open
    with ProjectStore(session / "project.sqlite", readonly=True) as store:
        got = store.get_tracks("left")
    assert got is None or got[2]["partial"]  # cancelled: kept for a resume, never as complete
