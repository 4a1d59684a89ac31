"""Marker identities from the helmet's geometry and the mouth dots' layout.

Without hand labels, R1..R15 are found among one frame's dots from the
session's helmet geometry on any rig (:mod:`analysis.capture.helmet_id`) and the fiducials P1..P4,
P2b are named by their layout (Fig. 2 of the paper). Along the tracks, a
per-frame DLT projection of the helmet (:func:`batched_dlt`) recovers helmet
points the tracker lost (:func:`recover_reference_points`) and exposes
identities that do not move with the helmet (:func:`nonrigid_reference_points`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from analysis.capture.detect import DetectionSettings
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


def nonrigid_reference_points(uv: np.ndarray, reference3d: np.ndarray, *, min_points: int = 8,
                              max_residual: float = 3.0, share: float = 0.1,
                              n_frames: int = 40) -> np.ndarray:
    """Reference markers whose tracks do not move with the helmet.

    In up to `n_frames` frames with more than `min_points` tracked reference
    markers, each one is predicted by a projection matrix (DLT) fitted to the
    others; a marker whose prediction misses its track by more than
    `max_residual` pixels in more than `share` of those frames is not on the
    helmet: its identity is wrong (e.g. a mouth dot taken for a hidden helmet
    point). The failing marker farthest off on average is set aside and the
    test repeated, so one wrong marker does not condemn the others through
    their fits.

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
        have = np.isfinite(uv[:, ref, 0])
        frames = np.flatnonzero(have.sum(axis=1) > min_points)
        if frames.size > n_frames:
            frames = frames[np.linspace(0, frames.size - 1, n_frames).astype(int)]
        fi, ii = np.nonzero(have[frames])            # every (frame, left-out marker) pair
        if fi.size == 0:
            return bad
        fr = frames[fi]
        mask = have[fr].copy()
        mask[np.arange(fi.size), ii] = False
        P = batched_dlt(X, uv[fr][:, ref], mask)
        h = np.einsum("kij,kj->ki", P, np.c_[X[ii], np.ones(ii.size)])
        with np.errstate(all="ignore"):
            r = np.linalg.norm(h[:, :2] / h[:, 2:3] - uv[fr, ref[ii]], axis=1)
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


MOUTH_RADIUS_MM = 50.0
"""How far from the mouth's middle dot a fiducial may be (P1..P4 span about 55 mm)."""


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
    dots below the helmet's points are the fiducials, named by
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


def identify_session(session, *, frame: int | None = None,
                     settings: DetectionSettings | None = None
                     ) -> tuple["Labels", dict[str, np.ndarray]]:
    """:func:`identify_markers`, and the image direction of the head's +x per view.

    R1..R15 are found from the session's own ``helmet.json`` on any rig
    (:func:`~analysis.capture.helmet_id.identify_view`: the nominal rig, else a
    search over camera placements). Without `frame`, the first frame every camera
    recorded is tried, then two more (a third and two thirds into the frames they
    share), until every view is identified.

    Returns
    -------
    labels : Labels
    laterals : dict
        ``{view: (2,) ndarray}``: the image displacement of 50 mm along the
        helmet's +x, which :func:`relabel_fiducials` needs.

    Raises
    ------
    WorkbenchError
        When a view cannot be identified in any frame tried: the message says
        which frame and view to label by hand, and how.
    """
    from analysis.session.stereo import StereoMedia

    with StereoMedia(session) as media:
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
            try:
                found = _identify_frame(session, media, f, settings)
            except _ViewFailed as exc:
                failure = failure or exc
                continue
            return found if frame is not None else _usual_mouth_frame(
                session, media, found, settings)
    raise WorkbenchError(
        f"view '{failure.view}', frame {failure.frame}: {failure.reason}; place the markers by "
        f"hand: open the session in the window (visemes-app {session.folder}), go to frame "
        f"{failure.frame} and in the Tracking panel press 'Label by clicking', then click "
        f"R1..R15 (at least six) and the mouth dots in the {failure.view} view; or write "
        f"labels.json into the session folder (its format: docs/formats.md)",
        path=session.folder)


MOUTH_FRAMES = 9
"""Frames, spread over the recording, in which the mouth's dots are counted per view."""


def _usual_mouth_frame(session, media, found, settings: DetectionSettings | None
                       ) -> tuple["Labels", dict[str, np.ndarray]]:
    """The identification `found` in a frame, or in another frame where every view shows
    its usual number of mouth dots, if the frame's view showed fewer or more.

    A fiducial hidden in the identified frame (an occlusion, a dot lost in a shadow) left
    three dots to name by their layout, and the layout then named the wrong dots: the lower
    lip as the chin. A glint inside an open mouth adds a dot. The mouth's dots are counted in
    :data:`MOUTH_FRAMES` frames spread over the recording (the helmet's projection from the
    identified frame sets the dots on the helmet aside: the head moves little), and the
    first frame where every view shows its most common count (of two as common, the
    smaller: glints between open lips come and go often) is identified instead.
    """
    labels, laterals, cameras = found
    lo = max(media.frame_range(v)[0] for v in media.views)
    hi = min(media.frame_range(v)[1] for v in media.views)
    frames = sorted({int(round(f)) for f in np.linspace(lo, hi - 1, MOUTH_FRAMES)}
                    | {int(next(iter(labels.frame.values())))})
    helmet = session.helmet_array()
    counts = {v: {f: _mouth_count(media, v, f, cameras[v], helmet, settings) for f in frames}
              for v in media.views}
    # the most common count; of two as common, the smaller (a glint between open lips is
    # more frequent than a hidden dot)
    usual = {v: max((n for n in set(c.values()) if n >= 0),
                    key=lambda n: (list(c.values()).count(n), -n), default=-1)
             for v, c in counts.items()}
    first = labels.frame[media.views[0]]
    if all(counts[v][first] == usual[v] for v in media.views):
        return labels, laterals
    for f in frames:
        if f != first and all(counts[v][f] == usual[v] for v in media.views):
            try:
                other, lat, _ = _identify_frame(session, media, f, settings)
            except _ViewFailed:
                continue
            fiducials = {v: sum(m in FACE_MARKERS for m in other.points[v]) for v in media.views}
            if all(fiducials[v] == min(usual[v], 5) for v in media.views):
                return other, lat
    return labels, laterals


