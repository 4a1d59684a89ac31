"""Reconstructing a session: its markers' 3D trajectories in the head frame, and their export.

``reconstruct_session`` triangulates every tracked marker in every frame with
the stored calibration (:mod:`analysis.capture.session_calibration`), fits
the head pose per frame from R1..R15 and expresses every marker in the head
frame, storing ``trajectories`` in the project.
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.capture.calibration import CameraCalibration, calibration_document
from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.headframe import fit_head_poses, to_head_frame
from analysis.capture.session_calibration import stereo_views
from analysis.capture.triangulation import triangulate_with_residuals
from analysis.errors import WorkbenchError
from analysis.progress import Progress, report
from analysis.session.files import atomic_text
from analysis.markers import REFERENCE_POINTS, TRACK_FLAGS, quality
from analysis.session.manifest import Session, write_json_atomic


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
        Helmet points the head-pose fit dropped as outliers or left out as doubtful.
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


# -- reconstruction ---------------------------------------------------------------------

def load_cameras(session: Session, store) -> CameraGroup:
    """The stored calibration of every view as a :class:`CameraGroup` (session view order)."""
    cams = []
    for view in stereo_views(session):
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
    "residual_mm", "head_R", "head_t", "rejected", "head_rms_mm", "flags", "quality"},
    meta={"markers", "fps", ...})``; ``flags`` (n_frames, n_markers) carries
    :data:`~analysis.markers.TRACK_FLAGS` bits: ``missing`` where no 3D
    point, ``filled`` where a view's 2D position was interpolated over a gap,
    ``doubtful`` where a view's position is doubtful or the stereo check
    (:mod:`analysis.capture.stereo_check`) fails; ``quality`` is
    :func:`analysis.markers.quality` of the flags (0 missing, 1 measured, 2 filled,
    3 doubtful).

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
        When a camera is not calibrated, a view has no tracks, fewer than
        three reference points are tracked anywhere, or no frame has a head pose.
    """
    views = stereo_views(session)
    report(progress, 0, 4)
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
    report(progress, 1, 4)
    flat = group.undistort(obs.reshape(len(views), -1, 2))
    tri = triangulate_with_residuals(flat, group.P)
    world = tri.points.reshape(n_frames, len(markers), 3)
    res_px = tri.residual_px.reshape(n_frames, len(markers))
    res_mm = tri.residual_mm.reshape(n_frames, len(markers))
    report(progress, 2, 4)
    ref_cols = [markers.index(r) for r in REFERENCE_POINTS if r in markers]
    ref_names = [markers[c] for c in ref_cols]
    if len(ref_cols) < 3:
        raise WorkbenchError("fewer than three reference points are tracked: the head pose "
                             "cannot be found", path=session.project_path)
    model = np.array([session.helmet[n] for n in ref_names])
    doubtful = _doubtful(session, group, views, tracks, markers, res_px)
    # a doubtful helmet point does not place the head where enough others are trusted
    poses = fit_head_poses(model, world[:, ref_cols], doubtful=doubtful[:, ref_cols])
    if not np.isfinite(poses.t[:, 0]).any():
        seen = int(np.isfinite(world[:, ref_cols, 0]).sum(axis=1).max())
        raise WorkbenchError(
            f"no head pose in any of the {n_frames} frames: at most {seen} reference points "
            f"are seen by both cameras in one frame (3 are needed). Try: check the tracks of "
            f"R1..R15 in both views (`visemes info`), re-track, or re-calibrate",
            path=session.project_path)
    head = to_head_frame(world, poses.R, poses.t)
    filled = np.zeros((n_frames, len(markers)), dtype=bool)
    for view in views:
        uv, fl, meta = tracks[view]
        cols = [markers.index(n) for n in meta.get("markers", [])]
        filled[:fl.shape[0], cols] |= (fl & TRACK_FLAGS["filled"]) > 0
    flags = np.where(np.isnan(world[..., 0]), TRACK_FLAGS["missing"], 0) | \
        np.where(filled & np.isfinite(world[..., 0]), TRACK_FLAGS["filled"], 0)
    flags = flags | np.where(doubtful & np.isfinite(world[..., 0]), TRACK_FLAGS["doubtful"], 0)
    rejected = np.zeros((n_frames, len(REFERENCE_POINTS)), dtype=bool)
    rejected[:, [REFERENCE_POINTS.index(n) for n in ref_names]] = poses.rejected
    report(progress, 3, 4)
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
                                      "flags": flags.astype(np.uint8),
                                      "quality": quality(flags)}, meta)
    finite = np.isfinite(res_mm)
    store.log("reconstruct", f"{n_frames} frames, {len(markers)} markers, "
              f"{int(finite.sum())} points; median residual "
              f"{np.nanmedian(res_px) if finite.any() else float('nan'):.3f} px; "
              f"{int(rejected.sum())} helmet points rejected")
    report(progress, 4, 4)
    return Reconstruction(markers=markers, head=head, world=world, residual_px=res_px,
                          residual_mm=res_mm, head_R=poses.R, head_t=poses.t,
                          rejected=rejected, meta=meta)


