"""Tracking that keeps its work: the detections of a view saved as it goes, resumed later.

Decoding and detecting the dots is nearly all of tracking's time; linking them
into identities takes a fraction of it. So while a view is tracked, its
detections are saved to the project every `every` frames (then in chunks of a
quarter of the frames done, so an hour is a few dozen chunks), each chunk in one
transaction (``arrays`` kind ``checkpoint/tracks/<view>/<chunk>``), under a
fingerprint of what they depend on (the detection settings and region, the
video, the frame range). A run that is cancelled, interrupted or killed leaves
the chunks saved up to then; the next run with the same fingerprint reads
them back and decodes only the frames after them. A finished view's chunks are
deleted. Linking is always redone over all the frames, so corrections and
labels added in between still win.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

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


DOTS_RESERVED = 64
"""Dots per frame :func:`load` reserves room for (address space only: pages that are
never written take no memory), so that a view's detections never move as they grow."""


def load(store, view: str, fp: str, frames: int = 0) -> FrameDots:
    """The detections saved for `view` under fingerprint `fp`, frame 0 on (empty if none).

    Chunks of another fingerprint, or after a missing chunk, are not used. `frames`
    (the view's length, when known) reserves room for :data:`DOTS_RESERVED` dots a frame.
    """
    out = FrameDots(capacity=max(int(frames), 0) * DOTS_RESERVED)
    for kind in chunk_kinds(store, view):
        got = store.get_arrays(kind)
        if got is None:
            break
        arrays, meta = got
        if meta.get("fingerprint") != fp or meta.get("first") != len(out):
            break
        out.extend_packed(arrays["points"], arrays["counts"])
    return out


def clear(store, view: str) -> None:
    """Delete every saved chunk of `view` (one transaction)."""
    with store.transaction() as cur:
        cur.execute("DELETE FROM arrays WHERE kind LIKE ?", (_kind(view) + "%",))


class Checkpoints:
    """Saves a view's new detections every `every` frames (call it after each batch).

    Parameters
    ----------
    store : ProjectStore
    view : str
    fp : str
        :func:`fingerprint` of the run.
    saved : int
        Frames already saved (those read back by :func:`load`).
    every : int
        Frames of the first chunks; later ones hold a quarter of the frames saved
        before them (at most ``20 * every``).
    """

    def __init__(self, store, view: str, fp: str, *, saved: int = 0, every: int = 500) -> None:
        self.store, self.view, self.fp = store, view, fp
        self.saved = int(saved)
        self.every = max(1, int(every))
        if saved == 0:
            clear(store, view)      # chunks of another fingerprint are of no use now

    def __call__(self, dets: FrameDots) -> None:
        # chunks grow with the work done (a quarter of it, at most 20 x `every`), so a
        # long recording is kept in a few dozen chunks and a kill loses at most a fifth
        if len(dets) - self.saved >= max(self.every, min(self.saved // 4, 20 * self.every)):
            self.save(dets)

    def save(self, dets: FrameDots) -> None:
        """Save the frames detected since the last save (nothing if none)."""
        if len(dets) <= self.saved:
            return
        points, counts = dets.packed(self.saved, len(dets))
        self.store.put_arrays(_kind(self.view, self.saved), {"points": points, "counts": counts},
                              {"fingerprint": self.fp, "first": self.saved,
                               "n": int(counts.size)})
        self.saved = len(dets)


def saved_frames(store, view: str) -> int:
    """Frames of `view` saved in checkpoints (whatever their fingerprint)."""
    n = 0
    for kind in chunk_kinds(store, view):
        got = store.get_arrays(kind)
        n += int(got[1].get("n", 0)) if got else 0
    return n



def keep_partial(store, view: str, dets: FrameDots, saver: Checkpoints, first: np.ndarray,
                 settings, *, start: int, anchors, reference3d: np.ndarray, n_total: int,
                 lo: int, meta: dict[str, Any]) -> bool:
    """What an interrupted run of `view` keeps: its detections (saved) and, when the
    labelled frame was reached, the tracks of the frames detected so far.

    The tracks are stored (meta ``partial``: True, ``frames_done``) unless the view
    already has complete tracks from an earlier run, which are kept. Returns whether
    tracks were stored.
    """
    from analysis.capture.tracking import MISSING, link_and_fill

    saver.save(dets)
    if not 0 <= start < len(dets):
        return False
    old = store.get_tracks(view, corrected=False)
    if old is not None and not old[2].get("partial"):
        return False
    part_uv, part_flags = link_and_fill(dets, first, settings, start=start, anchors=anchors,
                                        reference3d=reference3d)
    m = first.shape[0]
    uv = np.full((n_total, m, 2), np.nan)
    flags = np.full((n_total, m), MISSING, dtype=np.uint8)
    uv[lo:lo + len(dets)], flags[lo:lo + len(dets)] = part_uv, part_flags
    store.put_tracks(view, uv, flags, meta={**meta, "partial": True, "frames_done": len(dets)})
    store.log("track", f"view {view}: interrupted after {len(dets)} frames; kept their "
                       f"tracks and detections (the next run resumes from there)")
    return True
