"""Is a position plausible? A person's correction, and the tracker's own positions in one view.

A correction placed far from where the marker was tracked (or, with no track near, far
from every other marker of the frame) is more likely a slip of the mouse or the wrong
marker than a real position: the window warns and asks to confirm
(:func:`correction_doubt`). The check never refuses anything itself.

The tracker's positions in one view are doubtful, with no calibration needed
(:func:`doubtful_in_one_view`), when the track steps away from its path and back
(:func:`excursions`), when a flickering marker is sighted briefly between gaps
(:func:`brief_sightings`) or now and then among fills and gaps (:func:`sparse_sightings`) or matched ambiguously on its return from a gap
(:func:`uncertain_returns`), and when a fill bends away from the line between its ends
(:func:`bent_fills`), spans a motion that turns more than that (:func:`turning_fills`) or was
interpolated from a doubtful position
(:func:`fills_from_doubtful`). The stereo check (:mod:`analysis.capture.stereo_check`)
runs them too, with the checks that need both views.
"""

from __future__ import annotations

import warnings

import numpy as np

#: A correction that moves a marker this far (pixels) beyond what the marker's own
#: motion explains is doubted. At the workbench's video sizes (640x480 of the face, lip
#: dots 40-80 px apart) the tracker's misses are a few pixels to a dot's width away;
#: 40 px is about half the distance between neighbouring lip dots.
DOUBT_PX = 40.0

#: Frames on each side of the corrected one whose tracked positions predict it.
WINDOW = 12


