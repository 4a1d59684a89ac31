"""Tracking that keeps its work: the detections of a view saved as it goes, resumed later.

Decoding and detecting the dots is nearly all of tracking's time; linking them
into identities takes a fraction of it. So while a view is tracked, its
detections go to the project every `every` frames (then in chunks of a quarter
of the frames done, at most :data:`MOST_CHUNKS` times `every`: with `every` 500,
2000 frames, 90 chunks a view for an hour at 50 frames/s), each chunk in one
transaction (``arrays`` kind ``checkpoint/tracks/<view>/<first frame>``), under a
fingerprint of what they depend on (the detection settings and region, the video,
the frame range). A run that is cancelled, interrupted or
killed leaves the chunks saved up to then; the next run with the same
fingerprint takes them up and decodes only the frames after them. A finished
view's chunks are deleted. Linking is always redone over all the frames, so
corrections and labels added in between still win.

The detections are not held in memory for the whole recording
(:class:`DotSpool`): once saved, a chunk is read back when a frame of it is
asked for (linking, recovery, the stereo check go through the frames in order),
so a view's detections take at most two chunks' memory however long it is.
"""

from __future__ import annotations

import bisect
import hashlib
import json
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from analysis.capture.detect import LOOK_DTYPE
from analysis.capture.tracking import FrameDots

PREFIX = "checkpoint/tracks/"


def _kind(view: str, chunk: int | None = None) -> str:
    return f"{PREFIX}{view}/" + ("" if chunk is None else f"{chunk:06d}")


def fingerprint(view: str, detection: dict[str, Any], region: str | None, frames: tuple[int, int],
                video: Any) -> str:
    """A short hash of what a view's detections depend on."""
    from pathlib import Path

    path = Path(video)
    stat = path.stat() if path.exists() else None
    data = {"view": view, "detection": detection, "region": region, "frames": list(frames),
            "video": path.name, "size": stat.st_size if stat else None,
            "mtime": int(stat.st_mtime) if stat else None}
    return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def chunk_kinds(store, view: str) -> list[str]:
    """The saved chunks of `view`, in order."""
    return [k for k in store.array_kinds() if k.startswith(_kind(view))]


def clear(store, view: str) -> None:
    """Delete every saved chunk of `view` (one transaction)."""
    with store.transaction() as cur:
        cur.execute("DELETE FROM arrays WHERE kind LIKE ?", (_kind(view) + "%",))


def _delete(store, kinds: Iterable[str]) -> None:
    kinds = list(kinds)
    if kinds:
        with store.transaction() as cur:
            cur.executemany("DELETE FROM arrays WHERE kind=?", [(k,) for k in kinds])


MOST_CHUNKS = 4
"""A saved chunk holds at most this many times `every` frames (:class:`DotSpool`): larger
chunks (20 times, 10,000 frames and 4 MB of dots for 20 markers) raised tracking's peak
memory as they grew, by about 30 MB over an hour's first 20 minutes (both views' chunks
and their copies while saved, the two last read kept while linking)."""


class DotSpool(Sequence):
    """A view's detections (a sequence of ``(n_i, 2)`` arrays), saved to the project in
    chunks as they come and read back a chunk at a time.

    :func:`~analysis.capture.tracking.detect_all` appends to it (``out=``) and calls
    :meth:`checkpoint` after each batch (``on_batch=``); the frames not saved yet stay in
    memory (at most ``MOST_CHUNKS * every`` of them), the saved ones are read back from the
    project when asked for, the last two chunks read kept.

    Parameters
    ----------
    store : ProjectStore
    view : str
    fp : str
        :func:`fingerprint` of the run.
    every : int
        Frames of the first chunks; later ones hold a quarter of the frames saved
        before them (at most ``MOST_CHUNKS * every``).
    resume : bool
        Take up the chunks an earlier run saved under `fp`, frame 0 on (those of another
        fingerprint, or after a missing chunk, are deleted); False deletes them all.
    """

    def __init__(self, store, view: str, fp: str, *, every: int = 500,
                 resume: bool = True) -> None:
        self.store, self.view, self.fp = store, view, fp
        self.every = max(1, int(every))
        self._firsts: list[int] = []        # first frame of each saved chunk
        self._kinds: list[str] = []
        self.saved = 0                      # frames saved
        self._saved_dots = 0
        stale = chunk_kinds(store, view)
        if resume:
            for kind in list(stale):
                got = store.get_arrays(kind)
                if got is None:
                    break
                arrays, meta = got
                if meta.get("fingerprint") != fp or meta.get("first") != self.saved:
                    break
                self._firsts.append(self.saved)
                self._kinds.append(kind)
                self.saved += int(arrays["counts"].size)
                self._saved_dots += int(arrays["counts"].sum())
                stale.remove(kind)
        _delete(store, stale)               # of no use now, and would be counted as saved
        self._tail = FrameDots()
        self._cache: dict[int, tuple] = {}       # chunk -> offsets, points, looks

    # -- what detect_all needs -------------------------------------------------
    def extend(self, per_frame: Iterable[np.ndarray]) -> None:
        """Append frames' centroids (each ``(n_i, 2)``)."""
        self._tail.extend(per_frame)

    def checkpoint(self, _dets: Any = None) -> None:
        """Save the frames not saved yet once there are enough of them (after each batch)."""
        if len(self._tail) >= max(self.every, min(self.saved // 4, MOST_CHUNKS * self.every)):
            self.save()

    def save(self) -> None:
        """Save the frames detected since the last save (nothing if none), one transaction."""
        if len(self._tail) == 0:
            return
        points, counts = self._tail.packed()
        looks = self._tail.packed_looks()
        kind = _kind(self.view, self.saved)
        self.store.put_arrays(kind, {"points": points, "counts": counts,
                                     **{f: np.ascontiguousarray(looks[f]) for f in LOOK_DTYPE.names}},
                              {"fingerprint": self.fp, "first": self.saved,
                               "n": int(counts.size)})
        self._firsts.append(self.saved)
        self._kinds.append(kind)
        self.saved += int(counts.size)
        self._saved_dots += int(counts.sum())
        self._tail = FrameDots(capacity=points.shape[0] + 1024)

    # -- the sequence ----------------------------------------------------------
    def __len__(self) -> int:
        return self.saved + len(self._tail)

    @property
    def n_dots(self) -> int:
        """Dots over all frames."""
        return self._saved_dots + self._tail.n_dots

    def __getitem__(self, i):
        if isinstance(i, slice):
            return FrameDots.of(self[k] for k in range(*i.indices(len(self))))
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} outside 0..{len(self) - 1}")
        if i >= self.saved:
            return self._tail[i - self.saved]
        offsets, points, _, k = self._chunk_of(i)
        return points[offsets[k]:offsets[k + 1]]

    def looks(self, i: int) -> np.ndarray:
        """Frame `i`'s dots' appearance (:meth:`~analysis.capture.tracking.FrameDots.looks`;
        zeros for chunks saved without it)."""
        i = int(i) + (len(self) if int(i) < 0 else 0)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} outside 0..{len(self) - 1}")
        if i >= self.saved:
            return self._tail.looks(i - self.saved)
        offsets, _, looks, k = self._chunk_of(i)
        return looks[offsets[k]:offsets[k + 1]]

    def _chunk_of(self, i: int) -> tuple:
        c = bisect.bisect_right(self._firsts, i) - 1
        got = self._cache.get(c)
        if got is None:
            arrays, _ = self.store.get_arrays(self._kinds[c])
            counts = np.asarray(arrays["counts"], dtype=np.int64)
            looks = np.zeros(int(counts.sum()), LOOK_DTYPE)
            for f in LOOK_DTYPE.names:
                if f in arrays:
                    looks[f] = arrays[f]
            got = (np.concatenate([[0], np.cumsum(counts)]),
                   np.asarray(arrays["points"], dtype=float).reshape(-1, 2), looks)
            if len(self._cache) >= 2:
                self._cache.pop(next(iter(self._cache)))
            self._cache[c] = got
        return got + (i - self._firsts[c],)

    def release(self) -> None:
        """Let the chunks read back go (they are read again when asked for)."""
        self._cache.clear()


