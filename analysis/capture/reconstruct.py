"""Pipeline glue: calibrate a session's cameras, reconstruct its 3D trajectories, export.

``calibrate_session`` takes the reference observations R1..R15 of one session
frame from the labels (the project's, else ``labels.json``), else from the
2D tracks, else by detecting the dots in the video frame and identifying them
against the helmet from the rig's nominal placement. The world frame is the
helmet frame at that session frame.

``reconstruct_session`` triangulates every tracked marker in every frame,
fits the head pose per frame from R1..R15 and expresses every marker in the
head frame, storing ``trajectories`` in the project.
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from analysis.capture.calibration import (MIN_POINTS, CameraCalibration, LensModel,
                                          calibrate_camera, calibration_document)
from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.headframe import fit_head_poses, to_head_frame
from analysis.capture.triangulation import triangulate_with_residuals
from analysis.errors import Cancelled, WorkbenchError
from analysis.session.files import atomic_text
from analysis.session.labels import load_labels
from analysis.session.manifest import REFERENCE_POINTS, Session, write_json_atomic
from analysis.session.store import TRACK_FLAGS

Progress = Callable[[int, int], Any] | None


def _tick(progress: Progress, done: int, total: int) -> None:
    if progress is not None and progress(done, total) is False:
        raise Cancelled()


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
        return CameraGroup([c.camera for c in self.calibrations.values()])


@dataclass
class Reconstruction:
    """3D trajectories of every marker, in the world and the head frame.

    Attributes
    ----------
    markers : list of str
    head, world : (n_frames, n_markers, 3) ndarray
        mm, NaN where fewer than two views saw the marker (``head`` is also
        NaN where the head pose could not be fitted).
    residual_px, residual_mm : (n_frames, n_markers) ndarray
    head_R : (n_frames, 3, 3) ndarray
    head_t : (n_frames, 3) ndarray
        ``world = head_R @ head + head_t``.
    rejected : (n_frames, 15) bool ndarray
        Helmet points the head-pose fit dropped as outliers.
    """

    markers: list[str]
    head: np.ndarray
    world: np.ndarray
    residual_px: np.ndarray
    residual_mm: np.ndarray
    head_R: np.ndarray
    head_t: np.ndarray
    rejected: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


# -- reference observations ---------------------------------------------------------

def _views(session: Session) -> list[str]:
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
    video frame (`frame`, default 0), whose result is stored as the views'
    labels (source ``"automatic"``) for a person to check.

    Raises
    ------
    WorkbenchError
        When labelled views disagree on the frame, or no source has at least
        six reference points in every view.
    """
    views = _views(session)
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
            return _sharpen_with_tracks(store, views, ReferenceObservations(lframe, lab, "labels"))
    if frame is None:
        frame = _best_tracked_frame(store, views)
    if frame is not None:
        tracked = {v: _tracks_at(store, v, frame) for v in views}
        if all(t is not None and _count(t) >= MIN_POINTS for t in tracked.values()):
            return ReferenceObservations(int(frame), tracked, "tracks")
    frame = 0 if frame is None else int(frame)
    found = identify_in_video(session, frame, settings=detection_settings)
    if store is not None:
        # kept as labels (source "automatic") so that a person can see and correct them
        for view, pts in found.items():
            ok = np.all(np.isfinite(pts), axis=1)
            store.put_labels(view, frame, {n: (float(p[0]), float(p[1]))
                                           for n, p, k in zip(REFERENCE_POINTS, pts, ok) if k},
                             source="automatic")
    return ReferenceObservations(frame, found, "automatic")


def _sharpen_with_tracks(store, views: list[str], ref: ReferenceObservations, *,
                         max_px: float = 4.0) -> ReferenceObservations:
    """Replace hand-placed positions by the tracked dot centroids of the same frame.

    A hand-placed label is only as good as the click (about a pixel); the
    tracker, started from it, measures the dot's sub-pixel centroid. A tracked
    position more than `max_px` from its label is not trusted (a swapped
    identity) and the label is kept.
    """
    if store is None:
        return ref
    out, n_used = {}, 0
    for view in views:
        pts = ref.points[view].copy()
        tracked = _tracks_at(store, view, ref.frame)
        if tracked is not None:
            close = np.linalg.norm(tracked - pts, axis=1) <= max_px
            pts[close] = tracked[close]
            n_used += int(close.sum())
        out[view] = pts
    return ReferenceObservations(ref.frame, out, "labels+tracks" if n_used else ref.source)


