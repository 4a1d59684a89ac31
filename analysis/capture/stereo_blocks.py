"""The stereo check of a long recording, a block of frames at a time: memory bounded by the
block, whatever the length.

:func:`~analysis.capture.stereo_check.check_stereo` over a whole recording holds about
11 KB of working arrays a frame (about 2 GB for an hour at 50 frames/s).
:func:`check_stereo_blocks` gives the same result in blocks of `block` frames, each seen
with `overlap` frames either side (the checks that look along a track: running medians,
interpolation over gaps, runs of fills and sightings), from which only the block's own
frames are kept. What the check takes over the whole recording is computed first, in
passes over the blocks that stop where it is needed:

1. the head-frame positions of every marker, for their median positions and the face
   relations learnt from them;
2. the face markers' positions once those one view alone saw are placed on its ray, for
   their median (the region check);
3. the stereo residuals of the consistent face positions after re-finding, for the
   session's typical residual (re-finds to confirm);
4. the check itself, block by block.

Held over the whole recording: nothing a frame. The markers' head-frame positions of
pass 1 and the positions of pass 2, wanted for their medians, and the residuals of pass 3,
wanted for theirs, are written to temporary files (:class:`_Spill`, :class:`_Values`) and
their medians taken from there a block at a time
(:func:`~analysis.capture.block_median.median_of_blocks`, exactly ``np.median``'s). The
face relations are fitted to the face markers' head-frame positions in at most
:data:`FIT_FRAMES` frames spread evenly over the recording (every frame of a shorter one,
so that its result is the whole check's). A block is given, per view and marker, the
frames its track did not measure just before the block's window (:func:`gaps_before`), so
that a return from a gap begun before the window (a gap longer than `overlap` frames) is
judged a return from a gap (``loose_return``) as the whole check judges it. Only a run
that reaches past the overlap can come out otherwise than the whole check: a run of
re-finds far from the view's own track longer than `overlap` frames, whose median residual
is then taken over the frames in the block. As each block's check ends, the memory it freed
is handed back to the system (:func:`~analysis.allocator.trim`), which the C allocator
would otherwise keep for the next blocks, each pass's start higher than the last.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.allocator import trim
from analysis.capture.block_median import median_of_blocks
from analysis.capture.cameras import CameraGroup
from analysis.capture.stereo_check import (StereoCheck, StereoCheckSettings, _face_model,
                                           check_stereo)
from analysis.capture.track_file import FileField
from analysis.markers import FACE_MARKERS, FILLED, MISSING, REFERENCE_POINTS

BLOCK = 8192
"""Frames of a block."""

OVERLAP = 512
"""Frames seen on either side of a block (farther than any check looks along a track)."""

FIT_FRAMES = 1 << 15
"""Most frames the face relations are fitted to (about 11 minutes at 50 frames/s): a
longer recording's, spread evenly over it."""

COLUMN_ROWS = 1 << 16
"""Values of a column read at a time for its median."""


@dataclass
class _Block:
    """What a block's :func:`check_stereo` needs of the whole recording (``_block=``).

    ``core``: the block's own frames (indices into the block); ``stop``: return at that
    pass's statistic (``"heads"``, ``"face"``, ``"typical"``) instead of checking;
    ``looks``: the block's own, shared by its passes: the typical appearance its first
    pass with the detections found (``"windows"``, :class:`~analysis.capture.appearance.Windows`),
    so that its last does not read the detections for it again; ``gaps_before``
    ``(n_views, n_markers)``: :func:`gaps_before` of the block's first frame."""

    core: tuple[int, int]
    stop: str | None = None
    blame_fill: list | None = None
    centre_heads: np.ndarray | None = None
    rel: Any = None
    centre_face: np.ndarray | None = None
    typical: np.ndarray | None = None
    seen_counts: np.ndarray | None = None
    looks: dict | None = None
    gaps_before: np.ndarray | None = None


class _Shifted:
    """A view's detections from session frame `first` on, indexed from 0."""

    def __init__(self, dets: Sequence[np.ndarray], first: int) -> None:
        self.dets, self.first = dets, first

    def __len__(self) -> int:
        return max(0, len(self.dets) - self.first)

    def __getitem__(self, f: int) -> np.ndarray:
        return self.dets[self.first + f]

    def looks(self, f: int) -> np.ndarray:
        """The dots' appearance (:mod:`analysis.capture.appearance`)."""
        return self.dets.looks(self.first + f)


def blocks(n: int, block: int = BLOCK, overlap: int = OVERLAP
           ) -> list[tuple[int, int, int, int]]:
    """``(first, end, core_first, core_end)`` of each block of `n` frames: the frames it
    sees and, within them, its own."""
    out = []
    for c0 in range(0, n, block):
        c1 = min(n, c0 + block)
        a0, a1 = max(0, c0 - overlap), min(n, c1 + overlap)
        out.append((a0, a1, c0 - a0, c1 - a0))
    return out


