"""Whether a widget can be seen by the person, not only ``isVisible()``."""

from __future__ import annotations

from PySide6.QtWidgets import QDockWidget, QWidget


def shown(widget: QWidget) -> bool:
    """Whether `widget` can be seen: Qt keeps a dock that is behind another's tab visible
    (``isVisible()`` is True) and moves it out of the window, where nothing of it shows."""
    return widget.isVisible() and not widget.visibleRegion().isEmpty()


def dock_of(widget: QWidget) -> QDockWidget | None:
    """The dock `widget` sits in, or None (to be told when its tab is chosen: no show
    event comes then, only the dock's ``visibilityChanged``)."""
    dock = widget.parentWidget()
    while dock is not None and not isinstance(dock, QDockWidget):
        dock = dock.parentWidget()
    return dock
