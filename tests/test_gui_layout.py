"""The window's layout on small and half screens: what sets its smallest size, tab bars that
belong to their tab groups and to nothing else, labels that do not cover each other."""

from __future__ import annotations

import pytest
from PySide6.QtWidgets import QTabBar, QWidget

from _gui_helpers import make_window, wait_for_layout

pytestmark = pytest.mark.gui


def _shown_tab_bars(win) -> list[QTabBar]:
    return [b for b in win.findChildren(QTabBar)
            if b.parent() is win and b.isVisible() and not b.geometry().isEmpty()]


def _check_tab_bars(win) -> None:
    """One shown tab bar per tab group, naming its docks, covering no dock."""
    groups = []
    for dock in win.docks.values():
        tabbed = win.tabifiedDockWidgets(dock)
        if tabbed and dock.isVisible() and not dock.isFloating():
            group = {dock.windowTitle()} | {d.windowTitle() for d in tabbed
                                            if not d.isFloating() and not d.isHidden()}
            if group not in groups:
                groups.append(group)
    bars = _shown_tab_bars(win)
    names = sorted(sorted(b.tabText(i) for i in range(b.count())) for b in bars)
    assert names == sorted(sorted(g) for g in groups), names
    for bar in bars:
        for name, dock in win.docks.items():
            if dock.isVisible() and not dock.isFloating():
                assert not bar.geometry().intersects(dock.geometry()), (name, bar.geometry(),
                                                                      dock.geometry())


def _first_frame(qtbot, tmp_path, session, size=(1500, 950)):
    """The window as ``visemes-app --screenshot`` grabs it, and as a screen first shows it:
    the session opened, shown, one pass of the event loop (Qt sweeps stale tab bars away
    later, once the window is active)."""
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from capture_app.main_window import MainWindow

    win = MainWindow(settings=QSettings(str(tmp_path / "settings.ini"),
                                        QSettings.Format.IniFormat))
    qtbot.addWidget(win)
    win.resize(*size)
    assert win.open_session(session)
    win.show()
    QApplication.processEvents()
    return win


def test_no_stale_tab_bar_over_the_trajectory_panel(qtbot, tmp_path, minimal_session):
    """Qt left the tab bar of the first Trajectories/Segmentation tabbing where it was made,
    over the trajectory panel's row of check boxes (docs/workbench.png); a restored or a
    reset layout left the old bars shown too."""
    win = _first_frame(qtbot, tmp_path, minimal_session)
    _check_tab_bars(win)
    win.reset_layout()
    wait_for_layout(qtbot, win)
    _check_tab_bars(win)
    win.docks["visemes"].setFloating(True)  # a layout change after the reset
    wait_for_layout(qtbot, win)
    _check_tab_bars(win)
    win.docks["visemes"].setFloating(False)
    win.save_layout()
    win.close()
    again = _first_frame(qtbot, tmp_path, minimal_session)  # the saved layout
    _check_tab_bars(again)
    again.resize(1200, 800)
    wait_for_layout(qtbot, again)
    _check_tab_bars(again)


def test_the_window_fits_half_a_1920_screen_and_a_1024_laptop(qtbot, tmp_path, minimal_session):
    """The window could not be narrower than 1246 px (issue 15: a half 1920 screen or a 1024
    laptop must fit): the step panels' long rows and a one-line legend set it."""
    win = make_window(qtbot, tmp_path, minimal_session)
    _put_unseen(win)
    assert win.minimumSizeHint().width() <= 960, win.minimumSizeHint()
    for name in ("tracking", "calibration", "workflow"):
        assert win.panels[name].minimumSizeHint().width() <= 300, name
    for size in ((960, 1040), (1024, 700)):
        win.resize(*size)
        wait_for_layout(qtbot, win)
        assert (win.width(), win.height()) == size
        # the views keep a useful share of a short window
        assert win.view.graphics.height() >= 0.3 * win.height(), (size, win.view.graphics.height())


def _put_unseen(win) -> None:
    """Tracks in which the left view never sees P2b and R1: the panel says so on a long,
    wrapped line, under the gaps list's summary."""
    import numpy as np

    from analysis.markers import DEFAULT_MARKERS, TRACK_FLAGS

    markers = list(DEFAULT_MARKERS)
    n = win.frames.n_frames
    for view in ("left", "right"):
        uv = np.tile(np.array([[4.0 + 2.5 * j, 10.0 + j % 5] for j in range(len(markers))]),
                     (n, 1, 1))
        flags = np.zeros(uv.shape[:2], np.uint8)
        if view == "left":
            for name in ("P2b", "R1"):
                uv[:, markers.index(name)] = np.nan
                flags[:, markers.index(name)] = TRACK_FLAGS["missing"]
        win.session.store.put_tracks(view, uv, flags, {"markers": markers})
    win.session.results_changed("tracks")