def identify_in_video(session: Session, frame: int, *, settings=None,
                      nominal: dict[str, Camera] | None = None) -> dict[str, np.ndarray]:
    """Detect the dots of `frame` in every view and identify R1..R15 among them.

    Parameters
    ----------
    session : Session
    frame : int
        Session frame.
    settings : DetectionSettings, optional
    nominal : dict of Camera, optional
        Rough cameras by view; default :func:`~analysis.capture.helmet_id.nominal_cameras`.

    Returns
    -------
    dict
        ``{view: (15, 2)}`` pixels, NaN where a point was not identified.
    """
    from analysis.capture.detect import detect_dots
    from analysis.capture.helmet_id import identify_reference_points, nominal_cameras
    from analysis.session.media import StereoMedia

    helmet = session.helmet_array()
    out = {}
    with StereoMedia(session) as media:
        for view in _views(session):
            gray = media.frame(view, frame, gray=True)
            if gray is None:
                raise WorkbenchError(f"camera '{view}' did not record session frame {frame}")
            size = (gray.shape[1], gray.shape[0])
            rough = (nominal or nominal_cameras(size=size)).get(view)
            if rough is None:
                raise WorkbenchError(f"no nominal placement for view '{view}': label the "
                                     f"reference points by hand")
            dots = detect_dots(gray, settings, view=view)
            try:
                found = identify_reference_points(dots.centroids, helmet, camera=rough)
            except WorkbenchError as exc:
                raise WorkbenchError(f"view '{view}', frame {frame}: {exc.message}") from None
            out[view] = found.points2d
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
                       reference: ReferenceObservations) -> np.ndarray:
    obs = np.stack([np.stack([_tracks_at(store, v, f) for v in views]) for f in frames])
    obs[0] = np.stack([reference.points[v] for v in views])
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
    from analysis.capture.calibration import CalibrationError

    views = _views(session)
    total = len(views) + (3 if bundle else 0)
    _tick(progress, 0, total)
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
        _tick(progress, k + 1, total)
    summary = None
    if not bundle and all(store.get_tracks(v) is not None for v in views):
        frames = _bundle_frames(store, views, ref.frame, 13)[1:]
        if frames:
            from analysis.capture.bundle import heldout_frame_errors

            obs = np.stack([np.stack([_tracks_at(store, v, f) for v in views]) for f in frames])
            err = heldout_frame_errors([cals[v].camera for v in views], helmet, obs)
            for k, view in enumerate(views):
                cals[view].extra["heldout_frames"] = frames
                cals[view].extra["heldout_frames_px"] = float(np.sqrt(np.nanmean(err[:, k] ** 2)))
    if bundle:
        bmodel = LensModel(radial=1, fix_aspect=True) if isinstance(model, str) else model
        summary = _run_bundle(store, views, ref, helmet, cals, bmodel, bundle_frames,
                              lambda d: _tick(progress, len(views) + d, total))
    for view, cal in cals.items():
        if summary is not None:
            cal.extra["bundle"] = summary
        store.put_calibration(view, cal.to_dict())
    store.log("calibrate", f"frame {ref.frame} ({ref.source}): " + ", ".join(
        f"{v} RMS {c.rms:.3f} px, held-out {c.heldout_rms:.3f} px" for v, c in cals.items())
        + (f"; bundle over {summary['frames']} frames" if summary else ""))
    return SessionCalibration(calibrations=cals, observations=ref, bundle=summary)


def _run_bundle(store, views, ref, helmet, cals, model, n_frames, tick) -> dict[str, Any]:
    from analysis.capture.bundle import bundle_adjust, heldout_frame_errors

    if any(store.get_tracks(v) is None for v in views):
        raise WorkbenchError("bundle adjustment needs the 2D tracks of R1..R15 in both views: "
                             "run `visemes track` first")
    frames = _bundle_frames(store, views, ref.frame, n_frames)
    if len(frames) < 4:
        raise WorkbenchError(f"bundle adjustment needs R1..R15 tracked in at least 4 frames of "
                             f"both views, found {len(frames)}")
    obs = _observation_stack(store, views, frames, ref)
    single = [cals[v].camera for v in views]
    fit = [0] + list(range(2, len(frames), 2))
    held = list(range(1, len(frames), 2))
    first = bundle_adjust(single, helmet, obs[fit], model=model)
    tick(1)
    e_single = heldout_frame_errors(single, helmet, obs[held])
    e_bundle = heldout_frame_errors(first.cameras, helmet, obs[held])
    tick(2)
    final = bundle_adjust(first.cameras, helmet, obs, model=model)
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
            "heldout_single_px": {v: float(r) for v, r in zip(views, rms(e_single, (0, 2)))},
            "heldout_bundle_px": {v: float(r) for v, r in zip(views, rms(e_bundle, (0, 2)))}}


