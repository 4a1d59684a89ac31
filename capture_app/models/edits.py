"""Undoable edits of the project: each one a transaction in the store.

A :class:`QUndoCommand` holds what it needs to undo itself; the store is
written on ``redo`` (also when first pushed) and on ``undo``.
"""

from __future__ import annotations

from PySide6.QtGui import QUndoCommand

from capture_app.models.session import SessionModel


class CorrectMarker(QUndoCommand):
    """Move (or mark absent, NaN) one marker in one frame of one view."""

    def __init__(self, session: SessionModel, view: str, frame: int, marker: str,
                 u: float, v: float):
        super().__init__(f"correct {marker} in {view} frame {frame}")
        self.session = session
        self.key = (view, int(frame), marker)
        self.new = (float(u), float(v))
        self.old = session.correction(view, int(frame), marker)

    def redo(self) -> None:
        self.session.put_correction(*self.key, *self.new)

    def undo(self) -> None:
        if self.old is None:
            self.session.delete_correction(*self.key)
        else:
            self.session.put_correction(*self.key, *self.old)


class PlaceLabel(QUndoCommand):
    """Place or move a hand label (calibration points, first-frame markers)."""

    def __init__(self, session: SessionModel, view: str, frame: int, marker: str,
                 u: float, v: float):
        super().__init__(f"label {marker} in {view} frame {frame}")
        self.session = session
        self.view, self.frame, self.marker = view, int(frame), marker
        self.new = (float(u), float(v))
        old_frame, pts = session.store.labels(view)
        self.old_frame = old_frame
        self.old_points = dict(pts)

    def redo(self) -> None:
        self.session.set_label(self.view, self.frame, self.marker, *self.new)

    def undo(self) -> None:
        self.session.put_labels(self.view, self.old_frame if self.old_frame is not None
                                else self.frame, self.old_points)


class SetStartFrame(QUndoCommand):
    """Change a camera's frame offset (``start_frame`` in session.json)."""

    def __init__(self, session: SessionModel, view: str, start_frame: int):
        super().__init__(f"{view} start_frame = {start_frame}")
        self.session = session
        self.view = view
        self.new = int(start_frame)
        self.old = session.session.cameras[view].start_frame

    def redo(self) -> None:
        self.session.set_start_frame(self.view, self.new)

    def undo(self) -> None:
        self.session.set_start_frame(self.view, self.old)
