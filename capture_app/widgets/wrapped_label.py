"""A word-wrapped label whose minimum height is the height of its wrapped lines."""

from __future__ import annotations

from PySide6.QtWidgets import QLabel, QWidget


class WrappedLabel(QLabel):
    """A QLabel with word wrap that asks for as many lines as its text takes at its width.

    A plain word-wrapped QLabel asks its layout for the lines of some width of its own
    choosing: where the layout (or a splitter, which ignores height-for-width) gives it
    that, a text that wraps to more lines at the real width runs into the widgets below
    it. This one asks, as its minimum height, for the lines at its real width.
    """

    def __init__(self, text: str = "", parent: QWidget | None = None):
        super().__init__(text, parent)
        self.setWordWrap(True)

    def _fit(self) -> None:
        old = self.minimumHeight()
        self.setMinimumHeight(0)  # QLabel's height for a width is at least its minimum height
        height = self.heightForWidth(self.width()) if self.text() else 0
        self.setMinimumHeight(max(height, 0) if height != old else old)

    def setText(self, text: str) -> None:
        super().setText(text)
        self._fit()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if event.size().width() != event.oldSize().width():
            self._fit()