# -- reconstruction ---------------------------------------------------------------------

def load_cameras(session: Session, store) -> CameraGroup:
    """The stored calibration of every view as a :class:`CameraGroup` (session view order)."""
    cams = []
    for view in _views(session):
        cal = store.get_calibration(view)
        if not cal:
            raise WorkbenchError(f"camera '{view}' is not calibrated: run `visemes calibrate` first",
                                 path=session.project_path)
        cams.append(Camera.from_dict(view, cal))
    return CameraGroup(cams)


def inputs_digest(tracks: dict[str, tuple[np.ndarray, list[str]]],
                  calibrations: dict[str, dict | None]) -> str:
    """A digest of what trajectories are computed from, to tell when they are out of date.

    Parameters
    ----------
    tracks : dict
        ``{view: (uv (n_frames, n_markers, 2) with corrections applied, marker names)}``.
    calibrations : dict
        ``{view: calibration document or None}``.

    Returns
    -------
    str
        A hex digest; equal digests mean the same tracks and calibrations.
    """
    h = hashlib.sha1()
    for view in sorted(tracks):
        uv, names = tracks[view]
        h.update(view.encode())
        h.update(json.dumps(list(names)).encode())
        h.update(np.ascontiguousarray(uv, dtype=np.float64).tobytes())
    for view in sorted(calibrations):
        h.update(view.encode())
        h.update(json.dumps(calibrations[view], sort_keys=True, default=str).encode())
    return h.hexdigest()


def trajectories_out_of_date(session: Session, store) -> bool | None:
    """Whether the stored trajectories were computed from other tracks (a person's
    corrections since, re-tracking) or another calibration than the stored ones.

    Returns None when there are no trajectories or they carry no digest (older ones).
    """
    got = store.get_arrays("trajectories")
    if got is None or "inputs" not in got[1]:
        return None
    views = list(got[1].get("views", session.views))
    tracks = {}
    for view in views:
        t = store.get_tracks(view)
        if t is None:
            return True
        tracks[view] = (t[0], t[2].get("markers", []))
    calibrations = {view: store.get_calibration(view) for view in views}
    return inputs_digest(tracks, calibrations) != got[1]["inputs"]


