"""Calibrating a session's cameras from the helmet's reference points R1..R15.

:func:`calibrate_session` takes the reference observations of one session
frame (:func:`reference_observations`) from the labels (the project's, else
``labels.json``), else from the 2D tracks, else by detecting the dots in the
video frame and identifying them against the helmet from the rig's nominal
placement (:func:`identify_in_video`). Each camera is calibrated from that
frame (:func:`~analysis.capture.calibration.calibrate_camera`); optionally
both are then refined jointly over many tracked frames
(:func:`~analysis.capture.bundle.bundle_adjust`). The world frame is the
helmet frame at that session frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.capture.calibration import (MIN_POINTS, CalibrationError, CameraCalibration,
                                          LensModel, calibrate_camera, dlt)
from analysis.capture.cameras import Camera, CameraGroup
from analysis.errors import WorkbenchError
from analysis.progress import Progress, report
from analysis.session.labels import load_labels
from analysis.session.manifest import REFERENCE_POINTS, Session


@dataclass
class ReferenceObservations:
    """R1..R15 as seen by every view in one session frame.

    Attributes
    ----------
    frame : int
    points : dict[str, ndarray]
        ``{view: (15, 2)}`` distorted pixels, NaN where not seen.
    source : str
        ``"labels"``, ``"labels+tracks"`` (labels replaced by the tracked dot
        centroids of the same frame where they agree), ``"tracks"`` or
        ``"automatic"``.
    """

    frame: int
    points: dict[str, np.ndarray]
    source: str


@dataclass
class SessionCalibration:
    """What :func:`calibrate_session` produced and stored.

    Attributes
    ----------
    calibrations : dict[str, CameraCalibration]
    observations : ReferenceObservations
    bundle : dict or None
        Summary of the joint refinement: frames used, RMS, and the held-out
        frame error of the single-frame and bundle cameras.
    """

    calibrations: dict[str, CameraCalibration]
    observations: ReferenceObservations
    bundle: dict[str, Any] | None = None

    @property
    def group(self) -> CameraGroup:
        """The calibrated cameras as a :class:`CameraGroup`, in view order."""
        return _group(self.calibrations, list(self.calibrations))


# -- reference observations ---------------------------------------------------------

def stereo_views(session: Session) -> list[str]:
    """The session's views, refused with a clear error when there are fewer than two."""
    views = list(session.views)
    if len(views) < 2:
        raise WorkbenchError(f"stereo reconstruction needs two cameras, the session has "
                             f"{len(views)}", path=session.manifest_path)
    return views


def _tracks_at(store, view: str, frame: int) -> np.ndarray | None:
    got = store.get_tracks(view)
    if got is None:
        return None
    uv, _, meta = got
    names = list(meta.get("markers", []))
    out = np.full((len(REFERENCE_POINTS), 2), np.nan)
    if not 0 <= frame < len(uv):
        return out
    for i, name in enumerate(REFERENCE_POINTS):
        if name in names:
            out[i] = uv[frame, names.index(name)]
    return out


def _count(points: np.ndarray) -> int:
    return int(np.all(np.isfinite(points), axis=1).sum())


def _best_tracked_frame(store, views: list[str]) -> int | None:
    seen = None
    for view in views:
        got = store.get_tracks(view)
        if got is None:
            return None
        uv, _, meta = got
        names = list(meta.get("markers", []))
        cols = [names.index(n) for n in REFERENCE_POINTS if n in names]
        if not cols:
            return None
        n = np.all(np.isfinite(uv[:, cols]), axis=-1).sum(axis=1)
        seen = n if seen is None else np.minimum(seen[:len(n)], n[:len(seen)])
    if seen is None or len(seen) == 0 or seen.max() < MIN_POINTS:
        return None
    return int(np.argmax(seen))


