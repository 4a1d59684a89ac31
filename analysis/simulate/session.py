"""``simulate_session``: a complete synthetic recording session with its ground truth."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from analysis.errors import Cancelled, WorkbenchError
from analysis.markers import DEFAULT_MARKERS, FACE_MARKERS, REFERENCE_POINTS
from analysis.progress import Progress
from analysis.simulate import articulation, cameras as cams, geometry, render
from analysis.simulate.corpus import select_words
from analysis.simulate.options import SimulationOptions
from analysis.simulate.speech import speak_session
from analysis.simulate.truth import TRUTH_VERSION, per_marker, write_truth
from analysis.simulate.video import VideoEncoder

VIEWS = ("left", "right")
AIM_HEAD = np.array([0.0, 22.0, 45.0])      # head-frame point the cameras aim at
NECK_PIVOT = np.array([0.0, -100.0, -20.0])  # head motion rotates about the neck
VISIBLE_COS = np.cos(np.radians(80.0))       # painted dots seen up to 80 degrees off their normal
NOSE_TIP = np.array([0.0, -4.0, 109.0])
FOREHEAD = np.array([0.0, 62.0, 84.0])


def head_poses(n_frames: int, opts: SimulationOptions, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame head pose ``world = R @ head + t``: ``R (n, 3, 3)``, ``t (n, 3)``."""
    R0 = geometry.rotation_matrix(np.array([0.0, -np.radians(opts.head_yaw_deg), 0.0]))
    t0 = -R0 @ AIM_HEAD
    if opts.head_motion:
        angles, shift = geometry.head_motion(n_frames, opts.fps, rotation_deg=opts.head_rotation_deg,
                                             translation_mm=opts.head_translation_mm, rng=rng)
    else:
        angles, shift = np.zeros((n_frames, 3)), np.zeros((n_frames, 3))
    Rm = geometry.rotation_matrix(angles)
    R = R0 @ Rm
    t = t0 + R0 @ NECK_PIVOT - np.einsum("nij,j->ni", R, NECK_PIVOT) + shift
    return R, t


def _visibility(world: np.ndarray, head: np.ndarray, normals_world: np.ndarray, uv: np.ndarray,
                radius: np.ndarray, camera: cams.TruthCamera, head_R: np.ndarray,
                head_t: np.ndarray, is_face: np.ndarray) -> np.ndarray:
    """``(n, m)`` whether each marker is seen: facing the camera, not hidden by the head, in frame."""
    to_cam = camera.centre - world
    cos = np.einsum("nmi,nmi->nm", normals_world, to_cam) / np.linalg.norm(to_cam, axis=-1)
    centre_head = np.einsum("nji,nj->ni", head_R, camera.centre - head_t)      # R^T (C - t)
    hidden = np.empty(head.shape[:2], dtype=bool)
    for cols, shapes in ((is_face, geometry.CRANIUM), (~is_face, geometry.HEAD_SHAPES)):
        pts = head[:, cols].reshape(-1, 3)
        hidden[:, cols] = geometry.occluded(pts, np.repeat(centre_head, cols.sum(), axis=0),
                                            margin=3.0, shapes=shapes).reshape(len(head), -1)
    w, h = camera.size
    inside = ((uv[..., 0] > radius + 1) & (uv[..., 0] < w - 2 - radius)
              & (uv[..., 1] > radius + 1) & (uv[..., 1] < h - 2 - radius))
    facing = np.where(is_face[None, :], cos > VISIBLE_COS, True)   # helmet points are balls
    seen = facing & ~hidden & inside & (cams.depth(world, camera) > 0)
    return seen & ~_behind_another(uv, radius, cams.depth(world, camera), seen)


def _behind_another(uv: np.ndarray, radius: np.ndarray, depth: np.ndarray, seen: np.ndarray,
                    gap_px: float = 6.0) -> np.ndarray:
    """``(n, m)`` markers whose image comes within `gap_px` of a nearer seen marker's: the
    nearer one hides them (their blobs would merge)."""
    d = np.linalg.norm(uv[:, :, None] - uv[:, None], axis=-1)
    close = d < radius[:, :, None] + radius[:, None, :] + gap_px
    nearer = depth[:, None, :] < depth[:, :, None]
    return np.any(close & nearer & seen[:, None, :] & seen[:, :, None], axis=2)