def reconstruct_session(session: Session, store, *, progress: Progress = None) -> Reconstruction:
    """Triangulate every tracked marker, fit the head pose per frame, store trajectories.

    Stores ``store.put_arrays("trajectories", {"head", "world", "residual_px",
    "residual_mm", "head_R", "head_t", "rejected", "head_rms_mm", "flags"},
    meta={"markers", "fps", ...})``; ``flags`` (n_frames, n_markers) carries
    :data:`~analysis.session.store.TRACK_FLAGS` bits: ``missing`` where no 3D
    point, ``filled`` where a view's 2D position was interpolated over a gap.

    Parameters
    ----------
    session : Session
    store : ProjectStore
    progress : callable, optional
        ``progress(done, total)``; returning False cancels.

    Returns
    -------
    Reconstruction

    Raises
    ------
    WorkbenchError
        When a camera is not calibrated, a view has no tracks, or fewer than
        three reference points are tracked anywhere.
    """
    views = _views(session)
    _tick(progress, 0, 4)
    group = load_cameras(session, store)
    tracks = {}
    for view in views:
        got = store.get_tracks(view)
        if got is None:
            raise WorkbenchError(f"no 2D tracks for camera '{view}': run `visemes track` first",
                                 path=session.project_path)
        tracks[view] = got
    markers = [m for m in session.markers if any(m in t[2].get("markers", []) for t in tracks.values())]
    markers += [m for t in tracks.values() for m in t[2].get("markers", []) if m not in markers]
    n_frames = max(t[0].shape[0] for t in tracks.values())
    obs = np.full((len(views), n_frames, len(markers), 2), np.nan)
    for k, view in enumerate(views):
        uv, _, meta = tracks[view]
        names = list(meta.get("markers", []))
        if len(names) != uv.shape[1]:
            raise WorkbenchError(f"tracks of camera '{view}' name {len(names)} markers for "
                                 f"{uv.shape[1]} columns", path=session.project_path)
        cols = [markers.index(n) for n in names]
        obs[k, :uv.shape[0], cols] = np.moveaxis(uv, 1, 0)
    _tick(progress, 1, 4)
    flat = group.undistort(obs.reshape(len(views), -1, 2))
    tri = triangulate_with_residuals(flat, group.P)
    world = tri.points.reshape(n_frames, len(markers), 3)
    res_px = tri.residual_px.reshape(n_frames, len(markers))
    res_mm = tri.residual_mm.reshape(n_frames, len(markers))
    _tick(progress, 2, 4)
    ref_cols = [markers.index(r) for r in REFERENCE_POINTS if r in markers]
    ref_names = [markers[c] for c in ref_cols]
    if len(ref_cols) < 3:
        raise WorkbenchError("fewer than three reference points are tracked: the head pose "
                             "cannot be found", path=session.project_path)
    model = np.array([session.helmet[n] for n in ref_names])
    poses = fit_head_poses(model, world[:, ref_cols])
    head = to_head_frame(world, poses.R, poses.t)
    filled = np.zeros((n_frames, len(markers)), dtype=bool)
    for view in views:
        uv, fl, meta = tracks[view]
        cols = [markers.index(n) for n in meta.get("markers", [])]
        filled[:fl.shape[0], cols] |= (fl & TRACK_FLAGS["filled"]) > 0
    flags = np.where(np.isnan(world[..., 0]), TRACK_FLAGS["missing"], 0) | \
        np.where(filled & np.isfinite(world[..., 0]), TRACK_FLAGS["filled"], 0)
    rejected = np.zeros((n_frames, len(REFERENCE_POINTS)), dtype=bool)
    rejected[:, [REFERENCE_POINTS.index(n) for n in ref_names]] = poses.rejected
    _tick(progress, 3, 4)
    frame0 = (store.get_calibration(views[0]) or {}).get("frame")
    meta = {"markers": markers, "fps": session.fps, "views": views,
            "world_frame": f"helmet frame at session frame {frame0}",
            "n_rejected": int(rejected.sum()),
            "frames_without_pose": int(np.isnan(poses.t[:, 0]).sum()),
            "inputs": inputs_digest({v: (tracks[v][0], tracks[v][2].get("markers", []))
                                     for v in views},
                                    {v: store.get_calibration(v) for v in views})}
    store.put_arrays("trajectories", {"head": head, "world": world, "residual_px": res_px,
                                      "residual_mm": res_mm, "head_R": poses.R,
                                      "head_t": poses.t, "rejected": rejected,
                                      "head_rms_mm": poses.rms,
                                      "flags": flags.astype(np.uint8)}, meta)
    finite = np.isfinite(res_mm)
    store.log("reconstruct", f"{n_frames} frames, {len(markers)} markers, "
              f"{int(finite.sum())} points; median residual "
              f"{np.nanmedian(res_px) if finite.any() else float('nan'):.3f} px; "
              f"{int(rejected.sum())} helmet points rejected")
    _tick(progress, 4, 4)
    return Reconstruction(markers=markers, head=head, world=world, residual_px=res_px,
                          residual_mm=res_mm, head_R=poses.R, head_t=poses.t,
                          rejected=rejected, meta=meta)


# -- exports ----------------------------------------------------------------------------

def write_trajectories_csv(path: str | Path, head: np.ndarray, residual_mm: np.ndarray,
                           markers: list[str], fps: float) -> Path:
    """Write ``trajectories.csv``: frame, time_s, marker, x, y, z (head frame, mm), residual_mm.

    One row per session frame and marker that was reconstructed (rows with
    no 3D position are left out), ordered by frame then marker.
    """
    path = Path(path)
    with atomic_text(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "marker", "x", "y", "z", "residual_mm"])
        ok = np.all(np.isfinite(head), axis=-1)
        for f, j in zip(*np.nonzero(ok)):
            x, y, z = head[f, j]
            r = residual_mm[f, j]
            w.writerow([int(f), f"{f / fps:.6f}", markers[j], f"{x:.4f}", f"{y:.4f}",
                        f"{z:.4f}", f"{r:.4f}" if np.isfinite(r) else ""])
    return path


def export_reconstruction(session: Session, store, out_dir: str | Path) -> list[Path]:
    """Write ``calibration.json`` and ``trajectories.csv`` (DESIGN "Exports") to `out_dir`.

    Returns
    -------
    list of Path
        The files written (``trajectories.csv`` only when trajectories exist).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    cals = {}
    for view in _views(session):
        data = store.get_calibration(view)
        if data:
            cals[view] = CameraCalibration.from_dict(view, data)
    if not cals:
        raise WorkbenchError("nothing to export: the cameras are not calibrated",
                             path=session.project_path)
    doc = calibration_document(cals)
    write_json_atomic(out / "calibration.json", doc)
    written.append(out / "calibration.json")
    got = store.get_arrays("trajectories")
    if got is not None:
        arrays, meta = got
        written.append(write_trajectories_csv(out / "trajectories.csv", arrays["head"],
                                              arrays["residual_mm"], list(meta["markers"]),
                                              float(meta.get("fps", session.fps))))
    return written
