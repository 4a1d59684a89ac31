"""A view's linking, gap closing, helmet checks and gap filling, a block of frames at a time.

The passes read and write a view's rows (:class:`ViewRows`) of a
:class:`~analysis.capture.track_file.TrackFile` (the track command: float32, the whole
recording outside memory) or of arrays in memory (:meth:`ViewRows.of`, which
:func:`~analysis.capture.tracking.link_and_fill` passes: the same passes, so each
decision is made in one place), holding a block of frames at a time:

- the linker's two passes (forwards and backwards from the labelled frame) write a chunk of
  rows at a time (:data:`~analysis.capture.tracking.LINK_CHUNK`);
- gap closing (:func:`close_gaps_rows`) finds the short gaps a block at a time (with the
  rows on either side a gap and its run need), then follows each back from its far end
  over the rows it spans, gaps whose rows touch in their marker order as
  :func:`~analysis.capture.tracking.close_gaps` takes them;
- the helmet checks (:func:`unlink_off_the_helmet_rows`, :func:`recover_reference_points_rows`)
  fit each frame alone, a block of frames at a time; a face marker's runs, which the
  unlinking judges whole, are summed as the blocks go (a few numbers a run);
- the spline fill (:func:`fill_gaps_rows`) reads a marker's column a block at a time and
  fits each block of gaps over the observations of that block and a few on either side.

What is held for the whole recording: the short gaps' list and a face marker's run sums
(a few bytes a gap or run, not a frame).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from analysis.capture.identify import recover_reference_points
from analysis.capture.relink import helmet_projections
from analysis.capture.stereo_identities import RIGID_FACTOR
from analysis.capture.track_file import ROWS, TrackFile
from analysis.capture.tracking import (FILLED, LINK_CHUNK, MISSING, TrackingSettings,
                                       _as_settings, _chain, _link_one_way, closable_gaps,
                                       start_positions)
from analysis.errors import WorkbenchError


FILL_NEIGHBOURS = 32
"""Observations on either side of a block of gaps that its spline is fitted over
(:func:`fill_gaps_rows`)."""

FILL_BLOCK = 4096
"""Observations of a marker whose gaps one spline fills (:func:`fill_gaps_rows`)."""

FIT_ROWS = 4096
"""Frames whose helmet fits are made at once (by :func:`unlink_off_the_helmet_rows` and
:func:`recover_reference_points_rows`)."""


@dataclass
class Arrays:
    """A view's tracks held in memory, as a :class:`ViewRows` reads and writes them (in
    place of a :class:`TrackFile`: its reads are views of the arrays).

    Attributes
    ----------
    uv : (n_frames, n_markers, 2) ndarray
    flags : (n_frames, n_markers) uint8 ndarray
    """

    uv: np.ndarray
    flags: np.ndarray

    @property
    def m(self) -> int:
        return int(self.flags.shape[1])


class ViewRows:
    """Rows ``lo..lo + n - 1`` of a :class:`TrackFile` (or of :class:`Arrays`): one view's
    frames, row 0 its first; positions of the table's dtype."""

    def __init__(self, table: TrackFile | Arrays, lo: int, n: int) -> None:
        self.table, self.lo, self.n = table, int(lo), int(n)
        self.m = table.m
        self.dtype = table.uv.dtype

    @classmethod
    def of(cls, uv: np.ndarray, flags: np.ndarray) -> "ViewRows":
        """All rows of the arrays `uv` (n, m, 2) and `flags` (n, m), written in place."""
        return cls(Arrays(uv, flags), 0, flags.shape[0])

    def read(self, a: int, b: int, cols=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Positions and flags of rows ``a..b - 1`` (clipped to the view), columns `cols`."""
        a, b = max(0, a), min(self.n, b)
        b = max(a, b)
        return (self.table.uv[self.lo + a:self.lo + b, cols],
                self.table.flags[self.lo + a:self.lo + b, cols])

    def write(self, a: int, uv: np.ndarray, flags: np.ndarray, cols=slice(None)) -> None:
        """Rows from `a` on, columns `cols`."""
        self.table.uv[self.lo + a:self.lo + a + uv.shape[0], cols] = uv
        self.table.flags[self.lo + a:self.lo + a + flags.shape[0], cols] = flags

    def clear(self) -> None:
        """Every row NaN and ``missing`` again."""
        for a in range(0, self.n, ROWS):
            b = min(self.n, a + ROWS)
            self.write(a, np.full((b - a, self.m, 2), np.nan, self.dtype),
                       np.full((b - a, self.m), MISSING, np.uint8))


def link_rows(dets: Sequence[np.ndarray], first_positions: np.ndarray,
              settings: TrackingSettings | None, out: ViewRows, *, start: int = 0,
              anchors: dict[int, dict[int, tuple[float, float]]] | None = None,
              rows: int = ROWS) -> None:
    """:func:`~analysis.capture.tracking.link` (gap closing included) into `out` (NaN and
    ``missing`` before), a window of `rows` frames at a time (the same values)."""
    s = _as_settings(settings)
    n = len(dets)
    first = np.asarray(first_positions, dtype=float).reshape(-1, 2)
    if n == 0:
        return
    if not 0 <= start < n:
        raise WorkbenchError(f"labelled frame {start} is outside the tracked frames (0..{n - 1})")
    anchors = anchors or {}
    snapped, used = start_positions(first, dets[start], anchors.get(start, {}), s.snap)
    uv0 = np.full((1, first.shape[0], 2), np.nan, out.dtype)
    flags0 = np.full((1, first.shape[0]), MISSING, np.uint8)
    uv0[0, used >= 0] = snapped[used >= 0]
    flags0[0, used >= 0] = 0
    out.write(start, uv0, flags0)
    for order in (np.arange(start, n), np.arange(start, -1, -1)):
        _link_one_way(dets, order, snapped, s, anchors, out, chunk=min(rows, LINK_CHUNK))
    if s.close_gaps > 0:
        close_gaps_rows(dets, out, start=start, gate=s.gate, ambiguity=s.ambiguity,
                        max_gap=s.close_gaps, min_run=s.close_run, fixed=set(
                            (int(r), int(j)) for r, marks in anchors.items() for j in marks),
                        rows=rows)


def close_gaps_rows(dets: Sequence[np.ndarray], out: ViewRows, *, start: int, gate: float,
                    ambiguity: float, max_gap: int, min_run: int, fixed: set | None = None,
                    rows: int = ROWS) -> int:
    """:func:`~analysis.capture.tracking.close_gaps` on `out`, `rows` frames at a time.

    The gaps are found a block at a time, with the rows a gap and its run reach on either
    side. A gap's chain reads the positions of the rows from the frame before its far end
    to its near end and writes its own marker's gap: gaps whose such rows touch are
    followed together, in the marker order ``close_gaps`` takes them in, and such groups
    touch no common row, so the order among them changes nothing.

    Returns
    -------
    int
        Positions taken.
    """
    n, m = out.n, out.m
    fixed = fixed or set()
    pad = max_gap + min_run + 2
    todo = []                                   # (marker, far, step, near)
    for a in range(0, n, rows):
        lo = max(0, a - pad)
        uv, flags = out.read(lo, a + rows + pad)
        have = np.isfinite(uv[..., 0]) & ((flags & MISSING) == 0)
        del uv, flags
        # (a gap running off the block is longer than max_gap)
        todo += [gap[1:] for j in range(m)
                 for gap in closable_gaps(have[:, j], j, n, start, max_gap, min_run, fixed, lo)
                 if a <= gap[0] < a + rows]
    # groups of gaps whose rows (far - step .. near) touch, in row order, taken a batch
    # of about `rows` rows at a time (each gap in ``close_gaps``'s order within a batch:
    # gaps of different groups share no row)
    spans = sorted((min(far - step, near), max(far - step, near), k)
                   for k, (_, far, step, near) in enumerate(todo))
    taken = 0
    batch: list[int] = []
    b0 = b1 = -1
    for s0, s1, k in spans:
        if batch and s0 > b1 and s1 - b0 > rows:
            taken += _close_group(dets, out, [todo[i] for i in sorted(batch)], b0, b1,
                                  gate, ambiguity)
            batch = []
        if not batch:
            b0 = s0
        b1 = max(b1, s1) if batch else s1
        batch.append(k)
    if batch:
        taken += _close_group(dets, out, [todo[i] for i in sorted(batch)], b0, b1, gate,
                              ambiguity)
    return taken


def _close_group(dets, out: ViewRows, items, r0: int, r1: int, gate: float,
                 ambiguity: float) -> int:
    """The gaps `items` (in ``close_gaps``'s order) within rows ``r0..r1``, in place."""
    uv, flags = out.read(r0, r1 + 1)
    wanted = sorted({r for _, far, step, near in items for r in range(far + step, near, step)})
    gap_dets = {r - r0: np.array(dets[r]) for r in wanted}
    taken = 0
    for j, far, step, near in items:
        path = _chain(gap_dets, uv, j, far - r0, step, near - r0, gate, ambiguity)
        if path is None:
            continue
        rows = np.arange(far + step, near, step) - r0
        uv[rows, j] = path
        flags[rows, j] = 0
        taken += rows.size
    if taken:
        out.write(r0, uv, flags)
    return taken


def unlink_off_the_helmet_rows(out: ViewRows, reference3d: np.ndarray, *, radius: float = 3.0,
                               min_points: int = 8, min_share: float = 0.5,
                               never_held: bool = True, rows: int = ROWS) -> int:
    """Unlink the positions the helmet's projection says belong to no marker or to
    another (in `out`, `rows` frames at a time; NaN and ``missing``, to be recovered or
    filled).

    In every frame with more than `min_points` tracked helmet points, the helmet's
    projection (:func:`~analysis.capture.relink.helmet_projections`) tells where each
    helmet point is. A helmet point tracked farther than `radius` px from its projection
    took another dot while it was hidden. A face marker whose whole run of positions (from
    a return to the next loss) sits, for at least `min_share` of its frames, within
    `radius` of the projection of a helmet point seen in this view but given no position
    there took that point's dot; a marker passing over such a spot in a longer run did not.
    A helmet point this view never tracks is judged from its projection too, but a face
    marker is on it only within :data:`~analysis.capture.stereo_identities.RIGID_FACTOR`
    times the frame's median distance of the fitted helmet points from their projections:
    a dot that stays there moves with the helmet (the point's own dot, which the linker
    never gave it: issue904's right R10, under P2 for most of the recording), while a lip
    in front of a hidden helmet point only passes near where it projects (issue845's left
    P2 within 3 px of the hidden R13's projection in 15 of 378 frames, within that bound
    in 2). A frame's projection is its own; a run is judged whole, from its positions'
    count and the count of them on such a projection, summed over the blocks it spans.

    Parameters
    ----------
    out : ViewRows
    reference3d : (n_markers, 3) ndarray
        Helmet coordinates (mm), NaN rows for the markers not on the helmet (the face).
    radius, min_points, min_share
        As above.
    never_held : bool
        Judge the helmet points this view never tracks too (False: the calibrated pass,
        whose stereo check decides such a dot by its depth and what the other view holds:
        :func:`~analysis.capture.stereo_identities.helmet_face_owners`).
    rows : int
        Frames read at a time (the answer does not depend on it).

    Returns
    -------
    int
        Positions unlinked.
    """
    reference3d = np.asarray(reference3d, float)
    on_helmet = np.isfinite(reference3d[:, 0])
    n = out.n
    if on_helmet.sum() <= min_points or n == 0:
        return 0
    seen = np.zeros(out.m, bool)
    for a in range(0, n, rows):
        seen |= np.isfinite(out.read(a, a + rows)[0][..., 0]).any(axis=0)
    never = on_helmet & ~seen
    seen &= on_helmet
    face = np.flatnonzero(~on_helmet)
    helmet = np.flatnonzero(on_helmet)
    runs = [_RunSums() for _ in face]
    bad = 0
    for a in range(0, n, rows):
        part, flags = out.read(a, a + rows)
        proj, kept = helmet_projections(part, reference3d, min_points=min_points)
        with np.errstate(invalid="ignore"):
            dist = np.linalg.norm(part - proj, axis=2)
            off = dist > radius                                         # NaN: False
        off &= on_helmet[None]
        vacant = (np.isfinite(proj[..., 0]) & ~np.isfinite(part[..., 0]) | off) & seen[None]
        on = np.zeros((part.shape[0], face.size), dtype=bool)
        if face.size and vacant.any():
            on |= _on_projections(part[:, face], proj, vacant, radius)
        if face.size and never_held and never.any():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)         # frames without a fit
                rigid = RIGID_FACTOR * np.nanmedian(np.where(kept, dist, np.nan), axis=1)
            hidden = np.isfinite(proj[..., 0]) & never[None]
            on |= _on_projections(part[:, face], proj, hidden, np.nan_to_num(rigid)[:, None])
        have = np.isfinite(part[:, face, 0])
        for c in range(face.size):
            runs[c].add(have[:, c], on[:, c])
        if off.any():
            bad += int(off.sum())
            sub_uv, sub_flags = part[:, helmet], flags[:, helmet]
            sub_uv[off[:, helmet]] = np.nan
            sub_flags[off[:, helmet]] = MISSING
            out.write(a, sub_uv, sub_flags, helmet)
        del part, flags, proj, off, vacant, on
    judged = [(c, r.taken(min_share)) for c, r in enumerate(runs) if r.any_on]
    judged = [(c, t) for c, t in judged if t.any()]
    if not judged:
        return bad
    cols = face[[c for c, _ in judged]]
    walks = [_RunWalk(t) for _, t in judged]
    for a in range(0, n, rows):
        uv, flags = out.read(a, a + rows, cols)
        hit = np.column_stack([w.rows(np.isfinite(uv[:, k, 0]))
                               for k, w in enumerate(walks)])
        if hit.any():
            bad += int(hit.sum())
            uv[hit] = np.nan
            flags[hit] = MISSING
            out.write(a, uv, flags, cols)
    return bad


def _on_projections(face_uv: np.ndarray, proj: np.ndarray, vacant: np.ndarray,
                    radius: float | np.ndarray) -> np.ndarray:
    """Per frame and face column of `face_uv` (n, k, 2), whether it lies within `radius`
    (a number, or one a frame: (n, 1)) of the projection `proj` (n, m, 2) of a helmet
    point `vacant` (n, m) marks."""
    on = np.zeros(face_uv.shape[:2], dtype=bool)
    fr = np.flatnonzero(vacant.any(axis=1))
    if not fr.size:
        return on
    pv = np.where(vacant[fr, :, None], proj[fr], np.nan)
    d = np.linalg.norm(face_uv[fr][:, :, None, :] - pv[:, None, :, :], axis=3)
    r = np.broadcast_to(np.asarray(radius, float), (face_uv.shape[0], 1))[fr]
    on[fr] = np.where(np.isfinite(d), d, np.inf).min(axis=2) <= r
    return on


class _RunSums:
    """A column's runs of positions, block by block: each run's count of positions and of
    those on a vacant helmet point's projection (:func:`unlink_off_the_helmet_rows`'s
    shares)."""

    def __init__(self) -> None:
        self.count: list[np.ndarray] = []       # the runs ended (or not) before `cur`
        self.on: list[np.ndarray] = []
        self.cur: tuple[float, float] | None = None     # the last run's, maybe going on
        self.prev = False
        self.any_on = False

    def add(self, have: np.ndarray, on: np.ndarray) -> None:
        if not have.size:
            return
        self.any_on |= bool(on.any())
        start = have & ~np.r_[self.prev, have[:-1]]
        going_on = self.prev and bool(have[0])
        # ids: 0 is the run going on from the block before, when there is one
        ids = np.cumsum(start) - (0 if going_on else 1)
        k = int(start.sum()) + int(going_on)
        cnt = np.bincount(ids[have], minlength=k).astype(float)
        hits = np.bincount(ids[have], weights=on[have], minlength=k)
        if going_on:
            self.cur = (self.cur[0] + cnt[0], self.cur[1] + hits[0])
            cnt, hits = cnt[1:], hits[1:]
        if cnt.size:
            if self.cur is not None:
                self.count.append(np.array([self.cur[0]]))
                self.on.append(np.array([self.cur[1]]))
            self.count.append(cnt[:-1])
            self.on.append(hits[:-1])
            self.cur = (cnt[-1], hits[-1])
        self.prev = bool(have[-1])

    def taken(self, min_share: float) -> np.ndarray:
        """Per run, whether at least `min_share` of its positions are on a projection."""
        last = [] if self.cur is None else [np.array([self.cur[0]])]
        count = np.concatenate(self.count + last + [np.zeros(0)])
        last = [] if self.cur is None else [np.array([self.cur[1]])]
        on = np.concatenate(self.on + last + [np.zeros(0)])
        return on / count >= min_share


class _RunWalk:
    """The rows of the runs marked in `taken`, block by block (runs as :class:`_RunSums`
    numbered them)."""

    def __init__(self, taken: np.ndarray) -> None:
        self.taken, self.runs, self.prev = taken, 0, False

    def rows(self, have: np.ndarray) -> np.ndarray:
        if not have.size:
            return have
        start = have & ~np.r_[self.prev, have[:-1]]
        ids = self.runs + np.cumsum(start) - 1          # the run before when continued
        self.runs += int(start.sum())
        self.prev = bool(have[-1]) if have.size else self.prev
        return have & self.taken[np.clip(ids, 0, max(self.taken.size - 1, 0))]


class _Offset:
    """A sequence of detections from index `a` on (``[f]`` is ``dets[a + f]``)."""

    def __init__(self, dets, a: int) -> None:
        self.dets, self.a = dets, a

    def __getitem__(self, f) -> np.ndarray:
        return self.dets[self.a + int(f)]


def recover_reference_points_rows(out: ViewRows, dets: Sequence[np.ndarray],
                                  reference3d: np.ndarray, *, rows: int = ROWS) -> None:
    """:func:`~analysis.capture.identify.recover_reference_points` on `out`, `rows` frames
    at a time (each frame's fit is its own)."""
    for a in range(0, out.n, rows):
        uv, flags = out.read(a, a + rows)
        before = flags.copy()
        recover_reference_points(uv, flags, _Offset(dets, a), reference3d, copy=False)
        if (flags != before).any():
            out.write(a, uv, flags)


def fill_gaps_rows(out: ViewRows, max_gap: int, *, neighbours: int = FILL_NEIGHBOURS,
                   block: int = FILL_BLOCK, rows: int = ROWS) -> None:
    """Fill gaps of at most `max_gap` frames between observations by a cubic spline (in
    `out`, a marker's column read `rows` frames at a time); filled entries are flagged
    ``filled`` (not ``missing``).

    A gap's values are those of the marker's not-a-knot spline through its observations
    (linear between two), fitted over the observations of the gaps' `block` of `block`
    observations and `neighbours` more on either side (a spline's reach falls by about 3.7
    per observation: beyond 32 it changes nothing a float32 position can hold), so that the
    working memory is that of a block, whatever the recording's length. The observations
    are kept as the column is read until a block's last knot has been read, then let go.
    """
    if max_gap <= 0:
        return
    n = out.n
    for j in range(out.m):
        total = 0
        for a in range(0, n, rows):
            total += int(np.isfinite(out.read(a, a + rows, j)[0][:, 0]).sum())
        if total < 2 or total == n:
            continue
        _fill_column(out, j, n, total, max_gap, neighbours, block, rows)


def _fill_column(out: ViewRows, j: int, n: int, total: int, max_gap: int, neighbours: int,
                 block: int, rows: int) -> None:
    """:func:`fill_gaps_rows` of column `j` (`total` observations), streamed."""
    obs_rows = np.zeros(0, np.int64)            # observations first..first + len - 1
    obs_uv = np.zeros((0, 2), out.dtype)
    first = 0                                   # index of obs_rows[0] among all
    part = 0                                    # the next block of gaps to fill
    for a in range(0, n + rows, rows):
        if a < n:
            uv, _ = out.read(a, a + rows, j)
            f = np.flatnonzero(np.isfinite(uv[:, 0]))
            obs_rows = np.concatenate([obs_rows, f + a])
            obs_uv = np.concatenate([obs_uv, uv[f]])
        got = first + obs_rows.size             # observations read so far
        # block `part` (gaps after observations part*block..(part+1)*block - 1) needs
        # observations up to (part+1)*block + neighbours (its last knot)
        while part * block < total - 1 and (got == total
                                            or got > (part + 1) * block + neighbours + 1):
            _fill_part(out, j, obs_rows, obs_uv, first, part, total, max_gap, neighbours, block)
            part += 1
            keep = max(0, part * block - neighbours - first)
            obs_rows, obs_uv = obs_rows[keep:], obs_uv[keep:]
            first += keep
        if got == total and part * block >= total - 1:
            break


def _fill_part(out: ViewRows, j: int, obs_rows: np.ndarray, obs_uv: np.ndarray, first: int,
               part: int, total: int, max_gap: int, neighbours: int, block: int) -> None:
    """Fill the short gaps after observations ``part*block..(part+1)*block - 1`` of column
    `j` (observations from index `first` held)."""
    lo_i, hi_i = part * block, min(total - 1, (part + 1) * block)
    idx = np.arange(lo_i, hi_i)                 # gaps after these observations
    gaps = obs_rows[idx + 1 - first] - obs_rows[idx - first] - 1
    short = idx[(gaps > 0) & (gaps <= max_gap)]
    if not short.size:
        return
    lo = max(0, int(short[0]) - neighbours)
    hi = min(total, int(short[-1]) + 2 + neighbours)
    knots = obs_rows[lo - first:hi - first]
    values = obs_uv[lo - first:hi - first]
    size = obs_rows[short + 1 - first] - obs_rows[short - first] - 1
    fill = np.repeat(obs_rows[short - first] + 1 - np.cumsum(size) + size, size) \
        + np.arange(size.sum())
    if total < 3:
        filled = np.column_stack([np.interp(fill, knots, values[:, c]) for c in range(2)])
    else:
        filled = CubicSpline(knots, values, axis=0)(fill)
    r0, r1 = int(fill[0]), int(fill[-1]) + 1
    uv, flags = out.read(r0, r1, j)
    uv[fill - r0] = filled
    flags[fill - r0] = (flags[fill - r0] & ~np.uint8(MISSING)) | FILLED
    out.write(r0, uv, flags, j)


def link_and_fill_rows(dets: Sequence[np.ndarray], first_positions: np.ndarray,
                       settings: TrackingSettings | None, out: ViewRows, *, start: int = 0,
                       anchors: dict[int, dict[int, tuple[float, float]]] | None = None,
                       reference3d: np.ndarray | None = None, never_held: bool = True,
                       rows: int = ROWS) -> None:
    """:func:`link_rows` (gap closing included), then the helmet checks
    (:func:`unlink_off_the_helmet_rows`, with `never_held`, and
    :func:`recover_reference_points_rows`, with `reference3d`), then :func:`fill_gaps_rows`,
    into the view's rows `out` (NaN and ``missing`` before), `rows` frames at a time (the
    answer does not depend on it)."""
    s = _as_settings(settings)
    link_rows(dets, first_positions, s, out, start=start, anchors=anchors, rows=rows)
    if reference3d is not None:
        # a frame's helmet fit holds a few KB of working arrays: FIT_ROWS frames at a time
        unlink_off_the_helmet_rows(out, reference3d, never_held=never_held,
                                   rows=min(rows, FIT_ROWS))
        recover_reference_points_rows(out, dets, reference3d, rows=min(rows, FIT_ROWS))
    fill_gaps_rows(out, s.max_fill_gap, rows=rows)