def correction_doubt(uv: np.ndarray, markers: tuple[str, ...] | list[str], frame: int,
                     marker: str, position: tuple[float, float], *,
                     threshold_px: float = DOUBT_PX, window: int = WINDOW) -> str | None:
    """Why a correction of `marker` to `position` in `frame` looks implausible, or None.

    The position is compared with the marker's predicted position: its tracked position
    in `frame` if there is one, else the straight line between its nearest tracked
    positions before and after (within `window` frames), else the nearest one. It is
    doubted when it is more than `threshold_px` plus three times the marker's typical
    motion per frame (the median step over the window) times the frames to the nearest
    tracked position away from it. With no tracked position near, it is doubted when it
    is farther from every other marker of the frame than `threshold_px` plus twice the
    largest distance from one of them to its nearest neighbour.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
        Tracks of one view (NaN where missing), with corrections applied.
    markers : sequence of str
        Column names of `uv`.
    frame : int
        Session frame of the correction.
    marker : str
    position : (u, v)
        Where the person placed it (pixels); NaN (marked absent) is never doubted.
    threshold_px, window
        See :data:`DOUBT_PX`, :data:`WINDOW`.

    Returns
    -------
    str or None
        A sentence to show (distance, reference, threshold), or None when plausible.
    """
    p = np.asarray(position, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if not np.isfinite(p).all() or marker not in markers or uv.ndim != 3:
        return None
    j = list(markers).index(marker)
    n = uv.shape[0]
    lo, hi = max(0, frame - window), min(n, frame + window + 1)
    track = uv[lo:hi, j]
    frames = np.arange(lo, hi)
    known = np.isfinite(track).all(axis=1)
    if 0 <= frame < n and np.isfinite(uv[frame, j]).all():
        ref, gap, how = uv[frame, j], 1, f"where it was tracked in frame {frame}"
    else:
        known_frames = frames[known]
        before = known_frames[known_frames < frame]
        after = known_frames[known_frames > frame]
        if len(before) and len(after):
            a, b = before[-1], after[0]
            w = (frame - a) / (b - a)
            ref = (1 - w) * uv[a, j] + w * uv[b, j]
            gap, how = min(frame - a, b - frame), f"the line between frames {a} and {b}"
        elif len(before) or len(after):
            k = before[-1] if len(before) else after[0]
            ref, gap, how = uv[k, j], abs(frame - k), f"where it was in frame {k}"
        else:
            return _far_from_the_others(uv, markers, frame, j, p, threshold_px)
    steps = np.linalg.norm(np.diff(track, axis=0), axis=1)
    steps = steps[np.isfinite(steps)]
    step = float(np.median(steps)) if len(steps) else 0.0
    allowed = threshold_px + 3.0 * step * gap
    distance = float(np.linalg.norm(p - ref))
    if distance <= allowed:
        return None
    return (f"{marker} placed {distance:.0f} px from {how} (more than the {allowed:.0f} px "
            "its motion explains): is it the right marker and the right place?")


def _far_from_the_others(uv, markers, frame, j, p, threshold_px) -> str | None:
    if not 0 <= frame < uv.shape[0]:
        return None
    others = np.delete(uv[frame], j, axis=0)
    others = others[np.isfinite(others).all(axis=1)]
    if len(others) < 2:
        return None
    d = np.linalg.norm(others[:, None] - others[None], axis=2)
    np.fill_diagonal(d, np.inf)
    spread = float(d.min(axis=1).max())
    allowed = threshold_px + 2.0 * spread
    nearest = float(np.linalg.norm(others - p, axis=1).min())
    if nearest <= allowed:
        return None
    return (f"{markers[j]} placed {nearest:.0f} px from the nearest other marker of frame "
            f"{frame} (more than {allowed:.0f} px): is it the right marker and the right place?")


# --- Plausibility of tracked positions in one view (no calibration needed) ---------------

#: A sighting of at most this many frames ...
BRIEF_FRAMES = 2
#: ... between gaps of at least this many frames on both sides cannot be followed.
BRIEF_GAP = 3
#: A fill whose cubic spline departs from the straight line between its ends by more
#: than this (pixels) is a guess across a fast movement.
FILL_BEND_PX = 2.0
#: A fill of one view placed on the other view's ray is a guess of the depth along that ray
#: where the other view measured the marker farther than this (pixels) from the straight
#: line between the gap's ends: the ray fixes the rest, not how far the marker went along it.
OTHER_VIEW_BEND_PX = 3.0


def _runs(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """Labels of the runs of consecutive True frames of each column of `mask`
    ``(n_frames, n_markers)``."""
    from scipy.ndimage import label

    return label(mask, structure=np.array([[0, 1, 0], [0, 1, 0], [0, 1, 0]]))


def brief_sightings(observed: np.ndarray, *, max_frames: int = BRIEF_FRAMES,
                    min_gap: int = BRIEF_GAP) -> np.ndarray:
    """Observations in runs of at most `max_frames` frames with at least `min_gap` frames
    not observed on both sides: a marker that flickers in and out of view, found again each
    time with a grown gate and followed by nothing that could confirm it (on the simulated
    tuning scenes more than half of such sightings are another dot).

    Parameters
    ----------
    observed : (n_frames, n_markers) bool ndarray
        Measured positions (not missing, not filled).
    max_frames, min_gap : int

    Returns
    -------
    (n_frames, n_markers) bool ndarray

    Examples
    --------
    >>> seen = np.array([1, 1, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1], bool)[:, None]
    >>> np.flatnonzero(brief_sightings(seen)[:, 0]).tolist()
    [6]
    """
    observed = np.asarray(observed, bool)
    n = observed.shape[0]
    runs, count = _runs(observed)
    if count == 0:
        return np.zeros_like(observed)
    idx = np.arange(count + 1)
    frames = np.broadcast_to(np.arange(n)[:, None], observed.shape)
    first = np.full(count + 1, n)
    last = np.full(count + 1, -1)
    np.minimum.at(first, runs.ravel(), frames.ravel())
    np.maximum.at(last, runs.ravel(), frames.ravel())
    col = np.zeros(count + 1, int)
    col[runs.ravel()] = np.broadcast_to(np.arange(observed.shape[1]), observed.shape).ravel()
    # frames since the previous sighting and until the next, per column
    before = _gap_before(observed)
    after = _gap_before(observed[::-1])[::-1]
    ok = idx > 0
    ok &= (last - first + 1) <= max_frames
    fr_first, fr_last = first.clip(0, n - 1), last.clip(0, n - 1)
    ok &= (first >= min_gap) & (before[fr_first, col] >= min_gap)
    ok &= (last <= n - 1 - min_gap) & (after[fr_last, col] >= min_gap)
    ok[0] = False
    return ok[runs]


def _gap_before(observed: np.ndarray) -> np.ndarray:
    """``(n_frames, n_markers)`` frames not observed just before each frame (up to the start)."""
    frames = np.arange(observed.shape[0])[:, None]
    seen_at = np.maximum.accumulate(np.where(observed, frames, -1), axis=0)
    prev = np.vstack([np.full((1, observed.shape[1]), -1), seen_at[:-1]])
    return frames - prev - 1


#: An observation with at most SPARSE_MOST observations (itself included) among the
#: SPARSE_WINDOW frames centred on it is a sparse sighting (on the simulated tuning scenes,
#: 2 caught every wrong one there was at 20 more false flags in 190,000 positions; 3 at 46).
SPARSE_WINDOW = 9
SPARSE_MOST = 2


def sparse_sightings(observed: np.ndarray, *, window: int = SPARSE_WINDOW,
                     most: int = SPARSE_MOST) -> np.ndarray:
    """Observations with at most `most` observations (themselves included) among the
    `window` frames centred on them: a marker found now and then among fills and gaps
    (a hidden dot whose place a glint or the lip's edge takes from time to time), which
    :func:`brief_sightings` misses when the sightings are a frame or two apart.

    Parameters
    ----------
    observed : (n_frames, n_markers) bool ndarray
    window, most : int

    Returns
    -------
    (n_frames, n_markers) bool ndarray

    Examples
    --------
    >>> seen = np.array([1, 1, 1, 1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0], bool)[:, None]
    >>> np.flatnonzero(sparse_sightings(seen)[:, 0]).tolist()
    [8, 10]
    """
    observed = np.asarray(observed, bool)
    n = observed.shape[0]
    half = window // 2
    c = np.zeros((n + 1,) + observed.shape[1:], np.int64)
    np.cumsum(observed, axis=0, out=c[1:])
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    return observed & ((c[hi] - c[lo]) <= most)


def frames_to_nearest(observed: np.ndarray) -> np.ndarray:
    """``(n_frames, n_markers)`` frames from each frame to the nearest `observed` one of its
    column (0 on an observed frame; more than ``n_frames`` where the column has none).

    Examples
    --------
    >>> seen = np.array([0, 1, 0, 0, 0, 1, 0, 0], bool)[:, None]
    >>> frames_to_nearest(seen)[:, 0].tolist()
    [1, 0, 1, 2, 1, 0, 1, 2]
    """
    observed = np.asarray(observed, bool)
    n = observed.shape[0]
    frames = np.arange(n)[:, None]
    before = frames - np.maximum.accumulate(np.where(observed, frames, -2 * n - 1), axis=0)
    after = np.minimum.accumulate(np.where(observed, frames, 3 * n + 1)[::-1], axis=0)[::-1] \
        - frames
    return np.minimum(before, after)


def returns_from_gaps(observed: np.ndarray, *, min_gap: int = BRIEF_GAP,
                      earlier: np.ndarray | None = None) -> np.ndarray:
    """``(n_frames, n_markers)``: the observations right after at least `min_gap` frames not
    observed (not at the start of the recording): where a track came back from a gap.

    `earlier` ``(n_markers,)``: when row 0 is not the recording's first frame, each
    marker's frames not observed just before row 0 (-1: none observed before it, the
    gap reaches the start), so that a gap begun before row 0 is counted whole.

    Examples
    --------
    >>> seen = np.array([0, 1, 1, 0, 0, 0, 1, 1, 0, 1], bool)[:, None]
    >>> np.flatnonzero(returns_from_gaps(seen)[:, 0]).tolist()
    [6]
    >>> np.flatnonzero(returns_from_gaps(seen, earlier=np.array([2]))[:, 0]).tolist()
    [1, 6]
    """
    observed = np.asarray(observed, bool)
    before = _gap_before(observed)
    frames = np.arange(observed.shape[0])[:, None]
    inside = before < frames
    if earlier is not None:
        # a gap from row 0 on: it began `earlier` frames before row 0, or at the start
        lead = np.asarray(earlier)[None, :]
        from_row0 = ~inside & (lead >= 0)
        before = np.where(from_row0, before + lead, before)
        inside |= from_row0
    return observed & (before >= min_gap) & inside


def uncertain_returns(observed: np.ndarray, uncertain: np.ndarray) -> np.ndarray:
    """Ambiguous matches (flag ``uncertain``: another dot almost as near) of a marker coming
    back from a gap: with no path to choose between the dots, more than half of them took
    the wrong one on the simulated tuning scenes. Both ``(n_frames, n_markers)`` bool."""
    observed = np.asarray(observed, bool)
    return observed & np.asarray(uncertain, bool) & (_gap_before(observed) >= 1)


def fills_from_doubtful(filled: np.ndarray, doubtful: np.ndarray) -> np.ndarray:
    """Filled runs whose observation just before or just after is doubtful: the fill was
    interpolated from it. Both ``(n_frames, n_markers)`` bool; returns the same shape."""
    filled = np.asarray(filled, bool)
    doubtful = np.asarray(doubtful, bool)
    runs, count = _runs(filled)
    if count == 0:
        return np.zeros_like(filled)
    near = np.zeros_like(doubtful)
    near[1:] |= doubtful[:-1]
    near[:-1] |= doubtful[1:]
    keep = np.zeros(count + 1, bool)
    keep[np.unique(runs[filled & near])] = True
    keep[0] = False
    return keep[runs]


def doubtful_fill_runs(filled: np.ndarray, doubtful: np.ndarray) -> np.ndarray:
    """Filled runs any of whose positions is doubtful, whole: a run is one guess (one spline
    across the gap), and where a check shows it wrong in one frame, nothing holds it right
    in the frames beside (on the tuning scenes, a fill off the face model in its middle
    frame was as wrong in the frames around, just under the model's limit). Both
    ``(n_frames, n_markers)`` bool; returns the same shape.

    Examples
    --------
    >>> filled = np.array([0, 1, 1, 1, 0, 1, 1, 0], bool)[:, None]
    >>> doubtful = np.array([0, 0, 1, 0, 0, 0, 0, 0], bool)[:, None]
    >>> np.flatnonzero(doubtful_fill_runs(filled, doubtful)[:, 0]).tolist()
    [1, 2, 3]
    """
    filled = np.asarray(filled, bool)
    runs, count = _runs(filled)
    if count == 0:
        return np.zeros_like(filled)
    keep = np.zeros(count + 1, bool)
    keep[np.unique(runs[filled & np.asarray(doubtful, bool)])] = True
    keep[0] = False
    return keep[runs]


def _run_ends(runs: np.ndarray, count: int, filled: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The filled positions' frames, columns and run labels, and each run's first and last
    frame (indexed by label; label 0 is no run)."""
    frames, cols = np.nonzero(filled)
    lab = runs[frames, cols]
    first = np.full(count + 1, filled.shape[0])
    last = np.full(count + 1, -1)
    np.minimum.at(first, lab, frames)
    np.maximum.at(last, lab, frames)
    return frames, cols, lab, first, last


def bent_fills(uv: np.ndarray, filled: np.ndarray, *, bend_px: float = FILL_BEND_PX
               ) -> np.ndarray:
    """Filled runs whose positions depart from the straight line between the observations
    at their ends by more than `bend_px`: the spline guessed across a fast, curving
    movement, and nothing says the marker went that way.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
    filled : (n_frames, n_markers) bool ndarray

    Returns
    -------
    (n_frames, n_markers) bool ndarray
    """
    uv = np.asarray(uv, float)
    filled = np.asarray(filled, bool)
    n = filled.shape[0]
    runs, count = _runs(filled)
    out = np.zeros_like(filled)
    if count == 0:
        return out
    frames, cols, lab, first, last = _run_ends(runs, count, filled)
    a, b = first[lab] - 1, last[lab] + 1
    inside = (a >= 0) & (b < n)
    a, b = a.clip(0, n - 1), b.clip(0, n - 1)
    w = ((frames - a) / np.maximum(b - a, 1))[:, None]
    line = (1 - w) * uv[a, cols] + w * uv[b, cols]
    dev = np.linalg.norm(uv[frames, cols] - line, axis=-1)
    far = inside & (dev > bend_px)
    keep = np.zeros(count + 1, bool)
    keep[np.unique(lab[far])] = True
    keep[0] = False
    return keep[runs]


#: Frames before a gap (and after it) within which the observation lies that gives the
#: velocity the marker entered (left) it with (:func:`turning_fills`): across another short
#: gap, not farther than a few frames.
TURN_REACH = 8


def turning_fills(uv: np.ndarray, observed: np.ndarray, filled: np.ndarray, *,
                  bend_px: float = FILL_BEND_PX, reach: int = TURN_REACH) -> np.ndarray:
    """Filled runs across which the marker's motion turns more than a fill may bend: the
    velocity it entered or left the gap with (from the gap's end to the observation before
    it on that side, at most `reach` frames away) departs from the mean velocity across the
    gap (the line between the gap's ends), and a path of constant acceleration from that
    velocity to that mean departs from the line by ``frames / 4`` times the difference (at
    the gap's middle). Where that is over `bend_px`, the path across the gap bent that far,
    and a spline that bends less guessed it (on the tuning scenes: a lower lip stopping
    before the gap and back after it, 15 px up and down inside a 3-frame gap, its spline
    bending 2 px). Runs without such observations on both sides are not judged.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
    observed : (n_frames, n_markers) bool ndarray
        Measured positions.
    filled : (n_frames, n_markers) bool ndarray
    bend_px : float
    reach : int

    Returns
    -------
    (n_frames, n_markers) bool ndarray

    Examples
    --------
    >>> x = np.array([0., 3, 6, 0, 0, 0, 18, 21, 24])       # steady at 3 px a frame
    >>> uv = np.stack([x, 0 * x], axis=-1)[:, None]
    >>> filled = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], bool)[:, None]
    >>> turning_fills(uv, ~filled, filled)[:, 0].any()
    np.False_
    >>> uv[6:, 0, 0] = [6, 9, 12]                # back where it entered the gap: it turned
    >>> np.flatnonzero(turning_fills(uv, ~filled, filled)[:, 0]).tolist()
    [3, 4, 5]
    """
    uv = np.asarray(uv, float)
    observed = np.asarray(observed, bool) & np.isfinite(uv[..., 0])
    filled = np.asarray(filled, bool)
    n = filled.shape[0]
    runs, count = _runs(filled)
    out = np.zeros_like(filled)
    if count == 0:
        return out
    frames, cols, lab, first, last = _run_ends(runs, count, filled)
    col = np.zeros(count + 1, int)
    col[lab] = cols
    k = np.arange(1, count + 1)
    a, b, c = first[k] - 1, last[k] + 1, col[k]
    ok = (a >= 1) & (b <= n - 2)
    a, b, c, k = a[ok], b[ok], c[ok], k[ok]
    # the observation before the gap's first end and after its last, per column
    at = np.arange(n)[:, None]
    before = np.maximum.accumulate(np.where(observed, at, -n - reach - 1), axis=0)
    after = np.minimum.accumulate(np.where(observed, at, 2 * n + reach + 1)[::-1], axis=0)[::-1]
    p, q = before[a - 1, c], after[b + 1, c]
    ok = observed[a, c] & observed[b, c] & (a - p <= reach) & (q - b <= reach)
    a, b, c, k, p, q = a[ok], b[ok], c[ok], k[ok], p[ok], q[ok]
    frames_across = (b - a)[:, None]
    mean = (uv[b, c] - uv[a, c]) / frames_across
    v_in = (uv[a, c] - uv[p, c]) / (a - p)[:, None]
    v_out = (uv[q, c] - uv[b, c]) / (q - b)[:, None]
    turn = np.maximum(np.linalg.norm(v_in - mean, axis=-1), np.linalg.norm(v_out - mean, axis=-1))
    keep = np.zeros(count + 1, bool)
    keep[k[frames_across[:, 0] * turn / 4.0 > bend_px]] = True
    return keep[runs]



#: A step of a track larger than this many times the marker's median step around it ...
STEP_FACTOR = 5.0
#: ... and than this (pixels), out and back within EXCURSION_FRAMES frames, is an excursion.
STEP_PX = 4.0
EXCURSION_FRAMES = 8
#: Fewest moves in the window for the median step to be the window's (else the track's).
EXCURSION_MIN_MOVES = 5
#: Frames of a gap an excursion's hidden step away may lie in.
EXCURSION_GAP = 2
#: A step into the last this many frames of a run, the marker then not measured for
#: DEPART_LOST frames, is an excursion too (its return unseen).
DEPART_FRAMES = 2
DEPART_LOST = 3


#: The lower lip's and the chin's distance in a view's image is off its median when it is
#: shorter by more than this share, or longer by more than ``1 / (1 - JAW_STRETCH)`` times.
#: Both ride the jaw: on the tuning scenes the true distance keeps within 0.9-1.15 times
#: its median in every view, head turns and speech included.
JAW_STRETCH = 0.25


def jaw_span_outliers(lower_lip: np.ndarray, chin: np.ndarray, *,
                      trusted: np.ndarray | None = None, stretch: float = JAW_STRETCH
                      ) -> np.ndarray:
    """Frames where the lower lip (P3) and the chin (P4) of one view stand farther apart or
    nearer than the jaw that carries both lets them: their image distance is off its median
    (what soft tissue and head turns give is well within).

    Parameters
    ----------
    lower_lip, chin : (n_frames, 2) ndarray
        One view's positions (NaN: not measured).
    trusted : (n_frames,) bool ndarray, optional
        Frames whose two positions are confirmed (by the other view): the median is taken
        over those that give both when there are at least 10, else over every frame that
        gives both (a track that held a wrong dot most of the time would set it wrong).
    stretch : float
        A distance below ``1 - stretch`` or above ``1 / (1 - stretch)`` times the median
        is off.

    Returns
    -------
    (n_frames,) bool ndarray
        False wherever either position is missing, or fewer than 10 frames give both.
    """
    span = np.linalg.norm(np.asarray(chin, float) - np.asarray(lower_lip, float), axis=1)
    both = np.isfinite(span)
    if both.sum() < 10:
        return np.zeros(span.shape, bool)
    sure = both if trusted is None else both & trusted
    ratio = span / np.median(span[sure if sure.sum() >= 10 else both])
    with np.errstate(invalid="ignore"):
        return both & ((ratio < 1.0 - stretch) | (ratio > 1.0 / (1.0 - stretch)))


def running_nanmedian(x: np.ndarray, window: int, *, block: int = 4096) -> np.ndarray:
    """Median over axis 0 of `x` in a centred window of `window` frames (odd), NaN ignored
    (NaN where the window holds none), computed `block` frames at a time so that memory
    stays that of `x` however long the recording."""
    x = np.asarray(x, float)
    half = window // 2
    pad = np.full((half,) + x.shape[1:], np.nan)
    padded = np.concatenate([pad, x, pad])
    out = np.empty_like(x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for a in range(0, x.shape[0], block):
            b = min(a + block, x.shape[0])
            view = np.lib.stride_tricks.sliding_window_view(padded[a:b + 2 * half], window,
                                                            axis=0)
            out[a:b] = np.nanmedian(view, axis=-1)
    return out


def excursions(uv: np.ndarray, observed: np.ndarray, *, max_frames: int = EXCURSION_FRAMES,
               factor: float = STEP_FACTOR, floor_px: float = STEP_PX,
               window: int = 9, min_moves: int = EXCURSION_MIN_MOVES,
               max_gap: int = EXCURSION_GAP, depart_frames: int = DEPART_FRAMES,
               lost_frames: int = DEPART_LOST) -> np.ndarray:
    """Runs of a track that step away from its path and step back: a wrong dot taken for a
    few frames (a glint, the teeth), which for a marker one camera alone sees the other view
    cannot reveal.

    A step is a move between consecutive measured frames larger than ``max(floor_px,
    factor * the marker's median move over the `window` frames around)``: a jump while the
    marker was moving slowly. Where fewer than `min_moves` moves are measured in that window
    (a marker seen in a short run between gaps), the median is its median move over the
    whole track: of a few moves, the excursion's own steps would be half. An excursion is
    the run between a step and a later one (at most `max_frames` frames on) after which the
    marker is back where the path before the first step leads (within the size of the first
    step's half); or a run of at most
    `max_frames` frames just after a gap of at most `max_gap` frames that ends in a step
    back to where the path before the gap leads (within half that step: the step away
    hidden in the gap, a wrong dot taken as the marker was found again); or the frames from
    a step to the end of its run, within `depart_frames` of it, when the marker is then not
    measured for `lost_frames` frames (a wrong dot taken as its own left the view); or a run
    of at most `depart_frames` frames between gaps of at most `max_gap` frames off the
    straight path between the measured frames around it by more than a step (both steps
    hidden in the gaps), or, followed by a loss of `lost_frames` frames, off the path from
    before its gap.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
    observed : (n_frames, n_markers) bool ndarray
        Measured positions (no step is judged across a gap, but a return may follow one).
    max_frames, factor, floor_px, window, min_moves, max_gap, depart_frames, lost_frames
        See above.

    Returns
    -------
    (n_frames, n_markers) bool ndarray
    """
    uv = np.asarray(uv, float)
    observed = np.asarray(observed, bool) & np.isfinite(uv[..., 0])
    n = observed.shape[0]
    move = np.full(observed.shape, np.nan)                      # move into frame f
    both = observed[1:] & observed[:-1]
    move[1:] = np.where(both, np.linalg.norm(np.diff(uv, axis=0), axis=-1), np.nan)
    typical = running_nanmedian(move, window)
    measured = np.isfinite(move).astype(np.int64)
    cum = np.concatenate([np.zeros((1,) + move.shape[1:], np.int64), np.cumsum(measured, 0)])
    half = window // 2
    lo, hi = np.clip(np.arange(n) - half, 0, n), np.clip(np.arange(n) + half + 1, 0, n)
    few = (cum[hi] - cum[lo]) < min_moves
    if few.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            overall = np.nanmedian(move, axis=0)
        typical = np.where(few, overall[None], typical)
    with np.errstate(invalid="ignore"):
        step = move > np.maximum(floor_px, factor * np.nan_to_num(typical))
    out = np.zeros(observed.shape, bool)
    returned = np.zeros(observed.shape, bool)              # steps back onto the path
    for f, j in zip(*np.nonzero(step)):
        before = uv[f - 1, j]
        vel = uv[f - 1, j] - uv[f - 2, j] if f >= 2 and observed[f - 2, j] else np.zeros(2)
        size = move[f, j]
        for g in range(f + 1, min(n, f + max_frames + 1)):
            if not observed[g, j]:
                continue                            # a gap: the return may follow it
            back = np.linalg.norm(uv[g, j] - (before + vel * (g - f + 1))) < 0.5 * size
            if back and (step[g, j] or not observed[g - 1, j]):
                out[f:g, j] = observed[f:g, j]
                returned[g, j] = True
                break
    runs, count = _runs(observed)
    _, _, _, first, last = _run_ends(runs, count, observed)
    # ... and a run just after a short gap that steps back onto the path from before the
    # gap: its step away hidden in the gap
    for g, j in zip(*np.nonzero(step & ~out)):
        a = first[runs[g - 1, j]]
        lo = max(0, a - 1 - max_gap)
        before = np.flatnonzero(observed[lo:a, j])
        if g - a > max_frames or not before.size:
            continue
        b = lo + before[-1]                     # the last measured frame before the run
        vel = uv[b, j] - uv[b - 1, j] if b >= 1 and observed[b - 1, j] else np.zeros(2)
        if np.linalg.norm(uv[g, j] - (uv[b, j] + vel * (g - b))) < 0.5 * move[g, j]:
            out[a:g, j] = observed[a:g, j]
            returned[g, j] = True
    # ... and a step into the last frames of a run the marker is then lost after: a wrong
    # dot taken as its own left the view (no return can show it)
    for f, j in zip(*np.nonzero(step & ~out & ~returned)):
        e = last[runs[f, j]]
        if e - f < depart_frames and e + 1 < n and \
                not observed[e + 1:e + 1 + lost_frames, j].any():
            out[f:e + 1, j] = True
    out |= _islands_off_the_path(uv, observed, runs, first, last, typical, factor=factor,
                                 floor_px=floor_px, max_gap=max_gap,
                                 max_frames=depart_frames, lost_frames=lost_frames)
    return out


def _islands_off_the_path(uv, observed, runs, first, last, typical, *, factor: float,
                          floor_px: float, max_gap: int, max_frames: int,
                          lost_frames: int) -> np.ndarray:
    """Runs of at most `max_frames` measured frames between gaps of at most `max_gap`
    frames that lie off the straight path between the measured frames around them by more
    than a step (``max(floor_px, factor * typical)``): a wrong dot seen while the marker's
    own was not, whose steps away and back the gaps hide (scene 807's left P2b on a dot 7.4
    px off in one frame between gaps of 1 and 2 frames, its own undetected there); or,
    before a loss of at least `lost_frames` frames, off the path from before the gap at its
    velocity there (the same P2b 10.8 px off after a gap of 2 frames, then lost)."""
    n = observed.shape[0]
    out = np.zeros(observed.shape, bool)
    labels = np.flatnonzero((last - first >= 0) & (last - first < max_frames))
    labels = labels[labels > 0]
    if not labels.size:
        return out
    cols = np.zeros(first.size, np.int64)
    f_all, c_all = np.nonzero(observed)
    cols[runs[f_all, c_all]] = c_all
    for lab in labels:
        a, e, j = int(first[lab]), int(last[lab]), int(cols[lab])
        before = np.flatnonzero(observed[max(0, a - 1 - max_gap):a, j])
        after = np.flatnonzero(observed[e + 1:min(n, e + 2 + max_gap), j])
        lost = e + 1 + lost_frames <= n and not observed[e + 1:e + 1 + lost_frames, j].any()
        if not before.size or not (after.size or lost) or observed[a - 1, j] or \
                e + 1 < n and observed[e + 1, j]:
            continue
        b = max(0, a - 1 - max_gap) + int(before[-1])
        g = np.arange(a, e + 1)
        if after.size:
            c = e + 1 + int(after[0])
            path = uv[b, j] + (uv[c, j] - uv[b, j]) * ((g - b) / (c - b))[:, None]
        else:
            vel = uv[b, j] - uv[b - 1, j] if b >= 1 and observed[b - 1, j] else np.zeros(2)
            path = uv[b, j] + vel * (g - b)[:, None]
        off = np.linalg.norm(uv[g, j] - path, axis=-1)
        limit = np.maximum(floor_px, factor * np.nan_to_num(typical[g, j]))
        if (off > limit).any():
            out[g, j] = True
    return out


def doubtful_in_one_view(uv: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """The checks of one view's tracks that need no calibration: excursions, brief
    sightings, ambiguous returns from a gap, bent fills, fills across a turning motion and
    fills interpolated from a doubtful position.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
    flags : (n_frames, n_markers) uint8 ndarray
        Bits of :data:`~analysis.markers.TRACK_FLAGS`; ``manual`` positions are never
        doubtful.

    Returns
    -------
    (n_frames, n_markers) bool ndarray
        Positions to flag ``doubtful``.
    """
    from analysis.markers import FILLED, MANUAL, MISSING, UNCERTAIN

    flags = np.asarray(flags)
    have = np.isfinite(np.asarray(uv)[..., 0])
    observed = have & ((flags & (MISSING | FILLED)) == 0)
    filled = have & ((flags & FILLED) != 0)
    bad = excursions(uv, observed) | brief_sightings(observed) | bent_fills(uv, filled)
    bad |= turning_fills(uv, observed, filled)
    bad |= sparse_sightings(observed)
    bad |= uncertain_returns(observed, (flags & UNCERTAIN) != 0)
    bad |= fills_from_doubtful(filled, bad & observed)
    return bad & have & ((flags & MANUAL) == 0)