def _mouth_count(media, view: str, frame: int, camera, helmet: np.ndarray,
                 settings: DetectionSettings | None) -> int:
    """How many mouth dots (:func:`mouth_dots`) a view shows in a frame, with the dots
    within 8 px of the helmet's projection by `camera` set aside (-1: no frame)."""
    from analysis.capture.detect import detect_dots

    gray = media.frame(view, frame, gray=True)
    if gray is None:
        return -1
    dots = detect_dots(gray, settings, view=view).centroids
    proj = camera.project(helmet)
    rest = dots[np.linalg.norm(dots[:, None] - proj[None], axis=2).min(axis=1) > 8.0]
    origin, up = camera.project(np.array([[0.0, 0.0, 0.0], [0.0, 50.0, 0.0]]))
    return int(mouth_dots(rest, MOUTH_RADIUS_MM * np.linalg.norm(up - origin) / 50.0).shape[0])


class _ViewFailed(Exception):
    def __init__(self, view: str, frame: int, reason: str) -> None:
        super().__init__(reason)
        self.view, self.frame, self.reason = view, frame, reason


def _identify_frame(session, media, frame: int, settings: DetectionSettings | None
                    ) -> tuple["Labels", dict[str, np.ndarray], dict]:
    from analysis.capture.detect import detect_dots
    from analysis.session.labels import Labels

    helmet = session.helmet_array()
    labels = Labels()
    laterals: dict[str, np.ndarray] = {}
    cameras = {}
    for view in media.views:
        gray = media.frame(view, frame, gray=True)
        if gray is None:
            raise _ViewFailed(view, frame, f"camera '{view}' did not record session frame "
                                           f"{frame}")
        dots = detect_dots(gray, settings, view=view).centroids
        if dots.shape[0] < 6:
            from analysis.capture.propose_settings import why_no_dots
            raise _ViewFailed(view, frame, f"{dots.shape[0]} dots detected "
                                           f"({why_no_dots(gray, settings, view=view)})")
        try:
            pts, laterals[view], cameras[view] = _identify_dots(
                dots, helmet, view=view, size=(gray.shape[1], gray.shape[0]))
        except WorkbenchError as exc:
            raise _ViewFailed(view, frame, exc.message) from None
        labels.points[view] = {n: uv for n, uv in pts.items() if n in session.markers}
        labels.frame[view] = int(frame)
    return labels, laterals, cameras


def identify_dots(dots: np.ndarray, helmet: np.ndarray, *, view: str,
                  size: tuple[int, int]) -> tuple[dict[str, tuple[float, float]], np.ndarray]:
    """R1..R15 and the fiducials among the dots of one image.

    R1..R15 from the helmet's geometry on any rig
    (:func:`~analysis.capture.helmet_id.identify_view`); of the other dots, those away
    from every reference point's projection (found or not) and within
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
        The image displacement of 50 mm along the helmet's +x.

    Raises
    ------
    WorkbenchError
        When fewer than six reference points can be identified.
    """
    pts, lateral, _ = _identify_dots(dots, helmet, view=view, size=size)
    return pts, lateral


def _identify_dots(dots: np.ndarray, helmet: np.ndarray, *, view: str, size: tuple[int, int]):
    """:func:`identify_dots`, and the camera fitted to the reference points."""
    from analysis.capture.helmet_id import identify_view
    from analysis.markers import REFERENCE_POINTS

    dots = np.asarray(dots, dtype=float).reshape(-1, 2)
    found = identify_view(dots, helmet, view=view, size=size)
    pts = {n: (float(u), float(v)) for n, (u, v), i in
           zip(REFERENCE_POINTS, found.points2d, found.index) if i >= 0}
    rest = np.delete(dots, found.index[found.index >= 0], axis=0)
    proj = found.camera.project(helmet[found.index < 0])
    far = (np.linalg.norm(rest[:, None] - proj[None], axis=2).min(axis=1) > 8.0
           if proj.size else np.ones(rest.shape[0], dtype=bool))
    origin, side, up = found.camera.project(np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0],
                                                      [0.0, 50.0, 0.0]]))
    # the mouth's dots lie within about 45 mm of one another: a stray blob elsewhere
    # (a bar's end beside a helmet point, a highlight) is not a fiducial
    rest = mouth_dots(rest[far], MOUTH_RADIUS_MM * np.linalg.norm(up - origin) / 50.0)
    if rest.shape[0] >= 3:
        pts.update({n: (float(p[0]), float(p[1]))
                    for n, p in fiducials_by_layout(rest, side - origin).items()})
    return pts, side - origin, found.camera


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
    from analysis.markers import FACE_MARKERS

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
