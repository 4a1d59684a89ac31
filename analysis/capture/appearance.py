"""Does a tracked position's dot look like its marker? Area and contrast against the typical.

A painted dot keeps its size and its contrast against the skin from frame to frame, up to
a slow change (the light, the head turning, the skin flushing). A glint on the teeth or the
moist lip, a tooth's edge or a helmet highlight sitting where a marker is expected passes
the geometric checks (no jump, on the epipolar line) but rarely looks like the marker's
dot: smaller or larger, much brighter or fainter against what lies around it.

Each detected dot's area, contrast and peak are kept in the detection spool
(:data:`~analysis.capture.detect.LOOK_DTYPE`). Here:

- :func:`marker_looks`: the area and contrast of the dot under each measured position;
- :func:`typical_looks`: per marker, the median of their logarithms and their median
  absolute deviation (MAD) in windows of :data:`WINDOW_S` seconds (a slow change of
  lighting is followed; the same time span at any frame rate), interpolated between the
  windows' centres (:func:`window_stats`, :class:`Windows`);
- :func:`odd_looks`: positions whose dot departs from its marker's typical appearance by
  more than a margin (a robust z and a least ratio, set on the tuning scenes: on 10 of them
  no correct position of the first pass departs by more, and on the 39 cached ones the
  correct positions flagged stay at 0.13 %);
- :func:`doubtful_looks`: all three for one view's tracks (reason ``appearance`` in the
  stereo check); :func:`doubtful_looks_blocks` the same a block of frames at a time (the
  one-view checks before calibration: the windows' statistics first,
  :func:`windows_of_blocks`, a few numbers a window, then each block's odd positions);
- :func:`dot_areas`: the area of the dot under positions of a few frames;
- :func:`looks_like`: whether a candidate dot looks like a marker; :class:`ViewLooks`
  holds both views' typical appearance for the stereo check, whose re-find asks it
  (:meth:`ViewLooks.fits`) before taking a dot, and which flags odd positions
  (:meth:`ViewLooks.odd`, reason ``appearance``).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from analysis.capture.detect import LOOK_DTYPE
from analysis.markers import FACE_MARKERS, FILLED, MANUAL, MISSING

#: Seconds of each window of the typical appearance (300 frames at 50 frames/s, 150 at 25).
WINDOW_S = 6.0

#: The frame rate assumed when none is given (frames/s).
NOMINAL_FPS = 50.0

#: A position is odd when its log area or log contrast is more than this many robust
#: standard deviations (1.4826 MAD) from its marker's window median ...
Z_MARGIN = 6.0

#: ... and at least this ratio away from it (larger or smaller), so that a marker whose
#: dot hardly varies is not flagged for a small change.
AREA_RATIO = 2.0
CONTRAST_RATIO = 1.8

#: The smallest spread assumed of log area and log contrast (a dot that never varies).
MIN_SPREAD = 0.05

#: Measured frames a window needs for its typical appearance to be trusted (a count of
#: values for the median and MAD, the same at any frame rate).
MIN_FRAMES = 20

#: A tracked position is on a dot within this distance (pixels): positions are the
#: centroids themselves (float32).
ON_DOT_PX = 0.05


@dataclass
class Typical:
    """The typical appearance of each marker of one view, per frame.

    Attributes
    ----------
    log_area, log_contrast : (n_frames, n_markers) ndarray
        Window medians of the logarithms, interpolated between windows (NaN: too few
        measured frames near).
    spread_area, spread_contrast : (n_frames, n_markers) ndarray
        Robust standard deviations (1.4826 MAD), at least :data:`MIN_SPREAD`.
    """

    log_area: np.ndarray
    log_contrast: np.ndarray
    spread_area: np.ndarray
    spread_contrast: np.ndarray


def marker_looks(uv: np.ndarray, flags: np.ndarray, dets: Sequence[np.ndarray], *,
                 on_dot_px: float = ON_DOT_PX, block: int = 512
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The area and contrast of the dot under each measured position.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
        One view's tracks, rows the frames of `dets`.
    flags : (n_frames, n_markers) uint8 ndarray
        ``missing`` and ``filled`` positions are not measured.
    dets : sequence of (n_i, 2) ndarray with ``looks(i)``
        The view's detections (:class:`~analysis.capture.tracking.FrameDots`,
        :class:`~analysis.capture.track_checkpoint.DotSpool`, ...), read in frame order.
    on_dot_px : float
        Largest distance from the position to its dot's centroid (in u and in v).
    block : int
        Frames matched at once.

    Returns
    -------
    area, contrast : (n_frames, n_markers) float32 ndarray
        NaN where no position was measured, it is on no detected dot, or the dot's
        appearance is not known (area 0).
    """
    n, m = flags.shape
    area = np.full((n, m), np.nan, np.float32)
    contrast = np.full((n, m), np.nan, np.float32)
    if getattr(dets, "looks", None) is None:
        return area, contrast
    uv = np.asarray(uv)
    measured = np.isfinite(uv[..., 0]) & ((flags & (MISSING | FILLED)) == 0)
    rows = np.flatnonzero(measured.any(axis=1)[:len(dets)])
    for a in range(0, rows.size, block):
        fr = rows[a:a + block]
        pts = [np.asarray(dets[f]) for f in fr]
        counts = np.array([p.shape[0] for p in pts])
        if not counts.sum():
            continue
        pts = np.concatenate(pts).reshape(-1, 2)
        # as 4-byte words: numpy concatenates records field by field, 10 times slower
        look = np.concatenate([np.asarray(dets.looks(f)).view(np.uint32) for f in fr]
                              ).view(LOOK_DTYPE)
        frame = np.repeat(fr, counts)
        # every dot against every measured marker position of its frame
        at = np.where(measured[frame][..., None], uv[frame], np.nan)
        with np.errstate(invalid="ignore"):
            on = np.abs(at - pts[:, None, :]).max(axis=2) <= on_dot_px
        i, j = np.nonzero(on)
        ok = look["area"][i] > 0
        i, j = i[ok], j[ok]
        area[frame[i], j] = look["area"][i]
        contrast[frame[i], j] = np.maximum(look["contrast"][i], 1)
    return area, contrast


