"""Marker tracking with identities: prediction, optimal assignment, gaps (Section 3.3).

The dots of every frame are detected (:func:`detect_all`); then, from a labelled frame
forwards and backwards, each marker's position is predicted (constant velocity) and markers
are matched to detections by optimal assignment (the algorithm of
:func:`scipy.optimize.linear_sum_assignment`) within a gate (:func:`link`; the frame step is
compiled, :mod:`analysis.capture._link_kernels`). A marker not matched is a gap (NaN, flag
``missing``); short gaps are filled by a cubic spline (flag ``filled``,
:func:`link_and_fill`), long ones are left for a person. Positions set by a person
(``anchors``) reset a marker's state in their frame. Helmet points the tracker loses are
recovered from the tracked ones through a per-frame DLT projection of the helmet
(:func:`~analysis.capture.identify.recover_reference_points`).

These functions take arrays and return arrays; tracking a whole session (its
videos, labels, corrections and store) is :mod:`analysis.capture.session_tracking`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from analysis.capture._link_kernels import link_frames
from analysis.capture.detect import LOOK_DTYPE, DetectionSettings, detect_batch
from analysis.errors import WorkbenchError
from analysis.markers import TRACK_FLAGS
from analysis.progress import Progress, report
from analysis.settings import setting, validate

MISSING = TRACK_FLAGS["missing"]
FILLED = TRACK_FLAGS["filled"]
UNCERTAIN = TRACK_FLAGS["uncertain"]
_BIG = 1e9


@dataclass(frozen=True)
class TrackingSettings:
    """Parameters of the frame-to-frame linking (detection has its own record).

    Attributes
    ----------
    detection : DetectionSettings
    gate : float
        Largest distance (pixels) between a marker's prediction and the detection it
        is matched to; for a marker followed in the frame before, between the path from
        its last position to its prediction (it may slow down or stop anywhere along it)
        and the detection.
    gate_growth : float
        Pixels added to the gate per consecutive frame a marker has been lost.
    max_gate : float
        The gate never grows beyond this.
    max_coast : int
        Frames a lost marker keeps moving at its last velocity; after that it
        is searched for around where it was last seen.
    snap : float
        A labelled or corrected position is moved to the nearest detection
        within this distance (pixels); farther, it is kept as placed.
    max_fill_gap : int
        Gaps of at most this many frames between two observations are filled
        by a cubic spline and flagged ``filled``; longer gaps stay missing.
    persist_radius : float
        A marker returning from a gap may take a dot that was already present
        within this distance in the previous frame only inside the base `gate` (such a
        dot is another marker, tracked or not), and never one a marker held there.
    roi_margin : float or None
        Without a region of interest set for the view, detect only inside the
        bounding box of the labelled positions grown by this many pixels
        (None: the whole image).
    ambiguity : float
        A match is flagged ``uncertain`` when another detection lies within
        this factor of the matched distance (and inside the gate).
    prefetch : int
        Frames decoded ahead in a thread while tracking a session.
    close_gaps : int
        A gap of at most this many frames that a pass left (its marker lost, then found
        again) is followed back from where the marker was found again
        (:func:`close_gaps`); 0: never.
    close_run : int
        Only a gap followed by at least this many consecutive matched frames is closed.
    gate_margin : float
        Each marker's own gate is this factor times its largest recent prediction
        error (fading with `gate_memory`), within ``min_gate_share * gate..gate``: a helmet point,
        which moves little, cannot take a dot 10 px away when its own is hidden, and
        a lip marker cannot take a glint farther than its motion has ever gone.
    min_gate_share : float
        The smallest own gate, as a share of `gate` (so it follows the frame rate as
        `gate` does).
    gate_memory : int
        Frames over which a prediction error's weight in the own gate falls by e.
    gate_prior_frames : int
        Before a marker has shown its motion, its own gate is the whole `gate`; that
        prior's weight falls by e every this many frames the marker is matched in.
    """

    detection: DetectionSettings = setting(factory=DetectionSettings)
    gate: float = setting(8.0, above=0, unit="px", label="gate")
    gate_growth: float = setting(2.0, low=0, unit="px per frame", label="gate growth")
    max_gate: float = setting(20.0, above=0, unit="px", label="max gate")
    max_coast: int = setting(5, low=0, unit="frames", label="max coast")
    snap: float = setting(6.0, above=0, unit="px", label="snap")
    max_fill_gap: int = setting(5, low=0, unit="frames", label="max gap filled")
    persist_radius: float = setting(3.0, low=0, unit="px", label="persist radius")
    roi_margin: float | None = setting(80.0, low=0, unit="px", label="region margin")
    ambiguity: float = setting(1.5, low=0, label="ambiguity factor")
    gate_margin: float = setting(3.0, above=0, label="own gate margin")
    min_gate_share: float = setting(0.375, above=0, high=1, label="smallest own gate, share of the gate")
    gate_memory: int = setting(250, low=1, unit="frames", label="own gate memory")
    gate_prior_frames: int = setting(40, low=1, unit="frames", label="own gate prior")
    prefetch: int = setting(4, low=0, unit="frames", label="frames decoded ahead")
    close_gaps: int = setting(8, low=0, unit="frames", label="longest gap closed from its far end")
    close_run: int = setting(5, low=1, unit="frames",
                             label="matched frames after a gap before it is closed")

    def __post_init__(self) -> None:
        validate(self, "tracking setting")

    def to_dict(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "detection"}
        data["detection"] = self.detection.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrackingSettings":
        data = dict(data)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise WorkbenchError(f"unknown tracking setting '{unknown[0]}'")
        det = DetectionSettings.from_dict(data.pop("detection", {}))
        return cls(detection=det, **data)


@dataclass
class Tracks:
    """2D tracks of one view.

    Attributes
    ----------
    uv : (n_frames, n_markers, 2) ndarray
        Distorted pixel positions, NaN where missing.
    flags : (n_frames, n_markers) uint8 ndarray
        Bits of :data:`analysis.markers.TRACK_FLAGS`.
    markers : tuple of str
        Column names.
    first_frame : int
        Session frame of row 0.
    """

    uv: np.ndarray
    flags: np.ndarray
    markers: tuple[str, ...] = ()
    first_frame: int = 0

    @property
    def n_frames(self) -> int:
        return int(self.uv.shape[0])

    def tracked_share(self) -> float:
        """Share of marker-frames with a position (observed or filled)."""
        return float(np.isfinite(self.uv[..., 0]).mean()) if self.uv.size else 0.0


class FlagRun(NamedTuple):
    """Consecutive frames of one marker carrying one flag (see :func:`flag_runs`)."""

    marker: str
    first_frame: int
    last_frame: int
    flag: str


def flag_runs(flags: np.ndarray, markers: Sequence[str], *,
              names: Iterable[str] = ("missing", "filled", "uncertain", "doubtful")) -> list[FlagRun]:
    """Runs of consecutive frames in which a marker carries a flag.

    Parameters
    ----------
    flags : (n_frames, n_markers) uint8 ndarray
        Bits of :data:`analysis.markers.TRACK_FLAGS`.
    markers : sequence of str
        Names of the columns (n_markers).
    names : iterable of str
        The flags looked at (keys of TRACK_FLAGS).

    Returns
    -------
    list of FlagRun
        ``(marker, first_frame, last_frame, flag)``, frames inclusive rows of
        `flags`, ordered by marker column, then first frame, then the order of
        `names`. A run of one flag may overlap a run of another.

    Raises
    ------
    WorkbenchError
        When `flags` is not 2-D, its columns do not match `markers`, or a flag
        name is unknown.
    """
    flags = np.asarray(flags)
    markers = tuple(markers)
    if flags.ndim != 2 or flags.shape[1] != len(markers):
        raise WorkbenchError(f"flags of shape {flags.shape} do not match {len(markers)} markers")
    names = tuple(names)
    for name in names:
        if name not in TRACK_FLAGS:
            raise WorkbenchError(f"unknown track flag '{name}' (flags: {', '.join(TRACK_FLAGS)})")
    found = []
    for order, name in enumerate(names):
        hit = (flags & TRACK_FLAGS[name]) != 0
        padded = np.zeros((hit.shape[0] + 2, hit.shape[1]), dtype=np.int8)
        padded[1:-1] = hit
        edges = np.diff(padded, axis=0).T             # (n_markers, n_frames + 1)
        m_start, a = np.nonzero(edges == 1)
        _, b = np.nonzero(edges == -1)                 # same row-major order as the starts
        found.append(np.column_stack([m_start, a, b - 1, np.full(a.size, order)]))
    runs = np.concatenate(found) if found else np.zeros((0, 4), np.int64)
    runs = runs[np.lexsort((runs[:, 3], runs[:, 1], runs[:, 0]))]
    return [FlagRun(markers[m], int(a), int(b), names[k]) for m, a, b, k in runs.tolist()]


def _as_settings(settings: TrackingSettings | DetectionSettings | None) -> TrackingSettings:
    if settings is None:
        return TrackingSettings()
    if isinstance(settings, DetectionSettings):
        return TrackingSettings(detection=settings)
    return settings

class FrameDots(Sequence):
    """Dot centroids of many frames in one growing array (a sequence of ``(n_i, 2)`` views).

    Frame ``i``'s dots are ``points[offsets[i]:offsets[i + 1]]``: 16 bytes per dot and
    8 per frame, however long the recording, instead of one array object per frame.
    ``dots[i]`` is a view (do not keep it longer than the sequence). Each dot's
    appearance (:data:`~analysis.capture.detect.LOOK_DTYPE`: area, contrast, peak; 4 bytes
    a dot, zeros for frames appended as bare centroids) is :meth:`looks`.
    """

    def __init__(self, capacity: int = 1024) -> None:
        self._points = np.empty((max(capacity, 16), 2))
        self._looks = np.zeros(self._points.shape[0], LOOK_DTYPE)
        self._offsets = np.zeros(max(capacity // 8, 16) + 1, dtype=np.int64)
        self._n = 0

    @classmethod
    def of(cls, per_frame: Iterable[np.ndarray]) -> "FrameDots":
        """The sequence of these ``(n_i, 2)`` arrays."""
        out = cls()
        out.extend(per_frame)
        return out

    def extend(self, per_frame: Iterable[np.ndarray]) -> None:
        """Append frames' centroids (each ``(n_i, 2)``)."""
        for d in per_frame:
            self.append(d)

    def append(self, dots) -> None:
        """Append one frame: its ``(n, 2)`` centroids, or its :class:`~analysis.capture.detect.Dots`
        (centroids and appearance), or ``(centroids, looks)``."""
        looks = None
        if hasattr(dots, "looks"):
            dots, looks = dots.centroids, dots.looks()
        elif isinstance(dots, tuple):
            dots, looks = dots
        d = np.asarray(dots, dtype=float).reshape(-1, 2)
        end = self._offsets[self._n]
        if end + d.shape[0] > self._points.shape[0]:
            grown = np.empty((max(2 * self._points.shape[0], end + d.shape[0]), 2))
            grown[:end] = self._points[:end]
            self._points = grown
            more = np.zeros(grown.shape[0], LOOK_DTYPE)
            more[:end] = self._looks[:end]
            self._looks = more
        if self._n + 2 > self._offsets.size:
            self._offsets = np.concatenate([self._offsets, np.zeros_like(self._offsets)])
        self._points[end:end + d.shape[0]] = d
        self._looks[end:end + d.shape[0]] = 0 if looks is None else looks
        self._n += 1
        self._offsets[self._n] = end + d.shape[0]

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return FrameDots.of(self[k] for k in range(*i.indices(self._n)))
        i = int(i)
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(f"frame {i} outside 0..{self._n - 1}")
        return self._points[self._offsets[i]:self._offsets[i + 1]]

    def looks(self, i: int) -> np.ndarray:
        """Frame `i`'s dots' appearance, ``(n_i,)`` :data:`~analysis.capture.detect.LOOK_DTYPE`
        (a view), in the order of ``self[i]``."""
        i = int(i) + (self._n if int(i) < 0 else 0)
        if not 0 <= i < self._n:
            raise IndexError(f"frame {i} outside 0..{self._n - 1}")
        return self._looks[self._offsets[i]:self._offsets[i + 1]]

    def packed_looks(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """The appearance of :meth:`packed`'s points, ``(N,)`` (a copy)."""
        stop = self._n if stop is None else min(int(stop), self._n)
        return self._looks[self._offsets[start]:self._offsets[stop]].copy()

    def packed(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Frames ``start..stop-1`` as ``(points (N, 2), counts (n,))`` (a copy)."""
        stop = self._n if stop is None else min(int(stop), self._n)
        a, b = self._offsets[start], self._offsets[stop]
        return self._points[a:b].copy(), np.diff(self._offsets[start:stop + 1])

    def extend_packed(self, points: np.ndarray, counts: np.ndarray,
                      looks: np.ndarray | None = None) -> None:
        """Append frames given as :meth:`packed` (and :meth:`packed_looks`) return them."""
        bounds = np.concatenate([[0], np.cumsum(np.asarray(counts, dtype=np.int64))])
        pts = np.asarray(points, float).reshape(-1, 2)
        self.extend(pts[bounds[i]:bounds[i + 1]] if looks is None else
                    (pts[bounds[i]:bounds[i + 1]], looks[bounds[i]:bounds[i + 1]])
                    for i in range(len(counts)))

    @property
    def n_dots(self) -> int:
        """Dots over all frames."""
        return int(self._offsets[self._n])

    @property
    def nbytes(self) -> int:
        """Bytes held (the arrays' capacity)."""
        return int(self._points.nbytes + self._looks.nbytes + self._offsets.nbytes)


def detect_all(frames: Iterable[np.ndarray], settings: DetectionSettings, *,
               view: str | None = None, progress: Progress = None, total: int = 0,
               done: int = 0, batch: int = 16, out: FrameDots | None = None,
               on_batch: Callable[[FrameDots], None] | None = None) -> FrameDots:
    """Dot centroids of every frame: a sequence of ``(n_i, 2)`` arrays (:class:`FrameDots`).

    Frames are detected `batch` at a time (:func:`detect_batch`), each batch's
    frames released before the next is read. `progress(done + len(out), total)` is
    called after each batch; returning False raises :class:`~analysis.errors.Cancelled`.
    With `out` the frames are appended there (frames already in it count as done),
    so a caller keeps what was detected when the detection is cancelled or fails;
    `on_batch(out)` is called after each batch (e.g. to save a checkpoint).
    """
    out = FrameDots() if out is None else out
    chunk: list[np.ndarray] = []

    def flush() -> None:
        out.extend(detect_batch(chunk, settings, view=view))
        chunk.clear()
        if on_batch is not None:
            on_batch(out)
        report(progress, done + len(out), total, what="tracking cancelled")

    for gray in frames:
        chunk.append(gray)
        if len(chunk) >= batch:
            flush()
    if chunk:
        flush()
    return out


def _snap(points: np.ndarray, dets: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Each finite point moved to its nearest free detection within `radius`.

    Returns the snapped points (unsnapped ones as given) and the detection
    index used per point (-1 if none).
    """
    used = np.full(points.shape[0], -1)
    out = points.copy()
    ok = np.isfinite(points[:, 0])
    if not ok.any() or dets.shape[0] == 0:
        return out, used
    d = np.linalg.norm(points[ok, None, :] - dets[None, :, :], axis=2)
    d[d > radius] = _BIG
    rows, cols = linear_sum_assignment(d)
    good = d[rows, cols] < _BIG
    idx = np.flatnonzero(ok)[rows[good]]
    out[idx] = dets[cols[good]]
    used[idx] = cols[good]
    return out, used


LINK_CHUNK = 4096
"""Rows the compiled frame step links in one call (:func:`_link_one_way`): their dots are
packed and their tracks held in memory at once."""


@dataclass
class _LinkState:
    """What the linker carries from frame to frame (updated in place by
    :func:`~analysis.capture._link_kernels.link_frames`).

    Attributes
    ----------
    last, vel : (m, 2) ndarray
        Each marker's last position and velocity.
    miss : (m,) int64 ndarray
        Frames each marker has been lost (10**6: never seen).
    own : (m,) ndarray
        Each marker's largest recent prediction error, fading.
    matched : (m,) ndarray
        Frames each marker has been matched in.
    previous : (capacity, 2) ndarray
        The dots of the frame before (the first ``n_previous[0]``).
    previous_held : (capacity,) bool ndarray
        Which of them a marker held there.
    n_previous : (1,) int64 ndarray
    """

    last: np.ndarray
    vel: np.ndarray
    miss: np.ndarray
    own: np.ndarray
    matched: np.ndarray
    previous: np.ndarray
    previous_held: np.ndarray
    n_previous: np.ndarray

    @classmethod
    def at(cls, start_pos: np.ndarray) -> "_LinkState":
        """The state in the labelled frame: markers at `start_pos` (NaN: not seen)."""
        m = start_pos.shape[0]
        return cls(last=start_pos.astype(float), vel=np.zeros((m, 2)),
                   miss=np.where(np.isfinite(start_pos[:, 0]), 0, 10 ** 6).astype(np.int64),
                   own=np.zeros(m), matched=np.zeros(m), previous=np.zeros((16, 2)),
                   previous_held=np.zeros(16, dtype=bool), n_previous=np.zeros(1, np.int64))

    def hold(self, n: int) -> None:
        """Room for `n` dots of the frame before."""
        if self.previous.shape[0] < n:
            k = int(self.n_previous[0])
            grown = np.zeros((2 * n, 2))
            grown[:k] = self.previous[:k]
            held = np.zeros(2 * n, dtype=bool)
            held[:k] = self.previous_held[:k]
            self.previous, self.previous_held = grown, held


def _packed_rows(dets: Sequence[np.ndarray], lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames ``lo..hi - 1`` of `dets` as ``(points (N, 2) float64, offsets (hi - lo + 1,))``."""
    if hasattr(dets, "packed"):
        points, counts = dets.packed(lo, hi)
    else:
        per = [np.asarray(dets[r], dtype=float).reshape(-1, 2) for r in range(lo, hi)]
        points = np.concatenate(per) if per else np.zeros((0, 2))
        counts = np.array([d.shape[0] for d in per], dtype=np.int64)
    offsets = np.zeros(counts.size + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    return np.ascontiguousarray(points, dtype=float), offsets


def _anchor_steps(order: np.ndarray, anchors: dict[int, dict[int, tuple[float, float]]]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The positions set by a person in the rows `order` (after its first) as ``(step,
    marker, uv)`` arrays: the step (index into `order`) of each, in step order and, within
    a row, in its dict's order."""
    first, step = int(order[0]), (1 if order.size < 2 or order[1] > order[0] else -1)
    entries = sorted(((int(row) - first) * step, i, int(j), float(u), float(v))
                     for row, marks in anchors.items()
                     if 1 <= (int(row) - first) * step < order.size
                     for i, (j, (u, v)) in enumerate(marks.items()))
    at = np.array([e[0] for e in entries], dtype=np.int64)
    marker = np.array([e[2] for e in entries], dtype=np.int64)
    uv = np.array([e[3:] for e in entries], dtype=float).reshape(-1, 2)
    return at, marker, uv


def _link_one_way(dets: Sequence[np.ndarray], order: np.ndarray, start_pos: np.ndarray,
                  settings: TrackingSettings, anchors: dict[int, dict[int, tuple[float, float]]],
                  out, chunk: int = LINK_CHUNK) -> None:
    """Follow the markers through rows `order` (consecutive rows, up or down, from the
    labelled row `order[0]`, whose positions `start_pos` are set already), writing rows
    ``order[1:]`` to `out` (a :class:`~analysis.capture.track_passes.ViewRows`, NaN and
    ``missing`` where a marker is not found), `chunk` rows at a time.

    The frame step is compiled (:func:`~analysis.capture._link_kernels.link_frames`): the
    prediction at constant velocity, each marker's own gate, the anchors, the optimal
    assignment of markers to dots within the gates (a dot seen in the frame before is
    another marker's for a marker back from a gap), the velocity and the ``uncertain``
    flag.
    """
    s = settings
    m = start_pos.shape[0]
    state = _LinkState.at(start_pos)
    keep = np.exp(-1.0 / max(s.gate_memory, 1))
    # the own gate's prior after f matched frames (exactly 0 from exp(-800) on)
    prior = s.gate / max(s.gate_margin, 1e-9)
    frames = np.arange(min(order.size, int(800 * s.gate_prior_frames) + 1), dtype=float)
    prior_decay = prior * np.exp(-frames / s.gate_prior_frames)
    at, marker, anchor_uv = _anchor_steps(order, anchors)
    step = 1 if order.size < 2 or order[1] > order[0] else -1
    for a in range(1, order.size, chunk):
        b = min(order.size, a + chunk)
        lo = int(min(order[a], order[b - 1]))
        points, offsets = _packed_rows(dets, lo, int(max(order[a], order[b - 1])) + 1)
        state.hold(int(np.diff(offsets).max(initial=0)))
        q = np.searchsorted(at, np.arange(a, b + 1))
        uv = np.full((b - a, m, 2), np.nan)
        flags = np.full((b - a, m), MISSING, dtype=np.uint8)
        link_frames(points, offsets, (order[a:b] - lo).astype(np.int64), q - q[0],
                    marker[q[0]:q[-1]], anchor_uv[q[0]:q[-1]], state.last, state.vel,
                    state.miss, state.own, state.matched, state.previous, state.previous_held,
                    state.n_previous, prior_decay, s.max_coast, s.gate, s.gate_growth,
                    s.max_gate, s.gate_margin, s.min_gate_share * s.gate, keep, s.snap,
                    s.persist_radius, s.ambiguity, uv, flags)
        if step > 0:
            out.write(int(order[a]), uv, flags)
        else:
            out.write(int(order[b - 1]), uv[::-1], flags[::-1])


def start_positions(first: np.ndarray, dets: np.ndarray,
                    anchored: dict[int, tuple[float, float]], snap: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The labelled frame's positions (`first`, with the corrections `anchored` there)
    snapped to its detections `dets` within `snap` px: ``(positions, detection index or
    -1)``, as :func:`link` starts from them."""
    seed = first.copy()
    for j, (u, v) in anchored.items():
        seed[j] = (u, v)
    return _snap(seed, dets, snap)


def link(dets: list[np.ndarray], first_positions: np.ndarray, settings: TrackingSettings | None = None,
         *, start: int = 0, anchors: dict[int, dict[int, tuple[float, float]]] | None = None,
         dtype=float) -> tuple[np.ndarray, np.ndarray]:
    """Identities through a sequence of detections, forwards and backwards from `start`.

    Parameters
    ----------
    dets : list of (n_i, 2) ndarray
        Detections per frame.
    first_positions : (n_markers, 2) ndarray
        Marker positions in frame `start` (NaN: not labelled).
    settings : TrackingSettings, optional
    start : int
        Row of `first_positions`.
    anchors : dict, optional
        ``{row: {marker_index: (u, v)}}``: positions set by a person (NaN: marked
        absent), which reset the marker's state in that row.
    dtype : numpy dtype
        Of the positions returned (the linker's own state is float64 whatever it is:
        float32 halves the memory of a long recording's tracks).

    Returns
    -------
    uv : (n_frames, n_markers, 2) ndarray
    flags : (n_frames, n_markers) uint8 ndarray
        ``missing`` where not found; ``uncertain`` for ambiguous matches.
        Gaps are not filled here (see :func:`link_and_fill`).
    """
    from analysis.capture.track_passes import ViewRows, link_rows     # it imports this

    m = np.asarray(first_positions, dtype=float).reshape(-1, 2).shape[0]
    uv = np.full((len(dets), m, 2), np.nan, dtype=dtype)
    flags = np.full((len(dets), m), MISSING, dtype=np.uint8)
    link_rows(dets, first_positions, settings, ViewRows.of(uv, flags), start=start,
              anchors=anchors)
    return uv, flags


def closable_gaps(col: np.ndarray, j: int, n: int, start: int, max_gap: int, min_run: int,
                  fixed: set, lo: int = 0) -> list[tuple[int, int, int, int, int]]:
    """The gaps of marker `j`'s sightings `col` (rows ``lo..lo + len(col) - 1`` of `n`) that
    :func:`close_gaps` follows: inside the recording, at most `max_gap` rows, no position
    set by a person (`fixed`), and `min_run` sightings on the side the pass reached after
    it. Returns ``(first row, marker, far, step, near)`` each, in row order: the chain
    starts at `far` and moves by `step` to `near`."""
    gaps = []
    edges = np.diff(np.r_[0, (~col).astype(np.int8), 0])
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1):
        a, b = int(a) + lo, int(b) + lo
        if a == 0 or b >= n - 1 or b - a + 1 > max_gap:
            continue
        if any((r, j) in fixed for r in range(a, b + 1)):
            continue
        # march from the side the pass reached after the gap
        step = -1 if a > start else 1
        far = b + 1 if step == -1 else a - 1
        near = a - 1 if step == -1 else b + 1
        run = np.arange(far, far - step * min_run, -step)
        if run.min() < lo or run.max() >= min(n, lo + col.size) or not col[run - lo].all():
            continue
        gaps.append((a, j, far, step, near))
    return gaps


def close_gaps(dets: Sequence[np.ndarray], uv: np.ndarray, flags: np.ndarray, *, start: int,
               gate: float, ambiguity: float, max_gap: int, min_run: int,
               fixed: set | None = None) -> int:
    """Follow each marker back into the gaps a linking pass left, from where it found the
    marker again (in place).

    A pass loses a marker whose motion turns faster than its gate allows (a lip released,
    at 25-30 frames/s) and finds it again a few frames on, when the gate has grown. From
    the far side the path is the marker's own: from the frames where it was found again
    (at least `min_run` consecutive ones), each frame of the gap is predicted at constant
    velocity and matched to the nearest free detection (one no marker holds) within
    `gate`. The gap is closed only when the chain reaches the frame before the gap and
    that frame's position is where the chain's last two frames lead (within half the
    gate), so that both ends agree; a match with another free detection within
    `ambiguity` times its distance stops the chain. The gap's last frame, where the
    prediction from the far side misses (the motion turned there, between frames), is
    the free detection where both of its neighbours lead (the same agreement: its
    neighbours' midpoint within a quarter of the gate, unambiguous).

    Parameters
    ----------
    dets : sequence of (n_i, 2) ndarray
    uv, flags : (n_frames, n_markers, 2) and (n_frames, n_markers) ndarrays
        The linker's positions and flags, changed in place (closed positions flag 0).
    start : int
        The labelled row: gaps after it were left by the forward pass (followed back from
        their end), gaps before it by the backward pass (followed on from their start).
    gate, ambiguity : float
        As :class:`TrackingSettings` (``gate``, ``ambiguity``).
    max_gap, min_run : int
        As ``close_gaps`` and ``close_run`` of :class:`TrackingSettings`.
    fixed : set of (row, marker), optional
        Positions set by a person: never inside a closed gap.

    Returns
    -------
    int
        Positions taken.
    """
    from analysis.capture.track_passes import ViewRows, close_gaps_rows   # it imports this

    return close_gaps_rows(dets, ViewRows.of(uv, flags), start=start, gate=gate,
                           ambiguity=ambiguity, max_gap=max_gap, min_run=min_run, fixed=fixed,
                           rows=max(1, flags.shape[0]))


def _chain(dets, uv, j, far, step, near, gate, ambiguity):
    """The free detections linking marker `j` from row `far` (stepping by `step`) to row
    `near`, or None when the chain breaks, is ambiguous or does not meet `near`."""
    last = uv[far, j].copy()
    vel = uv[far, j] - uv[far - step, j]
    out = []
    for row in range(far + step, near, step):
        d = np.asarray(dets[row])
        held = uv[row][np.isfinite(uv[row, :, 0])]
        if d.shape[0] == 0:
            return None
        if held.size:
            d = d[np.linalg.norm(d[:, None] - held[None], axis=2).min(axis=1) > 0.5]
        k = _unambiguous(d, last + vel, gate, ambiguity)
        if row + step == near and (k is None or np.linalg.norm(
                2 * d[k] - last - uv[near, j]) > 0.5 * gate):
            # the last row: where both neighbours lead (the agreement the end test asks)
            k = _unambiguous(d, 0.5 * (last + uv[near, j]), 0.25 * gate, ambiguity)
            return None if k is None else np.array(out + [d[k]]).reshape(-1, 2)
        if k is None:
            return None
        vel = d[k] - last
        last = d[k]
        out.append(d[k])
    if np.linalg.norm(last + vel - uv[near, j]) > 0.5 * gate:
        return None
    return np.array(out).reshape(-1, 2)


def _unambiguous(d: np.ndarray, pred: np.ndarray, gate: float, ambiguity: float
                 ) -> int | None:
    """The row of `d` nearest `pred` within `gate`, or None: none there, or another within
    `ambiguity` times its distance."""
    dist = np.linalg.norm(d - pred, axis=1) if d.size else np.zeros(0)
    inside = np.sort(dist[dist <= gate])
    if inside.size == 0 or (inside.size > 1 and inside[1] < ambiguity * inside[0]):
        return None
    return int(np.flatnonzero(dist == inside[0])[0])


def track_view(frames_iter: Iterable[np.ndarray], first_positions: np.ndarray,
               settings: TrackingSettings | DetectionSettings | None = None, *,
               progress: Progress = None, total: int = 0, start: int = 0,
               anchors: dict[int, dict[int, tuple[float, float]]] | None = None,
               view: str | None = None, markers: tuple[str, ...] = (),
               reference3d: np.ndarray | None = None) -> Tracks:
    """Detect and track the markers of one view through a sequence of frames.

    Parameters
    ----------
    frames_iter : iterable of (h, w) ndarray
        Grey frames in order.
    first_positions : (n_markers, 2) ndarray
        Marker positions in frame `start` of the sequence (NaN: unknown).
    settings : TrackingSettings or DetectionSettings, optional
    progress : callable, optional
        ``progress(done, total)`` after each frame; returning False cancels
        (:class:`~analysis.errors.Cancelled`).
    total : int
        Frame count passed to `progress` (0 if unknown).
    start : int
        Row of the labelled frame; tracking runs forwards and backwards from it.
    anchors : dict, optional
        ``{row: {marker_index: (u, v)}}`` positions set by a person.
    view : str, optional
        Selects the detection region of interest.
    markers : tuple of str
        Names of the columns.
    reference3d : (n_markers, 3) ndarray, optional
        Helmet coordinates of the reference markers (NaN rows for the others):
        lost ones are then recovered by
        :func:`~analysis.capture.identify.recover_reference_points`.

    Returns
    -------
    Tracks
        uv (n_frames, n_markers, 2) and flags (n_frames, n_markers).
    """
    s = _as_settings(settings)
    det, key = detection_region(s, first_positions, anchors, view)
    dets = detect_all(frames_iter, det, view=key, progress=progress, total=total)
    uv, flags = link_and_fill(dets, first_positions, s, start=start, anchors=anchors,
                              reference3d=reference3d)
    return Tracks(uv=uv, flags=flags, markers=tuple(markers))


def link_and_fill(dets: list[np.ndarray], first_positions: np.ndarray,
                  settings: TrackingSettings | None = None, *, start: int = 0,
                  anchors: dict[int, dict[int, tuple[float, float]]] | None = None,
                  reference3d: np.ndarray | None = None, dtype=float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`link`, then the helmet checks, then the fill of short gaps: the passes of
    :func:`~analysis.capture.track_passes.link_and_fill_rows` into arrays.

    Parameters
    ----------
    dets, first_positions, settings, start, anchors, dtype
        As for :func:`link`.
    reference3d : (n_markers, 3) ndarray, optional
        Helmet coordinates of the reference markers (NaN rows for the others); with it,
        positions off the helmet's projection are unlinked
        (:func:`~analysis.capture.track_passes.unlink_off_the_helmet_rows`) and lost
        reference points recovered
        (:func:`~analysis.capture.identify.recover_reference_points`).

    Returns
    -------
    uv : (n_frames, n_markers, 2) ndarray
    flags : (n_frames, n_markers) uint8 ndarray
        Gaps of at most ``max_fill_gap`` frames filled by a cubic spline (flag
        ``filled``, :func:`~analysis.capture.track_passes.fill_gaps_rows`).
    """
    from analysis.capture.track_passes import ViewRows, link_and_fill_rows   # it imports this

    m = np.asarray(first_positions, dtype=float).reshape(-1, 2).shape[0]
    uv = np.full((len(dets), m, 2), np.nan, dtype=dtype)
    flags = np.full((len(dets), m), MISSING, dtype=np.uint8)
    link_and_fill_rows(dets, first_positions, settings, ViewRows.of(uv, flags), start=start,
                       anchors=anchors, reference3d=reference3d)
    return uv, flags


def detection_region(settings: TrackingSettings, first_positions: np.ndarray,
                     anchors: dict[int, dict[int, tuple[float, float]]] | None = None,
                     view: str | None = None) -> tuple[DetectionSettings, str | None]:
    """Detection settings and region-of-interest key for tracking one view.

    The view's own region of interest when it has one (or ``roi_margin`` is
    None); else the bounding box of the labelled and anchored positions grown
    by ``settings.roi_margin`` pixels, under the key `view` (``"auto"`` when
    None).

    Returns
    -------
    detection : DetectionSettings
    key : str or None
        The `view` argument to pass to the detector.
    """
    s = settings
    det = s.detection
    if (view is not None and view in det.rois) or s.roi_margin is None:
        return det, view
    pts = [np.asarray(first_positions, dtype=float).reshape(-1, 2)]
    for marks in (anchors or {}).values():
        pts.append(np.array([uv for uv in marks.values()], dtype=float).reshape(-1, 2))
    p = np.vstack(pts)
    p = p[np.isfinite(p).all(axis=1)]
    if p.shape[0] == 0:
        return det, view
    lo = np.floor(p.min(axis=0) - s.roi_margin).astype(int)
    hi = np.ceil(p.max(axis=0) + s.roi_margin).astype(int)
    lo = np.maximum(lo, 0)
    key = view if view is not None else "auto"
    rois = dict(det.rois)
    rois[key] = (int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    return det.updated(rois=rois), key