TRACK_DTYPE = np.float32
"""The type of tracked positions once linked: float32 is within 0.00003 px of the linker's
float64 at up to 1024 px (0.00006 px at up to 2048), half the memory and the file."""


def by_session_frame(uv: np.ndarray, flags: np.ndarray, lo: int, n_total: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """A view's tracks (rows its frames ``lo..``) as compact arrays by session frame.

    Returns
    -------
    uv : (n_total, n_markers, 2) ndarray of :data:`TRACK_DTYPE`
        NaN in the rows the camera did not record.
    flags : (n_total, n_markers) uint8 ndarray
        ``missing`` in those rows.
    """
    from analysis.capture.tracking import MISSING

    if uv.dtype == TRACK_DTYPE and lo == 0 and uv.shape[0] == n_total:
        return uv, flags
    out_uv = np.full((n_total,) + uv.shape[1:], np.nan, dtype=TRACK_DTYPE)
    out_flags = np.full((n_total,) + flags.shape[1:], MISSING, dtype=np.uint8)
    out_uv[lo:lo + uv.shape[0]] = uv
    out_flags[lo:lo + flags.shape[0]] = flags
    return out_uv, out_flags


def saved_frames(store, view: str) -> int:
    """Frames of `view` saved in checkpoints (whatever their fingerprint)."""
    n = 0
    for kind in chunk_kinds(store, view):
        got = store.get_arrays(kind)
        n += int(got[1].get("n", 0)) if got else 0
    return n


def keep_partial(store, view: str, dets: DotSpool, first: np.ndarray, settings, *,
                 start: int, anchors, reference3d: np.ndarray, n_total: int, lo: int,
                 meta: dict[str, Any]) -> bool:
    """What an interrupted run of `view` keeps: its detections (saved) and, when the
    labelled frame was reached, the tracks of the frames detected so far.

    The tracks are stored (meta ``partial``: True, ``frames_done``) unless the view
    already has complete tracks from an earlier run, which are kept. Returns whether
    tracks were stored.
    """
    from analysis.capture.track_file import TrackFile
    from analysis.capture.track_passes import ViewRows, link_and_fill_rows

    dets.save()
    if not 0 <= start < len(dets):
        return False
    old = store.track_meta(view)
    if old is not None and not old.get("partial"):
        return False
    # linked into a temporary file by session frame and stored a chunk at a time, as a
    # complete run's tracks (link_and_fill's, NaN and missing where the camera recorded
    # nothing)
    m = np.asarray(first).reshape(-1, 2).shape[0]
    with TrackFile(n_total, m) as table:
        link_and_fill_rows(dets, first, settings, ViewRows(table, lo, len(dets)), start=start,
                           anchors=anchors, reference3d=reference3d)
        dets.release()
        store.put_track_rows(view, n_total, lambda a, b: (table.uv[a:b], table.flags[a:b]),
                             meta={**meta, "partial": True, "frames_done": len(dets)})
    store.log("track", f"view {view}: interrupted after {len(dets)} frames; kept their "
                       f"tracks and detections (the next run resumes from there)")
    return True