def window_frames(fps: float = NOMINAL_FPS, seconds: float = WINDOW_S) -> int:
    """Frames of a window of `seconds` at `fps` frames/s (at least 2).

    Examples
    --------
    >>> window_frames(50.0), window_frames(25.0), window_frames(29.97), window_frames(60.0)
    (300, 150, 180, 360)
    """
    return max(2, int(round(float(seconds) * float(fps))))


@dataclass
class Windows:
    """Per marker, the median and robust spread of log area and log contrast in windows of
    frames (:func:`window_stats`): the typical appearance before it is interpolated to every
    frame (:meth:`frames`), a few values a window.

    Attributes
    ----------
    n_frames : int
    centres : (n_windows,) int ndarray
        The windows' centre frames.
    area, contrast : ((n_windows, n_markers), (n_windows, n_markers)) ndarrays
        Median and robust spread (1.4826 MAD) of each window (NaN: too few values).
    min_spread : float
    """

    n_frames: int
    centres: np.ndarray
    area: tuple[np.ndarray, np.ndarray]
    contrast: tuple[np.ndarray, np.ndarray]
    min_spread: float = MIN_SPREAD

    def frames(self, a: int = 0, b: int | None = None) -> Typical:
        """The typical appearance at frames ``a..b - 1`` (default: every frame),
        interpolated between the centres."""
        b = self.n_frames if b is None else b
        ma, sa = _interpolate(self.centres, *self.area, b, a)
        mc, sc = _interpolate(self.centres, *self.contrast, b, a)
        floor = np.float32(self.min_spread)
        return Typical(ma, mc, np.fmax(sa, floor), np.fmax(sc, floor))


