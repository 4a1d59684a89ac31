"""The segmentation being edited, its undoable edits and the editor's view settings.

One history: every edit of the segmentation editor is one :class:`SegmentationEdit` in the
window's undo stack, holding the store form before and after. The edit itself is made by the
segmentation model's own methods (``move_boundary``, ``split``, ``merge``...), which check
it and keep the tiling; the object edited stays the editor's once saved, with the model's
own history cleared (``clear_history``): its undo is never used in the window. An undo or
redo rebuilds the segmentation from the store form it writes.
Every edit (and its undo and redo) is written to the project at once
(``store.put_segmentation``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import QObject, Signal

from capture_app import backend
from capture_app.models.edits import Edit
from capture_app.models.session import SessionModel

VIEW_SETTINGS_KIND, VIEW_SETTINGS_NAME = "gui", "segmentation_view"


@dataclass(frozen=True)
class SpectrogramView:
    """How the editor draws the spectrogram (remembered in the project).

    Attributes
    ----------
    band : {"wide", "narrow"}
        Wide band (5 ms window: formants and boundaries) or narrow band (30 ms: harmonics).
    dynamic_range_db : float
        Levels this far below the maximum of the visible span are white.
    max_freq : float
        Highest frequency shown, Hz.
    snap : bool
        A dropped boundary moves to the nearest zero crossing (within 5 ms).
    """

    band: str = "wide"
    dynamic_range_db: float = 50.0
    max_freq: float = 5000.0
    snap: bool = False

    def __post_init__(self):
        if self.band not in ("wide", "narrow"):
            raise ValueError(f"band must be 'wide' or 'narrow', got {self.band!r}")
        if not 10.0 <= float(self.dynamic_range_db) <= 120.0:
            raise ValueError(f"dynamic range must be 10-120 dB, got {self.dynamic_range_db}")
        if not 500.0 <= float(self.max_freq) <= 24000.0:
            raise ValueError(f"maximum frequency must be 500-24000 Hz, got {self.max_freq}")


def load_view_settings(store) -> SpectrogramView:
    """The editor's view settings saved in the project (defaults where none are)."""
    data = store.get_document(VIEW_SETTINGS_KIND, VIEW_SETTINGS_NAME) if store else None
    if not isinstance(data, dict):
        return SpectrogramView()
    known = {k: v for k, v in data.items() if k in SpectrogramView.__dataclass_fields__}
    try:
        return SpectrogramView(**known)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"saved spectrogram settings: {exc}") from None


def save_view_settings(store, settings: SpectrogramView) -> None:
    """Save the editor's view settings in the project (not when it is read-only)."""
    if store is not None and not getattr(store, "readonly", False):
        store.put_document(VIEW_SETTINGS_KIND, VIEW_SETTINGS_NAME, asdict(settings))


