"""Which marker a click on a view places (one panel at a time arms it)."""

from __future__ import annotations

from typing import Sequence

from PySide6.QtCore import QObject, Signal


class LabelTool(QObject):
    """The marker the next click places, and the panel that asked for it.

    Attributes
    ----------
    action : {"label", "correct"}
        A click places a hand label (first frame, calibration points) or a
        correction of the tracks in the shown frame.
    owner : str or None
        Name of the panel that armed the tool (None: clicks label nothing).
    marker : str or None
    order : tuple of str
        Markers to label in turn; after a click the tool moves to the next
        one not yet labelled in that view.
    """

    changed = Signal()

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.owner: str | None = None
        self.marker: str | None = None
        self.order: tuple[str, ...] = ()
        self.action = "label"

    def arm(self, owner: str, marker: str, order: Sequence[str] = (), action: str = "label") -> None:
        """Let clicks place `marker` for panel `owner` (as a label or a correction)."""
        if action not in ("label", "correct"):
            raise ValueError(f"action must be 'label' or 'correct', got {action!r}")
        state = (owner, marker, tuple(order) or self.order, action)
        if state == (self.owner, self.marker, self.order, self.action):
            return
        self.owner, self.marker, self.order, self.action = state
        self.changed.emit()

    def disarm(self, owner: str | None = None) -> None:
        """Clicks place nothing any more (only if `owner` armed the tool, when given)."""
        if self.owner is None or (owner is not None and owner != self.owner):
            return
        self.owner = self.marker = None
        self.changed.emit()

    def advance(self, labelled: Sequence[str]) -> None:
        """Move to the next marker of `order` not in `labelled` (disarm when none is left)."""
        if self.marker not in self.order or self.action != "label":
            return
        i = self.order.index(self.marker)
        rest = [m for m in self.order[i + 1:] + self.order[:i] if m not in set(labelled)]
        if rest:
            self.marker = rest[0]
            self.changed.emit()
        else:
            self.disarm()
