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

Held over the whole recording, besides the tracks: the face markers' head-frame
positions of pass 1 (float64, 24 bytes a frame and face marker: 120 for five), to which
the face relations are fitted, freed before pass 2. The other markers' positions of pass 1
and the positions of pass 2, wanted only for their medians, are written to a temporary
file and read back a marker at a time (:class:`_Spill`; 24 bytes a frame and marker on
disk). Only a run that reaches past the overlap can come out otherwise than the
whole check: a run of re-finds far from the view's own track longer than `overlap`
frames, whose median residual is then taken over the frames in the block.
"""

from __future__ import annotations

import tempfile
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.capture.cameras import CameraGroup
from analysis.capture.stereo_check import (StereoCheck, StereoCheckSettings, _face_model,
                                           check_stereo)
from analysis.capture.track_file import FileField
from analysis.markers import FACE_MARKERS, FILLED, MISSING, REFERENCE_POINTS

BLOCK = 8192
"""Frames of a block."""

OVERLAP = 512
"""Frames seen on either side of a block (farther than any check looks along a track)."""


@dataclass
class _Block:
    """What a block's :func:`check_stereo` needs of the whole recording (``_block=``).

    ``core``: the block's own frames (indices into the block); ``stop``: return at that
    pass's statistic (``"heads"``, ``"face"``, ``"typical"``) instead of checking;
    ``looks``: the block's own, shared by its passes: the typical appearance its first
    pass with the detections found (``"windows"``, :class:`~analysis.capture.appearance.Windows`),
    so that its last does not read the detections for it again."""

    core: tuple[int, int]
    stop: str | None = None
    blame_fill: list | None = None
    centre_heads: np.ndarray | None = None
    rel: Any = None
    centre_face: np.ndarray | None = None
    typical: np.ndarray | None = None
    seen_counts: np.ndarray | None = None
    looks: dict | None = None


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


def _nanmedian_columns(x: np.ndarray) -> np.ndarray:
    """``np.nanmedian(x, axis=0)`` one column (axis 1) at a time (its copies stay a
    column's)."""
    out = np.full(x.shape[1:], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for j in range(x.shape[1]):
            out[j] = np.nanmedian(np.asarray(x[:, j], dtype=float), axis=0)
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

    def column(self, j: int) -> np.ndarray:
        """Column `j` of every row, ``(n, 3)``."""
        return self.rows[:, j]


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

    def part(a0: int, a1: int, g: _Block, with_dets: bool):
        return check_stereo({v: uv[v][a0:a1] for v in views},
                            {v: flags[v][a0:a1] for v in views}, group, markers, helmet,
                            dets={v: _Shifted(dets[v], a0) for v in views}
                            if with_dets and dets is not None else None, _block=g, **kw)

    stats: dict[str, Any] = {"blame_fill": [], "seen_counts": np.zeros((len(views), m), int)}
    for k, v in enumerate(views):
        fill = np.full((m, 2), np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for j in range(m):
                col = np.asarray(uv[v][:n, j], dtype=float)
                seen = ((flags[v][:n, j] & (MISSING | FILLED)) == 0) & np.isfinite(col[:, 0])
                if seen.any():
                    fill[j] = np.median(col[seen], axis=0)
                stats["seen_counts"][k, j] = int(seen.sum())
        stats["blame_fill"].append(fill)
    face = [j for j, name in enumerate(markers) if name in FACE_MARKERS]
    refs = [j for j, name in enumerate(markers) if name in REFERENCE_POINTS and name in helmet]
    held: list[dict] = [{} for _ in parts]      # each block's typical appearance (_Block.looks)
    if face and len(refs) >= 3:
        # the face's head-frame positions are held (the face relations are fitted to all
        # of them); the other markers' go to a file, for their medians a column at a time
        others = [j for j in range(m) if j not in face]
        hf = np.full((n, len(face), 3), np.nan)
        with _Spill(n, len(others)) as spill:
            for a0, a1, c0, c1 in parts:
                got = part(a0, a1, _Block((c0, c1), "heads", **stats), False)
                hf[a0 + c0:a0 + c1] = got[:, face]
                spill.write(a0 + c0, got[:, others])
            del got
            centre = np.full((m, 3), np.nan)
            centre[face] = _nanmedian_columns(hf)
            for c, j in enumerate(others):
                centre[j] = _nanmedian_columns(spill.column(c)[:, None])[0]
        stats["centre_heads"] = centre
        stats["rel"] = _face_model(hf, [markers[j] for j in face])
        del hf
        with _Spill(n, len(face)) as spill:
            for a0, a1, c0, c1 in parts:
                got = part(a0, a1, _Block((c0, c1), "face", **stats), False)
                spill.write(a0 + c0, np.full((c1 - c0, len(face), 3), np.nan)
                            if got is None else got)
            del got
            stats["centre_face"] = np.array([
                _nanmedian_columns(spill.column(c)[:, None])[0] for c in range(len(face))])[None]
        if dets is not None:
            typical = np.concatenate([
                part(a0, a1, _Block((c0, c1), "typical", looks=held[i], **stats), True)
                for i, (a0, a1, c0, c1) in enumerate(parts)])
            # the check takes only their median: it is held, not the residuals (8 bytes a
            # consistent face position), nor taken again in every block
            typical = typical[np.isfinite(typical)]
            stats["typical"] = np.array([np.median(typical)]) if typical.size else typical
            del typical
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
        check = part(a0, a1, _Block((c0, c1), None, looks=held[i], **stats), True)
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
    write(pending)
    return StereoCheck(uv=uv, flags=flags, residual_px=residual, doubtful=doubtful,
                       refound=refound, relinked=relinked, reasons=reasons)
