"""The window's layout on small and half screens: what sets its smallest size, tab bars that
belong to their tab groups and to nothing else, labels that do not cover each other."""

from __future__ import annotations

import pytest
from PySide6.QtWidgets import QTabBar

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
