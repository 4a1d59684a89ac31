"""A view's tracks outside memory while a session is tracked, and once stored.

:func:`~analysis.capture.session_tracking.track_session` links a view, writes its tracks
into a :class:`TrackFile` (a temporary file) and lets the arrays go, so that the second
view's linking, the checks, the stereo check and the store's write do not hold the first
view's tracks (180 bytes a frame for 20 markers) over the whole recording. The later steps
read and write the file a block of frames or a few markers at a time, through
:attr:`TrackFile.uv` and :attr:`TrackFile.flags`, which index as the arrays they stand for
(a slice of rows, or rows and columns) and return or take numpy arrays.

A temporary file, not the project: the checks change the tracks in place, a block at a
time, and the project keeps an earlier run's complete tracks until the new ones are done
(the detections of an interrupted run are what the project keeps of it:
:mod:`~analysis.capture.track_checkpoint`).

:class:`StoredTracks` is what ``track_session`` returns for a view: the stored tracks,
read from the project when asked, whole (:attr:`StoredTracks.uv`) or a stored chunk at a
time (:meth:`StoredTracks.blocks`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence

import numpy as np

from analysis.markers import MISSING

ROWS = 16384
"""Frames a block of :meth:`TrackFile.blocks` holds (as the store's chunks)."""


class FileField:
    """An ``(n, m) + tail`` array in a file, each column (axis 1) contiguous there from
    byte `offset` on (one of a :class:`TrackFile`'s, ``uv`` or ``flags``), indexed as a
    numpy array: ``[a:b]`` (rows), ``[a:b, j]``, ``[a:b, i:j]`` or ``[a:b, [j, ...]]``
    (rows and columns). Reads return new arrays; assignments take arrays broadcast to the
    selection (cast as numpy casts). `owner` gives ``n``, ``m`` and the file's ``fd``."""

    def __init__(self, owner: "TrackFile", offset: int, tail: tuple[int, ...], dtype) -> None:
        self.owner, self.offset = owner, offset
        self.tail, self.dtype = tail, np.dtype(dtype)
        self.row_bytes = self.dtype.itemsize * int(np.prod(tail, dtype=int))

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.owner.n, self.owner.m) + self.tail

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.owner.n

    def _where(self, key) -> tuple[int, int, np.ndarray, bool]:
        key = key if isinstance(key, tuple) else (key,)
        if len(key) > 2:
            raise IndexError("a TrackFile field takes rows and columns only")
        rows, cols = (key + (slice(None),))[:2]
        if not isinstance(rows, slice):
            raise IndexError("rows of a TrackFile field are a slice")
        a, b, step = rows.indices(self.owner.n)
        if step != 1:
            raise IndexError("rows of a TrackFile field are a slice of step 1")
        scalar = isinstance(cols, (int, np.integer))
        if scalar:
            cols = np.array([int(cols) % self.owner.m])
        elif isinstance(cols, slice):
            cols = np.arange(self.owner.m)[cols]
        else:
            cols = np.arange(self.owner.m)[np.asarray(cols)]
        return a, max(a, b), cols.reshape(-1), scalar

    def _pos(self, j: int, row: int) -> int:
        return self.offset + (int(j) * self.owner.n + row) * self.row_bytes

    def __getitem__(self, key) -> np.ndarray:
        a, b, cols, scalar = self._where(key)
        out = np.empty((b - a, cols.size) + self.tail, self.dtype)
        if b > a:
            size = (b - a) * self.row_bytes
            for k, j in enumerate(cols.tolist()):
                buf = os.pread(self.owner.fd, size, self._pos(j, a))
                out[:, k] = np.frombuffer(buf, self.dtype).reshape((b - a,) + self.tail)
        return out[:, 0] if scalar else out

    def __setitem__(self, key, value) -> None:
        a, b, cols, scalar = self._where(key)
        shape = (b - a,) + self.tail if scalar else (b - a, cols.size) + self.tail
        value = np.broadcast_to(np.asarray(value), shape)
        if scalar:
            value = value[:, None]
        if b <= a:
            return
        for k, j in enumerate(cols.tolist()):
            os.pwrite(self.owner.fd, np.ascontiguousarray(value[:, k], self.dtype).tobytes(),
                      self._pos(j, a))


