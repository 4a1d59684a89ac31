"""Undoable edits of the project: each one a transaction in the store.

A :class:`QUndoCommand` holds what it needs to undo itself; the store is
written on ``redo`` (also when first pushed) and on ``undo``.
"""

from __future__ import annotations

from PySide6.QtGui import QUndoCommand

from capture_app.models.messages import MessageLog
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
        try:
            self.session.put_correction(*self.key, *self.new)
        except BaseException:
            self.setObsolete(True)  # nothing was saved: the stack drops it
            raise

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
        try:
            self.session.set_label(self.view, self.frame, self.marker, *self.new)
        except BaseException:
            self.setObsolete(True)  # nothing was saved: the stack drops it
            raise

    def undo(self) -> None:
        self.session.put_labels(self.view, self.old_frame if self.old_frame is not None
                                else self.frame, self.old_points)


class SetStartFrame(QUndoCommand):
    """Change a camera's frame offset (``start_frame`` in session.json).

    The first ``redo`` (on push) applies the change silently: whoever pushes
    says what happened. Later undos and redos write a message to `messages`
    when given, and show a failure to write session.json there too instead
    of raising.
    """

    def __init__(self, session: SessionModel, view: str, start_frame: int,
                 messages: MessageLog | None = None):
        super().__init__(f"{view} start_frame = {start_frame}")
        self.session = session
        self.view = view
        self.new = int(start_frame)
        self.old = session.session.cameras[view].start_frame
        self.messages = messages
        self._pushed = False

    def redo(self) -> None:
        if not self._pushed:
            self._pushed = True
            self.session.set_start_frame(self.view, self.new)
            return
        self._apply(self.new, "redone")

    def undo(self) -> None:
        self._apply(self.old, "undone")

    def _apply(self, value: int, how: str) -> None:
        if self.messages is None:
            self.session.set_start_frame(self.view, value)
            return
        try:
            self.session.set_start_frame(self.view, value)
        except (ValueError, OSError) as exc:
            self.messages.exception(exc, f"{self.view} camera: start_frame not {how}")
        else:
            self.messages.info(f"{self.view} camera: start_frame = {value} "
                               f"({how}, saved to session.json)")


class ReplaceLabels(QUndoCommand):
    """Replace the hand labels of one or more views by points placed in one frame.

    Undo restores each view's previous project labels (their frame and points;
    none, when the view had none in the project).

    Parameters
    ----------
    session : SessionModel
    frame : int
        Session frame of the new labels.
    after : dict
        ``{view: {marker: (u, v)}}``, the whole new labels of each view.
    text : str, optional
        The command's name in the Edit menu.
    """

    def __init__(self, session: SessionModel, frame: int,
                 after: dict[str, dict[str, tuple[float, float]]], text: str | None = None):
        super().__init__(text or f"labels of frame {int(frame)}")
        self.session = session
        self.frame = int(frame)
        self.after = {view: {m: (float(u), float(v)) for m, (u, v) in pts.items()}
                      for view, pts in after.items()}
        self.before = {view: session.store.labels(view) for view in self.after}

    def _restore(self, views) -> None:
        for view in views:
            old_frame, pts = self.before[view]
            self.session.put_labels(view, self.frame if old_frame is None else old_frame,
                                    dict(pts))

    def redo(self) -> None:
        done = []
        try:
            for view, pts in self.after.items():
                self.session.put_labels(view, self.frame, pts)
                done.append(view)
        except Exception:
            # not kept on the stack (push deletes an obsolete command): nothing was changed
            self.setObsolete(True)
            self._restore(done)
            raise

    def undo(self) -> None:
        self._restore(self.before)


class SetRois(QUndoCommand):
    """Change the regions of interest of the detection settings (``rois``).

    Parameters
    ----------
    model : SettingsModel
        The detection settings being edited (saved to the project on change).
    rois : dict
        ``{view: (x, y, width, height)}``; a view left out is searched whole.
    text : str, optional
        The command's name in the Edit menu.
    """

    def __init__(self, model, rois: dict[str, tuple[int, int, int, int]],
                 text: str | None = None):
        super().__init__(text or "regions of interest")
        self.model = model
        self.new = {view: tuple(int(x) for x in r) for view, r in rois.items()}
        self.old = dict(model.settings.rois)

    def redo(self) -> None:
        try:
            self.model.set_value("rois", dict(self.new))
        except Exception:
            self.setObsolete(True)
            raise

    def undo(self) -> None:
        self.model.set_value("rois", dict(self.old))