class SegmentationDoc(QObject):
    """The session's segmentation and audio, as the editor shows them.

    The segmentation is read from the project whenever it changes there
    (``SessionModel.segmentationChanged``); :meth:`edit` changes it through the
    window's undo stack.

    Signals
    -------
    changed : the segmentation is another one (an edit, an undo, a job, a session).
    audioChanged : the samples are another recording (or none).

    Attributes
    ----------
    moved : (tier, index) or None
        While ``changed`` is emitted for an edit that only moved boundary `index` of `tier`:
        which one (a view may redraw only around it); None for any other change.
    """

    changed = Signal()
    audioChanged = Signal()

    def __init__(self, session: SessionModel, undo, parent: QObject | None = None):
        super().__init__(parent)
        self.session = session
        self.undo = undo
        self.samples = np.zeros(0, np.float32)
        self.sample_rate = 16000
        self.audio_error: str | None = None
        self.segmentation = backend.segmentation_from_dict(None, 0.0)
        self.load_error: str | None = None
        self._data: dict | None = None      # the store form of `segmentation`
        self._written: tuple | None = None  # what put() just wrote (no need to read it back)
        self.moved: tuple[str, int] | None = None
        session.opened.connect(self._opened)
        session.closed.connect(self._closed)
        session.segmentationChanged.connect(self.reload)

    @property
    def duration(self) -> float:
        """Seconds shown: the audio's length (or the segmentation's, the longer)."""
        return max(len(self.samples) / self.sample_rate, self.segmentation.duration)

    def _opened(self, session) -> None:
        try:
            self.samples, self.sample_rate = backend.read_session_audio(session)
            self.audio_error = None
        except (ValueError, OSError) as exc:
            self.samples, self.sample_rate = np.zeros(0, np.float32), 16000
            self.audio_error = str(exc)
        self.audioChanged.emit()
        self.reload()

    def _closed(self) -> None:
        self._data = None
        self.samples = np.zeros(0, np.float32)
        self.audio_error = None
        self.audioChanged.emit()
        self.segmentation = backend.segmentation_from_dict(None, 0.0)
        self.changed.emit()

    def reload(self) -> None:
        """Read the segmentation from the project again."""
        built, moved = None, None
        if self._written is not None:
            (data, built, moved), self._written = self._written, None
        else:
            data = self.session.segmentation() if self.session.is_open else None
        self._data = data
        audio_s = len(self.samples) / self.sample_rate
        if built is not None:         # the object just edited and saved: nothing to rebuild
            built.clear_history()
            self.segmentation, self.load_error = built, None
        else:
            try:
                self.segmentation = backend.segmentation_from_dict(data, audio_s)
                self.load_error = None
            except ValueError as exc:
                self.segmentation = backend.segmentation_from_dict(None, audio_s)
                self.load_error = str(exc)
        self.moved = moved
        try:
            self.changed.emit()
        finally:
            self.moved = None

    def data(self) -> dict | None:
        """The store form of what is in the project now (None: no segmentation yet)."""
        return self._data if self.session.is_open else None

    def put(self, data: dict | None, built=None, moved: tuple[str, int] | None = None) -> None:
        """Write the store form `data` to the project (None: remove it) and redraw; `built`:
        the segmentation `data` was made from (kept instead of one rebuilt), `moved`: the
        boundary the edit moved (``moved`` while ``changed`` is emitted)."""
        store = self.session.store
        if data is None:
            if getattr(store, "readonly", False):
                raise ValueError("the project is open read-only: nothing is saved")
            store.delete_document("segmentation", "current")
        else:
            backend.save_segmentation(store, data)
        self._written = (data, built, moved)
        self.session.results_changed("segmentation", written={"segmentation": data})

    def edit(self, text: str, change: Callable[[Any], Any], *,
             moved: tuple[str, int] | None = None) -> Any:
        """Apply ``change(segmentation)`` to the segmentation and push the result as one
        undoable edit named `text`; returns what `change` returned. `moved`: the edit only
        moves that ``(tier, boundary)`` (views redraw around it only).

        Raises
        ------
        ValueError
            When the segmentation model refuses the edit (``WorkbenchError``) or the
            project cannot be written: nothing changes then.
        """
        if not self.session.is_open:
            raise ValueError("no session is open")
        seg = self.segmentation
        out = change(seg)   # the model's edits change nothing when they refuse
        try:
            self.undo.push(SegmentationEdit(self, backend.segmentation_dict(seg), text,
                                            built=seg, moved=moved))
        except BaseException:
            self.reload()   # not saved: back to what the project holds
            raise
        return out

    def replace(self, segmentation, text: str) -> None:
        """Make `segmentation` the project's, as one undoable edit named `text`."""
        self.undo.push(SegmentationEdit(self, backend.segmentation_dict(segmentation), text))


class SegmentationEdit(Edit):
    """One edit of the segmentation: the store form before and after it."""

    def __init__(self, doc: SegmentationDoc, after: dict, text: str, *, built=None,
                 moved: tuple[str, int] | None = None):
        super().__init__(text)
        self.doc = doc
        self.before = doc.data()
        self.after = after
        self._built, self._moved = built, moved   # for the first apply only

    def apply(self) -> None:
        built, moved, self._built, self._moved = self._built, self._moved, None, None
        self.doc.put(self.after, built, moved)

    def revert(self) -> None:
        self.doc.put(self.before)
