"""The open session: manifest, project store, media, and the results stored so far.

Every edit goes straight to the project store (one transaction each), then the
matching signal tells the views to redraw. Results are read from the store
once and cached until a signal says they changed.
"""

from __future__ import annotations

import dataclasses
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, Signal

from analysis.session.labels import Labels, load_labels
from analysis.session.manifest import Session, load_session, write_session
from analysis.session.store import ProjectStore, open_store


@dataclasses.dataclass(frozen=True)
class Tracks:
    """2D tracks of one view with corrections applied (see ``ProjectStore.get_tracks``)."""

    uv: np.ndarray          # (n_frames, n_markers, 2), NaN = missing
    flags: np.ndarray       # (n_frames, n_markers) uint8, TRACK_FLAGS bits
    markers: tuple[str, ...]
    meta: dict[str, Any]

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``(uv (n_markers, 2), flags (n_markers,))`` of session frame `frame`, or None."""
        if not 0 <= frame < self.uv.shape[0]:
            return None
        return self.uv[frame], self.flags[frame]


class SessionModel(QObject):
    """The session shown in the window (or none).

    Signals carry the view name where one view changed ("" for all).
    """

    opened = Signal(object)
    closed = Signal()
    offsetsChanged = Signal()
    tracksChanged = Signal(str)
    labelsChanged = Signal(str)
    calibrationChanged = Signal()
    trajectoriesChanged = Signal()
    segmentationChanged = Signal()
    targetsChanged = Signal()

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.session: Session | None = None
        self.store: ProjectStore | None = None
        self.media = None
        self._cache: dict[Any, Any] = {}
        self._executor: ThreadPoolExecutor | None = None
        self._prefetch: list[Future] = []
        self._hold = None  # the session's write lock (backend.hold_session)
        self.busy: str | None = None
        """Who is writing the session when it is open read-only because of them, or None."""
        self._latest = None  # (media, frame, done) asked of decode_latest, not taken yet
        self._latest_lock = threading.Lock()
        self._latest_busy = False
        self._stepper: ThreadPoolExecutor | None = None

    # -- lifecycle -----------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self.session is not None

    def open(self, folder: str | Path, *, readonly: bool = False,
             missing_video_ok: bool = False) -> Session:
        """Open a session folder; raises WorkbenchError (nothing changes) on bad input.

        The same as ``adopt(prepare_session(folder, ...))``; the window runs
        :func:`prepare_session` in a worker and adopts its result, so that it stays
        usable while a long session opens.

        Parameters
        ----------
        readonly : bool
            A look without writing anything (a damaged project file: what can be read
            of it; another user's session): edits and jobs are refused with a message.
        missing_video_ok : bool
            Open without the views whose video is not found.

        Raises
        ------
        DamagedStoreError
            When the project file fails its integrity check (and not `readonly`).
        MissingVideoError
            When a video is not found (and not `missing_video_ok`).
        """
        return self.adopt(prepare_session(folder, readonly=readonly,
                                          missing_video_ok=missing_video_ok, warm=False))

    def adopt(self, opening: "Opening") -> Session:
        """Show the session `opening` made ready (closing the one open before)."""
        self.close()
        self.session, self.store, self.media = opening.session, opening.store, opening.media
        self._hold, self.busy = opening.hold, opening.busy
        self._cache.clear()
        self._cache.update(opening.cache)
        self.opened.emit(opening.session)
        return opening.session

    def close(self) -> None:
        """Close the media and the store (nothing is lost: every edit is saved already)."""
        if self.session is None:
            return
        self._wait_prefetch()
        with self._latest_lock:
            self._latest = None
        if self._stepper is not None:
            self._stepper.shutdown(wait=True)
            self._stepper = None
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
        if self.media is not None and hasattr(self.media, "close"):
            self.media.close()
        if self.store is not None:
            self.store.close()
        if self._hold is not None:
            self._hold.release()
        self.session = self.store = self.media = self._hold = self.busy = None
        self._cache.clear()
        self.closed.emit()

    @property
    def views(self) -> tuple[str, ...]:
        return self.session.views if self.session else ()

    @property
    def markers(self) -> tuple[str, ...]:
        return self.session.markers if self.session else ()

    @property
    def n_frames(self) -> int:
        """Number of session frames any camera recorded."""
        if self.media is None:
            return int(self.session.extra.get("n_frames", 0)) if self.session else 0
        return int(self.media.n_frames)

    # -- media -----------------------------------------------------------------
    def prefetch(self, frame: int, then=None) -> dict[str, Future]:
        """Decode session frame `frame` in the background so that stepping to it is fast.

        Each view is decoded by its own thread (PyAV releases the GIL while
        decoding), straight into the BGRA layout the views draw. The readers
        cache what they decode and serialise access with a lock, so a request
        from the GUI for the same frame waits for the decode instead of
        repeating it. Only one prefetch runs at a time; requests that arrive
        meanwhile are dropped.

        Parameters
        ----------
        then : callable, optional
            ``then(view, bgra or None)`` runs in the same thread after the
            decode (e.g. to compose the picture for the screen).

        Returns
        -------
        dict
            ``{view: Future}`` of `then`'s results (empty when nothing was started).
        """
        if self.media is None or not 0 <= frame < self.n_frames:
            return {}
        if any(not f.done() for f in self._prefetch):
            return {}
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=max(1, len(self.views)),
                                                thread_name_prefix="prefetch")
        media = self.media

        def decode(view):
            try:
                image = media.frame(view, frame, format="bgra")
            except Exception:  # shown, if it persists, when the frame is asked for
                image = None
            return None if then is None else then(view, image)

        futures = {view: self._executor.submit(decode, view) for view in self.views}
        self._prefetch = list(futures.values())
        return futures

    def decode_latest(self, frame: int, done) -> None:
        """Decode every view's picture of session `frame` off the GUI thread, then call
        ``done(frame)`` (from that thread), whether the decode worked or not (:meth:`frame`
        then finds the pictures decoded, or says why not).

        The latest request wins: one asked while another is being decoded replaces the
        one waiting (held-key stepping decodes the frame the timeline is at, not every
        frame it passed). The views are decoded in parallel, one thread each.
        """
        if self.media is None:
            return
        with self._latest_lock:
            self._latest = (self.media, self.views, int(frame), done)
            if self._latest_busy:
                return
            self._latest_busy = True
        if self._stepper is None:
            self._stepper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="step-decode")
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=max(1, len(self.views)),
                                                thread_name_prefix="prefetch")
        self._stepper.submit(self._latest_loop, self._executor)

    def _latest_loop(self, executor: ThreadPoolExecutor) -> None:  # in the stepper thread
        def decode(media, view, frame):
            try:
                media.frame(view, frame, format="bgra")
            except Exception:  # said by frame() on the GUI thread, when it is drawn
                pass

        while True:
            with self._latest_lock:
                request, self._latest = self._latest, None
                if request is None:
                    self._latest_busy = False
                    return
            media, views, frame, done = request
            try:
                for f in [executor.submit(decode, media, v, frame) for v in views]:
                    f.result()
            except RuntimeError:  # the executor shut down: the session is closing
                pass
            try:
                done(frame)
            except Exception:  # a listener gone (the window closed)
                pass

    def _wait_prefetch(self) -> None:
        for f in self._prefetch:
            f.result()
        self._prefetch = []

    def wait_prefetch(self) -> None:
        """Wait until the background decode (if any) has finished."""
        self._wait_prefetch()

    def display_frames(self, frame: int) -> dict[str, np.ndarray | None]:
        """``{view: image (h, w, 4) uint8 BGRA or None}`` of session frame `frame`
        (the layout a ``QImage.Format_RGB32`` wraps without a copy)."""
        if self.media is None:
            return {v: None for v in self.views}
        return {view: self.media.frame(view, frame, format="bgra") for view in self.views}

    def ready_frames(self, frame: int) -> dict[str, np.ndarray | None] | None:
        """:meth:`display_frames` of `frame` if every picture is decoded already, else None
        (never waits)."""
        if self.media is None:
            return {v: None for v in self.views}
        if not hasattr(self.media, "ready_frames") or not 0 <= frame < self.n_frames:
            return None
        return self.media.ready_frames(frame, format="bgra")

    def decode_ahead(self, frames, ready=None) -> None:
        """Decode session `frames` for the views in the background, in that order (a new
        call replaces what an earlier one has not done); ``ready(view, frame)`` is called
        from a decoding thread as each picture is there."""
        if self.media is None or not hasattr(self.media, "decode_ahead"):
            return
        n_frames = self.n_frames
        frames = [f for f in frames if 0 <= f < n_frames]
        if frames:
            self.media.decode_ahead(frames, format="bgra", ready=ready)

    def frames(self, frame: int) -> dict[str, np.ndarray | None]:
        """``{view: image (h, w, 3) uint8 RGB or None}`` of session frame `frame`.

        Made from the pictures the views show (one decode per frame, and the
        readers keep decoding forward in one pixel format).
        """
        import cv2

        return {view: None if image is None else cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
                for view, image in self.display_frames(frame).items()}

    def opening_frame(self) -> int:
        """The session frame to show first: the hand labels' frame when every view
        was labelled in that same frame (and recorded it), otherwise the first
        frame every camera recorded (or the first any camera recorded, when the
        recordings do not overlap)."""
        if self.media is None or not self.views:
            return 0
        ranges = [self.media.frame_range(v) for v in self.views]
        lo, hi = max(r[0] for r in ranges), min(r[1] for r in ranges)
        if lo >= hi:
            return min(r[0] for r in ranges)
        labelled = {self.labels().frame.get(v) for v in self.views}
        if len(labelled) == 1:
            frame = labelled.pop()
            if frame is not None and lo <= frame < hi:
                return int(frame)
        return int(lo)

    @property
    def readonly(self) -> bool:
        """Whether the session is open for a look only (nothing is written)."""
        return self.store is not None and self.store.readonly

    def set_start_frame(self, view: str, start_frame: int) -> None:
        """Change a camera's offset and write ``session.json`` at once."""
        cam = self.session.cameras[view]
        if cam.start_frame == int(start_frame):
            return
        if self.readonly:
            from analysis.errors import StoreError

            raise StoreError("the session is open read-only: the camera offset is not changed",
                             path=self.session.manifest_path)
        cameras = dict(self.session.cameras)
        cameras[view] = dataclasses.replace(cam, start_frame=int(start_frame))
        session = dataclasses.replace(self.session, cameras=cameras)
        write_session(session)
        self.session = session
        self._wait_prefetch()
        if self.media is not None and hasattr(self.media, "close"):
            self.media.close()
        self.media = _open_media(session)
        self.offsetsChanged.emit()

    # -- results, cached ---------------------------------------------------------
    def _cached(self, key: Any, load):
        if key not in self._cache:
            self._cache[key] = load()
        return self._cache[key]

    def invalidate(self, *keys: Any) -> None:
        """Forget cached results of the given keys or kinds."""
        kinds = {k[0] if isinstance(k, tuple) else k for k in keys}
        if kinds & {"tracks", "calibration", "trajectories"}:
            keys = keys + ("out_of_date",)
        for key in list(self._cache):
            if key in keys or (isinstance(key, tuple) and key[0] in keys):
                del self._cache[key]

    def tracks(self, view: str) -> Tracks | None:
        """2D tracks of `view` with corrections applied, or None before tracking."""
        def load():
            got = self.store.get_tracks(view)
            if got is None:
                return None
            uv, flags, meta = got
            return Tracks(uv, flags, tuple(meta.get("markers", ())), meta)
        return self._cached(("tracks", view), load) if self.store else None

    def labels(self) -> Labels:
        """Hand labels (project first, then labels.json) as ``analysis.session.labels.Labels``."""
        return self._cached("labels", lambda: load_labels(self.session, self.store)) \
            if self.session else Labels()

    def calibration(self, view: str) -> dict | None:
        """The calibration document of `view` (K, dist, R, t, P, residuals...), or None."""
        return self._cached(("calibration", view), lambda: self.store.get_calibration(view)) \
            if self.store else None

    def trajectories(self) -> tuple[dict[str, np.ndarray], dict] | None:
        """``({'head': (n_frames, n_markers, 3), 'world': ..., ...}, meta)`` or None."""
        return self._cached("trajectories", lambda: self.store.get_arrays("trajectories")) \
            if self.store else None

    def trajectories_out_of_date(self) -> bool:
        """Whether the stored 3D trajectories were computed from other tracks or another
        calibration than the current ones (a correction since, re-tracking)."""
        def load():
            from capture_app import backend

            return backend.trajectories_out_of_date(self.session, _CachedResults(self))
        return bool(self._cached("out_of_date", load)) if self.store else False

    def segmentation(self) -> dict | None:
        """``{'words': [[s, e, label]], 'phones': [[s, e, ipa]]}`` or None."""
        return self._cached("segmentation", lambda: self.store.get_segmentation()) \
            if self.store else None

    def targets(self) -> list[dict] | None:
        """The articulatory target records, or None."""
        return self._cached("targets", lambda: self.store.get_targets()) if self.store else None

    def reload(self) -> None:
        """Forget every cached result and tell every view (after a job stored new ones)."""
        self._cache.clear()
        self.tracksChanged.emit("")
        self.labelsChanged.emit("")
        self.calibrationChanged.emit()
        self.trajectoriesChanged.emit()
        self.segmentationChanged.emit()
        self.targetsChanged.emit()

    def results_changed(self, *kinds: str, written: dict | None = None) -> None:
        """Forget cached `kinds` ("tracks", "calibration", ...) and emit their signals;
        `written`: ``{kind: value}`` just stored, cached as it is (not read back)."""
        for kind in kinds:
            self.invalidate(kind)
            if written and kind in written:
                self._cache[kind] = written[kind]
            {"tracks": lambda: self.tracksChanged.emit(""),
             "labels": lambda: self.labelsChanged.emit(""),
             "calibration": self.calibrationChanged.emit,
             "trajectories": self.trajectoriesChanged.emit,
             "segmentation": self.segmentationChanged.emit,
             "targets": self.targetsChanged.emit}[kind]()

    # -- edits: each one transaction in the store ----------------------------------
    def correction(self, view: str, frame: int, marker: str) -> tuple[float, float] | None:
        """The person's edit of `marker` in `frame` of `view`, or None."""
        for c in self.store.corrections(view):
            if c.frame == frame and c.marker == marker:
                return (c.u, c.v)
        return None

    def put_correction(self, view: str, frame: int, marker: str, u: float, v: float) -> None:
        """Save a person's edit of one marker (NaN u, v: absent) and redraw."""
        self.store.put_correction(view, frame, marker, u, v)
        self.invalidate(("tracks", view))
        self.tracksChanged.emit(view)

    def delete_correction(self, view: str, frame: int, marker: str) -> None:
        """Remove a person's edit of one marker and redraw."""
        self.store.delete_correction(view, frame, marker)
        self.invalidate(("tracks", view))
        self.tracksChanged.emit(view)

    def set_label(self, view: str, frame: int, marker: str, u: float, v: float) -> None:
        """Place (or move) a hand label; labels of a view belong to one frame.

        The project's labels of a view replace those of ``labels.json`` for
        that view, so the first label placed in the frame of the file's labels
        starts from a copy of them.
        """
        frame_now, pts = self.store.labels(view)
        if not pts:
            from analysis.session.labels import read_labels_file
            file = read_labels_file(self.session)
            if file.frame.get(view) == frame:
                pts, frame_now = dict(file.points.get(view, {})), frame
        if pts and frame_now == frame:
            pts[marker] = (u, v)
            self.store.put_labels(view, frame, pts)
        else:
            self.store.put_labels(view, frame, {marker: (u, v)})
        self.invalidate("labels")
        self.labelsChanged.emit(view)

    def put_labels(self, view: str, frame: int, positions: dict[str, tuple[float, float]]) -> None:
        """Replace the hand labels of `view` by `positions` in `frame`."""
        self.store.put_labels(view, frame, positions)
        self.invalidate("labels")
        self.labelsChanged.emit(view)

    def remove_label(self, view: str, marker: str) -> None:
        """Remove one hand label of `view`."""
        frame, pts = self.store.labels(view)
        if marker in pts:
            pts.pop(marker)
            self.store.put_labels(view, frame, pts)
            self.invalidate("labels")
            self.labelsChanged.emit(view)


class _CachedResults:
    """The store's read API over a SessionModel's cache (what is loaded already is not
    read again)."""

    def __init__(self, model: SessionModel):
        self._model = model

    def get_arrays(self, kind: str):
        return self._model.trajectories() if kind == "trajectories" else \
            self._model.store.get_arrays(kind)

    def get_tracks(self, view: str):
        t = self._model.tracks(view)
        return None if t is None else (t.uv, t.flags, t.meta)

    def get_calibration(self, view: str):
        return self._model.calibration(view)


@dataclasses.dataclass
class Opening:
    """A session made ready to show by :func:`prepare_session` (off the GUI thread)."""

    session: Session
    store: ProjectStore
    media: Any
    cache: dict = dataclasses.field(default_factory=dict)
    """Results read already, as :class:`SessionModel` caches them."""
    hold: Any = None
    """The session's write lock held for the window (``backend.hold_session``), or None."""
    busy: str | None = None
    """Who is writing the session, when it opened read-only because of them."""

    def discard(self) -> None:
        """Close what was opened (the session was not adopted after all)."""
        if self.media is not None and hasattr(self.media, "close"):
            self.media.close()
        self.store.close()
        if self.hold is not None:
            self.hold.release()


def prepare_session(folder: str | Path, *, readonly: bool = False,
                    missing_video_ok: bool = False, warm: bool = True) -> Opening:
    """The slow part of opening a session, safe off the GUI thread: read session.json,
    open and check the project store, index the videos and (with `warm`) read the stored
    results the views draw and decode the frame shown first.

    Parameters and errors as :meth:`SessionModel.open`.
    """
    from analysis.errors import DamagedStoreError
    from analysis.session.store import look_at_damaged

    session = load_session(folder, missing_video_ok=missing_video_ok)
    hold = busy = None
    if not readonly:  # one writer per session: one a batch run is writing opens for a look
        from capture_app import backend
        hold, busy = backend.hold_session(session.folder)
        readonly = busy is not None
    if readonly and not session.project_path.exists():
        store = ProjectStore(":memory:")
        store.readonly = True
    elif readonly:
        try:
            store = open_store(session, readonly=True)
        except DamagedStoreError:
            store = look_at_damaged(session.project_path)
    else:
        try:
            store = open_store(session)
        except BaseException:
            if hold is not None:
                hold.release()
            raise
    try:
        media = _open_media(session)
    except BaseException:
        store.close()
        if hold is not None:
            hold.release()
        raise
    opening = Opening(session, store, media, hold=hold, busy=busy)
    if warm:
        opening.cache = _warm(opening)
    return opening


#: Modules the panels first import when a session opens: imported by the opening's worker
#: (an import on the GUI thread holds the window: the viseme panel's took ~15 ms).
OPENING_IMPORTS = ("analysis.visemes.build", "analysis.visemes.decisions",
                   "analysis.visemes.realisations", "analysis.speech.spectrogram",
                   "scipy.sparse.csgraph", "soundfile")


def _warm(opening: Opening) -> dict:
    """What the views ask for first, read through a model of its own (not shown); what
    fails to read is left to the views to ask for again (and say)."""
    import importlib

    for name in OPENING_IMPORTS:
        try:
            importlib.import_module(name)
        except Exception:  # (a panel that needs it says so itself)
            pass
    model = SessionModel()
    model.session, model.store, model.media = opening.session, opening.store, opening.media
    try:
        for view in model.views:
            model.tracks(view)
            model.calibration(view)
        model.labels()
        model.trajectories()
        model.trajectories_out_of_date()
        model.segmentation()
        model.targets()
        model.display_frames(model.opening_frame())  # kept in the readers' caches
    except Exception:
        pass
    cache = dict(model._cache)
    model.session = model.store = model.media = None  # still open: they are the opening's
    return cache


def _open_media(session: Session):
    """The session's synchronized media reader (analysis.session.stereo)."""
    try:
        from analysis.session.stereo import StereoMedia
    except ImportError:
        return None
    return StereoMedia(session)


def locate_video(folder: str | Path, view: str, video: str | Path) -> Session:
    """Give a moved video its new place in ``session.json`` (atomically)."""
    from analysis.session.manifest import relocate_video

    return relocate_video(folder, view, video)
