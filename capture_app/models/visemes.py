"""The visemes of the open session as the window sees them, and a person's decisions as
undoable edits in the window's one undo stack.

The decisions live in the project (``store.viseme_edits()``, applied in order over the
automatic clustering); a :class:`VisemeDecision` records one through the analysis decision
functions on its first ``redo``, takes it back with the analysis ``undo`` and records the
very same edit again on a later ``redo``: the stored list and the stack always agree.
"""

from __future__ import annotations

from PySide6.QtCore import QObject, Signal

from capture_app import backend
from capture_app.models.edits import Edit


class VisemesModel(QObject):
    """Says when the clustering, a decision or the database changed (``changed``)."""

    changed = Signal()

    def __init__(self, session, parent: QObject | None = None):
        super().__init__(parent)
        self.session = session
        session.targetsChanged.connect(self.changed)
        session.opened.connect(self.changed)
        session.closed.connect(self.changed)

    def state(self) -> dict | None:
        """``backend.viseme_state`` of the open session (None when none is open)."""
        if not self.session.is_open:
            return None
        return backend.viseme_state(self.session.store)


def visemes_model(ctx) -> VisemesModel:
    """The window's one :class:`VisemesModel` (made on first use, kept on the context)."""
    model = getattr(ctx, "visemes", None)
    if model is None:
        model = VisemesModel(ctx.session, ctx.session)
        ctx.visemes = model
    return model


class VisemeDecision(Edit):
    """One decision about the visemes (move, exclude, merge, split, rename).

    Parameters
    ----------
    model : VisemesModel
    op : str
        The decision (``analysis.visemes.decisions.EDIT_OPS``).
    text : str
        Its name in the Edit menu.
    *args, **kwargs
        The decision function's arguments after the store.
    """

    def __init__(self, model: VisemesModel, op: str, text: str, *args, **kwargs):
        super().__init__(text)
        self.model = model
        self.op, self.args, self.kwargs = op, args, kwargs
        self.edit: dict | None = None

    @property
    def store(self):
        return self.model.session.store

    def apply(self) -> None:
        if self.edit is None:
            self.edit = backend.viseme_decision(self.store, self.op, *self.args, **self.kwargs)
        else:
            backend.redo_viseme_decision(self.store, self.edit)
        self.model.changed.emit()

    def revert(self) -> None:
        edits = self.store.viseme_edits()
        if not edits or edits[-1] != self.edit:
            raise ValueError("the project's last viseme decision is not this one (changed "
                             "outside the window?): nothing undone")
        backend.undo_viseme_decision(self.store)
        self.model.changed.emit()
