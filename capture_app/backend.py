"""The analysis calls the GUI makes, in one place.

Every number the window shows comes from :mod:`analysis`; this module only
adapts its calls to what the widgets need (imports are lazy so that the
window opens fast and a missing step only disables its panel).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from analysis.progress import Progress


# -- cameras and reprojection ------------------------------------------------------
def camera_group(session_model) -> Any | None:
    """The calibrated views as an ``analysis.capture.cameras.CameraGroup``, or None."""
    from analysis.capture.cameras import CameraGroup

    cals = {v: session_model.calibration(v) for v in session_model.views}
    cals = {v: c for v, c in cals.items() if c}
    if not cals:
        return None
    return CameraGroup.from_dict({"cameras": cals})


def helmets_in_world(helmet: np.ndarray, head_R: np.ndarray, head_t: np.ndarray) -> np.ndarray:
    """The helmet model ``(15, 3)`` placed by every frame's head pose ``(n, 3, 3)``,
    ``(n, 3)``: world mm ``(n, 15, 3)`` (NaN where the pose is)."""
    from analysis.capture.headframe import to_world_frame
    head_R = np.asarray(head_R, dtype=float)
    return to_world_frame(np.broadcast_to(helmet, (len(head_R),) + np.shape(helmet)),
                          head_R, np.asarray(head_t, dtype=float))


def identify_reference_points(session, frame: int, settings=None) -> dict[str, np.ndarray]:
    """Automatic R1..R15 of session `frame`: ``{view: (15, 2)}`` pixels, NaN where not found."""
    from analysis.capture.session_calibration import identify_in_video
    return identify_in_video(session, frame, settings=settings)


# -- detection -------------------------------------------------------------------------
def detection_available() -> bool:
    """Whether the marker detector (analysis.capture.detect) can be imported."""
    try:
        import analysis.capture.detect  # noqa: F401
    except ImportError:
        return False
    return True


def detection_settings_class():
    """The ``DetectionSettings`` dataclass."""
    from analysis.capture.detect import DetectionSettings
    return DetectionSettings


def tracking_settings_class():
    """The ``TrackingSettings`` dataclass (linking; holds a DetectionSettings)."""
    from analysis.capture.tracking import TrackingSettings
    return TrackingSettings


def load_detection(store):
    """The detection part of the project's tracking settings."""
    from analysis.capture.session_tracking import load_tracking_settings
    return load_tracking_settings(store).detection


def save_detection(store, detection) -> None:
    """Save `detection` into the project's tracking settings (one transaction)."""
    from dataclasses import replace

    from analysis.capture.session_tracking import load_tracking_settings, save_tracking_settings
    save_tracking_settings(store, replace(load_tracking_settings(store), detection=detection))


def load_tracking(store):
    """The project's saved ``TrackingSettings`` (defaults where none are saved)."""
    from analysis.capture.session_tracking import load_tracking_settings
    return load_tracking_settings(store)


def save_tracking(store, tracking) -> None:
    """Save the linking parameters of `tracking`, keeping the saved detection settings."""
    from dataclasses import replace

    from analysis.capture.session_tracking import load_tracking_settings, save_tracking_settings
    save_tracking_settings(store, replace(tracking, detection=load_tracking_settings(store).detection))


def detect_centroids(gray: np.ndarray, settings, view: str | None = None) -> np.ndarray:
    """``(n, 2)`` sub-pixel centroids (u, v) of the dots in `gray`."""
    from analysis.capture.detect import detect_dots
    return np.asarray(detect_dots(gray, settings, view=view).centroids, dtype=float).reshape(-1, 2)


def threshold_stages(gray: np.ndarray, settings, view: str | None = None):
    """The detector's intermediate images (``ThresholdStages``) for the live preview.

    Returns
    -------
    images : dict[str, ndarray]
        Stage name -> image (region of interest), in the detector's order.
    offset : (int, int)
        Top-left corner of the region of interest in the full image.
    centroids : (n, 2) ndarray
        The dots found, full-image pixels.
    level : float
        The threshold level used.
    """
    from analysis.capture.detect import threshold_stages as stages
    got = stages(gray, settings, view=view)
    return got.images(), tuple(got.offset), np.asarray(got.dots.centroids, float).reshape(-1, 2), \
        float(got.level)


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey ``(h, w)`` uint8 of an RGB ``(h, w, 3)`` or grey picture."""
    from analysis.capture.detect import to_gray as gray
    return gray(image)


# -- long jobs (run in capture_app.workers.Worker) ---------------------------------------
def estimate_offsets(session) -> dict:
    """``{view: OffsetEstimate}`` from the audio tracks (``estimate_start_frames``)."""
    from analysis.session.stereo import estimate_start_frames
    return estimate_start_frames(session)


def track(session, store, settings=None, progress: Progress = None):
    """Track both views (``track_session``); `settings` a TrackingSettings or None (saved ones)."""
    from analysis.capture.session_tracking import track_session
    store.check_writable("tracking")    # before the work, not on the write at the end
    return track_session(session, store, settings=settings, progress=progress)


def calibrate(session, store, frame: int | None = None, progress: Progress = None):
    """Calibrate both cameras (``calibrate_session``), from the labels of `frame` if given."""
    from analysis.capture.session_calibration import calibrate_session
    store.check_writable("calibration")    # before the work, not on the write at the end
    return calibrate_session(session, store, frame=frame, progress=progress)


def reconstruct(session, store, progress: Progress = None):
    """Triangulate and express in the head frame (``reconstruct_session``)."""
    from analysis.capture.reconstruct import reconstruct_session
    store.check_writable("triangulation")    # before the work, not on the write at the end
    return reconstruct_session(session, store, progress=progress)


def find_targets(session, store, progress: Progress = None):
    """The articulatory target of every phone (``targets_session``, Section 3.4), stored."""
    from analysis.visemes.targets import targets_session
    store.check_writable("finding the targets")    # before the work, not on the write at the end
    return targets_session(session, store, progress=progress)


# -- checks on what is stored ------------------------------------------------------------
def correction_doubt(tracks, frame: int, marker: str, u: float, v: float) -> str | None:
    """Why correcting `marker` to (u, v) in `frame` looks implausible (``correction_doubt``
    on the view's `tracks`, a models.session.Tracks or None), or None."""
    from analysis.capture.plausible import correction_doubt as doubt
    if tracks is None:
        return None
    return doubt(tracks.uv, tracks.markers, frame, marker, (u, v))


def trajectories_out_of_date(session, results) -> bool | None:
    """Whether the stored 3D trajectories were computed from other tracks or another
    calibration than the current ones (``trajectories_out_of_date``); `results` answers
    like the project store (``get_tracks``, ``get_calibration``, ``get_arrays``)."""
    from analysis.capture.reconstruct import trajectories_out_of_date as out_of_date
    return out_of_date(session, results)


def flag_runs(flags: np.ndarray, markers, names=("missing", "filled", "uncertain")) -> list:
    """Runs of consecutive frames whose track flags hold one of `names` (``flag_runs``):
    ``(marker, first, last, flag)`` each."""
    from analysis.capture.tracking import flag_runs as runs
    return runs(flags, markers, names=names)


def voices() -> list[str]:
    """The eSpeak NG voices installed (``list_voices``; empty where none are found)."""
    from analysis.speech.espeak import list_voices
    return list_voices()
