"""The segmentation being edited, its undoable edits and the editor's view settings.

One history: every edit of the segmentation editor is one :class:`SegmentationEdit` in the
window's undo stack, holding the store form before and after. The edit itself is made by the
segmentation model's own methods (``move_boundary``, ``split``, ``merge``...), which check
it and keep the tiling; the object edited stays the editor's once saved, with the model's
own history cleared (``clear_history``): its undo is never used in the window. An undo or
redo rebuilds the segmentation from the store form it writes.
Every edit (and its undo and redo) is written to the project at once, in one transaction
(``store.put_segmentation``); only the rows an edit changed are encoded again
(``backend.rows_encoder``), so a save costs little more than the write itself.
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


def _reuse_rows(cols: list[np.ndarray], old: list | None) -> list[list]:
    """Rows ``[cols[0][i], cols[1][i], ...]`` as lists, `old`'s own row lists where `old`
    has the same row at the same distance from the start or the end (an edit changes a few
    rows: the others are neither made again nor encoded again)."""
    n = len(cols[0])
    m = len(old) if isinstance(old, list) else 0
    k = min(n, m)
    head = tail = 0
    if k:
        ahead = np.zeros(k, bool)
        behind = np.zeros(k, bool)
        try:
            for j, col in enumerate(cols):
                was = np.array([r[j] for r in old], dtype=col.dtype)
                ahead |= col[:k] != was[:k]
                behind |= col[n - k:] != was[m - k:]
        except (TypeError, ValueError, IndexError, KeyError):   # not rows: all made anew
            ahead[:] = behind[:] = True
        hit = np.flatnonzero(ahead)
        head = int(hit[0]) if hit.size else k
        hit = np.flatnonzero(behind[::-1])
        tail = min(int(hit[0]) if hit.size else k, k - head)
    fresh = [list(r) for r in zip(*(col[head:n - tail].tolist() for col in cols))]
    return (old[:head] if head else []) + fresh + (old[m - tail:] if tail else [])


def store_form(segmentation, like: dict | None = None) -> dict:
    """The store form of `segmentation` (equal to ``backend.segmentation_dict``), made of
    the row lists of the store form `like` wherever a row is the same.

    A drop makes a few rows new instead of thousands: no garbage-collector pause every few
    drops, undo steps that share their rows, and a save that encodes only the new ones.
    """
    like = like or {}
    out: dict = {}
    for name in ("words", "phones"):
        t = segmentation.boundaries(name)
        labels = np.array(segmentation.labels(name), dtype=object)
        out[name] = _reuse_rows([t[:-1], t[1:], labels], like.get(name))
    if segmentation.aligner is not None:
        out["aligner"] = segmentation.aligner
    conf = segmentation.confidence_points()
    if len(conf):
        rounded = np.array([round(float(c), 4) for c in conf[:, 1]])
        out["confidence"] = _reuse_rows([conf[:, 0].astype(float), rounded],
                                        like.get("confidence"))
    return out


class SegmentationDoc(QObject):
    """The session's segmentation and audio, as the editor shows them.

    The segmentation is read from the project whenever it changes there
    (``SessionModel.segmentationChanged``); :meth:`edit` changes it through the
    window's undo stack.

    A session's audio and segmentation are read when it opens, off the GUI thread
    (:meth:`_opened`; the window's opening pass stays short), and installed when read
    (``loaded``). Whatever asks for them before (:attr:`segmentation`, :attr:`samples`...)
    reads them at once instead, and the background result is dropped.

    Signals
    -------
    changed : the segmentation is another one (an edit, an undo, a job, a session).
    audioChanged : the samples are another recording (or none).
    loaded : the session's audio and segmentation are installed (after both signals above).

    Attributes
    ----------
    moved : (tier, index) or None
        While ``changed`` is emitted for an edit that only moved boundary `index` of `tier`:
        which one (a view may redraw only around it); None for any other change.
    """

    changed = Signal()
    audioChanged = Signal()
    loaded = Signal()

    def __init__(self, session: SessionModel, undo, parent: QObject | None = None,
                 workers=None, later=None):
        super().__init__(parent)
        self.session = session
        self.undo = undo
        self.workers = workers    # a QThreadPool for the background reading (None: at once)
        #: ``later(task, key)`` (the window's GUI queue): where what the background reading
        #: read is installed (drawn), a pass of the event loop of its own; None: at once.
        self.later = later
        self._read_done = None    # what the background reading read, not installed yet
        self._samples = np.zeros(0, np.float32)
        self._sample_rate = 16000
        self._audio_error: str | None = None
        self._segmentation = backend.segmentation_from_dict(None, 0.0)
        self._load_error: str | None = None
        self._loading = None      # the background reading under way (its worker), or None
        self._generation = 0      # sessions opened so far (a late reading is dropped)
        #: Installing a session just read: the listeners of ``changed`` and ``audioChanged``
        #: may leave the drawing to ``loaded``.
        self.installing = False
        self._data: dict | None = None      # the store form of `segmentation`
        self._written: tuple | None = None  # what put() just wrote (no need to read it back)
        self.moved: tuple[str, int] | None = None
        self._encoder = backend.rows_encoder()   # the text of the rows saved last
        session.opened.connect(self._opened)
        session.closed.connect(self._closed)
        session.segmentationChanged.connect(self.reload)

    # -- what was read, read at once when asked before the background reading ended ---------
    def _ensure(self) -> None:
        if self._loading is not None:
            got, self._read_done = self._read_done, None
            self._install(got if got is not None
                          else _read(self.session.session, self.session.segmentation()))

    @property
    def is_loading(self) -> bool:
        """Whether the session's audio and segmentation are still being read."""
        return self._loading is not None

    @property
    def samples(self) -> np.ndarray:
        self._ensure()
        return self._samples

    @property
    def sample_rate(self) -> int:
        self._ensure()
        return self._sample_rate

    @property
    def audio_error(self) -> str | None:
        """Why the session's audio could not be read (None: it was, or there is none open)."""
        self._ensure()
        return self._audio_error

    @property
    def load_error(self) -> str | None:
        """Why the stored segmentation could not be read (None: it was)."""
        self._ensure()
        return self._load_error

    @property
    def segmentation(self):
        """The segmentation edited (``analysis.speech.segmentation.Segmentation``)."""
        self._ensure()
        return self._segmentation

    @property
    def duration(self) -> float:
        """Seconds shown: the audio's length (or the segmentation's, the longer)."""
        return max(len(self.samples) / self.sample_rate, self.segmentation.duration)

    def _opened(self, session) -> None:
        self._generation += 1
        self._data = self.session.segmentation()
        self._encoder.clear()
        if self.workers is None:
            self._install(_read(session, self._data))
            return
        from capture_app.workers import Worker

        worker = Worker(_read_tagged, self._generation, session, self._data,
                        with_progress=False)
        worker.signals.returned.connect(self._read_in_background)
        self._loading = worker
        self.workers.start(worker)

    def _read_in_background(self, tagged) -> None:
        generation, got = tagged
        if generation != self._generation or self._loading is None:
            return
        if self.later is None:
            self._install(got)
            return
        self._read_done = got
        self.later(lambda: self._install_read(generation), key=("segmentation", id(self)))

    def _install_read(self, generation: int) -> None:
        if generation == self._generation and self._loading is not None \
                and self._read_done is not None:
            got, self._read_done = self._read_done, None
            self._install(got)

    def _install(self, got) -> None:
        """Show what :func:`_read` read (audio, then segmentation), then say ``loaded``."""
        self._loading = None
        (self._samples, self._sample_rate, self._audio_error, built,
         self._load_error) = got
        data = self.session.segmentation() if self.session.is_open else None
        if data is not self._data:    # replaced while it was read: read the new one
            self._data, built = data, None
            self._load_error = None
        self.installing = True
        try:
            self.audioChanged.emit()
            if built is None:
                self.reload()
            else:
                self._segmentation = built
                self.changed.emit()
        finally:
            self.installing = False
        self.loaded.emit()

    def _closed(self) -> None:
        self._generation += 1
        self._loading = None
        self._read_done = None
        self._data = None
        self._encoder.clear()
        self._samples = np.zeros(0, np.float32)
        self._audio_error = None
        self.audioChanged.emit()
        self._segmentation = backend.segmentation_from_dict(None, 0.0)
        self._load_error = None
        self.changed.emit()

    def reload(self) -> None:
        """Read the segmentation from the project again."""
        if self._loading is not None:   # (the background reading reads the new one)
            return
        built, moved = None, None
        if self._written is not None:
            (data, built, moved), self._written = self._written, None
        else:
            data = self.session.segmentation() if self.session.is_open else None
        self._data = data
        if built is not None:         # the object just edited and saved: nothing to rebuild
            built.clear_history()
            self._segmentation, self._load_error = built, None
        else:
            self._segmentation, self._load_error = _build(data, len(self._samples)
                                                          / self._sample_rate)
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
            backend.save_segmentation(store, data, self._encoder.encode(data))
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
            self.undo.push(SegmentationEdit(self, store_form(seg, self.data()), text,
                                            built=seg, moved=moved))
        except BaseException:
            self.reload()   # not saved: back to what the project holds
            raise
        return out

    def replace(self, segmentation, text: str) -> None:
        """Make `segmentation` the project's, as one undoable edit named `text`."""
        self.undo.push(SegmentationEdit(self, store_form(segmentation, self.data()), text))


def _build(data: dict | None, audio_s: float):
    """(segmentation, why it could not be read or None) of the store form `data`."""
    try:
        return backend.segmentation_from_dict(data, audio_s), None
    except ValueError as exc:
        return backend.segmentation_from_dict(None, audio_s), str(exc)


def _read(session, data: dict | None) -> tuple:
    """A session's audio and its segmentation built from the store form `data` (safe off
    the GUI thread): ``(samples, sample_rate, audio error, segmentation, its error)``."""
    try:
        samples, rate = backend.read_session_audio(session)
        audio_error = None
    except (ValueError, OSError) as exc:
        samples, rate, audio_error = np.zeros(0, np.float32), 16000, str(exc)
    return (samples, rate, audio_error, *_build(data, len(samples) / rate))


def _read_tagged(generation: int, session, data: dict | None) -> tuple:
    """``(generation, what _read read)``; an unexpected failure is said as the audio's."""
    try:
        return generation, _read(session, data)
    except Exception as exc:  # the segmentation is then built on the GUI thread
        return generation, (np.zeros(0, np.float32), 16000,
                            f"not read ({type(exc).__name__}: {exc})", None, None)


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