def reference_observations(session: Session, store, *, frame: int | None = None,
                           detection_settings=None) -> ReferenceObservations:
    """The reference points of one session frame in every view.

    Sources, in order: labels placed by hand (the project's, else
    ``labels.json``) when they are in `frame` (or `frame` is None), each
    replaced by the tracked centroid of its dot in that frame when the
    tracks agree with it to within 4 px; the 2D
    tracks at `frame` (or at the frame where most reference points are
    tracked in every view); automatic identification of detected dots in the
    video frame (`frame`, default the first one every camera recorded), whose
    result is stored as the views' labels (source ``"automatic"``) for a person to check.

    Raises
    ------
    WorkbenchError
        When labelled views disagree on the frame, or no source has at least
        six reference points in every view.
    """
    views = stereo_views(session)
    labels = load_labels(session, store)
    lab = {v: labels.array(v, REFERENCE_POINTS) for v in views}
    if all(_count(lab[v]) > 0 for v in views):
        frames = {v: labels.frame.get(v) for v in views}
        if len(set(frames.values())) > 1:
            raise WorkbenchError("the reference points are labelled in different frames ("
                                 + ", ".join(f"{v}: {f}" for v, f in frames.items())
                                 + "); both cameras must be labelled in the same session frame",
                                 path=session.labels_path)
        lframe = int(next(iter(frames.values())))
        if frame is None or frame == lframe:
            return _sharpen_with_tracks(store, views, ReferenceObservations(lframe, lab, "labels"),
                                        session.helmet_array())
    if frame is None:
        frame = _best_tracked_frame(store, views)
    if frame is not None:
        tracked = {v: _tracks_at(store, v, frame) for v in views}
        if all(t is not None and _count(t) >= MIN_POINTS for t in tracked.values()):
            return ReferenceObservations(int(frame), tracked, "tracks")
    frame = session.first_common_frame if frame is None else int(frame)
    named: dict[str, dict[str, tuple[float, float]]] = {}
    found = identify_in_video(session, frame, settings=detection_settings, named=named)
    if store is not None:
        # kept as labels (source "automatic") so that a person can see and correct them,
        # the fiducials too: tracking starts from these labels
        for view, pts in named.items():
            store.put_labels(view, frame, {n: p for n, p in pts.items() if n in session.markers},
                             source="automatic")
    return ReferenceObservations(frame, found, "automatic")


def _sharpen_with_tracks(store, views: list[str], ref: ReferenceObservations,
                         helmet: np.ndarray | None = None, *, max_px: float = 4.0,
                         outlier_px: float = 2.0) -> ReferenceObservations:
    """Replace hand-placed positions by the tracked dot centroids of the same frame.

    A hand-placed label is only as good as the click (about a pixel); the
    tracker, started from it, measures the dot's sub-pixel centroid. A tracked
    position more than `max_px` from its label is not trusted (a swapped
    identity) and the label is kept. With the `helmet` points, so is one that the
    other points do not confirm (:func:`_unconfirmed`): a centroid pulled a few
    pixels off by something beside the dot (tuning scene 109: R5 tracked 3.9 px off
    in the left view, its label 0.4 px off, and the calibration refused R5).
    """
    if store is None:
        return ref
    out, n_used = {}, 0
    for view in views:
        pts = ref.points[view].copy()
        tracked = _tracks_at(store, view, ref.frame)
        if tracked is not None:
            close = np.linalg.norm(tracked - pts, axis=1) <= max_px
            if helmet is not None:
                close &= ~_unconfirmed(helmet, pts, tracked, close, outlier_px)
            pts[close] = tracked[close]
            n_used += int(close.sum())
        out[view] = pts
    return ReferenceObservations(ref.frame, out, "labels+tracks" if n_used else ref.source)


def _unconfirmed(helmet: np.ndarray, labels: np.ndarray, tracked: np.ndarray,
                 replace: np.ndarray, outlier_px: float) -> np.ndarray:
    """The points of `replace` whose tracked position the other points do not confirm.

    Each point is predicted by a DLT of the others (the tracked positions where
    `replace`, else the labels); a tracked position more than `outlier_px` from that
    prediction, and farther than its label, is unconfirmed.
    """
    bad = np.zeros(len(labels), dtype=bool)
    both = np.where(replace[:, None], tracked, labels)
    seen = np.all(np.isfinite(both), axis=1)
    if seen.sum() <= MIN_POINTS:
        return bad
    for i in np.flatnonzero(replace & seen):        # a DLT of the others per point (<= 15)
        others = seen.copy()
        others[i] = False
        P = dlt(helmet[others], both[others])
        h = P @ np.append(helmet[i], 1.0)
        pred = h[:2] / h[2]
        e_track = float(np.linalg.norm(tracked[i] - pred))
        bad[i] = e_track > outlier_px and float(np.linalg.norm(labels[i] - pred)) < e_track
    return bad


