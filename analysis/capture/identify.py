"""Marker identities from the helmet's geometry and the mouth dots' layout.

Without hand labels, R1..R15 are found among one frame's dots from the
session's helmet geometry on any rig (:mod:`analysis.capture.helmet_id`) and the fiducials P1..P4,
P2b are named by their layout (Fig. 2 of the paper). Along the tracks, a
per-frame DLT projection of the helmet (:func:`batched_dlt`) recovers helmet
points the tracker lost (:func:`recover_reference_points`) and exposes
identities that do not move with the helmet (:func:`nonrigid_reference_points`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from analysis.capture.detect import DetectionSettings
from analysis.capture.helmet_frame import TYPICAL_MOUTH_MM, head_frame, session_head_frame
from analysis.errors import WorkbenchError
from analysis.markers import FACE_MARKERS

_BIG = 1e9


def batched_dlt(points3d: np.ndarray, points2d: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Projection matrices of many frames at once by the normalised DLT.

    Parameters
    ----------
    points3d : (n, 3) ndarray
        World points (mm), the same in every frame.
    points2d : (n_frames, n, 2) ndarray
        Their pixels per frame.
    observed : (n_frames, n) bool ndarray
        Which points each frame's fit uses (at least six, not coplanar).

    Returns
    -------
    (n_frames, 3, 4) ndarray
        ``P`` per frame, up to scale (NaN rows where the fit is undefined).
    """
    X = np.asarray(points3d, float)
    x = np.where(observed[..., None], np.asarray(points2d, float), 0.0)
    w = observed.astype(float)
    c3 = X.mean(axis=0)
    s3 = np.sqrt(3) / np.mean(np.linalg.norm(X - c3, axis=1))
    Xh = np.c_[(X - c3) * s3, np.ones(len(X))]                       # (n, 4)
    cnt = np.maximum(w.sum(axis=1), 1)
    c2 = x.sum(axis=1) / cnt[:, None]                                 # (F, 2)
    spread = (np.linalg.norm(x - c2[:, None], axis=2) * w).sum(axis=1) / cnt
    s2 = np.sqrt(2) / np.where(spread > 0, spread, 1.0)
    xn = (x - c2[:, None]) * s2[:, None, None] * w[..., None]
    F, n = w.shape
    A = np.zeros((F, 2 * n, 12))
    A[:, 0::2, 0:4] = Xh * w[..., None]
    A[:, 0::2, 8:12] = -xn[..., 0:1] * Xh
    A[:, 1::2, 4:8] = Xh * w[..., None]
    A[:, 1::2, 8:12] = -xn[..., 1:2] * Xh
    Pn = np.linalg.svd(A)[2][:, -1].reshape(F, 3, 4)
    T3 = np.diag([s3, s3, s3, 1.0])
    T3[:3, 3] = -s3 * c3
    T2inv = np.zeros((F, 3, 3))
    T2inv[:, 0, 0] = T2inv[:, 1, 1] = 1 / s2
    T2inv[:, :2, 2] = c2
    T2inv[:, 2, 2] = 1
    return T2inv @ Pn @ T3


def recover_reference_points(uv: np.ndarray, flags: np.ndarray, dets: list[np.ndarray],
                             reference3d: np.ndarray, *, radius: float = 3.0,
                             min_points: int = 8, max_rms: float = 1.5, copy: bool = True,
                             block: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Find rigidly attached markers the tracker lost, from the ones it holds.

    In each frame where some reference markers (known 3D positions on the
    helmet) are missing and at least `min_points` are tracked, a projection
    matrix is fitted to the tracked ones (DLT); each missing one is then taken
    as the free detection within `radius` of its projection. This recovers a
    helmet point hidden in the labelled frame, or lost for long.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) ndarray
    flags : (n_frames, n_markers) uint8 ndarray
    dets : sequence of (n_i, 2) ndarray
        Detections per frame (a list or :class:`~analysis.capture.tracking.FrameDots`).
    reference3d : (n_markers, 3) ndarray
        Helmet coordinates (mm) of the reference markers, NaN rows for the others.
    radius, min_points, max_rms : float, int, float
        Acceptance distance (px); least tracked reference markers; largest
        RMS residual (px) of the fitted projection.
    block : int
        Frames fitted at a time (the answer does not depend on it).

    Returns
    -------
    uv, flags : copies with the recovered positions (flag 0: observed); with
        ``copy=False`` the arrays given, changed in place.
    """
    if copy:
        uv, flags = uv.copy(), flags.copy()
    ref = np.flatnonzero(np.isfinite(np.asarray(reference3d, float)[:, 0]))
    if ref.size <= min_points:
        return uv, flags
    X = np.asarray(reference3d, float)[ref]
    have = np.isfinite(uv[:, ref, 0])
    todo_all = np.flatnonzero((have.sum(axis=1) >= min_points) & ~have.all(axis=1))
    Xh = np.c_[X, np.ones(len(X))]
    # each frame's fit is its own: `block` frames at a time keeps the fits' memory that of
    # a block, however long the recording
    for a in range(0, todo_all.size, block):
        todo = todo_all[a:a + block]
        _recover_frames(uv, flags, dets, todo, have[todo], ref, X, Xh, radius, max_rms)
    return uv, flags


def _recover_frames(uv, flags, dets, todo, have, ref, X, Xh, radius, max_rms) -> None:
    """:func:`recover_reference_points` in frames `todo` (`have`: their tracked reference
    markers), in place."""
    P = batched_dlt(X, uv[todo][:, ref], have)
    h = np.einsum("fij,nj->fni", P, Xh)
    with np.errstate(all="ignore"):
        proj = h[..., :2] / h[..., 2:3]
        sq = np.where(have, np.sum((proj - uv[todo][:, ref]) ** 2, axis=2), 0.0)
        rms = np.sqrt(sq.sum(axis=1) / have.sum(axis=1))
    for f, pr, obs in zip(todo[rms <= max_rms], proj[rms <= max_rms], have[rms <= max_rms]):
        d = dets[f]
        if d.shape[0] == 0:
            continue
        lost = np.flatnonzero(~obs)
        dist = np.linalg.norm(pr[lost][:, None] - d[None], axis=2)
        taken = uv[f][np.isfinite(uv[f, :, 0])]
        if taken.size:
            used = np.linalg.norm(d[:, None] - taken[None], axis=2).min(axis=1) <= 1.0
            dist[:, used] = np.inf
        near = dist.min(axis=1) <= radius
        if not near.any():
            continue
        rows, cols = linear_sum_assignment(np.where(np.isfinite(dist), dist, _BIG))
        ok = dist[rows, cols] <= radius
        uv[f, ref[lost[rows[ok]]]] = d[cols[ok]]
        flags[f, ref[lost[rows[ok]]]] = 0


def nonrigid_reference_points(uv, reference3d: np.ndarray, *, min_points: int = 8,
                              max_residual: float = 3.0, share: float = 0.1,
                              n_frames: int = 40, rows: int = 16384) -> np.ndarray:
    """Reference markers whose tracks do not move with the helmet.

    In up to `n_frames` frames with more than `min_points` tracked reference
    markers, each one is predicted by a projection matrix (DLT) fitted to the
    others; a marker whose prediction misses its track by more than
    `max_residual` pixels in more than `share` of those frames is not on the
    helmet: its identity is wrong (e.g. a mouth dot taken for a hidden helmet
    point). The failing marker farthest off on average is set aside and the
    test repeated, so one wrong marker does not condemn the others through
    their fits.

    Parameters
    ----------
    uv : (n_frames, n_markers, 2) array
        One view's tracks: an ndarray, or anything indexed by a slice of rows and
        columns as one (a :class:`~analysis.capture.track_file.FileField`), read `rows`
        frames at a time (the frames are chosen from the reference markers' columns,
        then only theirs are read whole).
    reference3d : (n_markers, 3) ndarray
        The helmet's points (NaN: not a reference marker).

    Returns
    -------
    (n_markers,) bool ndarray
        True for the reference markers that fail.
    """
    X_all = np.asarray(reference3d, float)
    bad = np.zeros(uv.shape[1], dtype=bool)
    while True:
        ref = np.flatnonzero(np.isfinite(X_all[:, 0]) & ~bad)
        if ref.size <= min_points:
            return bad
        X = X_all[ref]
        frames = _frames_with_points(uv, ref, min_points, n_frames, rows)
        part = (np.concatenate([np.asarray(uv[f:f + 1, ref]) for f in frames.tolist()])
                if frames.size else np.zeros((0, ref.size, 2)))
        have = np.isfinite(part[..., 0])
        fi, ii = np.nonzero(have)                    # every (frame, left-out marker) pair
        if fi.size == 0:
            return bad
        mask = have[fi].copy()
        mask[np.arange(fi.size), ii] = False
        P = batched_dlt(X, part[fi], mask)
        h = np.einsum("kij,kj->ki", P, np.c_[X[ii], np.ones(ii.size)])
        with np.errstate(all="ignore"):
            r = np.linalg.norm(h[:, :2] / h[:, 2:3] - part[fi, ii], axis=1)
        r = np.where(np.isfinite(r), r, np.inf)
        seen = np.bincount(ii, minlength=ref.size)
        miss = np.bincount(ii, r > max_residual, ref.size)
        total = np.bincount(ii, np.minimum(r, 1e3), ref.size)
        rate = miss / np.maximum(seen, 1)
        failing = np.flatnonzero(rate > share)
        if failing.size == 0:
            return bad
        # set aside the one farthest off on average: the others may fail only through it
        bad[ref[failing[np.argmax(total[failing] / seen[failing])]]] = True


def _frames_with_points(uv, ref: np.ndarray, min_points: int, n_frames: int, rows: int
                        ) -> np.ndarray:
    """The frames of `uv` with more than `min_points` of columns `ref` tracked, at most
    `n_frames` of them spread evenly over those (as
    ``frames[np.linspace(0, frames.size - 1, n_frames).astype(int)]``), counted and then
    picked `rows` frames at a time."""
    n = uv.shape[0]

    def enough(a: int) -> np.ndarray:
        return np.isfinite(np.asarray(uv[a:a + rows, ref])[..., 0]).sum(axis=1) > min_points

    count = sum(int(enough(a).sum()) for a in range(0, n, rows))
    want = (np.linspace(0, count - 1, n_frames).astype(int) if count > n_frames
            else np.arange(count))
    out, before = [], 0
    for a in range(0, n, rows):
        got = np.flatnonzero(enough(a))
        k = want[(want >= before) & (want < before + got.size)] - before
        out.append(a + got[k])
        before += got.size
    return np.concatenate(out) if out else np.zeros(0, int)


MOUTH_RADIUS_MM = 50.0
"""How far from the mouth's middle dot a fiducial may be (P1..P4 span about 55 mm)."""