def _dot_shapes(world: np.ndarray, normals_world: np.ndarray, uv: np.ndarray, diam_mm: np.ndarray,
                camera: cams.TruthCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image radius (px), foreshortening ratio and minor-axis direction of painted discs."""
    z = cams.depth(world, camera)
    radius = 0.5 * diam_mm[None, :] * camera.K[0, 0] / z
    to_cam = camera.centre - world
    to_cam /= np.linalg.norm(to_cam, axis=-1, keepdims=True)
    ratio = np.abs(np.einsum("nmi,nmi->nm", normals_world, to_cam))
    ratio[:, len(FACE_MARKERS):] = 1.0   # helmet points are small balls
    tip = cams.project(world + 2.0 * normals_world, camera)
    d = tip - uv
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    minor = np.where(n > 1e-6, d / np.maximum(n, 1e-9), np.array([1.0, 0.0]))
    return radius, ratio, minor


def _occlusions(n_frames: int, fps: float, rate: float, visible: np.ndarray, protect: int,
                rng: np.random.Generator) -> list[tuple[int, int, int]]:
    """Random short occlusions of face dots: ``(marker, start_frame, end_frame)`` triples."""
    count = rng.poisson(rate * n_frames / fps)
    out = []
    for _ in range(count):
        m = int(rng.integers(0, 4))
        start = int(rng.integers(0, max(1, n_frames - 8)))
        end = start + int(rng.integers(2, 9))
        if start <= protect < end or not visible[start:end, m].any():
            continue
        out.append((m, start, min(end, n_frames)))
    return out


@dataclass
class Plan:
    """Everything a simulated session is made of, before any image is rendered.

    Attributes
    ----------
    options : SimulationOptions
    seed : int
    corpus : str or list of str
    words : list of Word
        In spoken order.
    spoken : SpokenSession
        Audio samples and segmentation.
    realisations : list of Realisation
    art : Articulation
        Face-marker trajectories, jaw and lip quantities per session frame.
    face : FaceModel
    helmet : (15, 3) ndarray
    head, world : (n_frames, 20, 3) ndarray
        Markers in the head frame and in the world (rig) frame.
    head_R, head_t : ndarray
        Head pose per frame, ``world = R @ head + t``.
    rig : dict of TruthCamera
    start : dict of int
        Session frame at which each camera's video starts.
    image : dict of (n_frames, 20, 2) ndarray
        Distorted pixels, NaN where not seen.
    shapes : dict
        Per view: projections, dot radius, foreshortening, minor axis, visibility.
    labels : dict or None
        The content of ``labels.json``.
    rng_render : numpy.random.Generator
        The generator the rendering goes on with.
    """

    options: SimulationOptions
    seed: int
    corpus: str | list[str]
    words: list
    spoken: object
    realisations: list
    art: articulation.Articulation
    face: geometry.FaceModel
    helmet: np.ndarray
    head: np.ndarray
    world: np.ndarray
    head_R: np.ndarray
    head_t: np.ndarray
    rig: dict
    start: dict
    image: dict
    shapes: dict
    labels: dict | None
    rng_render: np.random.Generator
    rng_speech: np.random.Generator

    @property
    def n_frames(self) -> int:
        """Number of session frames."""
        return len(self.head)

    def manifest(self) -> dict:
        """The content of ``session.json``."""
        m = {"version": 1, "fps": float(self.options.fps),
             "cameras": {v: {"video": f"{v}.mp4", "start_frame": self.start[v]} for v in VIEWS},
             "audio": "audio.wav", "helmet": "helmet.json", "markers": list(DEFAULT_MARKERS),
             "prompts": [w.word for w in self.words], "voice": self.options.voice,
             "n_frames": self.n_frames, "speaker": "simulated",
             "created_by": f"visemes simulate (seed {self.seed})"}
        if self.options.interlaced:
            m["interlaced"] = True
        return m

    def truth(self) -> dict:
        """The content of ``truth.json`` (``docs/formats.md``, with the jaw and lip keys)."""
        markers, art, face, opts = DEFAULT_MARKERS, self.art, self.face, self.options
        return {
            "version": TRUTH_VERSION, "fps": float(opts.fps), "n_frames": self.n_frames,
            "start_frame": dict(self.start),
            "cameras": {v: self.rig[v].to_dict() for v in VIEWS},
            "markers": list(markers),
            "head": per_marker(self.head, markers),
            "world": per_marker(self.world, markers),
            "head_pose": [{"R": np.round(R, 8).tolist(), "t": np.round(t, 5).tolist()}
                          for R, t in zip(self.head_R, self.head_t)],
            "image": {v: per_marker(self.image[v], markers) for v in VIEWS},
            "segmentation": self.spoken.segmentation(),
            "realisations": [r.to_dict() for r in self.realisations],
            "tmj": {"centre_rest": face.tmj_centre.tolist(), "r4": face.r4, "r3": face.r3,
                    "angle_convention": "angle = atan2(z4 - cz(t0), y4 - cy(t0)) in the head frame "
                                        "(Eq. 2 with atan2); P4 = C(t0) + r4 [cos, sin] + translation",
                    "angle": np.round(art.jaw_angle, 6).tolist(),
                    "translation": np.round(art.tmj_translation, 5).tolist()},
            "lower_lip_own": np.round(art.lower_lip_own, 5).tolist(),
            "face_rest": {m: face.rest[i].tolist() for i, m in enumerate(FACE_MARKERS)},
            "articulation": {"params": list(articulation.PARAMS),
                             "values": np.round(art.params, 5).tolist(),
                             "visemes": {k: list(v) for k, v in articulation.VISEME_PARAMS.items()}},
            "seed": int(self.seed),
            "corpus": self.corpus if isinstance(self.corpus, str) else list(self.corpus),
            "prompts": [w.word for w in self.words],
            "speech": {"voice": opts.voice, "sample_rate": self.spoken.sample_rate,
                       "rates_wpm": self.spoken.rates, "pitches": self.spoken.pitches},
            "options": opts.to_dict(),
        }


def plan_session(*, corpus: str | list[str] = "demo", seed: int = 0,
                 options: SimulationOptions | None = None) -> Plan:
    """Speech, articulation, head motion, cameras and visibility of a session, without images.

    The same seed and options give the same plan as :func:`simulate_session` renders, so
    ``plan_session(...).truth()`` is the ``truth.json`` that session would have: a quick
    source of ground truth (the 102-word corpus in seconds) for checks that need no video.

    Parameters
    ----------
    corpus : str or list of str
    seed : int
    options : SimulationOptions, optional

    Returns
    -------
    Plan
    """
    opts = (options or SimulationOptions()).validate()
    if opts.scene is not None:
        from analysis.simulate.scenes import scene_options
        opts = scene_options(opts.scene, base=opts)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise WorkbenchError(f"the seed must be a non-negative integer, got {seed!r}")
    seeds = np.random.SeedSequence(int(seed)).spawn(8)
    rng_corpus, rng_speech, rng_art, rng_motion, rng_cam, rng_render, rng_labels, rng_scene = (
        np.random.default_rng(s) for s in seeds)

    words = select_words(corpus, rng=rng_corpus)
    spoken = speak_session(words, voice=opts.voice, rate_wpm=opts.rate_wpm,
                           rate_jitter=opts.rate_jitter, pitch=opts.pitch,
                           pitch_jitter=opts.pitch_jitter, pause_s=tuple(opts.pause_s),
                           lead_s=opts.lead_s, rng=rng_speech)
    fps = float(opts.fps)
    n_frames = int(np.floor(spoken.duration * fps))
    face = geometry.default_face()
    realisations = []
    for i, (w, ph) in enumerate(zip(words, spoken.phones)):
        realisations += articulation.plan_word(w, i, ph, fps, rng_art,
                                               noise_scale=opts.realisation_noise)
    art = articulation.articulate(realisations, [(s, e) for s, e, _ in spoken.words], n_frames,
                                  fps, face, rng_art, noise_scale=opts.realisation_noise)

    helmet = geometry.default_helmet()
    if opts.helmet_jitter_mm > 0:
        helmet = np.round(helmet + rng_scene.normal(0.0, opts.helmet_jitter_mm, helmet.shape), 2)
    markers = DEFAULT_MARKERS
    n_face = len(FACE_MARKERS)
    head = np.concatenate([art.markers, np.broadcast_to(helmet, (n_frames, 15, 3))], axis=1)
    normals_head = np.concatenate([face.normals, geometry.helmet_normals(helmet)])
    head_R, head_t = head_poses(n_frames, opts, rng_motion)
    world = np.einsum("nij,nmj->nmi", head_R, head) + head_t[:, None, :]
    normals_world = np.einsum("nij,mj->nmi", head_R, normals_head)
    rig = cams.make_rig(distance_mm=opts.camera_distance_mm, focal_px=opts.focal_px,
                        angle_deg=opts.camera_angle_deg, distortion=opts.distortion,
                        elevation_deg=opts.camera_elevation_deg, size=tuple(opts.image_size),
                        rng=rng_cam, jitter=opts.camera_jitter,
                        offset_deg=opts.camera_offset_deg)
    start = {"left": 0, "right": int(opts.right_start_frame)}
    is_face = np.arange(len(markers)) < n_face
    diam = np.where(is_face, opts.dot_mm, opts.helmet_dot_mm)
    label_frame = max(start.values())
    if label_frame >= n_frames:
        raise WorkbenchError(f"the session is only {n_frames} frames long, shorter than the "
                             f"right camera's start frame {label_frame}")

    image, shapes = {}, {}
    for view in VIEWS:
        cam = rig[view]
        uv = cams.project(world, cam)
        radius, ratio, minor = _dot_shapes(world, normals_world, uv, diam, cam)
        vis = _visibility(world, head, normals_world, uv, radius, cam, head_R, head_t, is_face)
        vis[:start[view]] = False
        if opts.interlaced and (n_frames - start[view]) % 2:
            vis[-1] = False                 # a lone last field makes no video frame
        for m, a, b in _occlusions(n_frames, fps, opts.occlusion_rate, vis, label_frame, rng_render):
            vis[a:b, m] = False
        image[view] = np.where(vis[..., None], uv, np.nan)
        shapes[view] = (uv, radius, ratio, minor, vis)

    labels = None
    if opts.labels:
        labels = {"frame": label_frame, "source": "simulated hand placement"}
        for view in VIEWS:
            pts = image[view][label_frame]
            r = opts.label_error_px * np.sqrt(rng_labels.uniform(0, 1, len(markers)))
            a = rng_labels.uniform(0, 2 * np.pi, len(markers))
            noisy = pts + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
            labels[view] = {m: [round(float(u), 2), round(float(v), 2)]
                            for m, (u, v) in zip(markers, noisy) if np.isfinite(u)}
    return Plan(options=opts, seed=int(seed), corpus=corpus, words=words, spoken=spoken,
                realisations=realisations, art=art, face=face, helmet=helmet, head=head,
                world=world, head_R=head_R, head_t=head_t, rig=rig, start=start, image=image,
                shapes=shapes, labels=labels, rng_render=rng_render, rng_speech=rng_speech)


def simulate_session(out: str | Path, *, corpus: str | list[str] = "demo", seed: int = 0,
                     options: SimulationOptions | None = None,
                     progress: Progress = None,
                     overwrite: bool = False) -> Path:
    """Write a complete synthetic recording session with ground truth.

    The folder holds ``session.json``, ``left.mp4`` and ``right.mp4`` (H.264,
    the right camera starting ``options.right_start_frame`` session frames
    later), ``audio.wav`` (eSpeak NG speech with pauses), ``helmet.json``,
    ``truth.json`` (``docs/formats.md``) and, unless ``options.labels`` is
    False, ``labels.json``. It is written into a temporary folder beside `out`
    and moved into place at the end, so a failed or cancelled run leaves
    nothing half-written.

    Parameters
    ----------
    out : str or Path
        Session folder to create.
    corpus : str or list of str
        ``"demo"``, ``"full"``, or words of the corpus (list or comma-separated).
    seed : int
        Same seed and options give the same session.
    options : SimulationOptions, optional
    progress : callable, optional
        ``progress(done, total)`` after each rendered frame; returning False cancels.
    overwrite : bool
        Replace an existing non-empty `out` if it is a session folder (holds a
        ``session.json``); any other non-empty folder, or a file, is refused.

    Returns
    -------
    Path
        The session folder.

    Raises
    ------
    WorkbenchError
        For a bad option, an unknown word, or an existing folder.
    Cancelled
        When `progress` returns False.
    """
    opts = (options or SimulationOptions()).validate()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WorkbenchError("is a file, not a session folder (choose another name)", path=out)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise WorkbenchError("exists and is not empty (choose another folder, or give --force to "
                                 "replace the session in it)",
                                 path=out)
        if not (out / "session.json").is_file():
            raise WorkbenchError("exists and holds no session.json: only a session folder is "
                                 "replaced (choose another folder)", path=out)
    plan = plan_session(corpus=corpus, seed=seed, options=opts)
    opts = plan.options
    out.parent.mkdir(parents=True, exist_ok=True)
    fps = float(opts.fps)
    spoken = plan.spoken
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        tracks = None
        if opts.audio_in_video:
            tracks = {}
            for v in VIEWS:
                k = int(round(plan.start[v] / fps * spoken.sample_rate))
                heard = spoken.samples[k:] * plan.rng_speech.uniform(0.6, 0.9)
                heard = heard + 1e-3 * plan.rng_speech.standard_normal(len(heard)).astype(np.float32)
                tracks[v] = (heard.astype(np.float32), spoken.sample_rate)
        _render_videos(tmp, plan.rig, plan.shapes, plan.start, plan.head, plan.head_R, plan.head_t,
                       plan.art, plan.helmet, plan.n_frames, opts, plan.rng_render, progress,
                       tracks)
        sf.write(tmp / "audio.wav", spoken.samples, spoken.sample_rate, subtype="PCM_16")
        if opts.helmet_jitter_mm > 0:
            _write_helmet(tmp / "helmet.json", plan.helmet)
        else:
            shutil.copyfile(geometry.HELMET_PATH, tmp / "helmet.json")
        (tmp / "session.json").write_text(json.dumps(plan.manifest(), indent=1, ensure_ascii=False)
                                          + "\n", encoding="utf-8")
        if plan.labels is not None:
            (tmp / "labels.json").write_text(json.dumps(plan.labels, indent=1) + "\n",
                                             encoding="utf-8")
        write_truth(tmp / "truth.json", plan.truth())
        if out.is_dir():
            shutil.rmtree(out)
        elif out.exists():
            out.unlink()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_helmet(path: Path, helmet: np.ndarray) -> None:
    """Write a session's own helmet layout in the format of ``resources/helmet.json``."""
    data = json.loads(geometry.HELMET_PATH.read_text(encoding="utf-8"))
    data["points"] = {n: [float(v) for v in p] for n, p in zip(REFERENCE_POINTS, helmet)}
    path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def _render_videos(folder: Path, rig: dict, shapes: dict, start: dict, head: np.ndarray,
                   head_R: np.ndarray, head_t: np.ndarray, art, helmet: np.ndarray,
                   n_frames: int, opts: SimulationOptions, rng: np.random.Generator,
                   progress, tracks: dict | None = None) -> None:
    """Render and encode both cameras' frames.

    Frames are rendered by two worker threads (numpy and OpenCV release the GIL)
    and encoded in order; every random choice is drawn beforehand, so the result
    does not depend on the threads' timing.
    """
    w, h = opts.image_size
    look = render.Look(skin_albedo=opts.skin_albedo, light_azimuth_deg=opts.light_azimuth_deg,
                       mouth_detail=opts.mouth_detail, bar_edge_grey=opts.bar_edge_grey)
    renderers = {v: render.CameraRenderer(rig[v], look=look) for v in VIEWS}
    bank = [(opts.noise_sigma * rng.standard_normal((h, w))).astype(np.float32) for _ in range(6)]
    paint = np.where(np.arange(head.shape[1]) < len(FACE_MARKERS), 236.0, 246.0)
    rest = articulation.markers_from_params(np.zeros((1, len(articulation.PARAMS))),
                                            geometry.default_face()).markers[0]
    rest_gap = rest[0, 1] - rest[2, 1]
    helmet_names = dict(zip(REFERENCE_POINTS, helmet))
    n_face = len(FACE_MARKERS)
    glint_at = rng.uniform(0.2, 0.8, 3)
    tasks = []
    last = {v: n_frames - (n_frames - start[v]) % 2 if opts.interlaced else n_frames for v in VIEWS}
    for k in range(n_frames):
        for v in VIEWS:
            if start[v] <= k < last[v]:
                tasks.append((k, v, int(rng.integers(len(bank))), int(rng.integers(h)),
                              int(rng.integers(w))))

    def frame(k: int, v: str, noise_index: int, dy: int, dx: int) -> np.ndarray:
        R, t = head_R[k], head_t[k]
        helmet_world = {n: R @ p + t for n, p in helmet_names.items()}
        ren = renderers[v]
        uv, radius, ratio, minor, vis = shapes[v]
        jaw = geometry.JawPose.from_angle(art.jaw_angle[k] - art.jaw_angle_rest,
                                          art.tmj_centre, art.tmj_translation[k],
                                          upper=head[k, 0] - rest[0], lower=art.lower_lip_own[k])
        img, skin = ren.background(R, t, jaw)
        ren.helmet_bars(img, helmet_world, R, t, uv[k, n_face:])
        ren.mouth(img, R, t, float(head[k, 0, 1] - head[k, 2, 1] - rest_gap), head[k])
        if opts.highlights:
            _highlights(img, ren.camera, R, t, helmet_world, glint_at)
        on = vis[k]
        render.draw_dots(img, render.DotSet(centres=uv[k][on], radius=radius[k][on],
                                            ratio=ratio[k][on], minor_dir=minor[k][on],
                                            value=paint[on]))
        noise = np.roll(bank[noise_index], (dy, dx), axis=(0, 1)) if opts.noise_sigma > 0 else None
        return render.to_yuv420(render.finish(img, blur_px=opts.blur_px, noise=noise), skin)

    video_fps = opts.fps / 2 if opts.interlaced else opts.fps
    encoders = {v: VideoEncoder(folder / f"{v}.mp4", fps=video_fps, size=(w, h), crf=opts.crf,
                                audio=tracks[v] if tracks else None, interlaced=opts.interlaced)
                for v in VIEWS}
    first_field: dict[str, np.ndarray] = {}

    def write(view: str, yuv: np.ndarray) -> None:
        if not opts.interlaced:
            encoders[view].write(yuv)
        elif view not in first_field:
            first_field[view] = yuv
        else:
            woven = first_field.pop(view).copy()       # top field: even rows of the first
            woven[1:h:2] = yuv[1:h:2]                  # bottom field: odd rows of the second
            encoders[view].write(woven)

    workers = max(1, min(2, os.cpu_count() or 1))
    done = 0
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            pending: deque = deque()
            for i, task in enumerate(tasks):
                pending.append((task[1], pool.submit(frame, *task)))
                if len(pending) <= 2 * workers and i + 1 < len(tasks):
                    continue
                while pending and (len(pending) > 2 * workers or i + 1 == len(tasks)):
                    view, future = pending.popleft()
                    write(view, future.result())
                    done += 1
                    if progress is not None and progress(done, len(tasks)) is False:
                        for _, f in pending:
                            f.cancel()
                        raise Cancelled()
    finally:
        for enc in encoders.values():
            try:
                enc.close()
            except Exception:
                pass


def _highlights(img: np.ndarray, camera: cams.TruthCamera, R: np.ndarray, t: np.ndarray,
                helmet_world: dict, glint_at: np.ndarray) -> None:
    """Specular highlights: an elongated one on the nose, a broad one on the forehead, and
    tiny glints on the helmet bars."""
    pts = [R @ NOSE_TIP + t, R @ FOREHEAD + t]
    chain = [helmet_world[n] for n in ("R2", "R3", "R4", "R5", "R6")]
    for a in glint_at:
        x = a * (len(chain) - 1)
        i = int(x)
        pts.append(chain[i] + (x - i) * (chain[i + 1] - chain[i]) + np.array([0.0, 4.0, 0.0]))
    uv = cams.project(np.array(pts), camera)
    n = len(pts)
    major = np.array([5.0, 13.0] + [0.9] * (n - 2))
    minor = np.array([2.0, 5.0] + [0.8] * (n - 2))
    angle = np.array([np.pi / 2, 0.1] + [0.0] * (n - 2))
    gain = np.array([75.0, 45.0] + [140.0] * (n - 2))
    ok = np.all(np.isfinite(uv), axis=1)
    render.draw_blobs(img, uv[ok], major[ok], minor[ok], angle[ok], gain[ok])