class TrackFile:
    """A view's tracks, ``uv`` ``(n, m, 2)`` float32 and ``flags`` ``(n, m)`` uint8, in a
    temporary file (each marker's column contiguous there), NaN and ``missing`` until
    written.

    Parameters
    ----------
    n, m : int
        Frames (session frames) and markers.
    markers : sequence of str
        Column names.

    Attributes
    ----------
    uv, flags
        The arrays, read and written a block at a time (:class:`FileField`).
    markers : tuple of str
    first_frame : int
        Session frame of row 0 (always 0).
    """

    first_frame = 0

    def __init__(self, n: int, m: int, markers: Sequence[str] = ()) -> None:
        self.n, self.m = int(n), int(m)
        self.markers = tuple(markers)
        self.file = tempfile.TemporaryFile()
        self.fd = self.file.fileno()
        self.uv = FileField(self, 0, (2,), np.float32)
        self.flags = FileField(self, self.n * self.m * self.uv.row_bytes, (), np.uint8)
        for a in range(0, self.n, ROWS):
            b = min(self.n, a + ROWS)
            self.uv[a:b] = np.float32(np.nan)
            self.flags[a:b] = np.uint8(MISSING)

    @property
    def n_frames(self) -> int:
        return self.n

    def write(self, row: int, uv: np.ndarray, flags: np.ndarray) -> None:
        """Rows ``row..row + len(uv) - 1``: `uv` ``(r, m, 2)``, `flags` ``(r, m)``."""
        self.uv[row:row + uv.shape[0]] = uv
        self.flags[row:row + flags.shape[0]] = flags

    def blocks(self, rows: int = ROWS) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """``(first row, uv, flags)`` of each block of `rows` frames, in order."""
        for a in range(0, self.n, rows):
            b = min(self.n, a + rows)
            yield a, self.uv[a:b], self.flags[a:b]

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> "TrackFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class StoredTracks:
    """A view's tracks as stored in the project (automatic, without a person's
    corrections), read when asked: whole (:attr:`uv`, :attr:`flags`) or a stored chunk at
    a time (:meth:`blocks`), so that holding it holds nothing of the recording.

    The project is read through `store` while it is open, else through a read-only
    store opened on its file for the read.

    Attributes
    ----------
    view : str
    markers : tuple of str
        Column names.
    n_frames : int
        Rows (session frames).
    first_frame : int
        Session frame of row 0 (always 0).
    """

    first_frame = 0

    def __init__(self, store, view: str, markers: Sequence[str], n_frames: int) -> None:
        self.store, self.view = store, view
        self.markers = tuple(markers)
        self.n_frames = int(n_frames)

    def _reading(self):
        from contextlib import nullcontext

        from analysis.session.store import ProjectStore

        if not self.store.closed:
            return nullcontext(self.store)
        return ProjectStore(self.store.path, readonly=True, check=False)

    def blocks(self, dtype=np.float32) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """``(first frame, uv, flags)`` of each stored chunk, in order (`dtype`: of uv)."""
        with self._reading() as store:
            yield from store.iter_tracks(self.view, corrected=False, dtype=dtype)

    def _whole(self, which: int) -> np.ndarray:
        with self._reading() as store:
            return store.get_tracks(self.view, corrected=False, dtype=np.float32)[which]

    @property
    def uv(self) -> np.ndarray:
        """``(n_frames, n_markers, 2)`` float32, the whole recording (read now)."""
        return self._whole(0)

    @property
    def flags(self) -> np.ndarray:
        """``(n_frames, n_markers)`` uint8, the whole recording (read now)."""
        return self._whole(1)

    def tracked_share(self) -> float:
        """Share of marker-frames with a position (observed or filled)."""
        have = size = 0
        for _, uv, _ in self.blocks():
            have += int(np.isfinite(uv[..., 0]).sum())
            size += uv[..., 0].size
        return have / size if size else 0.0
