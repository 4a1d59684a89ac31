"""The visemes of the open session as the window sees them, and a person's decisions as
undoable edits in the window's one undo stack.

The decisions live in the project (``store.viseme_edits()``, applied in order over the
automatic clustering); a :class:`VisemeDecision` records one through the analysis decision
functions on its first ``redo``, takes it back with the analysis ``undo`` and records the
very same edit again on a later ``redo``: the stored list and the stack always agree.
:class:`VisemeDecisions` does the same for several at once (a group of realisations moved or
excluded together is one step of the undo stack).
"""

from __future__ import annotations

from PySide6.QtCore import QObject, Signal

from capture_app import backend
from capture_app.models.edits import Edit


class VisemesModel(QObject):
    """Says when the clustering, a decision or the database changed (``changed``)."""

    changed = Signal()

    def __init__(self, session, parent: QObject | None = None, later=None):
        super().__init__(parent)
        self.session = session
        self._later = later   # AppContext.later: an opened session is said in a later pass
        session.targetsChanged.connect(self.changed)
        session.opened.connect(self._opened)
        session.closed.connect(self.changed)

    def _opened(self, opened) -> None:
        # the viseme state (realisations, clustering, decisions) is read in a pass of the
        # event loop of its own, not in the one that shows the session
        if self._later is None:
            self.changed.emit()
        else:
            self._later(lambda: self.session.session is opened and self.changed.emit(),
                        key=("visemes", "opened"))

    def state(self) -> dict | None:
        """``backend.viseme_state`` of the open session (None when none is open)."""
        if not self.session.is_open:
            return None
        return backend.viseme_state(self.session.store)


def visemes_model(ctx) -> VisemesModel:
    """The window's one :class:`VisemesModel` (made on first use, kept on the context)."""
    model = getattr(ctx, "visemes", None)
    if model is None:
        model = VisemesModel(ctx.session, ctx.session, later=getattr(ctx, "later", None))
        ctx.visemes = model
    return model


class VisemeDecisions(Edit):
    """Decisions about the visemes taken together (realisations moved or excluded as a
    group): one undoable edit, recorded in order and taken back together.

    Parameters
    ----------
    model : VisemesModel
    text : str
        Its name in the Edit menu.
    decisions : list of (op, args, kwargs)
        Each decision (``analysis.visemes.decisions.EDIT_OPS``) with the decision function's
        arguments after the store.

    When one of them is refused on the first ``redo``, those recorded before it are taken
    back and the refusal raised: all or none.
    """

    def __init__(self, model: VisemesModel, text: str, decisions):
        super().__init__(text)
        self.model = model
        self.decisions = [(op, tuple(args), dict(kwargs)) for op, args, kwargs in decisions]
        self.edits: list[dict] | None = None

    @property
    def store(self):
        return self.model.session.store

    def apply(self) -> None:
        if self.edits is None:
            done: list[dict] = []
            try:
                for op, args, kwargs in self.decisions:
                    done.append(backend.viseme_decision(self.store, op, *args, **kwargs))
            except BaseException:
                for _ in done:
                    backend.undo_viseme_decision(self.store)
                raise
            self.edits = done
        else:
            for edit in self.edits:
                backend.redo_viseme_decision(self.store, edit)
        self.model.changed.emit()

    def revert(self) -> None:
        n = len(self.edits or ())
        edits = list(self.store.viseme_edits())
        if n == 0 or edits[-n:] != self.edits:
            raise ValueError("the project's last viseme decisions are not these (changed "
                             "outside the window?): nothing undone")
        for _ in range(n):
            backend.undo_viseme_decision(self.store)
        self.model.changed.emit()


class VisemeDecision(VisemeDecisions):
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
        super().__init__(model, text, [(op, args, kwargs)])

    @property
    def edit(self) -> dict | None:
        """The decision as recorded (None before the first ``redo``)."""
        return self.edits[0] if self.edits else None
