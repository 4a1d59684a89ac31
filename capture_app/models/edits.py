"""Undoable edits of the project: each one a transaction in the store.

An :class:`Edit` holds what it needs to undo itself; the store is written on
``redo`` (also when first pushed) and on ``undo``. A failure to save on the
push raises (the stack drops the edit: nothing was saved); on a later undo or
redo it is kept in ``failed`` instead, for whoever moved the stack to report
and put the stack back (an exception raised inside Qt's undo would surface in
some other slot).
"""

from __future__ import annotations

from PySide6.QtGui import QUndoCommand

from capture_app.models.messages import MessageLog
from capture_app.models.session import SessionModel


class Edit(QUndoCommand):
    """An undoable edit: subclasses write in `apply` (do, redo) and `revert` (undo).

    Attributes
    ----------
    failed : Exception or None
        Why the last undo or redo could not be saved (None: it was).
    """

    def __init__(self, text: str):
        super().__init__(text)
        self.failed: Exception | None = None
        self._pushed = False

    def apply(self) -> None:
        raise NotImplementedError

    def revert(self) -> None:
        raise NotImplementedError

    def redo(self) -> None:
        self.failed = None
        if not self._pushed:
            try:
                self.apply()
            except BaseException:
                self.setObsolete(True)  # nothing was saved: the stack drops it
                raise
            self._pushed = True
            return
        try:
            self.apply()
        except (ValueError, OSError) as exc:
            self.failed = exc

    def undo(self) -> None:
        self.failed = None
        try:
            self.revert()
        except (ValueError, OSError) as exc:
            self.failed = exc


class CorrectMarker(Edit):
    """Move (or mark absent, NaN) one marker in one frame of one view."""

    def __init__(self, session: SessionModel, view: str, frame: int, marker: str,
                 u: float, v: float):
        super().__init__(f"correct {marker} in {view} frame {frame}")
        self.session = session
        self.key = (view, int(frame), marker)
        self.new = (float(u), float(v))
        self.old = session.correction(view, int(frame), marker)

    def apply(self) -> None:
        self.session.put_correction(*self.key, *self.new)

    def revert(self) -> None:
        if self.old is None:
            self.session.delete_correction(*self.key)
        else:
            self.session.put_correction(*self.key, *self.old)


class PlaceLabel(Edit):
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

    def apply(self) -> None:
        self.session.set_label(self.view, self.frame, self.marker, *self.new)

    def revert(self) -> None:
        self.session.put_labels(self.view, self.old_frame if self.old_frame is not None
                                else self.frame, self.old_points)


class SetStartFrame(Edit):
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

    def apply(self) -> None:
        self._set(self.new, "redone")

    def revert(self) -> None:
        self._set(self.old, "undone")

    def _set(self, value: int, how: str) -> None:
        self.session.set_start_frame(self.view, value)
        if self.messages is not None and self._pushed:  # the push itself says nothing
            self.messages.info(f"{self.view} camera: start_frame = {value} "
                               f"({how}, saved to session.json)")


class ReplaceLabels(Edit):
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

    def apply(self) -> None:
        done = []
        try:
            for view, pts in self.after.items():
                self.session.put_labels(view, self.frame, pts)
                done.append(view)
        except Exception:
            self._restore(done)  # all views or none
            raise

    def revert(self) -> None:
        self._restore(self.before)


class SetRois(Edit):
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

    def apply(self) -> None:
        self.model.set_value("rois", dict(self.new))

    def revert(self) -> None:
        self.model.set_value("rois", dict(self.old))


class SetSettings(Edit):
    """Replace a settings record at once (e.g. the detection settings proposed from the
    labels): one undoable edit however many fields it changes.

    Parameters
    ----------
    model : SettingsModel
        The settings being edited (saved to the project on change).
    settings : dataclass record
        The new record, of the model's class.
    text : str, optional
        The command's name in the Edit menu.
    """

    def __init__(self, model, settings, text: str | None = None):
        super().__init__(text or "settings")
        self.model = model
        self.new = settings
        self.old = model.settings

    def apply(self) -> None:
        self.model.set_settings(self.new)

    def revert(self) -> None:
        self.model.set_settings(self.old)
