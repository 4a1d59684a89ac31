"""The stereo pass after 2D tracking: both views must agree, and the face must stay a face.

Once the cameras are calibrated, the 2D tracks of two views are checked against each other
and against what a face can do (:func:`check_stereo`):

- a view that names face markers otherwise than the other for a run of frames (its column
  of one marker triangulating with the other view's column of another, never with its
  own) is renamed there, the view to rename decided by the face's layout in the head
  frame (:mod:`analysis.capture.stereo_identities`);
- every marker seen in both views is triangulated; a reprojection residual above
  ``max_residual_px`` means the two views did not see the same point (a swap, a distractor
  taken for the dot, a drift): the view whose position departs most from its own running
  median is blamed (both when neither stands out);
- in the head frame (the head pose fitted from R1..R15), a face marker that jumps from its
  running median by more than ``jump_mm``, moves faster than ``max_speed_mm_s``, leaves its
  region (farther than ``region_mm`` from its median position over the session), or a lower
  lip P3 above the upper lip P1 (in the head frame, or in one view's image, where the
  views disagree), is doubtful;
- where the two views disagree and one view's position agrees with another marker's in
  the other view (near where that marker is), that view took the other marker's dot (a
  swap): it is blamed, not the other;
- what the residual cannot see (a wrong dot on the epipolar line agrees with the other
  view): a helmet point farther than ``rigid_px`` from where the head pose puts it, a face
  marker on a helmet point's dot, a face marker off its position predicted from the other
  face markers (:mod:`analysis.capture.face_relations`, learnt from the session's own
  consistent frames) in one view, a track that steps away from its path and back, a brief
  sighting of a flickering marker, an ambiguous match on a marker's return from a gap, a
  fill bent away from the line between its ends (or over a gap where the other view saw
  the marker move far from that line) or interpolated from a doubtful position
  (:mod:`analysis.capture.plausible`);
- a doubtful or missing position in one view is looked for again (with the frame's
  detections): the marker's 3D position predicted from its neighbouring good frames (for
  a helmet point where none reaches, its place on the head pose, in a view whose track
  holds it in ``confirm_run`` frames at least) is
  moved onto the other view's ray and projected into this view; a detection within
  ``refind_px`` of that projection (``reclaim_px`` for a dot another marker holds
  doubtfully) whose triangulation with the other view has a residual under
  ``max_residual_px`` is taken (a re-link or a re-find), the position then measured (not a
  dot that pairs clearly better, :data:`CLEARLY_PX`, with a marker of the other kind,
  helmet or face, that the other view holds, near where that marker is expected: the
  helmet point behind a face marker, a turned-away mouth corner beside a helmet point);
  a marker doubtful in that view which holds the dot gives it back (it took another
  marker's dot: a swap) and is missing there;
- a position one view filled over a gap (a 2D spline) where the other view measured the
  marker is moved to the other view's ray, where the marker's 3D prediction puts it: the
  spline guesses both image directions, this only the depth along the other ray (it stays
  ``filled``);
- what stays doubtful is flagged ``doubtful`` (:data:`analysis.markers.TRACK_FLAGS`), never
  dropped: a person sees it in the gaps list and the trajectory plots.

Before calibration only the checks of one view's tracks run
(:func:`analysis.capture.plausible.doubtful_in_one_view`): the 2D tracker holds alone.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import label, median_filter

from analysis.capture.appearance import AREA_RATIO, ViewLooks, dot_areas, marker_looks
from analysis.capture.cameras import CameraGroup
from analysis.capture.headframe import fit_head_poses, kabsch, to_head_frame, to_world_frame
from analysis.capture.helmet_frame import helmet_in_head_frame
from analysis.capture.plausible import (FILL_BEND_PX, OTHER_VIEW_BEND_PX, bent_fills,
                                        brief_sightings, doubtful_fill_runs, excursions,
                                        fills_from_doubtful, jaw_span_outliers,
                                        returns_from_gaps, running_nanmedian,
                                        sparse_sightings, turning_fills, uncertain_returns)
from analysis.capture.stereo_identities import (RIGID_FACTOR, helmet_face_owners,
                                                reidentify_face, rename_columns)
from analysis.capture.triangulation import triangulate_with_residuals
from analysis.markers import (DOUBTFUL, FACE_MARKERS, FILLED, MANUAL, MISSING,
                              REFERENCE_POINTS, UNCERTAIN)
from analysis.settings import setting, validate

NOMINAL_FPS = 50.0
"""The frame rate the window and the jump threshold are given for."""
SWAP_RUN = 3
"""Frames in a row a view's column holds another marker's dot (the other view agreeing)
for the blame for that marker to go to this view."""

CLEARLY_PX = 0.5
"""A dot another marker's pairing explains better than this one's by this much residual
(px) is the other's: a helmet point right behind a face marker pairs with the marker's dot
as well as the marker does, to a few hundredths of a pixel (scene 478's left P2 and R13,
issue821's right P1 and R10: 0.001-0.04 px apart), while the dots that were the other's
were so by 0.6 px or more (issue814's right R10 on P2's dot, 745's right P2 on R10's)."""

HELMET_LIKE_SHARE = 0.5
"""A face marker's dot at least this share of the median area of the frame's helmet dots,
and :data:`~analysis.capture.appearance.AREA_RATIO` times its own in the frames around,
looks like a helmet dot (:func:`_helmet_like_dots`)."""

HELMET_LIKE_S = 3.0
"""... its own dots' area taken over this many seconds before and after."""

HELMET_AREA_SHARE = 0.25
"""A helmet point's dot is at least this share of the median area of the dots a view's
helmet points are on (the simulated helmet dots: about the same size in a view; a mouth
corner seen edge-on, 7-10 px against issue814's 51-66 px)."""

__all__ = ["StereoCheckSettings", "StereoCheck", "check_stereo", "reproject_residuals"]


@dataclass(frozen=True)
class StereoCheckSettings:
    """Thresholds of :func:`check_stereo`.

    Attributes
    ----------
    max_residual_px : float
        Largest reprojection residual (RMS over the two views) of a consistent match.
    jump_mm : float
        Largest distance of a face marker from its running median over `window` frames
        (head frame), at 50 frames/s (scaled with the frame interval below).
    max_speed_mm_s : float
        Largest speed of a face marker in the head frame (lips peak near 300 mm/s).
    region_mm : float
        Largest distance of a face marker from its median head-frame position.
    window : int
        Frames of the running medians (odd).
    refind_px : float
        Largest distance of a detection from the projected 3D prediction to be taken.
    swap_mm : float
        Where a marker's two views disagree, a view whose position agrees with another
        marker's position in the other view (within `max_residual_px`, the point within
        `swap_mm` of that marker's position interpolated from its consistent frames, else
        its median) holds that marker's dot: it is blamed (not the other view).
    reclaim_px : float
        The same for a dot another marker holds doubtfully in that view (it took this
        marker's dot: a swap, which the other view's ray shows): at 25-30 frames/s a lip
        moves farther between the good frames the prediction interpolates.
    max_predict_gap : int
        A 3D prediction interpolates good frames at most this many frames apart.
    rigid_px : float
        Largest distance (each view) of a helmet point from the projection of where the
        frame's head pose puts it (the helmet is rigid).
    helmet_dot_px : float
        A face marker closer than this to where the head pose projects a helmet point took
        the helmet's dot (within `rigid_px` where the views disagree or one view alone
        sees it).
    face_factor, face_floor_mm : float
        A face marker is doubtful in a view where it lies farther from the projection of
        its position predicted from the other face markers
        (:mod:`analysis.capture.face_relations`, learnt from the session's consistent
        frames) than ``max(face_floor_mm, face_factor * the model's typical error)``,
        converted to pixels at the marker's depth.
    mirror_mm : float
        A mouth corner with too few consistent frames for a place of its own is doubtful
        farther than this from its mirror corner's median place (x -> -x), in the view
        that sees it least (:func:`_far_from_mirror`).
    hidden_mm : float
        A helmet point's track on a dot that triangulates with the other view's face
        marker, where the head pose puts the helmet point more than this farther from the
        camera, is on the face marker's dot (the marker hides the point): the dot is given
        to the face marker (:func:`~analysis.capture.stereo_identities.helmet_face_owners`).
    confirm_frames, confirm_run, confirm_residual
        A detection taken by a re-find or re-link more than `confirm_frames` frames (at 50
        frames/s, scaled with the frame rate) from the view's own measured positions of
        the marker is kept but doubtful, unless it is in a run of such re-finds at least
        `confirm_run` frames long (at 50 frames/s) whose median stereo residual is at most
        `confirm_residual` times the session's typical (the median over the face markers'
        consistent positions): nothing in that view confirms it is the marker's dot. On
        the simulated tuning scenes the re-finds far from the track where a view cannot
        see P2b were a tooth or a glint, alone or in runs of 1-11 frames with residuals
        4-20 times the typical; the right ones were within 2 frames of the track, or in
        runs of 16-116 frames (P4 lost by the 2D tracker) at 1.3-1.5 times the typical.
        A view whose own track held the marker in fewer than `confirm_run` frames confirms
        none of its re-finds (scene 127's left view, which never sees P2b, took a tooth for
        it in runs of 3-6 frames at 0.04-0.55 px).
    """

    max_residual_px: float = setting(2.0, above=0, unit="px", label="largest stereo residual")
    jump_mm: float = setting(3.0, above=0, unit="mm", label="largest jump")
    max_speed_mm_s: float = setting(600.0, above=0, unit="mm/s", label="largest lip speed")
    region_mm: float = setting(25.0, above=0, unit="mm", label="face marker region radius")
    window: int = setting(7, low=3, unit="frames", label="running median window")
    refind_px: float = setting(6.0, above=0, unit="px", label="re-find radius")
    reclaim_px: float = setting(15.0, above=0, unit="px",
                                label="re-find radius on another marker's doubtful dot")
    swap_mm: float = setting(12.0, above=0, unit="mm",
                             label="swap: distance from the other marker's expected position")
    max_predict_gap: int = setting(25, low=1, unit="frames", label="longest 3D prediction gap")
    rigid_px: float = setting(3.0, above=0, unit="px",
                              label="largest helmet point distance from the head pose")
    helmet_dot_px: float = setting(1.0, above=0, unit="px",
                                   label="face marker on a helmet dot within")
    face_factor: float = setting(8.0, above=0, label="face model error factor")
    face_floor_mm: float = setting(3.0, above=0, unit="mm", label="least face model tolerance")
    mirror_mm: float = setting(8.0, above=0, unit="mm",
                               label="a rarely seen mouth corner from its mirror's place")
    hidden_mm: float = setting(10.0, above=0, unit="mm",
                               label="a helmet point behind a face marker is hidden by")
    confirm_frames: int = setting(10, low=0, unit="frames",
                                  label="re-finds confirmed by the view's own track within")
    confirm_run: int = setting(5, low=1, unit="frames",
                               label="shortest run of re-finds that confirms itself")
    confirm_residual: float = setting(4.0, above=0,
                                      label="re-find run's residual, times the typical")

    def __post_init__(self) -> None:
        validate(self, "stereo check setting")


@dataclass
class StereoCheck:
    """What :func:`check_stereo` found and changed.

    Attributes
    ----------
    uv : dict of (n_frames, n_markers, 2) ndarray
        Per view, the positions after re-linking and re-finding.
    flags : dict of (n_frames, n_markers) uint8 ndarray
        Per view, with ``doubtful`` set where a check failed.
    residual_px : (n_frames, n_markers) ndarray
        Stereo residual after the pass (NaN where not seen twice).
    doubtful : (n_frames, n_markers) bool ndarray
        A position of some view is doubtful.
    refound, relinked : dict of int
        Per view, positions found again where none was, and replaced.
    reasons : dict of int
        Marker-frames failing each check (``residual``, ``rigid``, ``on_helmet_dot``, ``face_model``,
        ``jump``, ``speed``, ``region``, ``lips_crossed``, ``excursion``: a step away from
        the track's path and back, ``brief``: a sighting of a
        flickering marker (brief between gaps, or sparse among fills and gaps) or an
        ambiguous match on its return from a gap, ``bent_fill``: a fill guessed across a curving movement,
        ``next_to_doubtful``: a fill interpolated from a doubtful position, ``fill_run``:
        the rest of a filled run part of which is doubtful; see
        :mod:`analysis.capture.plausible`; ``unconfirmed``: a re-find or re-link far from
        the view's own track, see ``confirm_frames``; ``filled_from_other_view``: fills
        moved to the other view's ray, not a failure; ``renamed``: positions of a view
        that named them as another face marker, renamed; ``given_back``: doubtful positions
        on a dot a re-find gave to the marker whose dot it is, now missing; ``swapped``:
        positions of one view that are another marker's in the other view; ``appearance``:
        a dot unlike the marker's own, see :mod:`analysis.capture.appearance`;
        ``loose_run``: positions the other view only loosely confirms (over
        ``confirm_residual`` times the typical residual) next to a doubtful one in the same
        run of the track; ``loose_return``: such a position right after a gap of the track;
        ``between_doubtful``: a position the other view does not confirm between two
        doubtful ones of the run; ``unchecked_fill``: a fill where the other view's measured
        position is doubtful).
    """

    uv: dict
    flags: dict
    residual_px: np.ndarray
    doubtful: np.ndarray
    refound: dict = field(default_factory=dict)
    relinked: dict = field(default_factory=dict)
    reasons: dict = field(default_factory=dict)


def reproject_residuals(group: CameraGroup, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points and their RMS reprojection residual (px) of observations in every view.

    Parameters
    ----------
    group : CameraGroup
    obs : (n_views, ...,  2) ndarray
        Distorted pixels, NaN where not seen.

    Returns
    -------
    world : (..., 3) ndarray
    residual_px : (...) ndarray
    """
    shape = obs.shape[1:-1]
    flat = group.undistort(obs.reshape(len(group), -1, 2))
    tri = triangulate_with_residuals(flat, group.P)
    return tri.points.reshape(shape + (3,)), tri.residual_px.reshape(shape)


def _blame(uv: np.ndarray, window: int, fill: np.ndarray | None = None) -> np.ndarray:
    """``(n_frames, n_markers)`` distance (px) of each position from its running median
    (missing positions taken at `fill` ``(n_markers, 2)``, default their median over `uv`)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        at = np.nanmedian(uv, axis=0, keepdims=True) if fill is None else fill[None]
        filled = np.where(np.isfinite(uv), uv, at)
    filled = np.nan_to_num(filled)
    med = median_filter(filled, size=(window, 1, 1), mode="nearest")
    return np.linalg.norm(uv - med, axis=-1)


def _count(hit: np.ndarray, lo: int, hi: int) -> int:
    """True values of `hit` (frames first) in frames ``lo..hi-1``."""
    return int(hit[lo:hi].sum())


def _off_the_line(hf: np.ndarray, max_gap: int) -> np.ndarray:
    """``(n_frames, n_face)`` distance of each seen position from the straight line between
    the nearest seen positions before and after it (within `max_gap` frames); inf where one
    side has none (a position next to a gap may be the first of a wrong run)."""
    n, m = hf.shape[:2]
    out = np.full((n, m), np.nan)
    for j in range(m):
        k = np.flatnonzero(np.isfinite(hf[:, j, 0]))
        if k.size == 0:
            continue
        prev = np.r_[-10 ** 6, k[:-1]]
        nxt = np.r_[k[1:], 10 ** 6]
        ok = (k - prev <= max_gap) & (nxt - k <= max_gap)
        d = np.full(k.size, np.inf)
        a, b, c = prev[ok], k[ok], nxt[ok]
        w = ((b - a) / (c - a))[:, None]
        line = (1 - w) * hf[a, j] + w * hf[c, j]
        d[ok] = np.linalg.norm(hf[b, j] - line, axis=-1)
        out[k, j] = d
    return out


def _longest_runs(seen: np.ndarray) -> np.ndarray:
    """``(n_columns,)`` the longest run of True frames of each column of `seen`
    ``(n_frames, n_columns)``."""
    n = seen.shape[0]
    if n == 0:
        return np.zeros(seen.shape[1], int)
    idx = np.arange(1, n + 1)[:, None]
    last_false = np.maximum.accumulate(np.where(seen, 0, idx), axis=0)
    return (idx - last_false).max(axis=0)


def _far_from_own(own: np.ndarray, fps: float, frames: int) -> np.ndarray:
    """``(n_views, n_frames, n_markers)``: farther than `frames` (at 50 frames/s, scaled
    with the frame rate) from the nearest position of `own` of the same view and marker."""
    from analysis.capture.plausible import frames_to_nearest

    limit = max(1, int(round(frames * float(fps) / NOMINAL_FPS))) if frames > 0 else 0
    return np.stack([frames_to_nearest(o) > limit for o in own])


def _unconfirmed(far: np.ndarray, res: np.ndarray, typical: np.ndarray, fps: float,
                 s: StereoCheckSettings) -> np.ndarray:
    """Of the re-found positions `far` ``(n_views, n_frames, n_markers)`` from their view's
    own track, those not confirmed: in a run shorter than ``confirm_run`` frames (at 50
    frames/s), or whose median stereo residual `res` is above ``confirm_residual`` times the
    median of the `typical` residuals (the session's consistent face positions)."""
    out = np.zeros_like(far)
    if not far.any():
        return out
    shortest = max(1, int(round(s.confirm_run * float(fps) / NOMINAL_FPS)))
    typical = typical[np.isfinite(typical)]
    limit = s.confirm_residual * float(np.median(typical)) if typical.size else 0.0
    for k in range(far.shape[0]):
        runs, count = label(far[k], structure=np.array([[0, 1, 0], [0, 1, 0], [0, 1, 0]]))
        if count == 0:
            continue
        lab = runs[far[k]]
        length = np.bincount(lab, minlength=count + 1)
        r = np.nan_to_num(res[far[k]], nan=np.inf)
        order = np.lexsort((r, lab))                 # by run, then residual
        start = np.concatenate([[0], np.cumsum(length[1:])])[:-1]
        median = np.full(count + 1, np.inf)
        median[1:] = r[order][start + (length[1:] - 1) // 2]
        ok = (length >= shortest) & (median <= limit)
        ok[0] = True
        out[k] = far[k] & ~ok[runs]
    return out


def _jumps(hf: np.ndarray, fps: float, s: StereoCheckSettings) -> np.ndarray:
    """``(n_frames, n_face)`` positions off their running median (of the positions seen) by
    more than the jump threshold, in runs that begin or end with a step (off the line
    between the nearest seen positions by half the threshold, or next to a gap): an
    outlier, not a fast but smooth movement. Window and threshold are for 50 frames/s and
    scale with the frame interval."""
    rate = NOMINAL_FPS / float(fps)
    window = max(3, int(round(s.window / max(rate, 1.0))) | 1)
    limit = s.jump_mm * max(rate, 1.0)
    med = running_nanmedian(hf, window)
    with np.errstate(invalid="ignore"):
        core = np.linalg.norm(hf - med, axis=-1) > limit
        step = _off_the_line(hf, max(2, window // 2 + 1)) > 0.5 * limit
    runs, count = label(core, structure=np.array([[0, 1, 0], [0, 1, 0], [0, 1, 0]]))
    if count == 0:
        return core
    keep = np.zeros(count + 1, bool)
    keep[np.unique(runs[core & (step | np.roll(step, 1, 0) | np.roll(step, -1, 0))])] = True
    keep[0] = False
    return keep[runs]


ALIKE = 0.5
"""Two views measure a face marker off the face model alike (the model's own error, doubted
only at twice its limit) where each sees it at least this share as far off as the other."""
MIRRORS = (("P2", "P2b"),)
"""Face markers that mirror each other across the midsagittal plane (x -> -x)."""
MIRROR_FRAMES = 30
"""Consistent frames a marker needs for its own median place (as the face model's own
models: :data:`analysis.capture.face_relations.MIN_FRAMES`)."""


def _along_doubt(doubtful: np.ndarray, filled: np.ndarray, loose: np.ndarray) -> np.ndarray:
    """``(n_frames, n_markers)``: the `loose` positions (measured, only loosely confirmed
    by the other view) in a run of loose or `filled` frames right before or after a
    `doubtful` measured position, or holding one."""
    passing = loose | filled
    runs, count = label(passing | doubtful, structure=np.array([[0, 1, 0]] * 3))
    if count == 0:
        return np.zeros_like(loose)
    hit = np.zeros(count + 1, bool)
    hit[runs[doubtful]] = True
    hit[0] = False
    # only through frames doubt can pass: a doubtful frame joins the runs on both sides
    return hit[runs] & loose & ~doubtful


def _between_doubt(doubtful: np.ndarray, passing: np.ndarray, max_span: int) -> np.ndarray:
    """``(n_frames, n_markers)``: the `passing` frames that lie between two `doubtful`
    frames of their column at most `max_span` frames apart (the frames between them),
    with only `passing` frames between."""
    n = doubtful.shape[0]
    frames = np.broadcast_to(np.arange(n)[:, None], doubtful.shape)
    stop = ~(passing | doubtful)
    last_doubt = np.maximum.accumulate(np.where(doubtful, frames, -1), axis=0)
    last_stop = np.maximum.accumulate(np.where(stop, frames, -1), axis=0)
    next_doubt = np.minimum.accumulate(np.where(doubtful, frames, n)[::-1], axis=0)[::-1]
    next_stop = np.minimum.accumulate(np.where(stop, frames, n)[::-1], axis=0)[::-1]
    return passing & ~doubtful & (last_doubt > last_stop) & (next_doubt < next_stop) & \
        (next_doubt - last_doubt - 1 <= max_span)


def _far_from_mirror(head: np.ndarray, exclude: np.ndarray, markers: list[str],
                     limit_mm: float) -> np.ndarray:
    """``(n_frames, n_markers)``: consistent head-frame positions `head` of a mouth corner
    with fewer than :data:`MIRROR_FRAMES` of them (not `exclude`) farther than `limit_mm`
    from its mirror corner's median place reflected across the midsagittal plane, the
    mirror having at least as many. A corner that one view barely sees is triangulated
    rarely, and then often from a wrong dot on the other view's epipolar line (a
    residual under 1 px, the point off along the ray): on the simulated scenes 6-20 mm from
    the mirror's place where 1.3 mm was the most for the right ones (scene 2795's left
    P2b), while the face model has no model of its own to judge it."""
    out = np.zeros(head.shape[:2], bool)
    good = np.isfinite(head[..., 0]) & ~exclude
    flip = np.array([-1.0, 1.0, 1.0])
    for a, b in MIRRORS:
        if a not in markers or b not in markers:
            continue
        for src, dst in ((markers.index(a), markers.index(b)),
                         (markers.index(b), markers.index(a))):
            if good[:, src].sum() < MIRROR_FRAMES or good[:, dst].sum() >= MIRROR_FRAMES:
                continue
            place = np.median(head[good[:, src], src], axis=0) * flip
            with np.errstate(invalid="ignore"):
                out[:, dst] = good[:, dst] & \
                    (np.linalg.norm(head[:, dst] - place, axis=-1) > limit_mm)
    return out


def _single_view_points(head: np.ndarray, obs: np.ndarray, observed: np.ndarray,
                        group: CameraGroup, R: np.ndarray, t: np.ndarray,
                        markers: list[str], s: StereoCheckSettings,
                        exclude: np.ndarray | None = None,
                        centre: np.ndarray | None = None) -> np.ndarray:
    """`head` with the markers one view alone saw placed on that view's ray, at the point
    nearest where the marker should be (its 3D prediction from the frames around, else its
    median head-frame position, else its mirror's), so that the face checks see them too.
    Positions `exclude` (already doubtful) predict nothing. `centre` ``(m, 3)``: the median
    head-frame positions, default `head`'s."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmedian(head, axis=0) if centre is None else centre.copy()   # (m, 3)
    for a, b in MIRRORS:
        if a in markers and b in markers:
            ia, ib = markers.index(a), markers.index(b)
            flip = np.array([-1.0, 1.0, 1.0])
            if not np.isfinite(centre[ib, 0]):
                centre[ib] = centre[ia] * flip
            if not np.isfinite(centre[ia, 0]):
                centre[ia] = centre[ib] * flip
    consistent = np.isfinite(head[..., 0])
    if exclude is not None:
        consistent &= ~exclude
    ref = _interpolate(head, consistent, s.max_predict_gap)
    ref = np.where(np.isfinite(ref), ref, centre[None])
    out = head.copy()
    face = np.array([name in FACE_MARKERS for name in markers])
    for k in range(len(group)):
        alone = observed[k] & ~observed[1 - k] & face[None] & np.isfinite(ref[..., 0]) & \
            np.isfinite(R[:, :1, 0])
        fr, mk = np.nonzero(alone)
        if fr.size == 0:
            continue
        target = np.einsum("nij,nj->ni", R[fr], ref[fr, mk]) + t[fr]
        on_ray = _closest_on_ray(group.cameras[k], obs[k, fr, mk], target)
        out[fr, mk] = np.einsum("nji,nj->ni", R[fr], on_ray - t[fr])
    return out


def _interpolate(head: np.ndarray, good: np.ndarray, max_gap: int) -> np.ndarray:
    """Head-frame positions interpolated over frames not `good`, NaN across longer gaps."""
    n, m, _ = head.shape
    out = np.full_like(head, np.nan)
    frames = np.arange(n)
    for j in range(m):
        k = np.flatnonzero(good[:, j])
        if k.size < 2:
            continue
        nxt = np.searchsorted(k, frames).clip(1, k.size - 1)
        gap = k[nxt] - k[nxt - 1]
        ok = (gap <= max_gap) & (frames >= k[0]) & (frames <= k[-1])
        for c in range(3):
            out[:, j, c] = np.where(ok, np.interp(frames, k, head[k, j, c]), np.nan)
    return out


def _closest_on_ray(camera, uv: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Points on the rays of distorted pixels `uv` ``(n, 2)`` closest to world points ``(n, 3)``."""
    norm = camera.undistort(uv)                       # undistorted pixels
    Kinv = np.linalg.inv(camera.K)
    rays_cam = np.c_[norm, np.ones(len(norm))] @ Kinv.T
    d = rays_cam @ camera.R                           # world directions, R^T r
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = camera.center
    s = np.einsum("ij,ij->i", target - c, d)
    return c + s[:, None] * d


def _small_helmet_dots(uv: np.ndarray, flags: np.ndarray, dets) -> tuple[np.ndarray, float]:
    """Which measured helmet positions (one view's helmet columns) are on a dot under
    :data:`HELMET_AREA_SHARE` of the median area of those columns' dots, and that median
    (NaN where no dot's area is known)."""
    try:
        if len(dets):
            dets.looks(len(dets) - 1)
    except (AttributeError, TypeError):                         # detections without looks
        return np.zeros(flags.shape, bool), float("nan")
    area, _ = marker_looks(uv, flags, dets)
    if not np.isfinite(area).any():
        return np.zeros(flags.shape, bool), float("nan")
    typical = float(np.nanmedian(area))
    with np.errstate(invalid="ignore"):
        return area < HELMET_AREA_SHARE * typical, typical


def _helmet_like_dots(obs: np.ndarray, own: np.ndarray, dets, frames: np.ndarray, j: int,
                      refs: Sequence[int], around: int) -> np.ndarray:
    """Per frame of `frames`, whether column `j`'s dot in one view's measured positions
    `obs` (n, m, 2) looks like a helmet dot and not like its own: at least
    :data:`HELMET_LIKE_SHARE` of the median area of the frame's helmet dots (columns
    `refs`), and at least :data:`~analysis.capture.appearance.AREA_RATIO` times the median
    area of the column's dots in its measured frames (`own`) within `around` frames (these
    frames too: a marker on a helmet point's projection for long, still, has its own dot
    there most of the time). False where an area is not known (detections without looks)."""
    frames = np.asarray(frames, dtype=np.int64)
    n = own.shape[0]
    near = np.zeros(n, bool)
    near[max(0, int(frames.min()) - around):min(n, int(frames.max()) + around + 1)] = True
    others = np.flatnonzero(near & own)
    rows = np.concatenate([frames, others])
    cols = np.r_[j, np.asarray(refs, dtype=int)]
    try:
        area = dot_areas(obs[rows][:, cols], dets, rows)
    except (AttributeError, TypeError):                         # detections without looks
        return np.zeros(frames.size, bool)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        helmet = np.nanmedian(area[:frames.size, 1:], axis=1)
        typical = np.nanmedian(area[frames.size:, 0]) if others.size else np.nan
    dot = area[:frames.size, 0]
    with np.errstate(invalid="ignore"):
        return (dot >= HELMET_LIKE_SHARE * helmet) & (dot >= AREA_RATIO * typical)


def _face_dots_held(looks: ViewLooks, view: str, frame: int, dots: np.ndarray,
                    near: np.ndarray, area: np.ndarray, held: np.ndarray, face: np.ndarray,
                    helmet_area: float) -> np.ndarray:
    """Which candidate dots `near` (indices into the frame's `dots`, areas `area`) a face
    marker of the view holds (`held`: the frame's measured positions) that look like that
    marker's dot and are under :data:`HELMET_LIKE_SHARE` of the view's median helmet dot
    area `helmet_area`: the marker's own dot, which a helmet point hidden behind it does
    not take (scene issue1119's right R10, behind P2 from there, re-found on P2's 25 px
    dot where that view's helmet dots are 94 px and P2's 22)."""
    out = np.zeros(near.size, bool)
    with np.errstate(invalid="ignore"):
        on = np.linalg.norm(dots[near][:, None] - held[face][None], axis=2) < 0.5
    on &= ((area > 0) & (area < HELMET_LIKE_SHARE * helmet_area))[:, None]
    for c, q in zip(*np.nonzero(on)):
        out[c] |= bool(looks.fits(view, frame, int(face[q]), near[c:c + 1])[0])
    return out


def _pairs_better_with(group: CameraGroup, k: int, dots: np.ndarray, others: np.ndarray,
                       expected: np.ndarray, res: np.ndarray, limit_px: float,
                       radius_px: float) -> np.ndarray:
    """Which of view `k`'s `dots` are another marker's: within `radius_px` of where it is
    expected in this view (`expected`, on the other view's ray through its position
    `others` there) and pairing with that position within `limit_px`, better by
    :data:`CLEARLY_PX` than their residual `res` with the marker looked for (or it has
    none: NaN). Two dots at the same height pair by chance along the epipolar line, far
    from where the marker is."""
    if others.shape[0] == 0 or dots.shape[0] == 0:
        return np.zeros(dots.shape[0], bool)
    pair = np.empty((2, dots.shape[0], others.shape[0], 2))
    pair[k] = dots[:, None]
    pair[1 - k] = others[None]
    _, r = reproject_residuals(group, pair.reshape(2, -1, 2))
    r = r.reshape(dots.shape[0], -1)
    with np.errstate(invalid="ignore"):
        near = np.linalg.norm(dots[:, None] - expected[None], axis=-1) <= radius_px
        r = np.where(near & np.isfinite(r), r, np.inf).min(axis=1)
        return (r <= limit_px) & ~(res <= r + CLEARLY_PX)


def _on_another_markers_dot(group: CameraGroup, obs: np.ndarray, observed: np.ndarray,
                            disagree: np.ndarray, expected: np.ndarray, limit_px: float,
                            gate_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``(n_views, n_frames, n_markers)``: of the markers whose two views disagree, the
    positions of a view that agree with another marker's position in the other view (stereo
    residual at most `limit_px`, the triangulated point within `gate_mm` of where that marker
    is `expected`, world ``(n_frames, n_markers, 3)``), and whose ray passes farther than
    `gate_mm` from where their own marker is expected: that view's dot is the other
    marker's (a swap, or a dot two markers share). Also returns, for each such position,
    that other marker's column (-1 elsewhere)."""
    n_views, n, m = observed.shape
    out = np.zeros((n_views, n, m), bool)
    whose = np.full((n_views, n, m), -1)
    fr, mk = np.nonzero(disagree)
    if fr.size == 0:
        return out, whose
    for k in range(n_views):
        o = 1 - k
        cam = group.cameras[k]
        hit = np.zeros(fr.size, bool)
        # a position whose ray passes where its own marker is expected is its own dot
        own = expected[fr, mk]
        known = np.isfinite(own[:, 0]) & np.isfinite(obs[k, fr, mk, 0])
        mine = np.zeros(fr.size, bool)
        if known.any():
            near_own = _closest_on_ray(cam, obs[k, fr[known], mk[known]], own[known])
            mine[known] = np.linalg.norm(near_own - own[known], axis=-1) <= gate_mm
        for h in range(m):
            ok = observed[o, fr, h] & (mk != h) & np.isfinite(expected[fr, h, 0]) & ~mine
            if not ok.any():
                continue
            i = np.flatnonzero(ok)
            # within the gate in 3D is within about as far in this view's image
            at = expected[fr[i], h]
            with np.errstate(invalid="ignore"):
                near = np.linalg.norm(obs[k, fr[i], mk[i]] - cam.project(at), axis=-1) <= \
                    gate_mm * _px_per_mm(cam, at) * 1.5
            i = i[near]
            if i.size == 0:
                continue
            pair = np.empty((2, i.size, 2))
            pair[k] = obs[k, fr[i], mk[i]]
            pair[o] = obs[o, fr[i], h]
            w, r = reproject_residuals(group, pair)
            with np.errstate(invalid="ignore"):
                now = (r <= limit_px) & \
                    (np.linalg.norm(w - expected[fr[i], h], axis=-1) <= gate_mm)
            whose[k, fr[i[now & ~hit[i]]], mk[i[now & ~hit[i]]]] = h
            hit[i] |= now
        out[k, fr, mk] = hit
    return out, whose


def _swap_moves(whose: np.ndarray, observed: np.ndarray, bad: np.ndarray,
                manual: np.ndarray, min_run: int):
    """The positions to move, ``(view, frames, from column, to column)`` each: where view
    ``k``'s column ``a`` holds marker ``h``'s dot (``whose``, as
    :func:`_on_another_markers_dot` gives it) in at least `min_run` frames in a row, and
    that view's ``h`` is missing or `bad` there (``(n_views, n_frames, n_markers)`` bool,
    as `observed` and `manual`, which is never moved). One move per frame and marker: the
    first column found; the frames of a view's moves are disjoint from those of another
    move onto the same column."""
    n_views, n, m = whose.shape
    kk, ff, aa = np.nonzero(whose >= 0)
    if kk.size == 0:
        return []
    hh = whose[kk, ff, aa]
    key = (kk * m + aa) * m + hh
    order = np.lexsort((ff, key))
    kk, ff, aa, hh, key = kk[order], ff[order], aa[order], hh[order], key[order]
    start = np.r_[True, (np.diff(ff) != 1) | (np.diff(key) != 0)]
    run = np.cumsum(start)
    ok = np.bincount(run)[run] >= min_run
    ok &= (~observed[kk, ff, hh] | bad[kk, ff, hh]) & ~manual[kk, ff, hh] & ~manual[kk, ff, aa]
    kk, ff, aa, hh = kk[ok], ff[ok], aa[ok], hh[ok]
    # one source per (view, frame, destination), one destination per (view, frame, source)
    _, first = np.unique((kk * n + ff) * m + hh, return_index=True)
    kk, ff, aa, hh = kk[first], ff[first], aa[first], hh[first]
    _, first = np.unique((kk * n + ff) * m + aa, return_index=True)
    kk, ff, aa, hh = kk[first], ff[first], aa[first], hh[first]
    moves = []
    for k, a, h in sorted(set(zip(kk.tolist(), aa.tolist(), hh.tolist()))):
        sel = (kk == k) & (aa == a) & (hh == h)
        moves.append((k, ff[sel], a, h))
    return moves


def _rejudge_partners(moves, obs: np.ndarray, blamed: np.ndarray, bad: np.ndarray,
                      group: CameraGroup, limit_px: float) -> None:
    """Clear in `bad` (in place) the residual's blame (`blamed`) of the other view's
    positions paired, before the swap `moves` (:func:`_swap_moves`), with a moved column:
    the moved-from column (now missing in the moving view) and the moved-to column where
    its views now agree within `limit_px` (`obs` as they are after the moves)."""
    for k, f, src, dst in moves:
        o = len(obs) - 1 - k
        pair = obs[:, f][:, :, [src, dst]]
        _, r = reproject_residuals(group, pair)
        with np.errstate(invalid="ignore"):
            fine = np.stack([~np.isfinite(pair[k, :, 0, 0]), r[:, 1] <= limit_px], axis=1)
        for c, col in enumerate((src, dst)):
            clear = blamed[o, f, col] & fine[:, c]
            bad[o, f[clear], col] = False
            blamed[o, f[clear], col] = False


def _off_path_on_helmet_dots(group: CameraGroup, obs: np.ndarray, observed: np.ndarray,
                             bad: np.ndarray, head: np.ndarray, R: np.ndarray, t: np.ndarray,
                             model: np.ndarray, refs: Sequence[int], face: Sequence[int],
                             limit_mm: float, max_gap: int, limit_px: float) -> np.ndarray:
    """``(n_views, n_frames, n_markers)``: doubtful face marker positions (`bad`) of a view
    on a dot where the frame's head pose projects a helmet point (as tightly as that
    view's own helmet points sit there: :data:`RIGID_FACTOR` times their median offset, a
    tenth of the stereo residual limit `limit_px` at least),
    farther than `limit_mm` (at the marker's depth, in that view's image) from where the
    marker's head-frame path puts it, the path interpolated from its consistent positions
    `head` ``(n_frames, n_markers, 3)`` (NaN elsewhere) over gaps of at most `max_gap`
    frames: the dot is the helmet point's, the marker's own was not detected there."""
    n_views, n, m = observed.shape
    out = np.zeros((n_views, n, m), bool)
    face = list(face)
    posed = np.isfinite(R[:, 0, 0])
    if not face or len(refs) == 0 or not posed.any():
        return out
    good = np.isfinite(head[:, face, 0]) & ~bad[:, :, face].any(axis=0)
    path = to_world_frame(_interpolate(np.where(good[..., None], head[:, face], np.nan),
                                       good, max_gap), R, t)              # (n, n_face, 3)
    _, off = _rigid_failures(group, obs[:, :, list(refs)], R, t, model, np.inf)
    helmet_world = np.einsum("nij,pj->npi", R, model) + t[:, None]
    for k in range(n_views):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            typical = float(np.nanmedian(off[k]))
        if not np.isfinite(typical):
            continue
        cam = group.cameras[k]
        proj = cam.project(helmet_world.reshape(-1, 3)).reshape(n, len(refs), 2)
        pos = obs[k][:, face]
        with np.errstate(invalid="ignore"):
            on = (np.linalg.norm(pos[:, :, None] - proj[:, None], axis=-1)
                  <= max(RIGID_FACTOR * typical, 0.1 * limit_px)).any(axis=2)
        cand = on & bad[k][:, face] & observed[k][:, face] & np.isfinite(path[..., 0])
        fr, q = np.nonzero(cand)
        if fr.size == 0:
            continue
        at = path[fr, q]
        away = np.linalg.norm(pos[fr, q] - cam.project(at), axis=-1) > \
            limit_mm * _px_per_mm(cam, at)
        out[k, fr[away], np.asarray(face)[q[away]]] = True
    return out


def _lips_crossed_in_views(group: CameraGroup, obs: np.ndarray, R: np.ndarray, t: np.ndarray,
                           p1: int, p3: int, *, tolerance_mm: float = 2.0) -> np.ndarray:
    """``(n_views, n_frames)``: P3 (column `p3` of `obs` ``(n_views, n_frames, m, 2)``) seen
    above P1 (column `p1`) in a view's image by more than `tolerance_mm`, "above" along the
    head's up axis (pose `R`, `t`) as that view projects it at the upper lip."""
    n_views, n = obs.shape[:2]
    out = np.zeros((n_views, n), bool)
    ok = np.isfinite(R[:, 0, 0])
    if not ok.any():
        return out
    up = R[:, :, 1]                                   # the head's y axis in the world
    for k, cam in enumerate(group.cameras):
        have = ok & np.isfinite(obs[k, :, p1, 0]) & np.isfinite(obs[k, :, p3, 0])
        f = np.flatnonzero(have)
        if f.size == 0:
            continue
        # a world point on P1's ray at the helmet's distance, and 10 mm up from it
        at = _closest_on_ray(cam, obs[k, f, p1], t[f])
        a, b = cam.project(at), cam.project(at + 10.0 * up[f])
        step = b - a
        length = np.linalg.norm(step, axis=1)
        above = np.einsum("ij,ij->i", obs[k, f, p3] - obs[k, f, p1], step) / \
            np.maximum(length, 1e-9)
        out[k, f] = above > tolerance_mm * length / 10.0
    return out


def _robust_poses(model: np.ndarray, observed: np.ndarray, *, rounds: int = 2,
                  loose_mm: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Head poses (:func:`~analysis.capture.headframe.fit_head_poses`), then, in frames whose
    fit is loose (RMS above `loose_mm`), the helmet point whose leaving out halves the RMS
    left out (a wrong point that agrees in both views pulls a fit of few points)."""
    poses = fit_head_poses(model, observed)
    R, t, used = poses.R.copy(), poses.t.copy(), poses.used.copy()
    rms = poses.rms.copy()
    for _ in range(rounds):
        loose = np.flatnonzero((np.nan_to_num(rms) > loose_mm) & (used.sum(axis=1) >= 5))
        if loose.size == 0:
            break
        best = np.full(loose.size, np.inf)
        pick = np.full(loose.size, -1)
        for i in range(model.shape[0]):
            w = used[loose].copy()
            has = used[loose, i]
            w[:, i] = False
            Ri, ti = kabsch(model, observed[loose], w.astype(float))
            r = np.linalg.norm(np.einsum("fij,pj->fpi", Ri, model) + ti[:, None]
                               - observed[loose], axis=-1)
            with np.errstate(invalid="ignore"):
                ri = np.sqrt(np.nanmean(np.where(w, r, np.nan) ** 2, axis=1))
            better = has & (ri < best)
            best[better], pick[better] = ri[better], i
        take = (pick >= 0) & (best < 0.5 * rms[loose])
        f = loose[take]
        used[f, pick[take]] = False
        R[f], t[f] = kabsch(model, observed[f], used[f].astype(float))
        rms[f] = best[take]
        if not take.any():
            break
    return R, t


def _rigid_failures(group: CameraGroup, obs: np.ndarray, R: np.ndarray, t: np.ndarray,
                    model: np.ndarray, limit_px: float) -> np.ndarray:
    """``(n_views, n_frames, n_refs)`` reference points `obs` ``(n_views, n_frames, n_refs, 2)``
    seen farther than `limit_px` from the projection of the helmet `model` ``(n_refs, 3)``
    placed by the frame's head pose, and those distances (px)."""
    world = np.einsum("nij,pj->npi", R, model) + t[:, None]
    off = np.linalg.norm(obs - group.project(world), axis=-1)
    with np.errstate(invalid="ignore"):
        return off > limit_px, off


def _helmet_dot_distance(group: CameraGroup, obs: np.ndarray, R: np.ndarray, t: np.ndarray,
                         model: np.ndarray) -> np.ndarray:
    """``(n_views, n_frames, n_markers)`` distance (px, inf where unknown) of positions `obs`
    ``(n_views, n_frames, n_markers, 2)`` from the nearest helmet point where the frame's
    head pose projects it."""
    out = np.full(obs.shape[:-1], np.inf)
    for point in model:                                  # one at a time: memory stays obs's
        proj = group.project(np.einsum("nij,j->ni", R, point) + t)     # (views, frames, 2)
        d = np.linalg.norm(obs - proj[:, :, None], axis=-1)
        out = np.minimum(out, np.nan_to_num(d, nan=np.inf))
    return out


def _px_per_mm(camera, world: np.ndarray) -> np.ndarray:
    """Pixels per millimetre (across the ray) at world points ``(..., 3)``."""
    depth = np.linalg.norm(world - camera.center, axis=-1)
    return float(camera.K[0, 0]) / depth


def _face_model(hf: np.ndarray, names: list[str]):
    """The face relations (:func:`~analysis.capture.face_relations.fit_face_relations`)
    learnt from head-frame face positions `hf` ``(n_frames, n_face, 3)`` named `names`."""
    from analysis.capture.face_relations import fit_face_relations

    mirrors = tuple((names.index(a), names.index(b)) for a, b in MIRRORS
                    if a in names and b in names)
    return fit_face_relations(hf, np.isfinite(hf[..., 0]), mirrors=mirrors)


def _face_model_failures(group, obs, uv, flags, head, R, t, face, markers, observed, s,
                         rel=None):
    """Per view, face positions (observed or filled) farther from the projection of their
    prediction from the other face markers than the model allows, and that distance (px).
    `rel`: the face relations (default: learnt from `head`, :func:`_face_model`)."""
    from analysis.capture.face_relations import face_outliers

    hf = head[:, face]
    usable = np.isfinite(hf[..., 0])
    n_views = len(group)
    hit = np.zeros((n_views,) + usable.shape, bool)
    ratio = np.full((n_views,) + usable.shape, np.nan)
    dist = np.full((n_views,) + usable.shape, np.nan)
    if rel is None:
        rel = _face_model(hf, [markers[j] for j in face])
    if not rel.models:
        return hit, dist
    _, pred, limit = face_outliers(rel, hf, usable, factor=s.face_factor,
                                   floor_mm=s.face_floor_mm)
    world = to_world_frame(pred, R, t)
    for k, cam in enumerate(group.cameras):
        have = (observed[k][:, face] | ((flags[group.names[k]][:, face] & FILLED) != 0)) & \
            np.isfinite(uv[group.names[k]][:, face, 0])
        d = np.linalg.norm(uv[group.names[k]][:, face] - cam.project(world), axis=-1)
        with np.errstate(invalid="ignore"):
            ratio[k] = np.where(have, d / (limit * _px_per_mm(cam, world)), np.nan)
        dist[k] = np.where(observed[k][:, face], d, np.nan)
    ratio = np.nan_to_num(ratio)
    # a wrong dot in one view leaves the other near the prediction; both views off alike
    # is more likely the model's own error, doubted only when twice as far: where a view
    # measured the marker (two fills are two guesses across one gap, as wrong together as
    # apart: scene issue833's P3, filled in both views 1.7-2 times the limit off)
    # ... and so is a point both views measured and agree on that each image shows at least
    # ALIKE as far off as the other: a wrong dot in one view that still pairs with the other
    # lies along the other view's ray, which sees it near the prediction (issue-like tuning
    # scenes: 66 of 67 such wrong dots under a quarter as far off in the other view; 63 of
    # the 71 right re-found positions doubted in one view alone at least three quarters)
    alike = ratio.min(axis=0) >= ALIKE * ratio.max(axis=0)
    both = (ratio > 1.0).all(axis=0) & observed[:, :, face].any(axis=0) | \
        alike & observed[:, :, face].all(axis=0) & usable
    hit = (ratio > 1.0) & ~both[None] | (ratio > 2.0) & both[None]
    return hit, dist


def _fill_from_the_other_view(group: CameraGroup, uv: dict, flags: dict, obs: np.ndarray,
                              good: np.ndarray, manual: np.ndarray, pred_world: np.ndarray
                              ) -> np.ndarray:
    """Filled positions of one view where the other view measured the marker well, moved
    (in `uv`, in place) to the projection of the point of the other view's ray nearest the
    marker's 3D prediction `pred_world` ``(n_frames, n_markers, 3)`` from the good frames
    around: the 2D spline guesses both image directions, this only the depth along the
    other ray. They stay ``filled``. Returns ``(n_views, n_frames, n_markers)``: how far
    (px) each was moved, NaN where not."""
    moved = np.full(good.shape, np.nan)
    for k, v in enumerate(group.names):
        o = 1 - k
        want = ((flags[v] & FILLED) != 0) & np.isfinite(uv[v][..., 0]) & good[o] & \
            ~manual[k] & np.isfinite(pred_world[..., 0])
        fr, mk = np.nonzero(want)
        if fr.size == 0:
            continue
        on_ray = _closest_on_ray(group.cameras[o], obs[o, fr, mk], pred_world[fr, mk])
        placed = group.cameras[k].project(on_ray)
        moved[k, fr, mk] = np.linalg.norm(placed - uv[v][fr, mk], axis=-1)
        uv[v][fr, mk] = placed
    return moved


def check_stereo(uv: Mapping[str, np.ndarray], flags: Mapping[str, np.ndarray],
                 group: CameraGroup, markers: Sequence[str], helmet: Mapping[str, Sequence[float]],
                 *, fps: float, dets: Mapping[str, Sequence[np.ndarray]] | None = None,
                 settings: StereoCheckSettings | None = None,
                 _block=None) -> StereoCheck:
    """Check two views' tracks against each other and a face's geometry; re-link, re-find, flag.

    Parameters
    ----------
    uv : dict of (n_frames, n_markers, 2) ndarray
        Per view of `group` (its order), distorted pixels, NaN where missing; rows are
        session frames.
    flags : dict of (n_frames, n_markers) uint8 ndarray
        Bits of :data:`~analysis.markers.TRACK_FLAGS`; ``manual`` positions are never
        changed or flagged.
    group : CameraGroup
        The calibrated cameras, two views.
    markers : sequence of str
        Column names.
    helmet : mapping
        Head-frame R1..R15 (``session.helmet``).
    fps : float
        Session frames per second.
    dets : dict of list of (n_i, 2) ndarray, optional
        Per view, every session frame's detections: without them nothing is re-found.
    settings : StereoCheckSettings, optional

    Returns
    -------
    StereoCheck
    """
    s = settings or StereoCheckSettings()
    # the head frame, not the file's: "up" and the midsagittal plane are the head's
    helmet = helmet_in_head_frame(helmet)
    views = group.names
    markers = list(markers)
    n = min(uv[v].shape[0] for v in views)
    # _block (analysis.capture.stereo_blocks): these frames are a block of a longer
    # recording, its statistics over the whole given, counted in its core frames only
    g = _block
    lo_c, hi_c = (0, n) if g is None else g.core
    out_uv = {v: np.array(uv[v][:n], dtype=float) for v in views}
    out_fl = {v: np.array(flags[v][:n], dtype=np.uint8) for v in views}
    m = len(markers)
    manual = np.zeros((len(views), n, m), bool)
    for k, v in enumerate(views):
        manual[k] = (out_fl[v] & MANUAL) != 0
        out_fl[v] &= np.uint8(~DOUBTFUL & 0xFF)
    obs = np.stack([out_uv[v] for v in views])
    observed = np.stack([(out_fl[v] & (MISSING | FILLED)) == 0 for v in views]) & \
        np.isfinite(obs[..., 0])
    obs = np.where(observed[..., None], obs, np.nan)
    # (n_views, n_markers) positions each view's own track measured, over the recording
    seen_counts = observed.sum(axis=1) if g is None or g.seen_counts is None else g.seen_counts
    face = [j for j, name in enumerate(markers) if name in FACE_MARKERS]
    refs = [j for j, name in enumerate(markers) if name in REFERENCE_POINTS and name in helmet]
    # a helmet point a view's track holds in fewer frames than a run that confirms itself
    # cannot be seen from there (behind the face): its few positions are other dots, and
    # it is left missing there (scene 8540: the right R10 in 4 frames, each on P2's dot)
    # ... and so is one it holds in under 2 s in single sightings only, none in a run that
    # long (scene 601's left R13, behind P2b from there, in 6 single frames on P2b's dot
    # or others, the left P2b undetected there)
    shortest = max(1, int(round(s.confirm_run * float(fps) / NOMINAL_FPS)))
    unseen = np.zeros_like(observed)
    can_see = np.ones((len(views), m), bool)
    for k, v in enumerate(views):
        runs = _longest_runs(observed[k][:, refs])
        rare = [j for q, j in enumerate(refs) if 0 < seen_counts[k, j] < shortest or
                (0 < seen_counts[k, j] < 2.0 * float(fps) and runs[q] < shortest)]
        if rare:
            can_see[k, rare] = False
            unseen[k][:, rare] = observed[k][:, rare] & ~manual[k][:, rare]
            out_uv[v][unseen[k]] = np.nan
            out_fl[v][unseen[k]] = MISSING
    observed &= ~unseen
    obs[unseen] = np.nan
    world, res = reproject_residuals(group, obs)
    reasons = dict.fromkeys(("residual", "rigid", "on_helmet_dot", "face_model", "jump", "speed", "region",
                             "lips_crossed", "excursion", "brief", "bent_fill",
                             "next_to_doubtful", "fill_run", "unconfirmed",
                             "filled_from_other_view", "swapped", "renamed", "helmet_face_dot",
                             "mirror", "loose_run", "loose_return", "between_doubtful", "jaw_span",
                             "unchecked_fill"),
                            0)
    reasons["unseen"] = _count(unseen.any(axis=0), lo_c, hi_c)
    vacated = unseen.copy()         # positions moved to another marker (fills from them)
    # a view that names face dots otherwise than the other for a run of frames (a dot it
    # never detected, the others named by their layout): renamed where the pairing holds
    if len(refs) >= 3 and len(face) >= 2:
        model = np.array([helmet[markers[j]] for j in refs], dtype=float)

        def poses():
            ok_world = np.where((res <= s.max_residual_px)[..., None], world, np.nan)
            return _robust_poses(model, ok_world[:, refs])
        poses_cache = []

        def cached_poses():
            if not poses_cache:
                poses_cache.append(poses())
            return poses_cache[0]

        def refresh(k):
            v = views[k]
            observed[k] = ((out_fl[v] & (MISSING | FILLED)) == 0) & \
                np.isfinite(out_uv[v][..., 0])
            obs[k] = np.where(observed[k][..., None], out_uv[v], np.nan)
        found = reidentify_face(group, obs, markers, face, cached_poses, s.max_residual_px,
                                reproject_residuals)
        if found is not None:
            k, renames, frames = found
            v = views[k]
            before = np.isfinite(out_uv[v][..., 0])
            moved = rename_columns(out_uv[v], out_fl[v], renames, frames, MISSING,
                                   keep=manual[k])
            reasons["renamed"] = _count(moved, lo_c, hi_c)
            vacated[k] |= before & ~np.isfinite(out_uv[v][..., 0])
            refresh(k)
            world, res = reproject_residuals(group, obs)
        # a dot a helmet point's track and a face marker's share: whose it is, by depth
        R0, t0 = cached_poses()
        helmet_like = None
        if dets is not None:
            def helmet_like(k, frames, j):
                return _helmet_like_dots(obs[k], observed[k][:, j], dets[views[k]], frames,
                                         j, refs, int(round(HELMET_LIKE_S * float(fps))))
        moves = helmet_face_owners(group, obs, face, refs, model, R0, t0, s.max_residual_px,
                                   hidden_mm=s.hidden_mm, on_dot_px=s.helmet_dot_px,
                                   region_mm=s.region_mm, swap_mm=s.swap_mm,
                                   held=np.stack([out_uv[v] for v in views]),
                                   fill_px=s.refind_px, names=[markers[j] for j in face],
                                   helmet_like=helmet_like)
        for k, fr, src, dst in moves:
            v = views[k]
            keep = ~manual[k][fr, src] & ~manual[k][fr, dst]
            fr, src, dst = fr[keep], src[keep], dst[keep]
            out_uv[v][fr, dst] = out_uv[v][fr, src]
            out_fl[v][fr, dst] = out_fl[v][fr, src]
            out_uv[v][fr, src] = np.nan
            out_fl[v][fr, src] = MISSING
            vacated[k][fr, src] = True
            reasons["helmet_face_dot"] += int(((fr >= lo_c) & (fr < hi_c)).sum())
            refresh(k)
        if moves:
            world, res = reproject_residuals(group, obs)
    # a view's helmet dots look alike (the same balls at about the same distance): a helmet
    # point on a dot a fraction of their size is on another dot, and not seen there
    # (issue814's right R10, behind the head from there, on P2's sliver of a dot seen
    # edge-on, 7-10 px against the view's 51-66 px helmet dots)
    helmet_area = np.full(len(views), np.nan)
    if dets is not None and refs:
        for k, v in enumerate(views):
            small, helmet_area[k] = _small_helmet_dots(out_uv[v][:, refs], out_fl[v][:, refs],
                                                       dets[v])
            hit = np.zeros((n, m), bool)
            hit[:, refs] = small & observed[k][:, refs] & ~manual[k][:, refs]
            if hit.any():
                out_uv[v][hit] = np.nan
                out_fl[v][hit] = MISSING
                vacated[k] |= hit
                observed[k] &= ~hit
                obs[k][hit] = np.nan
                reasons["unseen"] += _count(hit, lo_c, hi_c)
                world, res = reproject_residuals(group, obs)
    bad = np.zeros((len(views), n, m), bool)

    disagree = res > s.max_residual_px
    reasons["residual"] = _count(disagree, lo_c, hi_c)
    # how far each view's position is from where it should be: its own running median,
    # or better the projection of the 3D prediction from the consistent frames around
    dev = np.stack([_blame(np.where(observed[k, ..., None], out_uv[v], np.nan), s.window,
                           None if g is None else g.blame_fill[k])
                    for k, v in enumerate(views)])
    head = np.full((n, m, 3), np.nan)
    rel = None
    R = np.full((n, 3, 3), np.nan)
    t = np.full((n, 3), np.nan)
    if len(refs) >= 3:
        model = np.array([helmet[markers[j]] for j in refs], dtype=float)
        ok_world = np.where((res <= s.max_residual_px)[..., None], world, np.nan)
        R, t = _robust_poses(model, ok_world[:, refs])
        head = to_head_frame(np.where(disagree[..., None], np.nan, world), R, t)
        if g is not None and g.stop == "heads":
            return head[lo_c:hi_c]
        consistent = np.isfinite(head[..., 0])
        pred = to_world_frame(_interpolate(head, consistent, s.max_predict_gap), R, t)
        proj = group.project(pred)
        pdev = np.linalg.norm(obs - proj, axis=-1)
        dev = np.where(np.isfinite(pdev), pdev, dev)
        # the helmet is rigid: each view's reference points where the pose puts them
        rigid, off = _rigid_failures(group, obs[:, :, refs], R, t, model, s.rigid_px)
        # a helmet point a view holds in under 2 s of the recording (one it cannot see from
        # there, mostly) sits at its projection as tightly as that view's helmet points do,
        # or it is on another dot (rig 311: the right R7 in 8 frames, 1.6-3.0 px off, where
        # that view's helmet points are 0.06 px off in the median)
        rarely = seen_counts[:, refs] < 2.0 * float(fps)
        if rarely.any():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                typical_off = np.nanmedian(off.reshape(len(views), -1), axis=1)
            tight = np.maximum(RIGID_FACTOR * np.nan_to_num(typical_off, nan=np.inf),
                               0.1 * s.max_residual_px)
            with np.errstate(invalid="ignore"):
                rigid |= rarely[:, None, :] & (off > tight[:, None, None])
        reasons["rigid"] = _count(rigid.any(axis=0), lo_c, hi_c)
        for k in range(len(views)):
            bad[k][:, refs] |= rigid[k]
        # a face marker on a helmet point's dot took the wrong dot
        near = _helmet_dot_distance(group, obs[:, :, face], R, t, model)
        lone = (disagree | ~observed.all(axis=0))[:, face]
        on = (near < s.helmet_dot_px) | ((near < s.rigid_px) & lone[None])
        reasons["on_helmet_dot"] = _count(on.any(axis=0), lo_c, hi_c)
        bad[:, :, face] |= on
        # the face: each marker where the others put it
        if len(face) >= 2:
            rel = _face_model(head[:, face], [markers[j] for j in face]) if g is None \
                else g.rel
            hit, fdev = _face_model_failures(group, obs, out_uv, out_fl, head, R, t, face,
                                             markers, observed, s, rel=rel)
            reasons["face_model"] = _count(hit.any(axis=0), lo_c, hi_c)
            bad[:, :, face] |= hit
            dev[:, :, face] = np.where(np.isfinite(fdev), fdev, dev[:, :, face])
        # the lower lip above the upper lip in a view's image (what the head-frame check
        # cannot see where the views disagree: a track stuck on a dot above the mouth)
        if "P1" in markers and "P3" in markers:
            crossed = _lips_crossed_in_views(group, obs, R, t, markers.index("P1"),
                                             markers.index("P3"))
            reasons["lips_crossed"] += _count(crossed.any(axis=0), lo_c, hi_c)
            bad[:, :, markers.index("P3")] |= crossed
    dev = np.nan_to_num(dev)

    # 1. the views disagree: blame the view farther from where it should be
    worse = dev >= 2.0 * dev[::-1]
    neither = ~worse[0] & ~worse[1]
    blame = disagree[None] & (worse | neither[None])
    sure = bad & ~bad[::-1]                     # wrong by another check, the other view not
    blame = np.where(disagree[None] & sure.any(axis=0)[None], sure, blame)
    unblamed = bad.copy()
    bad |= blame
    # what the residual alone blames (re-judged where a swap move below changes the pair)
    blamed = blame & ~unblamed
    # ... unless one view's position is another marker's in the other view: a swap there
    whose = None
    if np.isfinite(R[:, 0, 0]).any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            centre = np.nanmedian(head, axis=0) if g is None else g.centre_heads
        expected = _interpolate(head, np.isfinite(head[..., 0]), s.max_predict_gap)
        expected = to_world_frame(np.where(np.isfinite(expected), expected, centre[None]), R, t)
        swapped, whose = _on_another_markers_dot(group, obs, observed, disagree, expected,
                                                 s.max_residual_px, s.swap_mm)
        bad |= swapped
        # the marker whose dot a view's other column holds there (the other view agrees with
        # it) is wrong in that view, where its views disagree: blamed there, not in the other
        # view (scene 1616's left P2b on P3's dot, the left P3 on a stray dot near where a
        # prediction over a 24-frame gap put it, the right P3 right); only over
        # SWAP_RUN frames in a row (two wrong positions agree in a single frame by chance)
        kk, ff, aa = np.nonzero(swapped & (whose >= 0))
        hh = whose[kk, ff, aa]
        mine = disagree[ff, hh] & ~manual[kk, ff, hh]
        if mine.any():
            key = (kk * m + aa) * m + hh
            order = np.lexsort((ff, key))
            kk, ff, aa, hh, key = kk[order], ff[order], aa[order], hh[order], key[order]
            start = np.r_[True, (np.diff(ff) != 1) | (np.diff(key) != 0)]
            run = np.cumsum(start)
            mine = mine[order] & (np.bincount(run)[run] >= SWAP_RUN)
        kk, ff, hh = kk[mine], ff[mine], hh[mine]
        bad[kk, ff, hh] = True
        bad[1 - kk, ff, hh] = unblamed[1 - kk, ff, hh]
        blamed &= ~swapped
        blamed[kk, ff, hh] = False
        dev[kk, ff, hh] = np.inf                    # and the head-frame checks' blame too
        reasons["swapped"] = _count(swapped.any(axis=0), lo_c, hi_c)

    # 2. the face in the head frame
    before_face = bad.copy()
    if face and np.isfinite(R[:, 0, 0]).any():
        # a mouth corner that the two views rarely see together, far from where its mirror
        # corner's place puts it: a wrong dot on the other view's epipolar line
        off_mirror = _far_from_mirror(head, bad.any(axis=0), markers, s.mirror_mm)
        reasons["mirror"] = _count(off_mirror & ~bad.any(axis=0), lo_c, hi_c)
        rare = np.argmin(seen_counts, axis=0)           # the view that sees it least
        for k in range(len(views)):
            bad[k] |= off_mirror & (rare == k)[None]
        head = _single_view_points(head, obs, observed, group, R, t, markers, s,
                                   exclude=bad.any(axis=0),
                                   centre=None if g is None else g.centre_heads)
    if face and np.isfinite(head).any():
        hf = head[:, face]
        if g is not None and g.stop == "face":
            return hf[lo_c:hi_c]
        seen = np.isfinite(hf[..., 0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            centre = np.nanmedian(hf, axis=0, keepdims=True) if g is None else g.centre_face
        region = np.linalg.norm(hf - centre, axis=-1) > s.region_mm
        jump = _jumps(hf, fps, s)
        step = np.linalg.norm(np.diff(hf, axis=0), axis=-1) * fps
        fast = np.zeros_like(jump)
        fast[1:] |= step > s.max_speed_mm_s
        fast[:-1] |= step > s.max_speed_mm_s
        fast &= jump | region                      # of the two ends, the one off its median
        crossed = np.zeros_like(jump)
        if "P1" in markers and "P3" in markers:
            p1, p3 = face.index(markers.index("P1")), face.index(markers.index("P3"))
            above = hf[:, p3, 1] > hf[:, p1, 1] + 1.0
            crossed[:, p3] = above
        for name, hit in (("jump", jump), ("speed", fast), ("region", region),
                          ("lips_crossed", crossed)):
            hit &= seen
            reasons[name] = _count(hit, lo_c, hi_c)
            for k in range(len(views)):
                bad[k][:, face] |= hit & (dev[k][:, face] >= 0.5 * dev[1 - k][:, face])

    if g is not None and g.stop == "face":
        return None
    blamed &= ~(bad & ~before_face)
    # 3. look again where a view is bad or missing but the other saw the marker well
    refound = dict.fromkeys(views, 0)
    relinked = dict.fromkeys(views, 0)
    given_back = dict.fromkeys(views, 0)
    took = np.zeros_like(bad)
    own = observed & ~bad                               # what each view's own track holds
    # a column of a view on another marker's dot for a run of frames (the swap test), where
    # that view's column of the marker is missing or doubtful: the dot is given to the
    # marker, as a re-find (scene 539's left P2b, which that view never sees, on P3's dot
    # for 270 frames, P3 missing or on other dots there: its typical dot in that view was
    # theirs, so a re-find on its own dot did not look like it)
    moves = _swap_moves(whose, observed, bad, manual, SWAP_RUN) if whose is not None else []
    was_uv = {views[k]: out_uv[views[k]].copy() for k in {mv[0] for mv in moves}}
    was_fl = {v: out_fl[v].copy() for v in was_uv}
    for k, f, src, _ in moves:                  # (a swap both ways moves both columns)
        v = views[k]
        out_uv[v][f, src] = np.nan
        out_fl[v][f, src] = MISSING
        vacated[k][f, src] = True
        obs[k, f, src] = np.nan
        observed[k, f, src] = False
        bad[k, f, src] = False
    for k, f, src, dst in moves:
        v = views[k]
        out_uv[v][f, dst] = was_uv[v][f, src]
        out_fl[v][f, dst] = was_fl[v][f, src] & np.uint8(~(UNCERTAIN | DOUBTFUL) & 0xFF)
        vacated[k][f, dst] = False
        obs[k, f, dst] = was_uv[v][f, src]
        observed[k, f, dst] = True
        bad[k, f, dst] = False
        took[k, f, dst] = True
        given_back[v] += int(((f >= lo_c) & (f < hi_c)).sum())
    if moves:
        _rejudge_partners(moves, obs, blamed, bad, group, s.max_residual_px)
    pred_world = None
    if np.isfinite(head).any():
        good = np.isfinite(head[..., 0]) & ~bad.any(axis=0)
        pred_head = _interpolate(np.where(good[..., None], head, np.nan), good, s.max_predict_gap)
        pred_world = to_world_frame(pred_head, R, t)
    # where to look for a marker in a view: its prediction, or for a helmet point the
    # pose's place for it (the helmet is rigid: scene 9005's right R10, on its dot in 173-175
    # only, held it in 173 alone, the right P2 on it in 174-175; no prediction from one
    # frame), in a view whose own track holds it in a confirming run's frames at least (not
    # one that cannot see it: scene 8540's right R10, behind the face)
    find_world = pred_world
    if pred_world is not None and len(refs) >= 3:
        at = pred_head.copy()
        at[:, refs] = np.where(np.isfinite(at[:, refs]), at[:, refs], model[None])
        find_world = to_world_frame(at, R, t)
    # each marker's typical dot in each view (a glint is not re-found: appearance)
    # (a block's is found once, in its "typical" pass, and handed to its last: _Block.looks)
    held = None if g is None else g.looks
    looks = ViewLooks.of(out_uv, out_fl, dets, markers, fps=fps,
                         windows=None if held is None else held.get("windows")
                         ) if dets is not None else None
    if held is not None and looks is not None:
        held["windows"] = looks.windows
    if dets is not None and pred_world is not None:
        res_before = res
        is_ref = np.isin(np.arange(m), refs)
        is_face = np.isin(np.arange(m), face)
        face_cols = np.asarray(face, dtype=int)
        ref_cols = np.asarray(refs, dtype=int)
        for k, v in enumerate(views):
            o = 1 - k
            # where each face marker and helmet point the other view holds well is, in
            # this view: on that view's ray, its prediction's place (the pose's for a
            # helmet point)
            expect = np.full((n, m, 2), np.nan)
            ff, cc = np.nonzero(observed[o] & ~bad[o] & (is_face | is_ref)[None] &
                                np.isfinite(find_world[..., 0]))
            if ff.size:
                expect[ff, cc] = group.cameras[k].project(_closest_on_ray(
                    group.cameras[o], obs[o, ff, cc], find_world[ff, cc]))
            want = (bad[k] | ~observed[k]) & observed[o] & ~bad[o] & ~manual[k] & \
                (np.isfinite(pred_world[..., 0]) |
                 (np.isfinite(find_world[..., 0]) &
                  ((seen_counts[k] >= shortest) & can_see[k])[None]))
            fr, mk = np.nonzero(want)
            if fr.size == 0:
                continue
            other = obs[o, fr, mk]
            on_ray = _closest_on_ray(group.cameras[o], other, find_world[fr, mk])
            guess = group.cameras[k].project(on_ray)
            for i in range(fr.size):
                f, j = fr[i], mk[i]
                d = np.asarray(dets[v][f]) if f < len(dets[v]) else np.zeros((0, 2))
                if d.size == 0:
                    continue
                dist = np.linalg.norm(d - guess[i], axis=1)
                cand = dist <= s.refind_px
                # a dot another marker holds doubtfully may be this one's (a swap) farther
                # from the prediction: the other view's ray decides below
                held = bad[k, f] & observed[k, f] & ~manual[k, f] & ~took[k, f]
                held[j] = False
                if held.any():
                    on_held = np.linalg.norm(d[:, None] - obs[k, f, held][None], axis=2) < 0.5
                    cand |= on_held.any(axis=1) & (dist <= s.reclaim_px)
                near = np.flatnonzero(cand)
                if looks is not None and near.size:
                    near = near[looks.fits(v, f, j, near)]
                if is_ref[j] and near.size and np.isfinite(helmet_area[k]):
                    area = np.asarray(dets[v].looks(f))["area"][near].astype(float)
                    keep = (area == 0) | (area >= HELMET_AREA_SHARE * helmet_area[k])
                    near, area = near[keep], area[keep]
                    if looks is not None and near.size:
                        near = near[~_face_dots_held(looks, v, f, d, near, area, obs[k, f],
                                                     face_cols, helmet_area[k])]
                if near.size == 0:
                    continue
                pair = np.empty((2, near.size, 2))
                pair[k] = d[near]
                pair[o] = other[i]
                _, r = reproject_residuals(group, pair)
                # a dot that pairs better with a marker of the other kind (helmet, face)
                # the other view holds well is that marker's: a helmet point hidden behind
                # a face marker (issue814's right R10, behind the head from there, on P2's
                # dot seen edge-on: 1.2-1.9 px with the left R10, 0.05-0.3 px with the left
                # P2; the right P2's own re-find stopped by R10's fill on it), a mouth
                # corner turned away beside a helmet point (scene 745's right P2 on R10's
                # dot: 0.7-1.8 px with the left P2, 0.07-0.14 px with the left R10)
                kind = face_cols if is_ref[j] else ref_cols if is_face[j] else face_cols[:0]
                kind = kind[np.isfinite(expect[f, kind, 0])]
                if kind.size:
                    r = np.where(_pairs_better_with(group, k, d[near], obs[o, f, kind],
                                                    expect[f, kind], r, s.max_residual_px,
                                                    s.refind_px), np.nan, r)
                best = int(np.argmin(np.where(np.isfinite(r), r, np.inf)))
                if not r[best] <= s.max_residual_px:
                    continue
                taken = out_uv[v][f]
                clash = np.linalg.norm(taken - d[near[best]], axis=1) < 0.5
                clash[j] = False
                # a marker doubtful here, or whose views disagree there while this one's
                # agree, holds the dot wrongly (scene 3233's right P2 on P3's dot, 8.85 px
                # from the left P2, 0.07 px from the left P3)
                # ... unless its own views agree on the dot better than this pair does
                # (scene issue826's right R10 under P2, doubtful as a rarely held helmet
                # point 0.56 px off its projection: 0.36 px with the left R10, 1.09 with P2)
                with np.errstate(invalid="ignore"):
                    yields = (bad[k, f] | (res_before[f] > s.max_residual_px)) & \
                        ~manual[k, f] & ~took[k, f] & ~(res_before[f] < r[best])
                if (clash & ~yields).any():
                    continue                        # that dot is another marker's
                # a marker doubtful in this view on the dot this one's other view and 3D
                # path explain took it (a swap): it gives the dot back
                for h in np.flatnonzero(clash):
                    out_uv[v][f, h] = np.nan
                    out_fl[v][f, h] = MISSING
                    obs[k, f, h] = np.nan
                    observed[k, f, h] = False
                    bad[k, f, h] = False
                    given_back[v] += int(lo_c <= f < hi_c)
                was = bool(observed[k, f, j])
                out_uv[v][f, j] = d[near[best]]
                out_fl[v][f, j] = out_fl[v][f, j] & np.uint8(~(MISSING | FILLED | DOUBTFUL) & 0xFF)
                bad[k, f, j] = False
                took[k, f, j] = True
                obs[k, f, j] = d[near[best]]
                observed[k, f, j] = True
                if was:
                    relinked[v] += int(lo_c <= f < hi_c)
                else:
                    refound[v] += int(lo_c <= f < hi_c)
        world, res = reproject_residuals(group, obs)
    reasons["given_back"] = sum(given_back.values())
    if g is not None and g.stop == "typical":
        return res[lo_c:hi_c, face][(observed.all(axis=0) & ~bad.any(axis=0))[lo_c:hi_c, face]]
    if took.any() and rel is not None:
        # a re-found dot on the other view's ray but at a depth the other face markers do
        # not put the marker at (scene 3233's right P2 on a dot 16 px from its own, along
        # the epipolar line: 0.3-0.5 px residual)
        ok_world = np.where((res <= s.max_residual_px)[..., None], world, np.nan)
        head_now = to_head_frame(ok_world, R, t)
        fr = np.flatnonzero(took.any(axis=(0, 2)))           # the frames with a re-find
        off = np.zeros_like(took[:, :, face])
        off[:, fr], _ = _face_model_failures(
            group, obs[:, fr], {v: out_uv[v][fr] for v in views},
            {v: out_fl[v][fr] for v in views}, head_now[fr], R[fr], t[fr], face, markers,
            observed[:, fr], s, rel=rel)
        off &= took[:, :, face]
        reasons["face_model"] += _count(off.any(axis=0) & ~bad[:, :, face].any(axis=0),
                                        lo_c, hi_c)
        bad[:, :, face] |= off
        # ... or a rarely seen mouth corner re-found far from its mirror's place
        far = _far_from_mirror(head_now, bad.any(axis=0), markers, s.mirror_mm)[None] & took
        reasons["mirror"] += _count(far.any(axis=0) & ~bad.any(axis=0), lo_c, hi_c)
        bad |= far
        # ... and a position of the view's own track next to a re-find of the marker in that
        # view that jumps off the head-frame path the re-finds now give (before them the
        # running median was of the track's wrong dots alone: scene 468's right P2 on a dot
        # 11 px off along the epipolar line in frames 324 and 327, re-found on its own in
        # 328-329, 6.5 mm off in 3D)
        jump_now = _jumps(head_now[:, face], fps, s) & np.isfinite(head_now[:, face, 0])
        reach = max(1, int(round(s.window * float(fps) / NOMINAL_FPS)) // 2)
        for k in range(len(views)):
            near = took[k][:, face].copy()
            for d in range(1, reach + 1):
                near[d:] |= took[k][:-d, face]
                near[:-d] |= took[k][d:, face]
            hit = jump_now & near & observed[k][:, face] & ~took[k][:, face] & \
                ~bad[k][:, face] & ~manual[k][:, face]
            reasons["jump"] += _count(hit & ~bad[:, :, face].any(axis=0), lo_c, hi_c)
            bad[k][:, face] |= hit
    if rel is not None:
        head_now = to_head_frame(np.where((res <= s.max_residual_px)[..., None], world, np.nan),
                                 R, t)
        # a doubtful face marker's dot where the pose projects a helmet point, off the
        # marker's path: the helmet point's (scene 582's right P2, its own dot undetected
        # in 4 frames, on R10's 0.2-0.3 px off R10's projection, 9 mm along the left P2's
        # ray from its path, re-found on its own dot in the frames between)
        rate = max(NOMINAL_FPS / float(fps), 1.0)
        lost = _off_path_on_helmet_dots(group, obs, observed, bad, head_now, R, t, model,
                                        refs, face, s.jump_mm * rate, s.max_predict_gap,
                                        s.max_residual_px)
        lost &= ~manual
        if lost.any():
            for k, v in enumerate(views):
                out_uv[v][lost[k]] = np.nan
                out_fl[v][lost[k]] = MISSING
            obs[lost] = np.nan
            observed &= ~lost
            bad &= ~lost
            vacated |= lost
            reasons["helmet_face_dot"] += _count(lost.any(axis=0), lo_c, hi_c)
            world, res = reproject_residuals(group, obs)
    if took.any():
        typical = g.typical if g is not None else \
            res[:, face][(observed.all(axis=0) & ~bad.any(axis=0))[:, face]] if face else res[:0]
        unconfirmed = _unconfirmed(took & _far_from_own(own, fps, s.confirm_frames), res,
                                   typical, fps, s)
        # a view whose own track never held the marker (it cannot see it from there: a
        # mouth corner turned away) confirms no re-find of it, however long the run
        shortest = max(1, int(round(s.confirm_run * float(fps) / NOMINAL_FPS)))
        unconfirmed |= took & (seen_counts < shortest)[:, None, :]
        reasons["unconfirmed"] = _count(unconfirmed.any(axis=0), lo_c, hi_c)
        bad |= unconfirmed

    # a fill guessed across a curving movement (judged on the 2D spline: the 3D prediction
    # below interpolates as straight a path)
    filled = np.stack([((out_fl[v] & FILLED) != 0) & np.isfinite(out_uv[v][..., 0])
                       for v in views])
    bent = np.stack([bent_fills(out_uv[v], filled[k]) | turning_fills(out_uv[v], observed[k],
                                                                      filled[k])
                     for k, v in enumerate(views)])
    # ... or across a movement the other view measured far from the straight line between
    # the gap's ends (the marker went out and back inside the gap: scene 160's chin, 4.5 px)
    seen_well = np.where((observed & ~bad)[..., None], obs, np.nan)
    bent |= np.stack([bent_fills(seen_well[1 - k], filled[k], bend_px=OTHER_VIEW_BEND_PX)
                      for k in range(len(views))])
    # a gap of one view that the other saw: filled on the other view's ray
    if pred_world is not None:
        shift = _fill_from_the_other_view(group, out_uv, out_fl, obs, observed & ~bad,
                                          manual, pred_world)
        reasons["filled_from_other_view"] = _count(np.isfinite(shift).any(axis=0), lo_c, hi_c)
        # ... where the spline was farther from the ray than a fill may bend: the other
        # view shows it that wrong, and the depth along the ray is only the straight 3D
        # prediction's (scene 553's left chin, moved 2.6 px, left 3.1 px off along the ray)
        with np.errstate(invalid="ignore"):
            far = shift > FILL_BEND_PX
        bent |= np.stack([doubtful_fill_runs(filled[k], far[k]) for k in range(len(views))])
    # a filled position (interpolated) the other view contradicts
    if filled.any():
        both = np.stack([np.where((observed[k] | filled[k])[..., None], out_uv[v], np.nan)
                         for k, v in enumerate(views)])
        _, res_all = reproject_residuals(group, both)
        bad |= filled & (res_all > s.max_residual_px)[None]
        reasons["residual"] += _count(filled.any(axis=0) & (res_all > s.max_residual_px),
                                      lo_c, hi_c)
    # a track that steps away from its path and back (what one view alone can show)
    exc = np.stack([excursions(out_uv[v], observed[k]) for k, v in enumerate(views)])
    reasons["excursion"] = _count((exc & ~bad).any(axis=0), lo_c, hi_c)
    bad |= exc
    # a marker that flickers: a brief sighting between gaps, or an ambiguous match on its
    # return from a gap, cannot be confirmed
    brief = np.stack([brief_sightings(observed[k]) | sparse_sightings(observed[k]) |
                      uncertain_returns(observed[k], (out_fl[v] & UNCERTAIN) != 0)
                      for k, v in enumerate(views)])
    reasons["brief"] = _count((brief & ~bad).any(axis=0), lo_c, hi_c)
    bad |= brief
    # a fill guessed across a curving movement, or interpolated from a doubtful position
    reasons["bent_fill"] = _count((bent & ~bad).any(axis=0), lo_c, hi_c)
    bad |= bent
    # a dot that does not look like the marker's own (a glint, a tooth's edge); before its
    # neighbours are judged: a fill between two such positions is no better (rig 333's
    # right chin, on a highlight in 19 frames and filled between them in 12)
    if looks is not None:
        odd = np.stack([looks.odd(v, out_uv[v], out_fl[v]) for v in views])
        reasons["appearance"] = _count((odd & ~bad).any(axis=0), lo_c, hi_c)
        bad |= odd
    # the lower lip and the chin ride the jaw: where their distance in a view's image is off
    # its median (over the frames both views agree on both), a lip or chin position that
    # view alone measures (nothing triangulates it) is doubtful, unless the other of the
    # two is doubtful there already (rig 333: the right chin on a highlight 12 px above its
    # dot, which the left view never sees)
    if "P3" in markers and "P4" in markers:
        jaw = [markers.index("P3"), markers.index("P4")]
        with np.errstate(invalid="ignore"):
            agreed = (res[:, jaw] <= s.max_residual_px).all(axis=1)
        for k in range(len(views)):
            lone = observed[k][:, jaw] & ~observed[len(views) - 1 - k][:, jaw]
            if lone.any():
                hit = jaw_span_outliers(obs[k][:, jaw[0]], obs[k][:, jaw[1]],
                                        trusted=agreed)[:, None] & lone
                hit &= ~bad[k][:, jaw].any(axis=1)[:, None]
                reasons["jaw_span"] += _count(hit.any(axis=1), lo_c, hi_c)
                bad[k][:, jaw] |= hit
    # a doubtful position's neighbours in the same run of the track, fills and positions the
    # other view only loosely confirms, up to the first it confirms: the track stayed on
    # the dot it took (scene 715's right P2 back from a gap on a dot 10 px off, its next
    # measured position 1.64 px from the left P2 where the consistent ones are 0.07)
    if face:
        typical_res = g.typical if g is not None else \
            res[:, face][(observed.all(axis=0) & ~bad.any(axis=0))[:, face]]
        typical_res = typical_res[np.isfinite(typical_res)]
        if typical_res.size:
            # (a tenth of the residual limit at least: noiseless positions confirm nothing)
            limit = max(s.confirm_residual * float(np.median(typical_res)),
                        0.1 * s.max_residual_px)
            loose = np.isfinite(res) & (res > limit)
            # ... and a return from a gap that the other view only loosely confirms, with
            # its run: nothing held the track to its dot across the gap (scene 454's right
            # P2 back after 23 frames on a dot 11 px off along the epipolar line, 0.6-0.9 px
            # from the left P2 where its consistent positions are 0.06)
            lead = None if g is None else g.gaps_before     # gaps begun before the block
            back = np.stack([returns_from_gaps(observed[k], earlier=None if lead is None
                                               else lead[k]) & loose
                             for k in range(len(views))])
            along = np.stack([_along_doubt((bad[k] | back[k]) & observed[k], filled[k],
                                           observed[k] & loose) for k in range(len(views))])
            reasons["loose_run"] = _count((along & ~bad).any(axis=0), lo_c, hi_c)
            bad |= along
            reasons["loose_return"] = _count((back & ~bad).any(axis=0), lo_c, hi_c)
            bad |= back
            # ... and a position the other view cannot confirm (it measures nothing there)
            # between two doubtful ones of the run, fewer frames apart than a run that
            # confirms itself (confirm_run), with nothing confirmed between (scene 502's
            # right P2 on a dot 15 px off in frames 90-95, doubtful in 90 and 92 but not in
            # 91, where the left P2 was filled)
            unconfirmable = observed & ~np.isfinite(res)[None]
            span = max(1, int(round(s.confirm_run * float(fps) / NOMINAL_FPS)))
            between = np.stack([_between_doubt(bad[k] & observed[k],
                                               (observed[k] & loose) | filled[k] |
                                               unconfirmable[k], span) & observed[k]
                                for k in range(len(views))])
            reasons["between_doubtful"] = _count((between & ~bad).any(axis=0), lo_c, hi_c)
            bad |= between
    # a fill where the other view's measured position is doubtful: the other view cannot
    # check it, and what failed there was the pair's 3D point, one half of it this guess
    # (a corner out and back 10 mm inside a 4-frame gap: the face model blamed the other
    # view's position, which measured it, and left the fill, 13 px off)
    unchecked = filled & (bad & observed)[::-1]
    reasons["unchecked_fill"] = _count((unchecked & ~bad).any(axis=0), lo_c, hi_c)
    bad |= unchecked
    nxt = np.stack([fills_from_doubtful(filled[k], (bad[k] & observed[k]) | vacated[k])
                    for k in range(len(views))])
    reasons["next_to_doubtful"] = _count((nxt & ~bad).any(axis=0), lo_c, hi_c)
    bad |= nxt
    # a filled run is one guess: doubtful in one frame, doubtful whole
    runs = np.stack([doubtful_fill_runs(filled[k], bad[k]) for k in range(len(views))])
    reasons["fill_run"] = _count((runs & ~bad).any(axis=0), lo_c, hi_c)
    bad |= runs
    bad &= ~manual
    for k, v in enumerate(views):
        out_fl[v][bad[k] & np.isfinite(out_uv[v][..., 0])] |= DOUBTFUL
    doubtful = np.zeros((n, m), bool)
    for v in views:
        doubtful |= (out_fl[v] & DOUBTFUL) != 0
    return StereoCheck(uv=out_uv, flags=out_fl, residual_px=res, doubtful=doubtful,
                       refound=refound, relinked=relinked, reasons=reasons)