def identify_in_video(session: Session, frame: int, *, settings=None,
                      nominal: dict[str, Camera] | None = None,
                      named: dict | None = None) -> dict[str, np.ndarray]:
    """Detect the dots of `frame` in every view and identify R1..R15 among them.

    Parameters
    ----------
    session : Session
    frame : int
        Session frame.
    settings : DetectionSettings, optional
    nominal : dict of Camera, optional
        Rough cameras by view; default the nominal rig, else a search over camera
        placements (:func:`~analysis.capture.helmet_id.identify_view`).
    named : dict, optional
        Filled with ``{view: {marker: (u, v)}}`` of every marker identified: R1..R15 and,
        without `nominal`, the fiducials P1..P4, P2b by their layout
        (:func:`~analysis.capture.identify.identify_dots`).

    Returns
    -------
    dict
        ``{view: (15, 2)}`` pixels, NaN where a point was not identified.
    """
    from analysis.capture.detect import detect_dots
    from analysis.capture.helmet_id import identify_reference_points
    from analysis.capture.identify import identify_dots
    from analysis.session.stereo import StereoMedia

    helmet = session.helmet_array()
    out = {}
    with StereoMedia(session) as media:
        for view in stereo_views(session):
            gray = media.frame(view, frame, gray=True)
            if gray is None:
                raise WorkbenchError(f"camera '{view}' did not record session frame {frame}")
            size = (gray.shape[1], gray.shape[0])
            dots = detect_dots(gray, settings, view=view)
            try:
                if nominal is None:     # the nominal rig, else a search over placements
                    points, _ = identify_dots(dots.centroids, helmet, view=view, size=size)
                elif view not in nominal:
                    raise WorkbenchError(f"no rough camera given for view '{view}'")
                else:
                    found = identify_reference_points(dots.centroids, helmet,
                                                      camera=nominal[view])
                    points = found.as_dict()
            except WorkbenchError as exc:
                raise WorkbenchError(f"view '{view}', frame {frame}: {exc.message}") from None
            out[view] = np.array([points.get(n, (np.nan, np.nan)) for n in REFERENCE_POINTS],
                                 dtype=float)
            if named is not None:
                named[view] = points
    return out


# -- calibration ----------------------------------------------------------------------

def _bundle_frames(store, views: list[str], reference: int, n: int) -> list[int]:
    seen = None
    for view in views:
        uv, _, meta = store.get_tracks(view)
        names = list(meta.get("markers", []))
        cols = [names.index(r) for r in REFERENCE_POINTS if r in names]
        k = np.all(np.isfinite(uv[:, cols]), axis=-1).sum(axis=1) if cols else np.zeros(len(uv))
        seen = k if seen is None else np.minimum(seen[:len(k)], k[:len(seen)])
    good = np.flatnonzero(seen >= 8)
    good = good[good != reference]
    if len(good) > n - 1:
        good = good[np.round(np.linspace(0, len(good) - 1, n - 1)).astype(int)]
    return [reference] + [int(f) for f in good]


def _observation_stack(store, views: list[str], frames: list[int],
                       reference: ReferenceObservations | None = None) -> np.ndarray:
    """``(n_views, n_frames, 15, 2)`` tracked R1..R15; frame 0 from `reference` if given."""
    obs = np.stack([np.stack([_tracks_at(store, v, f) for f in frames]) for v in views])
    if reference is not None:
        obs[:, 0] = np.stack([reference.points[v] for v in views])
    return obs


def _observations_file(session: Session, store, view: str,
                       ref: ReferenceObservations) -> Path | None:
    """The file a person would correct when `view`'s reference observations are refused."""
    if ref.source.startswith("labels") and store is not None and store.labels(view)[1]:
        return session.project_path
    if ref.source.startswith("labels") and session.labels_path.is_file():
        return session.labels_path
    return session.project_path if store is not None else None