SMALLEST_DOT_MM = 3.5
"""The smallest painted dot's diameter expected on the face, mm (the simulator draws
3.6-5.4 mm)."""


def mouth_projection(camera) -> tuple[np.ndarray, float, float]:
    """Where the typical mouth's middle projects, and the image scale there.

    Parameters
    ----------
    camera : Camera
        A camera in the head frame (fitted to the identified helmet points).

    Returns
    -------
    centre : (2,) ndarray
        Pixels.
    px_per_mm : float
        Image displacement of 1 mm along the head's up axis at the mouth.
    px2_per_mm2 : float
        Image area of 1 mm^2 of the head's x-y plane there (the determinant of the
        projection's Jacobian): a painted dot of diameter ``d`` facing forward covers
        about ``pi (d / 2)^2`` times this, foreshortened as the camera sees it.
    """
    c = TYPICAL_MOUTH_MM.mean(axis=0)
    o, x, y = camera.project(np.array([c, c + [1.0, 0, 0], c + [0, 1.0, 0]]))
    jx, jy = x - o, y - o
    return o, float(np.linalg.norm(jy)), float(abs(jx[0] * jy[1] - jx[1] * jy[0]))


def mouth_dots(dots: np.ndarray, radius_px: float, *, most: int = 5) -> np.ndarray:
    """The mouth's dots among one view's dots that are not helmet points.

    The dot with the most others within `radius_px` (then the smallest summed distance
    to them) is taken as the mouth's middle; the dots within `radius_px` of it, at most
    `most` of them nearest first, are the mouth's.

    Parameters
    ----------
    dots : (n, 2) ndarray
    radius_px : float
        The mouth's radius in the image (:data:`MOUTH_RADIUS_MM` at the head's scale).

    Returns
    -------
    (k, 2) ndarray
        In the order of `dots`.

    Examples
    --------
    >>> mouth = [[100, 100], [120, 115], [80, 115], [100, 125], [100, 160]]
    >>> mouth_dots(np.array(mouth + [[100, 10]]), 70.0).shape
    (5, 2)
    """
    dots = np.asarray(dots, dtype=float).reshape(-1, 2)
    if dots.shape[0] <= 1:
        return dots
    d = np.linalg.norm(dots[:, None] - dots[None], axis=2)
    near = d <= radius_px
    middle = int(np.lexsort((np.where(near, d, 0).sum(axis=1), -near.sum(axis=1)))[0])
    keep = np.flatnonzero(near[middle])
    keep = keep[np.argsort(d[middle, keep], kind="stable")[:most]]
    return dots[np.sort(keep)]


MOUTH_REGION_MM = ((-55.0, 55.0), (-105.0, -15.0))
"""Where the mouth's dots are first looked for: x and y ranges (mm) of the head frame, in
the plane of the typical mouth (:data:`TYPICAL_MOUTH_MM`'s mean depth). A lip moves about
10 mm up, the chin about 25 mm down with the jaw open; the nose's highlight (about y = -7)
and the helmet bars are outside."""


def face_plane_mm(camera, uv: np.ndarray, z_mm: float | None = None) -> np.ndarray:
    """Head-frame (x, y) where each pixel's ray meets the plane z = `z_mm`.

    Parameters
    ----------
    camera : Camera
        Distortion-free, in the head frame (fitted to the helmet points).
    uv : (n, 2) ndarray
    z_mm : float, optional
        Default: the typical mouth's mean depth.

    Returns
    -------
    (n, 2) ndarray
    """
    z = float(TYPICAL_MOUTH_MM[:, 2].mean()) if z_mm is None else float(z_mm)
    uv = np.asarray(uv, float).reshape(-1, 2)
    centre = -camera.R.T @ camera.t
    rays = (camera.R.T @ np.linalg.solve(camera.K, np.c_[uv, np.ones(len(uv))].T)).T
    with np.errstate(all="ignore"):
        lam = (z - centre[2]) / rays[:, 2]
    return (centre + lam[:, None] * rays)[:, :2]


def mouth_candidates(camera, dots: np.ndarray) -> np.ndarray:
    """The dots within :data:`MOUTH_REGION_MM` (where a typical mouth lies), when there are
    at least three; else all of them (a head frame placed otherwise)."""
    dots = np.asarray(dots, float).reshape(-1, 2)
    if dots.shape[0] == 0:
        return dots
    xy = face_plane_mm(camera, dots)
    (x0, x1), (y0, y1) = MOUTH_REGION_MM
    inside = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    return dots[inside] if inside.sum() >= 3 else dots