def _nanmedian_rows(x: np.ndarray) -> np.ndarray:
    """``np.nanmedian(x, axis=1)`` of ``(n, k, m)`` float `x`: the same values (the mean of
    the two middle values in `x`'s type), from one sort (NaN sorts last); NaN where a
    row holds none."""
    s = np.sort(x, axis=1)
    k = np.isfinite(x).sum(axis=1)                       # (n, m)
    lo = np.take_along_axis(s, np.maximum((k - 1) // 2, 0)[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(s, np.maximum(k // 2, 0)[:, None], axis=1)[:, 0]
    out = (lo + hi) / x.dtype.type(2)
    out[k == 0] = np.nan
    return out


def window_bounds(n: int, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The windows of :func:`window_stats` over `n` frames: ``(centres, first, end)``, window
    ``k`` frames ``first[k]..end[k] - 1`` (int ndarrays)."""
    half = max(1, window // 2)
    centres = np.arange(0, max(n, 1), half) + half // 2
    centres = np.minimum(centres, max(n - 1, 0))
    a = np.maximum(0, centres - half)
    b = np.minimum(n, centres + half + 1)
    short = b - a < window
    a = np.where(short, np.maximum(0, b - window), a)
    b = np.where(short, np.minimum(n, a + window), b)
    return centres, a, b


def _stats_of_windows(x: np.ndarray, a: np.ndarray, b: np.ndarray, min_frames: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Median and robust spread of `x` ``(n, m)`` (``n > 0``) over rows ``a[k]..b[k] - 1``
    of each window ``k`` (NaN where fewer than `min_frames` are finite), float64."""
    n, m = x.shape
    med = np.full((a.size, m), np.nan)
    spread = np.full((a.size, m), np.nan)
    # every window's frames at once, padded with NaN to the longest
    span = int((b - a).max())
    idx = a[:, None] + np.arange(span)[None]
    inside = idx < b[:, None]
    part = x[np.minimum(idx, n - 1)]                      # (n_windows, span, m)
    part[~inside] = np.nan
    ok = np.isfinite(part).sum(axis=1) >= min_frames
    mc = _nanmedian_rows(part)
    sc = 1.4826 * _nanmedian_rows(np.abs(part - mc[:, None]))
    med[ok], spread[ok] = mc[ok], sc[ok]
    return med, spread


def window_stats(x: np.ndarray, window: int, min_frames: int = MIN_FRAMES
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median and robust spread of `x` ``(n, m)`` over windows of `window` frames, centred
    every half window (a short recording: the window is the whole of it;
    :func:`window_bounds`).

    Returns
    -------
    centres : (n_windows,) int ndarray
    median, spread : (n_windows, m) float64 ndarrays
        NaN where a window holds fewer than `min_frames` finite values.
    """
    n, m = x.shape
    centres, a, b = window_bounds(n, window)
    if n == 0 or m == 0:
        return centres, np.full((centres.size, m), np.nan), np.full((centres.size, m), np.nan)
    return (centres,) + _stats_of_windows(x, a, b, min_frames)


def _interpolate(centres: np.ndarray, med: np.ndarray, spread: np.ndarray, n: int,
                 first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Window values (:func:`window_stats`) interpolated linearly to frames
    ``first..n-1`` (float32; NaN for a marker no window knows)."""
    m = med.shape[1]
    frames = np.arange(first, max(first, n))
    out_m = np.full((frames.size, m), np.nan, np.float32)
    out_s = np.full((frames.size, m), np.nan, np.float32)
    for j in range(m):
        ok = np.isfinite(med[:, j])
        if ok.any():
            out_m[:, j] = np.interp(frames, centres[ok], med[ok, j])
            out_s[:, j] = np.interp(frames, centres[ok], spread[ok, j])
    return out_m, out_s


def typical_windows(area: np.ndarray, contrast: np.ndarray, *, fps: float = NOMINAL_FPS,
                    window_s: float = WINDOW_S, min_frames: int = MIN_FRAMES,
                    min_spread: float = MIN_SPREAD) -> Windows:
    """:func:`typical_looks` before the interpolation to every frame (:class:`Windows`)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        la, lc = np.log(area), np.log(contrast)
    window = window_frames(fps, window_s)
    ca, ma, sa = window_stats(la, window, min_frames)
    _, mc, sc = window_stats(lc, window, min_frames)
    return Windows(int(area.shape[0]), ca, (ma, sa), (mc, sc), float(min_spread))


def typical_looks(area: np.ndarray, contrast: np.ndarray, *, fps: float = NOMINAL_FPS,
                  window_s: float = WINDOW_S, min_frames: int = MIN_FRAMES,
                  min_spread: float = MIN_SPREAD) -> Typical:
    """Each marker's typical area and contrast in windows of `window_s` seconds (median and
    MAD of the logarithms).

    Parameters
    ----------
    area, contrast : (n_frames, n_markers) ndarray
        From :func:`marker_looks` (NaN: not measured).
    fps : float
        Frames per second of the recording.
    window_s : float
        Seconds of a window (:func:`window_frames` frames); windows overlap by half, and
        the typical values are interpolated linearly between their centres, so that a slow
        change (lighting, the head turning) moves the typical with it.
    min_frames : int
        Measured frames a window needs.
    min_spread : float
        Least robust spread of the logarithms.

    Returns
    -------
    Typical
    """
    return typical_windows(area, contrast, fps=fps, window_s=window_s, min_frames=min_frames,
                           min_spread=min_spread).frames()


def odd_looks(area: np.ndarray, contrast: np.ndarray, typical: Typical, *,
              z_margin: float = Z_MARGIN, area_ratio: float = AREA_RATIO,
              contrast_ratio: float = CONTRAST_RATIO) -> np.ndarray:
    """Positions whose dot departs from its marker's typical appearance.

    A dot is odd when its log area is more than `z_margin` robust standard deviations
    and a factor `area_ratio` from the typical one, or its log contrast more than
    `z_margin` deviations and a factor `contrast_ratio`.

    Returns
    -------
    (n_frames, n_markers) bool ndarray
        False where the dot or the typical appearance is not known.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        da = np.abs(np.log(area) - typical.log_area)
        dc = np.abs(np.log(contrast) - typical.log_contrast)
        odd_a = (da > z_margin * typical.spread_area) & (da > np.log(area_ratio))
        odd_c = (dc > z_margin * typical.spread_contrast) & (dc > np.log(contrast_ratio))
    return odd_a | odd_c


def judged(markers: Sequence[str] | None, m: int) -> np.ndarray:
    """The columns the appearance is judged on: the face markers (all `m` columns when
    `markers` is None). A helmet point's ring takes in the bars behind it, so its
    contrast halves or doubles as the head turns; the helmet's rigid fit checks it."""
    if markers is None:
        return np.arange(m)
    return np.array([j for j, name in enumerate(markers) if name in FACE_MARKERS], dtype=int)


def doubtful_looks(uv: np.ndarray, flags: np.ndarray, dets: Sequence[np.ndarray],
                   markers: Sequence[str] | None = None, *, fps: float = NOMINAL_FPS,
                   **kw) -> np.ndarray:
    """One view's measured positions whose dot does not look like its marker's
    (:func:`marker_looks`, :func:`typical_looks`, :func:`odd_looks`).

    Parameters
    ----------
    uv, flags, dets
        As :func:`marker_looks`.
    markers : sequence of str, optional
        Column names: only the face markers are judged (:func:`judged`).
    fps : float
        Frames per second (the typical appearance's windows are :data:`WINDOW_S` long).
    **kw
        Passed to :func:`odd_looks`.

    Returns
    -------
    (n_frames, n_markers) bool ndarray
        Never a ``manual`` position.
    """
    flags = np.asarray(flags)
    cols = judged(markers, flags.shape[1])
    odd = np.zeros(flags.shape, bool)
    if cols.size == 0:
        return odd
    area, contrast = marker_looks(np.asarray(uv)[:, cols], flags[:, cols], dets)
    odd[:, cols] = odd_looks(area, contrast, typical_looks(area, contrast, fps=fps), **kw)
    return odd & ((flags & MANUAL) == 0)


#: Frames a block of :func:`doubtful_looks_blocks` reads at once (besides its windows').
BLOCK_ROWS = 16384


def _looks_of_rows(uv, flags, dets: Sequence[np.ndarray], cols: np.ndarray, a: int, b: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`marker_looks` of rows ``a..b - 1``, columns `cols`, of the row-sliceable `uv`
    and `flags` (arrays, or :class:`~analysis.capture.track_file.FileField`): each frame's
    looks are its own, so they are those of the whole recording's rows."""
    rows = np.arange(a, max(a, min(b, len(dets))))
    some = _Rows(dets, rows) if getattr(dets, "looks", None) is not None else rows
    return marker_looks(np.asarray(uv[a:b, cols]), np.asarray(flags[a:b, cols]), some)


def windows_of_blocks(uv, flags, dets: Sequence[np.ndarray], cols: np.ndarray, *,
                      fps: float = NOMINAL_FPS, window_s: float = WINDOW_S,
                      min_frames: int = MIN_FRAMES, min_spread: float = MIN_SPREAD,
                      rows: int | None = None) -> Windows:
    """:func:`typical_windows` of :func:`marker_looks` of columns `cols` of the whole
    recording, read about `rows` frames at a time: the windows centred in a block, from the
    frames they span (a few hundred either side of the block). The same values.

    Parameters
    ----------
    uv, flags
        ``(n, m, 2)`` and ``(n, m)``, row-sliceable (arrays, or
        :class:`~analysis.capture.track_file.FileField`).
    dets, fps, window_s, min_frames, min_spread
        As :func:`marker_looks` and :func:`typical_windows`.
    cols : (k,) int ndarray
        The columns judged.
    rows : int, optional
        Frames of a block (whose windows' centres lie in it); default :data:`BLOCK_ROWS`.
    """
    rows = BLOCK_ROWS if rows is None else int(rows)
    n, k = int(flags.shape[0]), int(cols.size)
    centres, a, b = window_bounds(n, window_frames(fps, window_s))
    stats = [np.full((centres.size, k), np.nan) for _ in range(4)]
    if n and k:
        for c0 in range(0, n, rows):
            w0, w1 = np.searchsorted(centres, [c0, c0 + rows])
            if w1 <= w0:
                continue
            lo, hi = int(a[w0:w1].min()), int(b[w0:w1].max())
            area, contrast = _looks_of_rows(uv, flags, dets, cols, lo, hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                la, lc = np.log(area), np.log(contrast)
            for out, got in zip(stats, _stats_of_windows(la, a[w0:w1] - lo, b[w0:w1] - lo,
                                                         min_frames)
                                + _stats_of_windows(lc, a[w0:w1] - lo, b[w0:w1] - lo,
                                                    min_frames)):
                out[w0:w1] = got
            del area, contrast, la, lc
    return Windows(n, centres, (stats[0], stats[1]), (stats[2], stats[3]), float(min_spread))


def doubtful_looks_blocks(uv, flags, dets: Sequence[np.ndarray],
                          markers: Sequence[str] | None = None, *, fps: float = NOMINAL_FPS,
                          rows: int | None = None, **kw):
    """:func:`doubtful_looks` a block of frames at a time: the same positions, with memory
    that of a block whatever the recording's length. The detections are read twice: for the
    typical appearance's windows (:func:`windows_of_blocks`), then for each block's odd
    positions.

    Parameters
    ----------
    uv, flags
        ``(n, m, 2)`` and ``(n, m)`` of one view, row-sliceable (arrays, or
        :class:`~analysis.capture.track_file.FileField`); not changed.
    dets, markers, fps, **kw
        As :func:`doubtful_looks`.
    rows : int, optional
        Frames of a block; default :data:`BLOCK_ROWS`.

    Yields
    ------
    first : int
        The block's first row.
    doubtful : (r, m) bool ndarray
        Its rows' doubtful positions (:func:`doubtful_looks`'s), never a ``manual`` one.
    """
    rows = BLOCK_ROWS if rows is None else int(rows)
    n, m = int(flags.shape[0]), int(flags.shape[1])
    cols = judged(markers, m)
    if cols.size == 0:
        return
    windows = windows_of_blocks(uv, flags, dets, cols, fps=fps, rows=rows)
    for c0 in range(0, n, rows):
        c1 = min(n, c0 + rows)
        area, contrast = _looks_of_rows(uv, flags, dets, cols, c0, c1)
        odd = np.zeros((c1 - c0, m), bool)
        odd[:, cols] = odd_looks(area, contrast, windows.frames(c0, c1), **kw)
        yield c0, odd & ((np.asarray(flags[c0:c1]) & MANUAL) == 0)


def looks_like(look: np.ndarray, log_area: float, log_contrast: float, spread_area: float,
               spread_contrast: float, **kw) -> np.ndarray:
    """Whether candidate dots look like a marker of this typical appearance.

    Parameters
    ----------
    look : (k,) :data:`~analysis.capture.detect.LOOK_DTYPE` ndarray
        The candidates' appearance.
    log_area, log_contrast, spread_area, spread_contrast : float
        The marker's typical appearance in the frame (a row of :class:`Typical`); NaN:
        not known, every candidate looks like it.
    **kw
        Margins, as :func:`odd_looks`.

    Returns
    -------
    (k,) bool ndarray
        True for a candidate whose appearance is not known (area 0).
    """
    area = look["area"].astype(float)
    contrast = np.maximum(look["contrast"], 1).astype(float)
    one = Typical(*(np.full(area.shape, v, float) for v in
                    (log_area, log_contrast, spread_area, spread_contrast)))
    known = area > 0
    odd = odd_looks(np.where(known, area, np.nan), np.where(known, contrast, np.nan), one, **kw)
    return ~odd


def dot_areas(uv: np.ndarray, dets: Sequence[np.ndarray], rows: np.ndarray) -> np.ndarray:
    """The area of the dot under each position of some frames.

    Parameters
    ----------
    uv : (k, n_markers, 2) ndarray
        Positions in frames `rows` (NaN: none).
    dets : sequence of (n_i, 2) ndarray with ``looks(i)``
        The view's detections by frame.
    rows : (k,) int ndarray
        The frames.

    Returns
    -------
    (k, n_markers) float32 ndarray
        NaN where there is no position, it is on no detected dot or the dot's area is not
        known.
    """
    rows = np.asarray(rows, dtype=np.int64)
    flags = np.zeros(np.shape(uv)[:2], np.uint8)
    return marker_looks(uv, flags, _Rows(dets, rows))[0]


class _Rows:
    """Some frames of a view's detections (`rows`), indexed from 0."""

    def __init__(self, dets: Sequence[np.ndarray], rows: np.ndarray) -> None:
        self.dets, self.rows = dets, rows

    def __len__(self) -> int:
        return int(self.rows.size)

    def __getitem__(self, i: int) -> np.ndarray:
        return self.dets[int(self.rows[i])]

    def looks(self, i: int) -> np.ndarray:
        return self.dets.looks(int(self.rows[i]))


def _measured(uv: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """The positions :func:`marker_looks` looks up (finite, neither missing nor filled)."""
    return np.isfinite(uv[..., 0]) & ((flags & (MISSING | FILLED)) == 0)


class ViewLooks:
    """Both views' typical appearance of each marker, for the stereo check.

    Parameters
    ----------
    uv, flags : dict of ndarray
        Per view, the tracks (session frames) before anything is re-found.
    dets : dict of sequence with ``looks(frame)``
        Per view, the detections by session frame.
    markers : sequence of str
        Column names.
    fps : float
        Frames per second (windows of :data:`WINDOW_S` seconds).
    windows : dict of Windows, optional
        Per view, the typical appearance as an earlier ViewLooks of the same `uv`, `flags`
        and `dets` found it (:attr:`windows`): the detections are not read for it again.

    Notes
    -----
    A marker the view never measured has no typical appearance there. A dot seen there
    may still be its own (a mouth corner turned away shows a smaller, fainter dot), but a
    glint or a highlight is larger than a painted dot: a candidate more than
    :data:`AREA_RATIO` times the view's largest typical face dot is refused.

    Built from the detections (no `windows`), it keeps the looks it read of the positions
    given, so that :meth:`odd` reads the detections again only for the frames whose
    measured positions have changed since (the re-finds).
    """

    def __init__(self, uv: Mapping[str, np.ndarray], flags: Mapping[str, np.ndarray],
                 dets: Mapping[str, Sequence[np.ndarray]], markers: Sequence[str], *,
                 fps: float = NOMINAL_FPS, windows: Mapping[str, Windows] | None = None
                 ) -> None:
        self.dets = dets
        self.cols = judged(markers, len(markers))
        self.column = {int(j): i for i, j in enumerate(self.cols)}
        self.windows: dict[str, Windows] = {}
        self.typical: dict[str, Typical] = {}
        self.largest_face: dict[str, np.ndarray] = {}
        self._read: dict[str, tuple] = {}      # view -> positions, flags, area, contrast read
        for v in uv:
            if windows is not None and v in windows:
                self.windows[v] = windows[v]
            else:
                u, f = np.array(uv[v][:, self.cols]), np.array(flags[v][:, self.cols])
                area, contrast = marker_looks(u, f, dets[v])
                self._read[v] = (u, _measured(u, f), area, contrast)
                self.windows[v] = typical_windows(area, contrast, fps=fps)
            self.typical[v] = self.windows[v].frames()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                self.largest_face[v] = (np.nanmax(self.typical[v].log_area, axis=1)
                                        if self.cols.size else np.full(len(flags[v]), np.nan))

    @classmethod
    def of(cls, uv, flags, dets, markers, *, fps: float = NOMINAL_FPS,
           windows: Mapping[str, Windows] | None = None) -> "ViewLooks | None":
        """The views' looks, or None when the detections carry no appearance."""
        if dets is None:
            return None
        try:
            for v in uv:
                if len(dets[v]):
                    dets[v].looks(len(dets[v]) - 1)
        except (AttributeError, TypeError):
            return None
        return cls(uv, flags, dets, markers, fps=fps, windows=windows)

    def fits(self, view: str, frame: int, marker: int, candidates: np.ndarray) -> np.ndarray:
        """Which of frame `frame`'s detections `candidates` (indices) look like `marker`'s
        dot in `view` (:func:`looks_like`; for a marker the view never measured, no
        larger than :data:`AREA_RATIO` times its largest typical face dot).

        Returns
        -------
        (k,) bool ndarray
        """
        t = self.typical[view]
        marker = self.column.get(int(marker))
        if marker is None or frame >= t.log_area.shape[0]:
            return np.ones(len(candidates), bool)
        look = self.dets[view].looks(frame)[candidates]
        if np.isfinite(t.log_area[frame, marker]) and np.isfinite(t.log_contrast[frame, marker]):
            return looks_like(look, t.log_area[frame, marker], t.log_contrast[frame, marker],
                              t.spread_area[frame, marker], t.spread_contrast[frame, marker])
        top = self.largest_face[view][frame]
        area = look["area"].astype(float)
        if not np.isfinite(top):
            return np.ones(len(candidates), bool)
        return (area == 0) | (area <= AREA_RATIO * np.exp(top))

    def odd(self, view: str, uv: np.ndarray, flags: np.ndarray) -> np.ndarray:
        """``(n_frames, n_markers)``: the measured positions of `view` whose dot does not
        look like the marker's typical one (:func:`odd_looks`; face markers only, never
        ``manual``)."""
        out = np.zeros(flags.shape, bool)
        if self.cols.size:
            area, contrast = self._looks_now(view, uv[:, self.cols], flags[:, self.cols])
            out[:, self.cols] = odd_looks(area, contrast, self.typical[view])
        return out & ((flags & MANUAL) == 0)

    def _looks_now(self, view: str, uv: np.ndarray, flags: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`marker_looks` of the judged columns `uv`, `flags`: what was read when the
        typical was built, the frames whose measured positions changed since read again
        (each frame's looks are its own, so the result is the same)."""
        got = self._read.get(view)
        if got is None or got[0].shape != uv.shape:
            return marker_looks(uv, flags, self.dets[view])
        uv0, measured0, area0, contrast0 = got
        measured = _measured(uv, flags)
        with np.errstate(invalid="ignore"):
            moved = measured & (uv != uv0).any(axis=-1)
        rows = np.flatnonzero(((measured != measured0) | moved).any(axis=1))
        rows = rows[rows < len(self.dets[view])]
        area, contrast = area0.copy(), contrast0.copy()
        area[~measured], contrast[~measured] = np.nan, np.nan
        if rows.size:
            area[rows], contrast[rows] = marker_looks(uv[rows], flags[rows],
                                                      _Rows(self.dets[view], rows))
        return area, contrast