def gaps_before(uv: Mapping[str, Any], flags: Mapping[str, Any], views: Sequence[str],
                starts: Sequence[int]) -> list[np.ndarray]:
    """Per frame of `starts` (increasing), ``(n_views, n_markers)``: the frames just before
    it that each view's track did not measure (missing or filled), -1 where it measured
    the marker in none (the gap reaches the recording's start). The rows between two
    starts are read at once."""
    m = flags[views[0]].shape[1]
    last = np.full((len(views), m), -1)         # the last measured frame before `prev`
    out, prev = [], 0
    for a0 in starts:
        for k, v in enumerate(views):
            if a0 > prev:
                col = np.asarray(uv[v][prev:a0])[..., 0]
                seen = ((np.asarray(flags[v][prev:a0]) & (MISSING | FILLED)) == 0) \
                    & np.isfinite(col)
                rows = np.where(seen, np.arange(prev, a0)[:, None], -1).max(axis=0)
                last[k] = np.maximum(last[k], rows)
        prev = max(prev, a0)
        out.append(np.where(last >= 0, a0 - last - 1, -1))
    return out


class _Spill:
    """Rows of an ``(n, m, 3)`` float64 array written a block at a time to a temporary
    file, each column (axis 1) contiguous there, read back a column at a time: the
    column's statistics without the whole array in memory (a column holds 24 bytes a
    frame, the array ``24 * m``)."""

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m
        self.file = tempfile.TemporaryFile()
        self.fd = self.file.fileno()
        self.rows = FileField(self, 0, (3,), np.float64)

    def __enter__(self) -> "_Spill":
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()

    def write(self, row: int, rows: np.ndarray) -> None:
        """Rows ``row..row + len(rows) - 1`` (``(r, m, 3)``)."""
        self.rows[row:row + rows.shape[0]] = rows

    def median(self, j: int) -> np.ndarray:
        """``np.nanmedian`` of column `j` over the rows, ``(3,)``, read a block at a time
        (:func:`~analysis.capture.block_median.median_of_blocks`)."""
        def values(c):
            for a in range(0, self.n, COLUMN_ROWS):
                x = self.rows[a:a + COLUMN_ROWS, j][:, c]
                yield x[~np.isnan(x)]

        return np.array([median_of_blocks(lambda c=c: values(c)) for c in range(3)])


class _Values:
    """Float64 values appended to a temporary file, read back a block at a time."""

    def __init__(self) -> None:
        self.file = tempfile.TemporaryFile()
        self.count = 0

    def __enter__(self) -> "_Values":
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()

    def append(self, values: np.ndarray) -> None:
        self.file.write(np.ascontiguousarray(values, np.float64).tobytes())
        self.count += values.size

    def blocks(self):
        """The values, :data:`COLUMN_ROWS` at a time."""
        self.file.flush()
        for a in range(0, self.count, COLUMN_ROWS):
            size = min(COLUMN_ROWS, self.count - a)
            yield np.frombuffer(os.pread(self.file.fileno(), 8 * size, 8 * a), np.float64)