def fiducials_by_layout(dots: np.ndarray, lateral: np.ndarray) -> dict[str, np.ndarray]:
    """Name the mouth dots of one view by their layout (Fig. 2 of the paper).

    P1 (upper lip) is the highest dot and P4 (chin) the lowest; of the others,
    the one nearest the P1-P4 line (the midline) is P3 (lower lip), and the
    rest are the mouth corners: P2 on the speaker's left, P2b on the right.

    Parameters
    ----------
    dots : (n, 2) ndarray
        The mouth dots of one image (3 to 5), (u, v) pixels.
    lateral : (2,) ndarray
        Image direction of the head frame's +x (towards the speaker's left).

    Returns
    -------
    dict
        ``{name: (u, v)}`` for the dots named.
    """
    dots = np.asarray(dots, dtype=float).reshape(-1, 2)
    if not 3 <= dots.shape[0] <= 5:
        raise WorkbenchError(f"expected 3 to 5 mouth dots to name by their layout, found "
                             f"{dots.shape[0]}")
    order = np.argsort(dots[:, 1])
    top, bottom = dots[order[0]], dots[order[-1]]
    out = {"P1": top, "P4": bottom}
    middle = dots[order[1:-1]]
    axis = (bottom - top) / max(np.linalg.norm(bottom - top), 1e-9)
    rel = middle - top
    off = rel - np.outer(rel @ axis, axis)        # offset from the midline
    k3 = int(np.argmin(np.linalg.norm(off, axis=1)))
    out["P3"] = middle[k3]
    for k in range(middle.shape[0]):
        if k != k3:
            out["P2" if off[k] @ lateral > 0 else "P2b"] = middle[k]
    return out


def identify_markers(session, *, frame: int | None = None,
                     settings: DetectionSettings | None = None) -> "Labels":
    """Automatic labels for a session without hand-placed ones.

    R1..R15 are identified among the dots of `frame` from the session's helmet
    geometry on any rig (:func:`~analysis.capture.helmet_id.identify_view`: the
    nominal placement, else a search over camera placements); the remaining
    dots where a typical mouth projects are the fiducials, named by
    :func:`fiducials_by_layout` with the head's lateral direction taken from
    the camera fitted to the reference points.

    Parameters
    ----------
    session : Session
    frame : int, optional
        Session frame recorded by every camera; default the first such frame.
    settings : DetectionSettings, optional

    Returns
    -------
    Labels
    """
    return identify_session(session, frame=frame, settings=settings)[0]


RIG_RANGE = ("cameras 0.8-1.8 m from the head, focal lengths 1100-2200 px, 60-120 degrees "
             "apart, each 25-65 degrees off the midline")
"""The rigs over which identification without labels is tested
(``benchmarks/eval_identify_rigs.py``, ``docs/identification.md``)."""


@dataclass
class Identified:
    """What :func:`identify_session_settings` found.

    Attributes
    ----------
    labels : Labels
    laterals : dict
        ``{view: (2,) ndarray}``: the image displacement of 50 mm along the head frame's
        +x (the speaker's left; :mod:`analysis.capture.helmet_frame`).
    settings : DetectionSettings
        The detection settings the labels were found with: those given, or the ones
        proposed from the helmet's scale (:func:`settings_for_scale`).
    proposal : SettingsProposal or None
        The proposal, when the settings given lost the face's dots.
    """

    labels: "Labels"
    laterals: dict[str, np.ndarray]
    settings: DetectionSettings
    proposal: object | None = None


def identify_session(session, *, frame: int | None = None,
                     settings: DetectionSettings | None = None
                     ) -> tuple["Labels", dict[str, np.ndarray]]:
    """:func:`identify_markers`, and the image direction of the head's +x per view.

    :func:`identify_session_settings` without the settings it found the labels with.

    Returns
    -------
    labels : Labels
    laterals : dict
        ``{view: (2,) ndarray}``: the image displacement of 50 mm along the
        head frame's +x (the speaker's left), which :func:`relabel_fiducials` needs.
    """
    found = identify_session_settings(session, frame=frame, settings=settings)
    return found.labels, found.laterals


def identify_session_settings(session, *, frame: int | None = None,
                              settings: DetectionSettings | None = None) -> Identified:
    """Identify the markers of a session without labels, and the settings that find them.

    R1..R15 are found from the session's own ``helmet.json`` on any rig
    (:func:`~analysis.capture.helmet_id.identify_view`: the nominal rig, else a
    search over camera placements). Without `frame`, the first frame every camera
    recorded is tried, then two more (a third and two thirds into the frames they
    share), until every view is identified. When the settings given lose the face's
    dots there (fewer than three where a typical mouth lies, or a least dot area above
    0.8 of a :data:`SMALLEST_DOT_MM` dot's at the helmet's scale), settings
    are proposed from the helmet's scale and the dots found with them
    (:func:`settings_for_scale`) and the frame is identified again with those. The
    frame whose mouth the views agree on is then chosen (:func:`_agreed_mouth_frame`).
    With settings proposed, identification is run again with them, which the next run
    (a re-track, ``visemes identify`` after ``track``) is given: the answer is the same
    either way. R1..R15 are in the head frame of :mod:`analysis.capture.helmet_frame`.

    Returns
    -------
    Identified

    Raises
    ------
    WorkbenchError
        When a view cannot be identified in any frame tried: the message says
        which frame and view to label by hand, in which video file, and how.
    """
    from analysis.session.stereo import StereoMedia

    settings = settings or DetectionSettings()
    with StereoMedia(session) as media:
        cache = _Detections(media, session)
        found = _identify_with(session, cache, frame, settings)
        # the next run (a re-track, `visemes identify` after `track`) is given the settings
        # proposed here: identifying again with them makes the answer the same either way
        # (rig 309 was identified in frame 21, then in frame 56 with the proposal)
        seen = {repr(settings)}
        while found.proposal is not None and repr(found.settings) not in seen:
            seen.add(repr(found.settings))
            try:
                again = _identify_with(session, cache, frame, found.settings)
            except WorkbenchError:
                break
            found = Identified(labels=again.labels, laterals=again.laterals,
                               settings=again.settings,
                               proposal=again.proposal or found.proposal)
            if again.proposal is None:
                break
        return found