@pytest.mark.parametrize("size", [(960, 1040), (1920, 1080), (1280, 720)])
def test_wrapped_texts_do_not_run_into_the_widgets_below(qtbot, tmp_path, minimal_session, size):
    """The gaps list's summary overlapped the list's last row at 1920x1080 (a word-wrapped
    label in a splitter gets the lines of a width of its own choosing, not of its own)."""
    from PySide6.QtWidgets import QLabel

    win = make_window(qtbot, tmp_path, minimal_session)
    win.resize(*size)
    _put_unseen(win)
    for name in ("tracking", "calibration"):
        win.docks[name].show()
        win.docks[name].raise_()
        wait_for_layout(qtbot, win)
        panel = win.panels[name]
        labels = [w for w in panel.findChildren(QLabel)
                  if w.wordWrap() and w.isVisible() and w.text()]
        assert labels
        for label in labels:
            assert label.height() >= label.heightForWidth(label.width()), (name, label.text())
            parent = label.parentWidget()
            for other in parent.findChildren(QWidget):
                if other is label or other.parentWidget() is not parent or not other.isVisible():
                    continue
                assert not label.geometry().intersects(other.geometry()), (
                    name, label.text(), type(other).__name__, label.geometry(), other.geometry())
    tracking = win.panels["tracking"]
    assert tracking.unseen_info.text().startswith("never tracked in left: P2b, R1")


def test_detection_settings_readable_at_1280x720(qtbot, tmp_path, minimal_session):
    """At 1280x720 the settings form was about 2.5 rows tall: every basic setting is now
    shown whole, without scrolling the form, and the preview keeps its height."""
    win = make_window(qtbot, tmp_path, minimal_session)
    win.resize(1280, 720)
    wait_for_layout(qtbot, win)
    panel = win.panels["tracking"]
    form = panel.form
    shown = [name for name, c in form.controls.items() if c.isVisible()]
    assert "threshold" in shown and "min_area" in shown and len(shown) >= 6
    for name in shown:
        control = form.controls[name]
        seen = control.visibleRegion().boundingRect()
        assert seen.size() == control.size(), (name, seen, control.size())
    assert panel.preview.height() >= 200


def test_the_trajectory_axis_titles_do_not_touch_in_a_700_px_window(qtbot, tmp_path,
                                                                   minimal_session):
    """At 1024x700 the three plots are about 50 px tall: their rotated titles ("Δx (mm)")
    ran into each other. A low plot's title is the coordinate's name alone."""
    from capture_app.panels.trajectories import TrajectoryPanel

    win = make_window(qtbot, tmp_path, minimal_session)
    panel = win.panels["trajectories"]
    win.resize(1024, 700)
    wait_for_layout(qtbot, win)

    def titles():
        return [p.getAxis("left").label.sceneBoundingRect() for p in panel.plots]

    def apart() -> bool:
        rects = titles()
        return all(a.bottom() <= b.top() for a, b in zip(rects, rects[1:]))

    qtbot.waitUntil(apart, timeout=3000)
    low = [p for p in panel.plots
           if p.getAxis("left").geometry().height() < TrajectoryPanel.LONG_TITLE_PX]
    assert low and all("(mm)" not in p.getAxis("left").labelText for p in low)
    win.resize(1500, 1100)  # tall again: the units come back where there is room
    wait_for_layout(qtbot, win)
    qtbot.waitUntil(lambda: all("(mm)" in p.getAxis("left").labelText for p in panel.plots
                                if p.getAxis("left").geometry().height()
                                >= TrajectoryPanel.LONG_TITLE_PX), timeout=3000)
    assert apart()


def test_the_timeline_puts_the_offsets_below_the_slider_when_narrow(qtbot, tmp_path,
                                                                    minimal_session):
    """The timeline's one row (buttons, slider, frame, time, each camera's offset) was 636 px
    at least: it set the window's least width and left the slider 15 px wide at 1024 px.
    Narrow, the offsets take a row of their own."""
    from capture_app.widgets.timeline import TimelineWidget

    win = make_window(qtbot, tmp_path, minimal_session)
    timeline = win.timeline
    assert timeline.minimumSizeHint().width() <= 400
    box = timeline.offset_box
    for width, two_rows in ((1024, True), (1600, False)):
        win.resize(width, 700)
        wait_for_layout(qtbot, win)
        qtbot.waitUntil(lambda: timeline.slider.width() >= TimelineWidget.SLIDER_PX, timeout=3000)
        below = box.mapTo(timeline, box.rect().topLeft()).y() > timeline.slider.geometry().bottom()
        assert below == two_rows, width
        assert box.isVisible() and timeline.offsets["right"].isVisible()