def check_stereo_blocks(uv: Mapping[str, np.ndarray], flags: Mapping[str, np.ndarray],
                        group: CameraGroup, markers: Sequence[str],
                        helmet: Mapping[str, Sequence[float]], *, fps: float,
                        dets: Mapping[str, Sequence[np.ndarray]] | None = None,
                        settings: StereoCheckSettings | None = None, block: int = BLOCK,
                        overlap: int = OVERLAP, residuals: bool = True) -> StereoCheck:
    """:func:`~analysis.capture.stereo_check.check_stereo` a block of frames at a time,
    its results written into `uv` and `flags` in place.

    Parameters
    ----------
    uv, flags, group, markers, helmet, fps, dets, settings
        As :func:`~analysis.capture.stereo_check.check_stereo`; `uv` and `flags` (per view,
        any float and uint8 arrays, rows session frames) receive the checked positions
        and flags in their first ``n`` rows (``n``: the shorter view's).
    block, overlap : int
        Frames of a block, and seen on either side of it (at least `overlap`; `block`
        at least `overlap`). A recording of at most ``block + 2 * overlap`` frames is
        checked whole.
    residuals : bool
        False: ``residual_px`` and ``doubtful`` of a recording checked in blocks are None
        (not held: 5 bytes a frame and marker; ``doubtful`` is also in the flags).

    Returns
    -------
    StereoCheck
        ``uv`` and ``flags`` are the arrays given; ``residual_px`` float32.
    """
    views = group.names
    markers = list(markers)
    n = min(uv[v].shape[0] for v in views)
    m = len(markers)
    kw = dict(fps=fps, settings=settings)
    if n <= block + 2 * overlap:
        check = check_stereo(uv, flags, group, markers, helmet, dets=dets, **kw)
        for v in views:
            uv[v][:n] = check.uv[v]
            flags[v][:n] = check.flags[v]
        return StereoCheck(uv=uv, flags=flags, residual_px=check.residual_px.astype(np.float32),
                           doubtful=check.doubtful, refound=check.refound,
                           relinked=check.relinked, reasons=check.reasons)
    if block < overlap:
        raise ValueError(f"block ({block}) shorter than the overlap ({overlap})")
    parts = blocks(n, block, overlap)
    lead = gaps_before(uv, flags, views, [a0 for a0, _, _, _ in parts])

    def part(a0: int, a1: int, g: _Block, with_dets: bool):
        return check_stereo({v: uv[v][a0:a1] for v in views},
                            {v: flags[v][a0:a1] for v in views}, group, markers, helmet,
                            dets={v: _Shifted(dets[v], a0) for v in views}
                            if with_dets and dets is not None else None, _block=g, **kw)

    stats: dict[str, Any] = {"blame_fill": [], "seen_counts": np.zeros((len(views), m), int)}
    for k, v in enumerate(views):
        fill = np.full((m, 2), np.nan)
        for j in range(m):
            # each marker's median sighting, its column read a block at a time
            def sightings(c, v=v, j=j):
                for a in range(0, n, COLUMN_ROWS):
                    col = np.asarray(uv[v][a:min(n, a + COLUMN_ROWS), j], dtype=float)
                    seen = ((flags[v][a:a + col.shape[0], j] & (MISSING | FILLED)) == 0) \
                        & np.isfinite(col[:, 0])
                    yield col[seen, c]

            count = sum(x.size for x in sightings(0))
            if count:
                fill[j] = [median_of_blocks(lambda c=c: sightings(c)) for c in range(2)]
            stats["seen_counts"][k, j] = count
        stats["blame_fill"].append(fill)
    face = [j for j, name in enumerate(markers) if name in FACE_MARKERS]
    refs = [j for j, name in enumerate(markers) if name in REFERENCE_POINTS and name in helmet]
    held: list[dict] = [{} for _ in parts]      # each block's typical appearance (_Block.looks)
    if face and len(refs) >= 3:
        # every marker's head-frame positions go to a file, for their medians a column
        # at a time; the face relations are fitted to the face's in up to FIT_FRAMES
        # frames spread evenly over the recording (every frame of a shorter one)
        every = -(-n // FIT_FRAMES)
        hf = np.full((-(-n // every), len(face), 3), np.nan)
        with _Spill(n, m) as spill:
            for a0, a1, c0, c1 in parts:
                got = part(a0, a1, _Block((c0, c1), "heads", **stats), False)
                spill.write(a0 + c0, got)
                first = -(-(a0 + c0) // every) * every          # the block's first sampled
                hf[first // every:-(-(a0 + c1) // every)] = \
                    got[first - a0 - c0::every][:, face]
                trim()
            del got
            centre = np.array([spill.median(j) for j in range(m)])
        stats["centre_heads"] = centre
        stats["rel"] = _face_model(hf, [markers[j] for j in face])
        del hf
        with _Spill(n, len(face)) as spill:
            for a0, a1, c0, c1 in parts:
                got = part(a0, a1, _Block((c0, c1), "face", **stats), False)
                spill.write(a0 + c0, np.full((c1 - c0, len(face), 3), np.nan)
                            if got is None else got)
                trim()
            del got
            stats["centre_face"] = np.array([spill.median(c) for c in range(len(face))])[None]
        if dets is not None:
            # the check takes only their median: the residuals (8 bytes a consistent face
            # position) go to a file, the median is taken from it a block at a time
            with _Values() as typical:
                for i, (a0, a1, c0, c1) in enumerate(parts):
                    got = part(a0, a1, _Block((c0, c1), "typical", looks=held[i], **stats),
                               True)
                    typical.append(got[np.isfinite(got)])
                    trim()
                del got
                value = median_of_blocks(typical.blocks)
            stats["typical"] = np.array([value]) if typical.count else np.zeros(0)
    residual = np.full((n, m), np.nan, np.float32) if residuals else None
    doubtful = np.zeros((n, m), bool) if residuals else None
    refound = dict.fromkeys(views, 0)
    relinked = dict.fromkeys(views, 0)
    reasons: dict[str, int] = {}
    pending = None          # a block's own frames, written once the next block has read

    def write(p) -> None:
        lo, got_uv, got_fl = p
        for v in views:
            uv[v][lo:lo + got_uv[v].shape[0]] = got_uv[v]
            flags[v][lo:lo + got_fl[v].shape[0]] = got_fl[v]

    for i, (a0, a1, c0, c1) in enumerate(parts):
        check = part(a0, a1, _Block((c0, c1), None, looks=held[i], gaps_before=lead[i],
                                    **stats), True)
        held[i] = None                          # the block's typical appearance, used
        if pending is not None:
            write(pending)
        lo, hi = a0 + c0, a0 + c1
        pending = (lo, {v: check.uv[v][c0:c1] for v in views},
                   {v: check.flags[v][c0:c1] for v in views})
        if residuals:
            residual[lo:hi] = check.residual_px[c0:c1]
            doubtful[lo:hi] = check.doubtful[c0:c1]
        for v in views:
            refound[v] += check.refound[v]
            relinked[v] += check.relinked[v]
        for key, count in check.reasons.items():
            reasons[key] = reasons.get(key, 0) + count
        del check
        trim()
    write(pending)
    return StereoCheck(uv=uv, flags=flags, residual_px=residual, doubtful=doubtful,
                       refound=refound, relinked=relinked, reasons=reasons)