def _identify_with(session, cache, frame: int | None, settings: DetectionSettings
                   ) -> Identified:
    """:func:`identify_session_settings` with `settings`, once (`cache`: the session's frames
    and dots)."""
    media = cache.media
    if frame is not None:
        frames = [int(frame)]
    else:
        lo = max(media.frame_range(v)[0] for v in media.views)
        hi = min(media.frame_range(v)[1] for v in media.views)
        if hi <= lo:
            raise WorkbenchError("the cameras recorded no frame in common: label the "
                                 "markers of each view by hand", path=session.folder)
        frames = sorted({lo, lo + (hi - lo) // 3, lo + 2 * (hi - lo) // 3})
    failure = None
    for f in frames:
        helmet_with = settings
        try:
            found = _identify_frame(session, cache, f, settings)
        except _ViewFailed as exc:
            failure = failure or exc
            # too few dots at the least area given (the helmet's balls 3 px wide: rig 332,
            # 1.8 m with f 1100): the helmet is looked for among smaller ones, and the
            # settings proposed from its scale are then the answer
            helmet_with = replace(settings, min_area=max(2.0, settings.min_area / 4))
            if not exc.few_dots or helmet_with.min_area >= settings.min_area:
                continue
            try:
                found = _identify_frame(session, cache, f, helmet_with)
            except _ViewFailed:
                continue
        used, proposal = settings, None
        better = settings_for_scale(cache, f, found, settings)
        if better is not None:
            try:
                found = _identify_frame(session, cache, f, better[0], hints=found[2],
                                        helmet_settings=helmet_with)
                used, proposal = better
            except _ViewFailed:
                pass
        if proposal is None and helmet_with is not settings:
            continue
        if frame is None:
            try:
                found = _agreed_mouth_frame(
                    session, cache, found, used,
                    helmet_settings=None if proposal is None else helmet_with)
            except _ViewFailed as exc:
                failure = exc
                break
        return Identified(labels=found[0], laterals=found[1], settings=used,
                          proposal=proposal)
    reason = failure.reason
    if cache.head.note():
        reason += f" ({cache.head.note()})"
    raise WorkbenchError(identify_failure_text(session, failure.view, failure.frame, reason),
                         path=session.folder)


def identify_failure_text(session, view: str, frame: int, reason: str) -> str:
    """The message of an identification that failed: what went wrong, the rigs it covers,
    and what to click (the frame, the view and its video file), or which file to write.

    When the head frame could not be derived from the helmet's own geometry, `reason` says
    so and names the ``helmet.json`` entry to add (:meth:`HeadFrame.note`)."""
    camera = getattr(session, "cameras", {}).get(view)
    video = f" ({camera.video.name})" if camera is not None and camera.video.exists() else ""
    labels = getattr(session, "labels_path", None)
    write = (f"or correct {labels}" if labels is not None and labels.is_file() else
             "or write labels.json into the session folder")
    return (f"view '{view}', frame {frame}: {reason}. Identification without labels is tested "
            f"on {RIG_RANGE} (docs/identification.md). Place the markers by hand: open the "
            f"session in the window (visemes-app {session.folder}), go to frame {frame} and "
            f"in the Tracking panel press 'Label by clicking', then click R1..R15 (at least "
            f"six) and the mouth dots in the {view} view{video}; {write} (its format: "
            f"docs/formats.md)")


class _Detections:
    """Frames and their dots, read and detected once per view, frame and settings."""

    def __init__(self, media, session) -> None:
        self.media, self.views = media, media.views
        # R1..R15 in the head frame (from the helmet's own geometry: helmet.json may be
        # measured in any frame); the cameras fitted to them are in it too
        self.head = session_head_frame(session)
        self.helmet = self.head.apply(session.helmet_array())
        self._gray: dict = {}
        self._dots: dict = {}

    def frame_range(self, view: str) -> tuple[int, int]:
        return self.media.frame_range(view)

    def gray(self, view: str, frame: int):
        key = (view, frame)
        if key not in self._gray:
            self._gray[key] = self.media.frame(view, frame, gray=True)
        return self._gray[key]

    def detected(self, view: str, frame: int, settings: DetectionSettings):
        """The :class:`~analysis.capture.detect.Dots` of a frame (None: not recorded)."""
        from analysis.capture.detect import detect_dots

        key = (view, frame, repr(settings))
        if key not in self._dots:
            gray = self.gray(view, frame)
            self._dots[key] = None if gray is None else detect_dots(gray, settings, view=view)
        return self._dots[key]

    def dots(self, view: str, frame: int, settings: DetectionSettings) -> np.ndarray | None:
        """The dots' centroids of a frame (None: not recorded)."""
        found = self.detected(view, frame, settings)
        return None if found is None else found.centroids


MOUTH_FRAMES = 9
"""Frames, spread over the recording, in which the mouth's dots are counted per view."""

STEREO_PX = 3.0
"""Largest reprojection residual (px) of a fiducial triangulated from the views that named it
in one frame, with the cameras fitted to each view's helmet points (the head frame), for
the views to agree on the mouth."""


def _agreed_mouth_frame(session, cache, found, settings: DetectionSettings, *,
                        helmet_settings: DetectionSettings | None = None):
    """The identification `found` in a frame, or in another frame where every view shows
    its usual number of mouth dots and the views agree on them, if they did not.

    A fiducial hidden in the identified frame (an occlusion, a dot lost in a shadow) left
    three dots to name by their layout, and the layout then named the wrong dots: the lower
    lip as the chin. A glint inside an open mouth adds a dot, and a glint with a hidden
    chin keeps the usual count (tuning scene 107's right view, frame 3: P3 on the glint).
    The mouth's dots are counted in :data:`MOUTH_FRAMES` frames spread over the recording
    (the helmet's projection from the identified frame sets the dots on the helmet aside:
    the head moves little); the usual count is :func:`usual_count`. Of the frames where every view
    shows its usual count, the first whose naming the views agree on is taken (every view
    names the fiducials it can show, :func:`views_name_the_mouth`, and
    :func:`mouth_disagreement`: each fiducial triangulated from the views that named it
    reprojects within :func:`stereo_tolerance`, and P1 lies above P3, P3 above P4 in the
    head frame); else `found` itself when its views agree though a count is not the usual
    one. When none agrees, the names cannot be trusted: :class:`_ViewFailed`, naming the
    frame that disagrees least and its view naming the fewest fiducials.
    """
    labels, laterals, cameras = found
    media_views = cache.views
    lo = max(cache.frame_range(v)[0] for v in media_views)
    hi = min(cache.frame_range(v)[1] for v in media_views)
    first = int(next(iter(labels.frame.values())))
    frames = sorted({int(round(f)) for f in np.linspace(lo, hi - 1, MOUTH_FRAMES)} | {first})
    counts = {v: {f: _mouth_count(cache, v, f, cameras[v], settings) for f in frames}
              for v in media_views}
    usual = {v: usual_count(list(c.values())) for v, c in counts.items()}
    tried = []

    def named_mouth(points, cams) -> bool:
        return views_name_the_mouth(points, cams, sizes, media_views)

    sizes = {v: cache.gray(v, first).shape[::-1] for v in media_views}
    if named_mouth(labels.points, cameras):
        score = mouth_disagreement(labels, cameras, relative=True)
        if score <= 1.0 and all(counts[v][first] == usual[v] for v in media_views):
            return found
        # a frame whose count is not the usual one is taken when no other agrees
        tried.append((score, found))
    for f in frames:
        if f == first or not all(counts[v][f] == usual[v] for v in media_views):
            continue
        try:
            other = _identify_frame(session, cache, f, settings, hints=cameras,
                                    helmet_settings=helmet_settings)
        except _ViewFailed:
            continue
        if not named_mouth(other[0].points, other[2]):
            continue
        score = mouth_disagreement(other[0], other[2], relative=True)
        if score <= 1.0:
            return other
        tried.append((score, other))
    if tried and tried[0][1] is found and tried[0][0] <= 1.0:
        return found
    # none agrees: the names cannot be trusted (rig 325, 130 degrees apart, named three
    # wrong dots with no message before the views were held to agree)
    score, (labels, _, cameras) = min(tried, key=lambda t: t[0]) if tried else (None, found)
    frame = int(next(iter(labels.frame.values())))
    if score is None:
        reason = ("no frame tried shows the mouth's dots in every view (3 named in each, "
                  "or in a view that sees the face from the side those another view named)")
    else:
        reason = (f"the views do not agree on the mouth's dots in any frame tried (at best "
                  f"{score:.1f} times the {STEREO_MM:g} mm allowed, in frame {frame})")
    raise _ViewFailed(_worst_view(labels, cameras), frame, reason)


SIDE_VIEW_FIDUCIALS = 1
"""The fewest fiducials a view seeing the face from the side (fewer than three to show) must
name among those it shows, for the views to agree on the mouth."""


def views_name_the_mouth(points: dict, cameras: dict, sizes: dict, views) -> bool:
    """Whether every view names the mouth's fiducials it can show (:func:`expected_fiducials`).

    A view that can show three or more names three; a view seeing the face from the side
    (fewer than three to show) names those of them another view named, and at least
    :data:`SIDE_VIEW_FIDUCIALS` of them: positive evidence for its camera. A view whose
    camera, fitted to a wrong naming of the helmet, shows no fiducial at all would
    otherwise name none, and nothing would contradict it (:func:`mouth_disagreement`
    compares only the fiducials two views name).

    Parameters
    ----------
    points : dict
        ``{view: {name: (u, v)}}``.
    cameras : dict
        ``{view: Camera}`` in the head frame.
    sizes : dict
        ``{view: (width, height)}`` of the images.
    views : sequence of str

    Returns
    -------
    bool
        False as well when no view can show three fiducials.
    """
    shown = {v: expected_fiducials(cameras[v], sizes[v]) for v in views}
    full = [v for v in views if len(shown[v]) >= 3]
    if not full:
        return False
    for v in views:
        named = {m for m in points[v] if m in FACE_MARKERS}
        if v in full:
            if len(named) < 3:
                return False
        elif (len(named & shown[v]) < SIDE_VIEW_FIDUCIALS
              or not {m for w in full for m in points[w] if m in shown[v]} <= named):
            return False
    return True


def _worst_view(labels, cameras) -> str:
    """The view naming the fewest fiducials (the first of two alike): the one to label."""
    views = list(labels.points)
    return min(views, key=lambda v: sum(m in FACE_MARKERS for m in labels.points[v]))


def usual_count(counts: list[int]) -> int:
    """A view's usual number of mouth dots: the smallest count seen in at least a third of
    the frames, else the most common (of two as common, the smaller); -1 for none.

    A glint or a highlight between open lips adds a dot in every frame where the mouth
    is open, which may be most of them; a closed mouth shows the dots alone in a third of
    the frames or more. A dot hidden (an occlusion, a shadow) is rarer.

    Examples
    --------
    >>> usual_count([4, 4, 5, 5, 5, 5, 4, 5, 4])
    4
    >>> usual_count([3, 3, 4, 4, 4, 4, 4, 4, 4])
    4
    >>> usual_count([-1, 5, 4, 5, 5])
    5
    """
    seen = [n for n in counts if n >= 0]
    if not seen:
        return -1
    often = [n for n in set(seen) if 3 * seen.count(n) >= len(seen)]
    if often:
        return min(often)
    return max(set(seen), key=lambda n: (seen.count(n), -n))


def mouth_disagreement(labels, cameras: dict, *, relative: bool = False) -> float:
    """How far the views' named fiducials are from one 3D mouth, pixels.

    Each fiducial named in two or more views is triangulated with the cameras fitted to
    each view's helmet points (in the head frame); the result is the largest
    reprojection residual, and infinite when P1 is not above P3 or P3 not above P4
    along the head's up axis (y) by 2 mm. One view alone: 0.

    Parameters
    ----------
    labels : Labels
    cameras : dict
        ``{view: Camera}`` in the head frame.

    Returns
    -------
    float
    """
    from analysis.capture.triangulation import triangulate

    views = [v for v in labels.points if v in cameras]
    if len(views) < 2:
        return 0.0
    names = [m for m in FACE_MARKERS
             if sum(m in labels.points[v] for v in views) >= 2]
    if not names:
        return 0.0
    uv = np.array([[labels.points[v].get(m, (np.nan, np.nan)) for m in names] for v in views])
    P = np.array([cameras[v].P for v in views])
    X = triangulate(uv, P)
    worst = 0.0
    for k, v in enumerate(views):
        seen = np.isfinite(uv[k, :, 0])
        if seen.any():
            px = float(np.max(np.linalg.norm(cameras[v].project(X[seen]) - uv[k, seen],
                                             axis=1)))
            worst = max(worst, px / stereo_tolerance(cameras[v]) if relative else px)
    y = dict(zip(names, X[:, 1]))
    for upper, lower in (("P1", "P3"), ("P3", "P4"), ("P1", "P4")):
        if upper in y and lower in y and not y[upper] > y[lower] + 2.0:
            return float("inf")
    return worst


STEREO_MM = 2.5
"""The views agree on the mouth when each named fiducial reprojects within this many mm
at the mouth's scale (:func:`stereo_tolerance`)."""


def stereo_tolerance(camera) -> float:
    """The largest reprojection residual (px) of the views' agreement on the mouth in a
    view: :data:`STEREO_MM` at the mouth's scale, at least 1.5 px.

    A fixed 3 px (:data:`STEREO_PX`) is 5 mm at 0.6 px per mm, where rig 306's views agreed
    within 1.8 px on a mouth corner named P3 and a helmet point's dot named P1, and 1 mm at
    3 px per mm, where rig 320 (0.6 m) disagreed by 5-6 px on a right naming."""
    _, scale, _ = mouth_projection(camera)
    return max(1.5, STEREO_MM * scale)


def _mouth_count(cache, view: str, frame: int, camera, settings: DetectionSettings) -> int:
    """How many mouth dots (:func:`mouth_dots`, from where a typical mouth lies) a view
    shows in a frame, with the dots within 3 px of the helmet's projection by `camera`, and
    within 8 px (5 mm, if less) of those of the helmet points facing it, set aside (-1: no
    frame)."""
    dots = cache.dots(view, frame, settings)
    if dots is None:
        return -1
    _, scale, _ = mouth_projection(camera)
    if dots.shape[0]:
        d = np.linalg.norm(dots[:, None] - camera.project(cache.helmet)[None], axis=2)
        d[:, behind_the_face(camera, cache.helmet)] = np.inf
        facing = _facing(camera, cache.helmet)
        near = (d.min(axis=1) <= 3.0) | (d[:, facing].min(axis=1, initial=np.inf)
                                         <= min(8.0, 5.0 * scale))
        dots = dots[~near]
    rest = dots
    return int(mouth_dots(mouth_candidates(camera, rest), MOUTH_RADIUS_MM * scale).shape[0])


LARGEST_DOT_MM = 6.5
"""The largest painted dot's diameter expected on the face, mm."""


def _painted(dots, camera) -> np.ndarray:
    """The centroids of `dots` (:class:`~analysis.capture.detect.Dots`) no larger than a
    painted dot (:func:`largest_dot_area`)."""
    area = getattr(dots, "area", None)
    if area is None:
        return dots.centroids
    return dots.centroids[np.asarray(area, float) <= largest_dot_area(camera)]


def largest_dot_area(camera) -> float:
    """The largest area (px) a painted fiducial covers in a view: twice a
    :data:`LARGEST_DOT_MM` dot's, facing the camera, at the mouth's scale
    (:func:`mouth_projection`). A blob larger is a highlight (of the teeth, of moist lips),
    not a dot: rig 305's right view, 1.6 m with f 1300, named a 62 px highlight of the
    teeth P1 among dots of 12 px (the limit there is 44 px); rig 332's an 81 px one P2."""
    _, scale, _ = mouth_projection(camera)
    return 2.0 * np.pi * (LARGEST_DOT_MM / 2 * scale) ** 2


def settings_for_scale(cache, frame: int, found, settings: DetectionSettings):
    """Detection settings proposed from the helmet's scale, when `settings` lose the face.

    The identified helmet gives each view's camera, hence the image scale at the mouth
    (:func:`mouth_projection`): a forward-facing :data:`SMALLEST_DOT_MM` dot there covers
    ``pi (d / 2)^2`` times the projected area of a square millimetre. When a view shows
    fewer than three dots near the typical mouth, or the least dot area is above 0.8
    of that area, the frame's dots are detected again with settings drawn from the scale and
    the helmet's own dots: areas from a third of the smallest dot's to twice the
    largest's (:data:`LARGEST_DOT_MM`), contrast and threshold a fifth of the helmet
    dots' median contrast. The helmet's dots and the mouth's dots found so (near where a
    typical mouth projects) are then taken as labels for
    :func:`~analysis.capture.propose_settings.propose_detection_settings`, which finds
    the settings that detect those and little else.

    Parameters
    ----------
    cache : _Detections
    frame : int
    found : tuple
        ``(labels, laterals, cameras)`` of the frame, under `settings`.
    settings : DetectionSettings

    Returns
    -------
    (DetectionSettings, SettingsProposal) or None
        None when `settings` keep the face's dots, or the proposal finds no more of them.
    """
    labels, _, cameras = found
    scales = {v: mouth_projection(cameras[v]) for v in cameras}
    disc = {v: np.pi * (SMALLEST_DOT_MM / 2) ** 2 * a for v, (_, _, a) in scales.items()}
    faces = {v: sum(m in FACE_MARKERS for m in labels.points[v]) for v in cameras}
    if min(faces.values()) >= 3 and settings.min_area <= 0.8 * min(disc.values()):
        return None
    grays, points = {}, {}
    for v, cam in cameras.items():
        gray, dots = cache.gray(v, frame), cache.detected(v, frame, settings)
        if gray is None or dots is None or dots.centroids.shape[0] == 0:
            continue
        helmet_px = cam.project(cache.helmet)
        centre, s, a = scales[v]
        on = np.linalg.norm(dots.centroids[:, None] - helmet_px[None], axis=2).min(axis=1) <= 3.0
        strong = float(np.median(dots.contrast[on])) if on.any() else 4 * settings.min_contrast
        big = np.pi * (LARGEST_DOT_MM / 2) ** 2 * s * s
        loose = replace(settings, min_area=float(max(1, np.floor(disc[v] / 3))),
                        max_area=float(np.ceil(2 * big)),
                        min_contrast=round(0.2 * strong, 1),
                        threshold=round(min(settings.threshold, 0.2 * strong), 1),
                        min_peak=0.0, min_fill=min(settings.min_fill, 0.6),
                        max_eccentricity=max(settings.max_eccentricity, 0.98))
        near = cache.dots(v, frame, loose)
        off = np.linalg.norm(near[:, None] - helmet_px[None], axis=2).min(axis=1) > 3.0 \
            if near.shape[0] else np.zeros(0, dtype=bool)
        mouth = mouth_dots(mouth_candidates(cam, near[off]), MOUTH_RADIUS_MM * s)
        if mouth.shape[0] < 3:
            continue
        named = {n: p for n, p in labels.points[v].items() if n.startswith("R")}
        named.update({f"mouth{k}": (float(p[0]), float(p[1])) for k, p in enumerate(mouth)})
        grays[v], points[v] = gray, named
    if not grays:
        return None
    from analysis.capture.propose_settings import propose_detection_settings

    proposed, report = propose_detection_settings(grays, points, base=settings)
    report.frames = {v: int(frame) for v in grays}
    new = {v: _mouth_count(cache, v, frame, cameras[v], proposed) for v in grays}
    old = {v: _mouth_count(cache, v, frame, cameras[v], settings) for v in grays}
    if sum(new.values()) <= sum(old.values()):
        return None
    return proposed, report


class _ViewFailed(Exception):
    def __init__(self, view: str, frame: int, reason: str, *, few_dots: bool = False) -> None:
        super().__init__(reason)
        self.view, self.frame, self.reason, self.few_dots = view, frame, reason, few_dots


def _identify_frame(session, cache, frame: int, settings: DetectionSettings, *,
                    hints: dict | None = None, helmet_settings: DetectionSettings | None = None
                    ) -> tuple["Labels", dict[str, np.ndarray], dict]:
    """Labels, laterals and head-frame cameras of every view in one frame (`hints`: cameras
    of another frame, tried first as rough cameras; `helmet_settings`: the settings whose
    dots R1..R15 are found among, default `settings`, which the fiducials' dots are
    detected with: settings proposed for small face dots find more stray blobs near the
    helmet's hidden points)."""
    from analysis.session.labels import Labels

    labels = Labels()
    laterals: dict[str, np.ndarray] = {}
    cameras, sizes = {}, {}
    for view in cache.views:
        gray = cache.gray(view, frame)
        if gray is None:
            raise _ViewFailed(view, frame, f"camera '{view}' did not record session frame "
                                           f"{frame}")
        first = helmet_settings or settings
        dots = cache.dots(view, frame, first)
        if dots.shape[0] < 6:
            from analysis.capture.propose_settings import why_no_dots
            n = dots.shape[0]
            raise _ViewFailed(view, frame, f"{n} dot{'s' if n != 1 else ''} detected "
                                           f"({why_no_dots(gray, first, view=view)})",
                              few_dots=True)
        try:
            pts, laterals[view], cameras[view] = _identify_dots(
                dots, cache.helmet, view=view, size=(gray.shape[1], gray.shape[0]),
                start=(hints or {}).get(view),
                mouth_from=None if helmet_settings is None else cache.dots(view, frame, settings),
                mouth_area=None if helmet_settings is None else getattr(
                    cache.detected(view, frame, settings), "area", None),
                contrast=getattr(cache.detected(view, frame, first), "contrast", None),
                area=getattr(cache.detected(view, frame, first), "area", None))
        except WorkbenchError as exc:
            raise _ViewFailed(view, frame, exc.message) from None
        labels.points[view] = {n: uv for n, uv in pts.items() if n in session.markers}
        labels.frame[view] = int(frame)
        sizes[view] = (gray.shape[1], gray.shape[0])
    # a view that sees the face from the side (the head turned away from it) can show one
    # or two fiducials, too few for their layout: its dots are named by the other views'
    # (rig 330's left view, 76 degrees off the face: a lip's edge named P2)
    profile = [v for v in cache.views if len(expected_fiducials(cameras[v], sizes[v])) < 3]
    full = [v for v in cache.views if v not in profile]
    for view in profile if full else []:
        rest = _mouth_rest(_painted(cache.detected(view, frame, settings), cameras[view]),
                           cameras[view], cache.helmet)
        named = fiducials_by_other_views(
            rest, cameras[view], expected_fiducials(cameras[view], sizes[view]),
            {v: labels.points[v] for v in full}, {v: cameras[v] for v in full})
        points = {n: p for n, p in labels.points[view].items() if n not in FACE_MARKERS}
        points.update({n: p for n, p in named.items() if n in session.markers})
        labels.points[view] = points
    return labels, laterals, cameras


PROFILE_MM = 20.0
"""How far from the typical mouth's fiducial (mm, head frame) a side view's dot may be
triangulated, with the other views' dot of that name, to be named after it."""

PROFILE_PX = 1.0
"""And the largest reprojection residual (px) of that triangulation (rig 330's left view:
P2 0.02 px, a lip's edge beside it 0.8 px)."""


def fiducials_by_other_views(dots: np.ndarray, camera, names: set[str], points: dict,
                             cameras: dict) -> dict[str, tuple[float, float]]:
    """Name one view's mouth dots after the fiducials the other views named.

    Each dot is triangulated with each fiducial of `names` that the other views named;
    it may take that name when it reprojects within :data:`PROFILE_PX` in every view and
    lies within :data:`PROFILE_MM` of the typical mouth's fiducial
    (:data:`TYPICAL_MOUTH_MM`); names go one to a dot, the nearest to the typical mouth
    first (optimal assignment). A view seeing the face from the side shows a mouth
    corner beside the lips' edges and the teeth, which lie along the same image rows:
    only depth, which the other views give, tells them apart.

    Parameters
    ----------
    dots : (k, 2) ndarray
        The view's mouth dots (not the helmet's).
    camera : Camera
        The view's camera in the head frame.
    names : set of str
        The fiducials the view can show (:func:`expected_fiducials`).
    points : dict
        ``{view: {name: (u, v)}}`` of the other views.
    cameras : dict
        ``{view: Camera}`` of the other views, in the head frame.

    Returns
    -------
    dict
        ``{name: (u, v)}``.
    """
    from analysis.capture.triangulation import triangulate

    dots = np.asarray(dots, float).reshape(-1, 2)
    order = [n for n in _MOUTH_NAMES if n in names and any(n in p for p in points.values())]
    if not order or dots.shape[0] == 0:
        return {}
    others = [v for v in points if v in cameras]
    cost = np.full((dots.shape[0], len(order)), _BIG)
    P = np.array([camera.P] + [cameras[v].P for v in others])
    for j, n in enumerate(order):
        uv = np.full((len(others) + 1, dots.shape[0], 2), np.nan)
        uv[0] = dots
        for k, v in enumerate(others, start=1):
            uv[k] = points[v].get(n, (np.nan, np.nan))
        X = triangulate(uv, P)
        res = np.zeros(dots.shape[0])
        for k, cam in enumerate([camera] + [cameras[v] for v in others]):
            seen = np.isfinite(uv[k, :, 0])
            with np.errstate(invalid="ignore"):
                r = np.linalg.norm(cam.project(X) - uv[k], axis=1)
            res = np.where(seen, np.fmax(res, r), res)
        far = np.linalg.norm(X - TYPICAL_MOUTH_MM[_MOUTH_NAMES.index(n)], axis=1)
        ok = (res <= PROFILE_PX) & (far <= PROFILE_MM)
        cost[ok, j] = far[ok]
    rows, cols = linear_sum_assignment(cost)
    return {order[c]: (float(dots[r, 0]), float(dots[r, 1]))
            for r, c in zip(rows, cols) if cost[r, c] < _BIG}


def _mouth_rest(dots: np.ndarray | None, camera, helmet: np.ndarray) -> np.ndarray:
    """One view's dots away from the helmet's projection (3 px; 8 px, or 5 mm if less, for
    the points facing the camera). Not :func:`mouth_candidates`: seen from the side, a
    ray meets the mouth's plane far from the dot (rig 330's P2, 76 degrees off the face:
    70 mm to the side)."""
    if dots is None or dots.shape[0] == 0:
        return np.zeros((0, 2))
    _, scale, _ = mouth_projection(camera)
    d = np.linalg.norm(dots[:, None] - camera.project(helmet)[None], axis=2)
    d[:, behind_the_face(camera, helmet)] = np.inf
    facing = _facing(camera, helmet)
    near = (d.min(axis=1) <= 3.0) | (d[:, facing].min(axis=1, initial=np.inf)
                                     <= min(8.0, 5.0 * scale))
    return dots[~near]


def identify_dots(dots: np.ndarray, helmet: np.ndarray, *, view: str,
                  size: tuple[int, int]) -> tuple[dict[str, tuple[float, float]], np.ndarray]:
    """R1..R15 and the fiducials among the dots of one image.

    R1..R15 from the helmet's geometry on any rig
    (:func:`~analysis.capture.helmet_id.identify_view`); of the other dots, those away
    from every reference point's projection (found or not), where a typical mouth
    lies (:func:`mouth_candidates`) and within
    :data:`MOUTH_RADIUS_MM` of the mouth's middle (:func:`mouth_dots`) are the fiducials,
    named by :func:`fiducials_by_layout`.

    Parameters
    ----------
    dots : (n, 2) ndarray
        Dot centroids of the image.
    helmet : (15, 3) ndarray
        R1..R15 in the head frame, mm.
    view : str
    size : (int, int)
        Image width and height.

    Returns
    -------
    points : dict
        ``{name: (u, v)}`` of the markers identified.
    lateral : (2,) ndarray
        The image displacement of 50 mm along the head frame's +x (the speaker's left).

    Raises
    ------
    WorkbenchError
        When fewer than six reference points can be identified.
    """
    helmet = head_frame(helmet).apply(helmet)
    pts, lateral, _ = _identify_dots(dots, helmet, view=view, size=size)
    return pts, lateral


WEAK_HELMET_DOT = 1 / 3
"""A helmet point's dot with less contrast than this share of the identified helmet dots'
median is set aside: the helmet's painted balls look alike, and a faint blob on a hidden
point's projection is a bar's edge (rig 311's right view: R7 at contrast 37 among helmet
dots of 190-225, with settings proposed for small face dots)."""


SMALL_HELMET_DOT = 1 / 2
"""A helmet point's dot with less area than this share of the identified helmet dots'
median is set aside too: the balls are alike in the image, and a face dot on a hidden
point's projection is smaller (rig 325's right view: R10, behind the face, on P1's dot of
25 px among balls of 61-77 px)."""


def behind_the_face(camera, helmet: np.ndarray) -> np.ndarray:
    """Helmet points that the face hides from the camera.

    A point behind the plane of the mouth's corners (:data:`TYPICAL_MOUTH_MM`) whose ray
    from the camera crosses that plane between the corners, at the mouth's height
    (:data:`MOUTH_REGION_MM`), is hidden by the face, and a dot on its projection is the
    face's: rig 305's right view, 46 degrees off the face, put R10 (beside the far cheek)
    on P1's dot, 0.1 px from its projection (its ray crosses that plane about 14 mm from
    the midline; rig 306's right view, 37 degrees off, sees R10: 36 mm). Such a point
    claims no dot: neither as its own nor as one set aside near its projection.

    Parameters
    ----------
    camera : Camera
        In the head frame.
    helmet : (n, 3) ndarray
        Head frame, mm.

    Returns
    -------
    (n,) bool ndarray
    """
    corners = TYPICAL_MOUTH_MM[[_MOUTH_NAMES.index("P2"), _MOUTH_NAMES.index("P2b")]]
    z, half = float(corners[:, 2].mean()), float(np.abs(corners[:, 0]).max())
    centre = -camera.R.T @ camera.t
    helmet = np.asarray(helmet, float)
    if centre[2] <= z:
        return np.zeros(len(helmet), dtype=bool)
    with np.errstate(all="ignore"):
        t = (centre[2] - z) / (centre[2] - helmet[:, 2])
    xy = centre[:2] + t[:, None] * (helmet[:, :2] - centre[:2])
    _, (y0, y1) = MOUTH_REGION_MM
    return ((helmet[:, 2] < z) & (np.abs(xy[:, 0]) <= half)
            & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))


def helmet_like(area: np.ndarray, contrast: np.ndarray, *, n: int = 15) -> np.ndarray:
    """The dots that look like the helmet's painted balls.

    The `n` dots of most contrast are taken as the helmet's (its balls are alike, and
    their size in the image changes little over the helmet); a dot with less than a
    quarter of their median area or less than :data:`WEAK_HELMET_DOT` of their median
    contrast is not one of them (settings loose enough for small face dots break a
    bright bar's edge into blobs of 1-6 px at half the balls' contrast: rig 330).

    Parameters
    ----------
    area, contrast : (k,) ndarray
        Of one image's dots (:class:`~analysis.capture.detect.Dots`).

    Returns
    -------
    (k,) bool ndarray

    Examples
    --------
    >>> helmet_like(np.array([40.0, 38, 42, 3, 36]), np.array([200.0, 210, 190, 90, 60]))
    array([ True,  True,  True, False, False])
    """
    area, contrast = np.asarray(area, float), np.asarray(contrast, float)
    if area.size == 0:
        return np.zeros(0, dtype=bool)
    top = np.argsort(-contrast, kind="stable")[:n]
    return ((area >= 0.25 * float(np.median(area[top])))
            & (contrast >= WEAK_HELMET_DOT * float(np.median(contrast[top]))))


def _identify_dots(dots: np.ndarray, helmet: np.ndarray, *, view: str, size: tuple[int, int],
                   start=None, mouth_from: np.ndarray | None = None,
                   contrast: np.ndarray | None = None, area: np.ndarray | None = None,
                   mouth_area: np.ndarray | None = None):
    """:func:`identify_dots`, and the camera fitted to the reference points (`start`: a
    rough camera tried first, e.g. another frame's; `mouth_from`: the dots the fiducials
    are found among, detected with other settings, default `dots`; `contrast`: the dots'
    contrast, which sets aside a helmet point's dot much fainter than the others,
    :data:`WEAK_HELMET_DOT`; `area` with it: R1..R15 are looked for among the dots that
    look like the helmet's balls too, :func:`helmet_like`, and a blob larger than a
    painted dot is no fiducial, :func:`largest_dot_area`; `mouth_area`: the areas of
    `mouth_from`'s dots)."""
    from analysis.capture.calibration import MIN_POINTS
    from analysis.capture.helmet_id import (_rms, found_rank, identify_reference_points,
                                            identify_view, ranks_above)
    from analysis.markers import REFERENCE_POINTS

    dots = np.asarray(dots, dtype=float).reshape(-1, 2)

    def among(rows: np.ndarray):
        found = None
        if start is not None:
            try:
                found = identify_reference_points(dots[rows], helmet, camera=start)
            except WorkbenchError:
                found = None
            if found is not None and not (found.n_found >= 8 and _rms(found) <= 1.5):
                found = None
        if found is None:
            found = identify_view(dots[rows], helmet, view=view, size=size)
        return replace(found, index=np.where(found.index >= 0,
                                             rows[np.maximum(found.index, 0)], -1))

    # among all the dots, and among those alone that look like the helmet's balls (a bar's
    # edge broken into small faint blobs by loose settings drew the search off: rig 330)
    tries = [np.arange(dots.shape[0])]
    if area is not None and contrast is not None and dots.shape[0]:
        like = np.flatnonzero(helmet_like(np.asarray(area, float), np.asarray(contrast, float)))
        if MIN_POINTS <= like.size < dots.shape[0]:
            tries.append(like)
    found, failure = None, None
    for rows in tries:
        try:
            other = among(rows)
        except WorkbenchError as exc:
            failure = failure or exc
            continue
        if found is None or ranks_above(found_rank(other, helmet), found_rank(found, helmet)):
            found = other
    if found is None:
        raise failure
    if contrast is not None and found.n_found:
        on = found.index >= 0
        c = np.asarray(contrast, float)[found.index[on]]
        weak = np.zeros(on.shape, dtype=bool)
        weak[on] = c < WEAK_HELMET_DOT * float(np.median(c))
        if area is not None:
            a = np.asarray(area, float)[found.index[on]]
            weak[on] |= a < SMALL_HELMET_DOT * float(np.median(a))
        weak |= on & behind_the_face(found.camera, helmet)
        if weak.any():
            found = replace(found, index=np.where(weak, -1, found.index),
                            points2d=np.where(weak[:, None], np.nan, found.points2d))
    pts = {n: (float(u), float(v)) for n, (u, v), i in
           zip(REFERENCE_POINTS, found.points2d, found.index) if i >= 0}
    _, scale, _ = mouth_projection(found.camera)
    if mouth_from is None:
        free = np.ones(dots.shape[0], dtype=bool)
        free[found.index[found.index >= 0]] = False
        rest = dots[free]
        rest_area = None if area is None else np.asarray(area, float)[free]
    else:
        rest = np.asarray(mouth_from, dtype=float).reshape(-1, 2)
        rest_area = None if mouth_area is None else np.asarray(mouth_area, float)
        taken = found.points2d[found.index >= 0]
        if taken.size and rest.size:
            free = np.linalg.norm(rest[:, None] - taken[None], axis=2).min(axis=1) > 3.0
            rest = rest[free]
            rest_area = None if rest_area is None else rest_area[free]
    if rest_area is not None:
        rest = rest[rest_area <= largest_dot_area(found.camera)]
    # a helmet point not found may be hidden by a bar or the lighting, its dot found
    # nearby: the dots near the projections of those facing the camera are set aside
    # (and a dot within 3 px of any helmet point's projection is that point's)
    lost = (found.index < 0) & ~behind_the_face(found.camera, helmet)
    far = np.ones(rest.shape[0], dtype=bool)
    if lost.any() and rest.size:
        d = np.linalg.norm(rest[:, None] - found.camera.project(helmet[lost])[None], axis=2)
        facing = _facing(found.camera, helmet)[lost]
        far = (d.min(axis=1) > 3.0) & (d[:, facing].min(axis=1, initial=np.inf)
                                       > min(8.0, 5.0 * scale))
    origin, side = found.camera.project(np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]]))
    # the mouth's dots lie within about 45 mm of one another, where a typical mouth
    # lies: a stray blob elsewhere (a bar's end beside a helmet point, the nose's
    # highlight) is not a fiducial
    rest = mouth_dots(mouth_candidates(found.camera, rest[far]), MOUTH_RADIUS_MM * scale,
                      most=7)
    expected = expected_fiducials(found.camera, size)
    if rest.shape[0] > 5 and len(expected) >= 3:
        # more dots than a mouth has (highlights on the lips or the chin): the nearest
        # typical fiducials the view can show, one each
        named = fiducials_by_typical_mouth(rest, found.camera, expected)
    elif rest.shape[0] >= 3:
        rest = mouth_dots(rest, MOUTH_RADIUS_MM * scale)
        named = fiducials_by_layout(rest, side - origin)
        if expected and (not set(named) <= expected or rest.shape[0] > len(expected)):
            # the layout named a dot the view cannot show, or there are more dots than it
            # can show (a highlight on the chin): the nearest typical fiducials, one each
            named = fiducials_by_typical_mouth(rest, found.camera, expected)
    else:
        named = {}
    pts.update({n: (float(p[0]), float(p[1])) for n, p in named.items()})
    return pts, side - origin, found.camera