def _doubtful(session: Session, group: CameraGroup, views: list[str], tracks: dict,
              markers: list[str], residual_px: np.ndarray) -> np.ndarray:
    """``(n_frames, n_markers)`` 3D positions to doubt: a view's 2D position is doubtful
    (the tracking's stereo check), or the stereo check of the stored tracks fails now
    (:func:`~analysis.capture.stereo_check.check_stereo`: residual, jump, speed, region)."""
    from analysis.capture.stereo_check import StereoCheckSettings, check_stereo

    n = residual_px.shape[0]
    uv, fl = {}, {}
    for view in views:
        u, f, meta = tracks[view]
        cols = [markers.index(name) for name in meta.get("markers", [])]
        uv[view] = np.full((n, len(markers), 2), np.nan)
        fl[view] = np.full((n, len(markers)), TRACK_FLAGS["missing"], np.uint8)
        uv[view][:u.shape[0], cols] = u
        fl[view][:f.shape[0], cols] = f
    out = np.zeros((n, len(markers)), bool)
    for view in views:
        out |= (fl[view] & TRACK_FLAGS["doubtful"]) != 0
    out |= residual_px > StereoCheckSettings().max_residual_px
    if len(views) == 2:
        check = check_stereo(uv, fl, group, markers, session.helmet, fps=session.fps)
        out |= check.doubtful
    return out


# -- exports ----------------------------------------------------------------------------

def write_trajectories_csv(path: str | Path, head: np.ndarray, residual_mm: np.ndarray,
                           markers: list[str], fps: float, *,
                           quality: np.ndarray | None = None) -> Path:
    """Write ``trajectories.csv``: frame, time_s, marker, x, y, z (head frame, mm),
    residual_mm, quality.

    One row per session frame and marker that was reconstructed (rows with
    no 3D position are left out), ordered by frame then marker. ``quality`` is
    ``measured``, ``filled`` or ``doubtful`` (:func:`analysis.markers.quality` of the
    trajectories' flags), empty where `quality` is None.
    """
    from analysis.markers import QUALITIES

    path = Path(path)
    with atomic_text(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "marker", "x", "y", "z", "residual_mm", "quality"])
        ok = np.all(np.isfinite(head), axis=-1)
        for f, j in zip(*np.nonzero(ok)):
            x, y, z = head[f, j]
            r = residual_mm[f, j]
            q = QUALITIES[int(quality[f, j])] if quality is not None else ""
            w.writerow([int(f), f"{f / fps:.6f}", markers[j], f"{x:.4f}", f"{y:.4f}",
                        f"{z:.4f}", f"{r:.4f}" if np.isfinite(r) else "", q])
    return path


def export_calibration(session: Session, store, out_dir: str | Path) -> list[Path]:
    """Write ``calibration.json`` (``docs/formats.md``) to `out_dir` if a camera is calibrated.

    Returns
    -------
    list of Path
        The file written, or an empty list when no camera is calibrated.
    """
    cals = {}
    for view in stereo_views(session):
        data = store.get_calibration(view)
        if data:
            cals[view] = CameraCalibration.from_dict(view, data)
    if not cals:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "calibration.json", calibration_document(cals))
    return [out / "calibration.json"]


def export_trajectories(session: Session, store, out_dir: str | Path) -> list[Path]:
    """Write ``trajectories.csv`` (``docs/formats.md``) to `out_dir` if trajectories exist.

    Returns
    -------
    list of Path
        The file written, or an empty list when the project holds no trajectories.
    """
    got = store.get_arrays("trajectories")
    if got is None:
        return []
    arrays, meta = got
    if not np.all(np.isfinite(arrays["head"]), axis=-1).any():
        raise WorkbenchError("nothing to write into trajectories.csv: no marker has a "
                             "head-frame position in any frame (no head pose, or no marker "
                             "seen by both cameras). Try: `visemes info` to see what was "
                             "tracked, then re-track or re-calibrate and reconstruct",
                             path=session.project_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    q = arrays.get("quality")
    if q is None and "flags" in arrays:
        q = quality(arrays["flags"])
    return [write_trajectories_csv(out / "trajectories.csv", arrays["head"],
                                   arrays["residual_mm"], list(meta["markers"]),
                                   float(meta.get("fps", session.fps)), quality=q)]


def export_reconstruction(session: Session, store, out_dir: str | Path) -> list[Path]:
    """Write ``calibration.json`` and ``trajectories.csv`` (``docs/formats.md``) to `out_dir`.

    Returns
    -------
    list of Path
        The files written (``trajectories.csv`` only when trajectories exist).

    Raises
    ------
    WorkbenchError
        When the cameras are not calibrated.
    """
    written = export_calibration(session, store, out_dir)
    if not written:
        raise WorkbenchError("nothing to export: the cameras are not calibrated",
                             path=session.project_path)
    return written + export_trajectories(session, store, out_dir)
