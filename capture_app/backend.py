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


def propose_detection(session, store, detection=None):
    """Detection settings proposed from the labelled dots (``propose_session_settings``):
    ``(DetectionSettings, SettingsProposal, [SettingChange])``, the changes from
    `detection`, the current settings (kept where the proposal says nothing, e.g. regions
    of interest)."""
    from analysis.capture.detect import DetectionSettings
    from analysis.capture.propose_settings import changed_settings, propose_session_settings
    detection = detection if detection is not None else DetectionSettings()
    settings, report = propose_session_settings(session, store, base=detection)
    return settings, report, changed_settings(detection, settings)


def why_no_dots(gray: np.ndarray, settings, view: str | None = None) -> str:
    """Why the detector finds nothing in `gray` (``why_no_dots``), or how many it finds."""
    from analysis.capture.propose_settings import why_no_dots as why
    return why(gray, settings, view=view)


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey ``(h, w)`` uint8 of an RGB ``(h, w, 3)`` or grey picture."""
    from analysis.capture.detect import to_gray as gray
    return gray(image)


def _in_window_terms(fn):
    """`fn` with the messages of its WorkbenchErrors in the window's terms
    (:func:`in_window_terms`: the window's buttons, not command lines)."""
    import functools

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        from analysis.errors import WorkbenchError
        try:
            return fn(*args, **kwargs)
        except WorkbenchError as exc:
            exc.message = in_window_terms(exc.message)
            exc.args = (str(exc),)
            raise
    return wrapped


# -- long jobs (run in capture_app.workers.Worker) ---------------------------------------
def estimate_offsets(session) -> dict:
    """``{view: OffsetEstimate}`` from the audio tracks (``estimate_start_frames``)."""
    from analysis.session.stereo import estimate_start_frames
    return estimate_start_frames(session)


@_in_window_terms
def track(session, store, settings=None, progress: Progress = None):
    """Track both views (``track_session``); `settings` a TrackingSettings or None (saved ones)."""
    from analysis.capture.session_tracking import track_session
    store.check_writable("tracking")    # before the work, not on the write at the end
    return track_session(session, store, settings=settings, progress=progress)


@_in_window_terms
def calibrate(session, store, frame: int | None = None, progress: Progress = None):
    """Calibrate both cameras (``calibrate_session``), from the labels of `frame` if given."""
    from analysis.capture.session_calibration import calibrate_session
    store.check_writable("calibration")    # before the work, not on the write at the end
    return calibrate_session(session, store, frame=frame, progress=progress)


@_in_window_terms
def reconstruct(session, store, progress: Progress = None):
    """Triangulate and express in the head frame (``reconstruct_session``)."""
    from analysis.capture.reconstruct import reconstruct_session
    store.check_writable("triangulation")    # before the work, not on the write at the end
    return reconstruct_session(session, store, progress=progress)


@_in_window_terms
def find_targets(session, store, progress: Progress = None):
    """The articulatory target of every phone (``targets_session``, Section 3.4), stored."""
    from analysis.visemes.targets import targets_session
    store.check_writable("finding the targets")    # before the work, not on the write at the end
    return targets_session(session, store, progress=progress)


# -- visemes: clustering, a person's decisions, the database (the viseme panel) ------------
def clustering_settings(store):
    """The ``ClusteringSettings`` the stored clustering was made with (defaults when none)."""
    from analysis.visemes.clustering import ClusteringSettings
    stored = store.get_clustering() if store is not None else None
    return ClusteringSettings.from_dict(stored["settings"]) if stored else ClusteringSettings()


def clustering_settings_with(settings, **changes):
    """`settings` with `changes` (k_min, k_max, runs, seed, separation_factor...), checked."""
    from dataclasses import replace
    return replace(settings, **changes).validate()


@_in_window_terms
def cluster(session, store, settings=None, progress: Progress = None) -> dict:
    """Cluster the stored targets into visemes (``cluster_session``, Section 3.5), stored;
    a person's decisions are kept and apply over the new clustering."""
    from analysis.visemes.build import cluster_session
    store.check_writable("clustering the visemes")
    return cluster_session(session, store, settings=settings, progress=progress)


def clustering_out_of_date(store) -> bool | None:
    """Whether the stored clustering was made from other targets (``clustering_out_of_date``);
    None without a clustering."""
    from analysis.visemes.build import clustering_out_of_date as stale
    return stale(store)


def targets_out_of_date(store) -> bool | None:
    """Whether the stored targets were found on a segmentation that was replaced since."""
    from analysis.commands.info import targets_out_of_date as stale
    return stale(store)


def viseme_state(store) -> dict:
    """What the viseme panel shows, from the store.

    Returns
    -------
    dict
        ``clustering`` (the record or None), ``out_of_date`` (bool or None),
        ``realisations`` (list of Realisation, empty without targets), ``visemes``
        (the ``VisemeSet`` after a person's edits, or None), ``edits`` (the stored
        decisions) and ``problem`` (why there are no visemes to show, or None).
    """
    from analysis.errors import WorkbenchError
    from analysis.visemes.build import session_realisations
    from analysis.visemes.decisions import apply_edits

    out = {"clustering": store.get_clustering(), "out_of_date": None, "realisations": [],
           "visemes": None, "edits": list(store.viseme_edits()), "problem": None}
    try:
        out["realisations"] = session_realisations(store)
    except WorkbenchError as exc:
        out["problem"] = in_window_terms(exc.message)
        return out
    if out["clustering"] is None:
        out["problem"] = in_window_terms("no viseme clustering yet: run `visemes cluster` first")
        return out
    out["out_of_date"] = clustering_out_of_date(store)
    out["visemes"] = apply_edits(out["clustering"], out["edits"], out["realisations"])
    return out


@_in_window_terms
def viseme_decision(store, op: str, *args, **kwargs) -> dict:
    """Record one decision (``analysis.visemes.decisions``: move, exclude, merge, split,
    rename), checked against the current visemes; returns the edit stored."""
    from analysis.visemes import decisions
    if op not in decisions.EDIT_OPS:
        raise ValueError(f"unknown viseme decision {op!r}")
    store.check_writable("a viseme decision")
    return getattr(decisions, op)(store, *args, **kwargs)


def undo_viseme_decision(store) -> dict | None:
    """Take back the last decision (``decisions.undo``); returns it."""
    from analysis.visemes import decisions
    return decisions.undo(store)


def redo_viseme_decision(store, edit: dict) -> None:
    """Record a decision taken back before (the same edit, as it was stored)."""
    store.add_viseme_edit(dict(edit))


@_in_window_terms
def build_database(session, store, progress: Progress = None) -> dict:
    """The viseme database of the session (``visemes_session``: clusters first when there is
    no clustering or it is out of date, applies a person's decisions), stored."""
    from analysis.visemes.build import visemes_session
    store.check_writable("the viseme database")
    return visemes_session(session, store, progress=progress)


def viseme_table(session, store) -> list[dict]:
    """The paper's Tables 1 and 2 of the current visemes (the clustering with a person's
    decisions), built in memory (``session_database``, ``table_rows``); nothing stored."""
    from analysis.visemes.build import session_database
    from analysis.visemes.database import table_rows
    return table_rows(session_database(session, store))


def viseme_table_rows(db: dict) -> list[dict]:
    """The database as the paper's Tables 1 and 2 (``table_rows``)."""
    from analysis.visemes.database import table_rows
    return table_rows(db)


def export_database(db: dict, json_path=None, csv_path=None) -> list:
    """Write the database (visemes.json) and/or its tables (CSV), atomically."""
    from analysis.visemes.database import write_database, write_table_csv
    out = []
    if json_path:
        out.append(write_database(json_path, db))
    if csv_path:
        out.append(write_table_csv(csv_path, db))
    return out


def plane_of(targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 2-D picture of 12-D targets ``(n, 12)``: their first two principal components.

    Returns
    -------
    xy : (n, 2) ndarray
        mm along the components (zero where there is no spread).
    share : (2,) ndarray
        The share of the variance each component holds.
    """
    x = np.asarray(targets, dtype=float).reshape(len(targets), -1)
    xy, share = np.zeros((len(x), 2)), np.zeros(2)
    if len(x) < 2:
        return xy, share
    c = x - x.mean(axis=0)
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    k = min(2, len(s))
    xy[:, :k] = c @ vt[:k].T
    total = float(np.sum(s ** 2))
    if total > 0:
        share[:k] = s[:k] ** 2 / total
    return xy, share


def davies_bouldin_curve(clustering: dict, phoneme: str) -> tuple[np.ndarray, np.ndarray, int]:
    """``(k, index)`` of the Davies-Bouldin curve of a phoneme's clustering, and its k."""
    ph = (clustering or {}).get("phonemes", {}).get(phoneme)
    if not ph:
        return np.zeros(0), np.zeros(0), 0
    items = sorted((int(k), float(v)) for k, v in ph.get("db_index", {}).items())
    k = np.array([a for a, _ in items], float)
    return k, np.array([b for _, b in items], float), int(ph.get("k", 0))


# -- the window's own words for what analysis says ------------------------------------------
WINDOW_BUTTONS = {
    "track": "'Track both views' (Detection and tracking panel)",
    "calibrate": "'Calibrate both cameras' (Calibration panel)",
    "reconstruct": "'Triangulate' (Calibration panel)",
    "segment": "'Align all' (Segmentation panel)",
    "targets": "'Find targets' (Trajectories panel)",
    "cluster": "'Cluster' (Visemes panel)",
    "database": "'Build database' (Visemes panel)",
    "export": "Export > Export all results",
}
"""The button of the window that does what each ``visemes`` subcommand does."""


def in_window_terms(text: str) -> str:
    """`text` with every "run `visemes STEP ...`" replaced by the window's button for STEP
    (:data:`WINDOW_BUTTONS`), so that a message names what the window offers."""
    import re

    def button(m) -> str:
        step = m.group(2)
        return f"press {WINDOW_BUTTONS[step]}" if step in WINDOW_BUTTONS else m.group(0)

    text = re.sub(r"(run\s+)?[`']visemes (\w+)[^`']*[`']",
                  lambda m: button(m) if m.group(2) in WINDOW_BUTTONS else m.group(0), text)
    return text


# -- the face preview (Section 4) ------------------------------------------------------------
def animation_formats() -> list[tuple[str, str]]:
    """``(suffix, description)`` of every animation export (glTF, MP4, C3D, CSV, cues)."""
    from analysis.animation.export_formats import FORMAT_MODULES, FORMATS
    import importlib
    for module in FORMAT_MODULES:
        importlib.import_module(module)
    return [(s, f.description) for s, f in FORMATS.items()]


def preview_database(store):
    """The viseme database the face preview uses: the session's (stored) when it has one,
    else the shipped default. Returns ``(VisemeSet, where)``."""
    from analysis.animation.visemedb import load_database, parse_database
    data = store.get_visemes() if store is not None else None
    if data:
        return parse_database(data, path="project.sqlite"), "the session's database"
    return load_database(), "the shipped default database"


@_in_window_terms
def session_animation(session, store, db, *, fps: float = 50.0):
    """The animation of the session's own segmentation with its audio (``synthesize``)."""
    from analysis.animation import timeline as tl
    from analysis.animation.synthesis import synthesize
    from analysis.errors import WorkbenchError
    data = store.get_segmentation()
    if not data:
        raise WorkbenchError(in_window_terms("the session has no segmentation yet: run "
                                             "`visemes segment` first"))
    line = tl.from_segmentation(data, source=f"session {session.folder.name}",
                                audio_path=session.audio)
    return synthesize(line, db, fps=fps)


def text_animation(text: str, db, *, voice: str = "pt-br", fps: float = 50.0,
                   progress: Progress = None):
    """The animation of typed text spoken by eSpeak NG (``from_text`` then ``synthesize``)."""
    from analysis.animation import timeline as tl
    from analysis.animation.synthesis import synthesize
    report_ = progress or (lambda d, t: True)
    report_(0, 2)
    line = tl.from_text(text, voice=voice)
    report_(1, 2)
    anim = synthesize(line, db, fps=fps)
    report_(2, 2)
    return anim


def animation_audio(animation) -> tuple[np.ndarray, int] | None:
    """Mono samples and rate of an animation's sound (synthesized, or its recording)."""
    if animation.audio is not None and animation.sample_rate:
        return np.asarray(animation.audio, np.float32).ravel(), int(animation.sample_rate)
    if animation.audio_path:
        from analysis.session.audio import read_audio
        x, sr = read_audio(animation.audio_path)
        return np.asarray(x, np.float32), int(sr)
    return None


def export_animation(animation, path, progress: Progress = None):
    """Write `animation` in the format its suffix names (glb, mp4, c3d, csv, tsv/json cues)."""
    from pathlib import Path

    from analysis.animation.export_formats import format_for
    path = Path(path)
    fmt = format_for(path)
    if path.suffix.lower() == ".mp4":
        from analysis.animation.render import export_mp4
        return export_mp4(animation, path, progress=progress)
    if progress is not None:
        progress(0, 1)
    out = fmt.write(animation, path)
    if progress is not None:
        progress(1, 1)
    return out


class FacePicture:
    """The face of one animation, deformed a frame at a time (``Deformer``, Section 4.4) and
    drawn by the software rasteriser (``analysis.animation.render``) into an RGB image.

    Parameters
    ----------
    animation : Animation
    size : (int, int)
        Width and height of the pictures.
    """

    def __init__(self, animation, size: tuple[int, int] = (480, 400)):
        from analysis.animation.deform import Deformer
        from analysis.animation.face import face_for, rest_markers
        from analysis.animation.render import albedo, face_camera

        self.animation = animation
        self.mesh, self.weights = face_for(rest_markers(animation), animation.tmj.centre)
        self.deformer = Deformer(self.weights)
        tmj = animation.tmj      # rows (angle from rest, ty, tz): the Deformer's input
        self.jaw = np.stack([tmj.rotation_angle, tmj.ty, tmj.tz], axis=-1).astype(float)
        self.displacements = animation.displacements()
        self.camera = face_camera(self.mesh.vertices, size)
        self.skin = albedo(self.mesh).astype(np.float32)
        regions = self.skin.copy()
        w = self.weights
        regions[w.group >= 4] = regions[w.group >= 4] * 0.4 + np.array([0.1, 0.3, 0.9]) * 0.6
        regions[(w.group == 2) | (w.group == 3)] = (regions[(w.group == 2) | (w.group == 3)] * 0.4
                                                    + np.array([0.1, 0.8, 0.3]) * 0.6)
        regions[w.group == 1] = regions[w.group == 1] * 0.6 + np.array([0.9, 0.8, 0.2]) * 0.4
        self.regions = regions
        self.n_frames = animation.n_frames
        from analysis.animation.render import (BACKGROUND, CAVITY, FILL, key_light,
                                               mouth_cavity)
        _, pocket = mouth_cavity(self.mesh, np.asarray(self.mesh.vertices)[None])
        self.cavity_faces = np.concatenate([np.asarray(self.mesh.faces), pocket])
        """``(m, 3)`` the mesh's triangles and the mouth pocket's (apex: the last vertex)."""
        self.shading = {"key": key_light(self.camera), "fill": FILL, "cavity": CAVITY,
                        "background": BACKGROUND}
        """The software picture's head-frame lights and colours (``render.shade``)."""

    def cavity_vertices(self, frame: int) -> np.ndarray:
        """``(n_vertices + 1, 3)`` the deformed mesh of `frame` and the apex of its mouth
        pocket (the vertices of :attr:`cavity_faces`)."""
        from analysis.animation.render import mouth_cavity
        verts = self.vertices(frame)
        apex, _ = mouth_cavity(self.mesh, verts[None])
        return np.concatenate([verts, apex])

    def vertices(self, frame: int) -> np.ndarray:
        """``(n_vertices, 3)`` the deformed mesh of `frame` (a reused buffer)."""
        k = int(np.clip(frame, 0, self.n_frames - 1))
        return self.deformer(self.displacements[k], self.jaw[k])

    def image(self, frame: int, *, regions: bool = False) -> np.ndarray:
        """``(h, w, 3)`` uint8 picture of the face in `frame` (regions: the spheroid regions
        tinted, jaw yellow, upper green, lower blue)."""
        from analysis.animation.render import CAVITY, mouth_cavity, rasterise, shade

        verts = self.vertices(frame).astype(np.float64)
        apex, pocket = mouth_cavity(self.mesh, verts[None])
        faces = np.concatenate([np.asarray(self.mesh.faces), pocket])
        allv = np.concatenate([verts, apex])
        uv, z = self.camera.project(allv)
        base = np.concatenate([self.regions if regions else self.skin, [CAVITY]])
        front, back = shade(allv, np.asarray(self.mesh.faces), base, self.camera)
        front, back = front.astype(np.float32), back.astype(np.float32)
        front[-1] = back[-1] = CAVITY * 0.7
        img = rasterise(uv, z, faces, front, back, self.camera.size)
        return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)

    def markers(self, frame: int) -> np.ndarray:
        """``(4, 2)`` pixels of P1..P4 in `frame`."""
        k = int(np.clip(frame, 0, self.n_frames - 1))
        return self.camera.project(self.animation.positions[k])[0]

    def tmj_ends(self, frame: int, half_mm: float = 60.0) -> np.ndarray:
        """``(2, 3)`` head-frame ends of the TMJ rotation axis (lateral, through the centre
        moved by the jaw's translation in `frame`)."""
        k = int(np.clip(frame, 0, self.n_frames - 1))
        c = np.asarray(self.animation.tmj.centre, float).copy()
        c[1:] += self.jaw[k, 1:]
        return np.stack([c - [half_mm, 0, 0], c + [half_mm, 0, 0]])

    def tmj_axis(self, frame: int, half_mm: float = 60.0) -> np.ndarray:
        """``(2, 2)`` pixels of :meth:`tmj_ends`."""
        return self.camera.project(self.tmj_ends(frame, half_mm))[0]


# -- the whole workflow (the checklist) -------------------------------------------------------
@_in_window_terms
def export_all(session, store, out_dir, progress: Progress = None):
    """Every export whose results exist (``export_results``); the report's skipped lines
    are in the window's terms. Returns ``(written paths, skipped lines)``."""
    from analysis.exports import export_results
    if progress is not None:
        progress(0, 1)
    report_ = export_results(session, store, out_dir)
    if progress is not None:
        progress(1, 1)
    return list(report_.written), [in_window_terms(s) for s in report_.skipped_lines()]


def workflow_state(session_model) -> dict[str, tuple[str, str]]:
    """The state of every step of a session: ``{step: (state, detail)}`` with state
    ``"done"``, ``"out of date"`` or ``"to do"`` (from the store and its digests)."""
    s = session_model
    store = s.store
    summary = store.summary()
    kinds = set(summary)
    has = lambda k: any(x == k or x.startswith(k + "/") for x in kinds)  # noqa: E731
    views = list(s.views)
    out: dict[str, tuple[str, str]] = {}
    placed = s.labels().points   # the project's labels, else labels.json's (cached)
    labelled = [v for v in views if placed.get(v)]
    out["label"] = (("done", f"{len(labelled)} of {len(views)} views labelled") if labelled
                    else ("to do", "place the markers by hand in one frame"))
    cals = [v for v in views if v in summary.get("calibration", ())]
    out["calibrate"] = (("done", f"{len(cals)} of {len(views)} cameras") if len(cals) == len(views)
                        and views else ("to do", f"{len(cals)} of {len(views)} cameras"))
    tracked = [v for v in views if f"tracks/{v}" in kinds or v in summary.get("tracks", ())]
    out["track"] = (("done", f"{len(tracked)} of {len(views)} views")
                    if len(tracked) == len(views) and views
                    else ("to do", f"{len(tracked)} of {len(views)} views"))
    n_corr = len(summary.get("corrections", []))
    out["correct"] = (("done", "corrections saved") if n_corr else
                      (("done", "nothing corrected (check the gaps list)") if tracked
                       else ("to do", "after tracking")))
    if has("trajectories"):
        stale = s.trajectories_out_of_date()
        out["triangulate"] = (("out of date", "the tracks or the calibration changed since")
                              if stale else ("done", "3D trajectories in the head frame"))
    else:
        out["triangulate"] = ("to do", "after calibrating and tracking")
    seg = s.segmentation()     # the session's cached copy (not parsed again on each refresh)
    out["segment"] = (("done", f"{sum(1 for p in seg.get('phones', []) if str(p[2]).strip())} "
                       "phones") if seg else ("to do", "words and phones of the audio"))
    if seg and seg.get("confidence"):
        # a boundary a person moved has no confidence any more (it is keyed by time), so
        # the doubtful ones left are those nobody has corrected yet
        n = len(segmentation_from_dict(seg, 0.0).doubtful(doubtful_level()))
        out["correct segmentation"] = (
            ("to do", f"{n} doubtful boundar{'y' if n == 1 else 'ies'} to look at "
                      "('Next doubtful' in the Segmentation panel)") if n
            else ("done", "no doubtful boundary left"))
    else:
        out["correct segmentation"] = (("done", "") if seg else ("to do", "after segmenting"))
    targets = store.get_targets()
    if targets:
        out["targets"] = (("out of date", "the segmentation was replaced since")
                          if targets_out_of_date(store) else ("done", f"{len(targets)} targets"))
    else:
        out["targets"] = ("to do", "after triangulating and segmenting")
    clustering = store.get_clustering()
    if clustering is not None:
        stale = clustering_out_of_date(store) if targets else None
        out["visemes"] = (("out of date", "the targets changed since") if stale
                          else ("done", f"{len(clustering.get('visemes', []))} visemes"))
    else:
        out["visemes"] = ("to do", "after the targets")
    db = store.get_visemes()
    if db is not None:
        stale = clustering is not None and (
            out["visemes"][0] != "done" or db.get("clustering", {}).get("phonemes")
            != clustering.get("phonemes") or db.get("edits", {}).get("applied", [])
            != [e for e in store.viseme_edits()])
        out["database"] = (("out of date", "the clustering or the decisions changed since")
                           if stale else ("done", f"{len(db.get('visemes', []))} visemes"))
    else:
        out["database"] = ("to do", "after the visemes")
    out["preview"] = (("done", "") if db is not None else
                      ("to do", "the shipped database until the session has its own"))
    out["export"] = ("to do", "whenever results exist")
    return out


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


# -- segmentation (the segmentation editor) ----------------------------------------------
def segmentation_from_dict(data: dict | None, duration: float):
    """The store form of a segmentation as an ``analysis.speech.segmentation.Segmentation``
    covering `duration` seconds (an empty one, all silence, for None)."""
    from analysis.speech.segmentation import Segmentation
    if not data:
        return Segmentation(duration=max(float(duration), 0.0))
    return Segmentation.from_dict(data, duration=max(float(duration), _data_end(data)),
                                  source="project.sqlite")


def _data_end(data: dict) -> float:
    ends = [float(r[1]) for tier in ("words", "phones") for r in data.get(tier, ()) or ()]
    return max(ends, default=0.0)


def segmentation_dict(segmentation) -> dict:
    """The store form of `segmentation`, as ``Segmentation.to_dict`` gives it, built from its
    boundary and label arrays (a few ms for a 10-minute recording where ``to_dict``, one
    Interval record per interval, takes tens)."""
    out: dict = {}
    for name in ("words", "phones"):
        t = segmentation.boundaries(name).tolist()
        out[name] = [[a, b, lab] for a, b, lab in zip(t[:-1], t[1:], segmentation.labels(name))]
    if segmentation.aligner is not None:
        out["aligner"] = segmentation.aligner
    conf = segmentation.confidence_points()
    if len(conf):
        out["confidence"] = [[float(t), round(float(c), 4)] for t, c in conf]
    return out


def rows_encoder():
    """An encoder of store forms as JSON that encodes again only the rows changed since
    its last document (``analysis.session.json_rows.RowsEncoder``)."""
    from analysis.session.json_rows import RowsEncoder
    return RowsEncoder()


def save_segmentation(store, data: dict, text: str | None = None) -> None:
    """Store a segmentation (store form) as the project's current one (one transaction);
    `text`: `data` encoded already (``ProjectStore.put_document``)."""
    store.put_segmentation(data, text=text)


def doubtful_level() -> float:
    """Confidence below which a boundary of the aligner is doubtful (``DOUBTFUL``)."""
    from analysis.speech.segmentation import DOUBTFUL
    return DOUBTFUL


def read_session_audio(session) -> tuple[np.ndarray, int]:
    """Mono float32 samples and rate of the session's audio (the first camera's sound when
    session.json names no audio file)."""
    from analysis.session.audio import read_audio, sound_source

    x, sr = read_audio(sound_source(session))
    return np.asarray(x, np.float32), int(sr)


def spectrogram_image(samples: np.ndarray, sample_rate: int, t0: float, t1: float, *,
                      narrow: bool = False, dynamic_range_db: float = 50.0,
                      max_freq: float = 5000.0, max_frames: int = 2000):
    """Grey image of the spectrogram of ``samples[t0:t1]`` only (Praat's view).

    Returns
    -------
    image : (n_frames, n_freqs) float32 ndarray
        0..1 (:func:`analysis.speech.spectrogram.to_image`); empty when the span is.
    t_first, t_last : float
        Centre times of the first and last frames, seconds.
    f_top : float
        Frequency of the last row, Hz.
    """
    from analysis.speech.spectrogram import NARROW_BAND, WIDE_BAND, spectrogram, to_image

    base = NARROW_BAND if narrow else WIDE_BAND
    t0, t1 = max(0.0, float(t0)), min(len(samples) / sample_rate, float(t1))
    span = max(t1 - t0, 0.0)
    step = max(base.step_s, span / max(int(max_frames), 1))
    settings = base.with_(step_s=step, max_freq=float(max_freq),
                          dynamic_range_db=float(dynamic_range_db))
    a, b = int(t0 * sample_rate), int(np.ceil(t1 * sample_rate))
    spec = spectrogram(samples[a:b], sample_rate, settings, t0=a / sample_rate)
    if spec.power_db.size == 0:
        return np.zeros((0, 0), np.float32), t0, t1, float(max_freq)
    return to_image(spec), float(spec.times[0]), float(spec.times[-1]), float(spec.freqs[-1])


def nearest_zero_crossing(samples: np.ndarray, sample_rate: int, time_s: float, *,
                          within_s: float = 0.005) -> float:
    """The instant nearest `time_s` where the signal crosses zero (interpolated between the
    two samples), within `within_s`; `time_s` itself where none is."""
    n = len(samples)
    k = int(round(time_s * sample_rate))
    r = int(round(within_s * sample_rate))
    a, b = max(k - r, 0), min(k + r + 1, n)
    if b - a < 2:
        return float(time_s)
    x = np.asarray(samples[a:b], np.float64)
    i = np.flatnonzero(np.signbit(x[:-1]) != np.signbit(x[1:]))
    if i.size == 0:
        return float(time_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(x[i] != x[i + 1], x[i] / (x[i] - x[i + 1]), 0.0)
    t = (a + i + frac) / sample_rate
    return float(t[np.argmin(np.abs(t - time_s))])


def import_segmentation(path, duration: float):
    """A segmentation read from a TextGrid or Audacity labels (``import_segmentation``)."""
    from analysis.speech.textgrid import import_segmentation as read
    return read(path, duration=duration)


def export_textgrid(path, segmentation) -> None:
    """Write `segmentation` as a TextGrid (tiers words and phones, atomically)."""
    from analysis.speech.textgrid import write_textgrid
    write_textgrid(path, segmentation)


def export_audacity_labels(path, segmentation, tier: str = "phones") -> None:
    """Write one tier of `segmentation` as an Audacity label track (atomically)."""
    from analysis.speech.textgrid import write_audacity_labels
    write_audacity_labels(path, segmentation.intervals(tier))


def segment_all(session, store, progress: Progress = None):
    """Segment the whole session (``segment_session``), stored (the replaced one kept as
    ``previous``)."""
    from analysis.speech.align import segment_session
    store.check_writable("segmentation")    # before the work, not on the write at the end
    return segment_session(session, store, progress=progress)


def align_word(samples: np.ndarray, sample_rate: int, segmentation, word: int, *,
               voice: str = "pt-br", progress: Progress = None):
    """`segmentation` with the phones of word interval `word` aligned again (``align`` on
    that word's audio and label); the other phones are kept.

    Returns
    -------
    Segmentation
        A new one (the given one is not changed).
    """
    from analysis.errors import WorkbenchError
    from analysis.speech.align import align
    from analysis.speech.segmentation import EPS, Segmentation

    w = segmentation.intervals("words")[word]
    if not w.label.strip():
        raise WorkbenchError(f"the interval at {w.start:.3f} s is a silence: choose a word")
    a, b = int(w.start * sample_rate), int(np.ceil(w.end * sample_rate))
    got = align(samples[a:b], sample_rate, w.label, voice=voice, progress=progress)
    t0 = a / sample_rate
    new = [[t0 + p.start, min(t0 + p.end, w.end), p.label] for p in got.phones if p.label]
    new = [r for r in new if r[1] - r[0] > EPS and r[0] >= w.start - EPS]
    if not new:
        raise WorkbenchError(f"no phones found in '{w.label}'")
    new[0][0], new[-1][1] = w.start, w.end   # the word's phones fill the word
    keep = [[p.start, p.end, p.label] for p in segmentation.phones
            if p.label and (p.end <= w.start + EPS or p.start >= w.end - EPS)]
    phones = sorted(keep + new, key=lambda r: r[0])
    conf = segmentation.confidence_points()
    conf = conf[(conf[:, 0] <= w.start + EPS) | (conf[:, 0] >= w.end - EPS)]
    ours = got.confidence_points()
    ours[:, 0] += t0
    ours = ours[(ours[:, 0] > w.start + EPS) & (ours[:, 0] < w.end - EPS)]
    return Segmentation(segmentation.intervals("words"), phones,
                        duration=segmentation.duration, aligner=got.aligner,
                        confidence=np.concatenate([conf, ours]))


# -- one writer per session: the window or a batch run ----------------------------------
def hold_session(folder) -> tuple[Any, str | None]:
    """Take the session's write lock (the one ``visemes batch`` takes) for as long as the
    window shows the session: ``(hold, None)``, ``hold.release()`` giving it back; ``(None,
    why)`` when another program is writing the session (a batch run, another window), which
    the window then shows read-only; ``(None, None)`` when no lock can be made there (a
    read-only folder: opening the store says so).

    The window's own openings of one session share the lock.
    """
    from analysis.batch.lock import SessionBusy, hold_session as hold, lock_holder
    from analysis.errors import WorkbenchError

    try:
        return hold(folder, who="the window"), None
    except SessionBusy:
        holder = lock_holder(folder) or "another process"
        what = "another window" if holder.endswith("the window") else "a batch run"
        return None, f"{what} is writing this session ({holder})"
    except WorkbenchError:
        return None, None