_MOUTH_NAMES = FACE_MARKERS          # the rows of TYPICAL_MOUTH_MM (P1, P2, P3, P4, P2b)
_MOUTH_NORMALS = np.array([[0.0, 0.15, 1.0], [0.57, 0.0, 0.82], [0.0, -0.2, 1.0],
                           [0.0, -0.45, 1.0], [-0.57, 0.0, 0.82]])
"""Outward directions of the typical mouth's skin at its dots (the corners face about 35
degrees sideways)."""


def expected_fiducials(camera, size: tuple[int, int], *, margin: float = 4.0) -> set[str]:
    """The fiducials a view can show: those of the typical mouth (:data:`TYPICAL_MOUTH_MM`)
    whose skin faces the camera (within 75 degrees) and whose projection lies in the image
    (`margin` px in).

    A camera close to the face, or aimed high, leaves the chin out of the picture; a
    camera to one side does not see the far mouth corner.
    """
    uv = camera.project(TYPICAL_MOUTH_MM)
    centre = -camera.R.T @ camera.t
    to_cam = centre - TYPICAL_MOUTH_MM
    cos = np.sum(_MOUTH_NORMALS * to_cam, axis=1) / (
        np.linalg.norm(_MOUTH_NORMALS, axis=1) * np.linalg.norm(to_cam, axis=1))
    facing = cos > np.cos(np.radians(75.0))
    inside = np.all((uv >= margin) & (uv <= np.array(size, float) - 1 - margin), axis=1)
    return {n for n, ok in zip(_MOUTH_NAMES, facing & inside) if ok}