def calibrate_session(session: Session, store, *, frame: int | None = None,
                      bundle: bool = False, bundle_frames: int = 24,
                      model: LensModel | str = "auto", progress: Progress = None,
                      detection_settings=None) -> SessionCalibration:
    """Calibrate every camera of the session and store the results.

    Parameters
    ----------
    session : Session
    store : ProjectStore
    frame : int, optional
        Session frame of the reference observations (default: the labels'
        frame, else the best-tracked frame, else 0).
    bundle : bool
        Then refine both cameras jointly over up to `bundle_frames` tracked
        frames (needs 2D tracks of R1..R15), reporting held-out frame errors
        of the single-frame and the joint calibration. Without it, when
        tracks exist, the single-frame cameras are still scored on up to 12
        other tracked frames (``extra["heldout_frames_px"]``: each frame's
        helmet pose fitted, the cameras fixed).
    model : LensModel or "auto"
        Intrinsics and distortion terms fitted to the single frame ("auto":
        chosen by held-out error, see
        :func:`~analysis.capture.calibration.calibrate_camera`); the bundle
        adjustment fits one focal length, the principal point and k1 (or `model`).
    progress : callable, optional
        ``progress(done, total)``; returning False cancels.

    Returns
    -------
    SessionCalibration

    Raises
    ------
    WorkbenchError
        On degenerate or missing reference observations, naming the view.
    Cancelled
    """
    views = stereo_views(session)
    total = len(views) + (3 if bundle else 0)
    report(progress, 0, total)
    ref = reference_observations(session, store, frame=frame,
                                 detection_settings=detection_settings)
    helmet = session.helmet_array()
    cals: dict[str, CameraCalibration] = {}
    for k, view in enumerate(views):
        try:
            cals[view] = calibrate_camera(helmet, ref.points[view], names=REFERENCE_POINTS,
                                          name=view, model=model, frame=ref.frame)
        except CalibrationError as exc:
            raise CalibrationError(f"camera '{view}' (frame {ref.frame}, points from "
                                   f"{ref.source}): {exc.message}",
                                   path=_observations_file(session, store, view, ref)) from None
        cals[view].extra["source"] = ref.source
        report(progress, k + 1, total)
    summary = None
    if not bundle and all(store.get_tracks(v) is not None for v in views):
        frames = _bundle_frames(store, views, ref.frame, 13)[1:]
        if frames:
            from analysis.capture.bundle import heldout_frame_errors

            err = heldout_frame_errors(_group(cals, views), helmet,
                                       _observation_stack(store, views, frames))
            for k, view in enumerate(views):
                cals[view].extra["heldout_frames"] = frames
                cals[view].extra["heldout_frames_px"] = float(np.sqrt(np.nanmean(err[k] ** 2)))
    if bundle:
        bmodel = LensModel(radial=1, fix_aspect=True) if isinstance(model, str) else model
        summary = _run_bundle(store, views, ref, helmet, cals, bmodel, bundle_frames,
                              lambda d: report(progress, len(views) + d, total))
    for view, cal in cals.items():
        if summary is not None:
            cal.extra["bundle"] = summary
        store.put_calibration(view, cal.to_dict())
    store.log("calibrate", f"frame {ref.frame} ({ref.source}): " + ", ".join(
        f"{v} RMS {c.rms:.3f} px, held-out {c.heldout_rms:.3f} px" for v, c in cals.items())
        + (f"; bundle over {summary['frames']} frames" if summary else ""))
    return SessionCalibration(calibrations=cals, observations=ref, bundle=summary)


def _group(cals: dict[str, CameraCalibration], views: list[str]) -> CameraGroup:
    return CameraGroup([cals[v].camera for v in views])


def _run_bundle(store, views, ref, helmet, cals, model, n_frames, tick) -> dict[str, Any]:
    from analysis.capture.bundle import heldout_frame_errors

    if any(store.get_tracks(v) is None for v in views):
        raise WorkbenchError("bundle adjustment needs the 2D tracks of R1..R15 in both views: "
                             "run `visemes track` first")
    frames = _bundle_frames(store, views, ref.frame, n_frames)
    if len(frames) < 4:
        raise WorkbenchError(f"bundle adjustment needs R1..R15 tracked in at least 4 frames of "
                             f"both views, found {len(frames)}")
    obs = _observation_stack(store, views, frames, ref)
    single = _group(cals, views)
    fit = [0] + list(range(2, len(frames), 2))
    held = list(range(1, len(frames), 2))
    first = single.bundle_adjust(helmet, obs[:, fit], model=model)
    tick(1)
    e_single = heldout_frame_errors(single, helmet, obs[:, held])
    e_bundle = heldout_frame_errors(first.cameras, helmet, obs[:, held])
    tick(2)
    final = first.cameras.bundle_adjust(helmet, obs, model=model)
    tick(3)
    for v, cam in zip(views, final.cameras):
        cal = cals[v]
        m = np.all(np.isfinite(ref.points[v]), axis=1)
        cal.camera = cam
        cal.residuals = np.linalg.norm(cam.project(helmet[m]) - ref.points[v][m], axis=1)
        cal.method = cal.method + "+bundle"

    def rms(e: np.ndarray, axis=None) -> Any:
        return np.sqrt(np.nanmean(e**2, axis=axis))
    return {"frames": len(frames), "frame_list": frames,
            "rms_px": {v: float(r) for v, r in zip(views, final.rms())},
            "heldout_frames": [frames[i] for i in held],
            "heldout_single_px": {v: float(r) for v, r in zip(views, rms(e_single, (1, 2)))},
            "heldout_bundle_px": {v: float(r) for v, r in zip(views, rms(e_bundle, (1, 2)))}}
