"""What a person feels: the plots' labels, the frame cache and decode-ahead, opening a
session in the background (issue 15, "Speed a person feels")."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg


def test_phone_labels_are_one_item_that_paints_only_what_is_in_view(qtbot):
    from capture_app.widgets.plot_labels import LabelsItem

    plot = pg.PlotWidget()
    qtbot.addWidget(plot)
    plot.resize(400, 200)
    # given out of order; "b" overlaps "a" on the screen, "far" is outside the range shown
    labels = LabelsItem([5.0, 1.0, 50.0, 1.0001], ["c", "a", "far", "b"], y=1.0)
    plot.addItem(labels, ignoreBounds=True)
    plot.setXRange(0, 10, padding=0)
    plot.setYRange(0, 2, padding=0)
    plot.show()
    qtbot.waitExposed(plot)
    qtbot.waitUntil(lambda: bool(labels.drawn), timeout=2000)
    assert labels.texts == ("a", "b", "c", "far")
    assert labels.drawn == [0, 2]  # "b" would overlap "a"; "far" is not in view
    plot.setXRange(45, 55, padding=0)
    qtbot.waitUntil(lambda: labels.drawn == [3], timeout=2000)


def test_the_live_preview_follows_steps_from_a_thread(qtbot, tmp_path, minimal_session,
                                                       monkeypatch):
    """Stepping does not wait for the detection preview: it is computed off the GUI thread
    and shown once done, for the frame that is current then."""
    import threading

    from capture_app import backend
    from _gui_helpers import make_window

    threads = []
    stages = backend.threshold_stages

    def recording(*args, **kwargs):
        threads.append(threading.current_thread())
        return stages(*args, **kwargs)

    monkeypatch.setattr(backend, "threshold_stages", recording)
    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["tracking"]
    win.docks["tracking"].show()
    win.docks["tracking"].raise_()
    qtbot.waitUntil(panel.isVisible, timeout=2000)
    for frame in (1, 2, 3):
        win.frames.set_frame(frame)
    qtbot.waitUntil(lambda: panel.info.text().startswith("left frame 3:"), timeout=5000)
    assert threads and threading.main_thread() not in threads
    assert "1 dots" in panel.info.text()