def fiducials_by_typical_mouth(dots: np.ndarray, camera, names: set[str]) -> dict[str, np.ndarray]:
    """Name mouth dots by the nearest typical fiducial among `names` (one dot each).

    Distances are taken where each dot's ray meets the typical mouth's plane
    (:func:`face_plane_mm`), against the typical fiducials' own projections met the same
    way; a lower lip or chin lower than typical (an open jaw) costs a third. With more dots
    than names, the dots farthest from every typical fiducial are left unnamed.

    Returns
    -------
    dict
        ``{name: (u, v)}``.
    """
    dots = np.asarray(dots, float).reshape(-1, 2)
    order = [n for n in _MOUTH_NAMES if n in names]
    typical = TYPICAL_MOUTH_MM[[_MOUTH_NAMES.index(n) for n in order]]
    want = face_plane_mm(camera, camera.project(typical))
    got = face_plane_mm(camera, dots)
    diff = got[:, None] - want[None]
    jaw = np.array([n in ("P3", "P4") for n in order])
    dy = np.where(jaw[None] & (diff[..., 1] < 0), diff[..., 1] / 3, diff[..., 1])
    cost = np.hypot(diff[..., 0], dy)
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, _BIG))
    return {order[c]: dots[r] for r, c in zip(rows, cols)}


def _facing(camera, helmet: np.ndarray) -> np.ndarray:
    """Helmet points whose outward direction (radial from the head's vertical axis) is
    within 100 degrees of the direction to the camera
    (:func:`~analysis.capture.helmet_id.facing`)."""
    from analysis.capture.helmet_id import facing

    return facing(camera, helmet)


def relabel_fiducials(first: np.ndarray, wrong: np.ndarray, markers: tuple[str, ...],
                      lateral: np.ndarray) -> np.ndarray:
    """Labels with the wrong reference markers' dots handed to the fiducials' layout.

    Parameters
    ----------
    first : (n_markers, 2) ndarray
        Positions of the labelled frame, columns named by `markers`.
    wrong : (n_markers,) bool ndarray
        Reference markers whose identity does not move with the helmet
        (:func:`nonrigid_reference_points`).
    markers : tuple of str
    lateral : (2,) ndarray
        Image direction of the head's +x (from :func:`identify_session`).

    Returns
    -------
    (n_markers, 2) ndarray
        `first` with the wrong ones NaN and the fiducials renamed by
        :func:`fiducials_by_layout` over their dots and the wrong ones' dots.
    """
    first = first.copy()
    fid = [j for j, m in enumerate(markers) if m in FACE_MARKERS]
    pool = np.vstack([first[fid], first[wrong]])
    pool = pool[np.isfinite(pool[:, 0])]
    first[wrong] = np.nan
    if 3 <= pool.shape[0] <= 5:
        named = fiducials_by_layout(pool, lateral)
        for j in fid:
            first[j] = named.get(markers[j], (np.nan, np.nan))
    return first
