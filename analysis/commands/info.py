"""``visemes info SESSION``: what a session holds and what has been computed."""

from __future__ import annotations

import argparse
import json
import sys

from analysis.capture.reconstruct import trajectories_out_of_date
from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.video import VideoReader
from analysis.session.store import KNOWN_KINDS, ProjectStore


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="show what a session holds and what has been computed",
                       description="Show the session's media, markers and prompts, and which "
                                   "pipeline steps have results in its project file.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    p.set_defaults(func=run)


def _audio_duration(path) -> float:
    import soundfile

    try:
        return float(soundfile.info(str(path)).duration)
    except (RuntimeError, soundfile.LibsndfileError) as exc:
        raise WorkbenchError(f"audio file cannot be read: {exc}", path=path) from None


_COMMON_RATES = (8000, 11025, 16000, 22050, 24000, 32000, 44100, 48000, 88200, 96000)
#: The sound and the videos may differ in length by this share (and half a second) unflagged.
LENGTH_TOLERANCE = 0.10


def sound_video_mismatch(audio_s: float, video_s: float, rate: int | None,
                         name: str = "the audio") -> str | None:
    """What is wrong when the session's sound and its videos differ much in length.

    Parameters
    ----------
    audio_s, video_s : float
        Lengths of the sound and of the videos' session frames, seconds.
    rate : int, optional
        The sample rate the audio file's header gives, Hz.
    name : str
        The audio file's name, for the message.

    Returns
    -------
    str or None
        One line naming both lengths and, when the ratio is that of two usual sample
        rates, the rate at which the sound would last as long as the videos; None when
        they agree within :data:`LENGTH_TOLERANCE` (and half a second).

    Examples
    --------
    >>> sound_video_mismatch(6.26, 12.48, 88200, "audio.wav").split(": ")[0]
    'audio.wav lasts 6.26 s but the videos 12.48 s'
    >>> sound_video_mismatch(12.52, 12.48, 44100) is None
    True
    """
    if not (audio_s > 0 and video_s > 0):
        return None
    if abs(audio_s - video_s) <= max(0.5, LENGTH_TOLERANCE * video_s):
        return None
    text = (f"{name} lasts {audio_s:.2f} s but the videos {video_s:.2f} s: the sound is not "
            f"this recording's, or its sample rate is wrong")
    if rate:
        wanted = rate * audio_s / video_s
        near = [r for r in _COMMON_RATES if r != rate and abs(r - wanted) <= 0.03 * wanted]
        if near:
            text += (f" (its header says {rate} Hz; at {near[0]} Hz it would last "
                     f"{audio_s * rate / near[0]:.2f} s)")
        else:
            text += f" (its header says {rate} Hz)"
    return text + ": the segmentation would not match the video"


def session_sound_problem(session) -> str | None:
    """:func:`sound_video_mismatch` for a session's audio file and videos (None when it has
    no audio file, or a file cannot be read: that is said elsewhere)."""
    import soundfile

    if session.audio is None or not session.cameras:
        return None
    try:
        sound = soundfile.info(str(session.audio))
    except (RuntimeError, soundfile.LibsndfileError, OSError):
        return None
    ends = []
    fields = session.extra.get("field_order", "top") if session.interlaced else None
    for cam in session.cameras.values():
        try:
            reader = VideoReader(cam.video, cache_size=0, fields=fields)
        except WorkbenchError:
            return None
        ends.append(cam.start_frame + reader.info.n_frames)
        reader.close()
    return sound_video_mismatch(float(sound.duration), max(ends) / session.fps,
                                int(sound.samplerate), session.audio.name)


def targets_out_of_date(store: ProjectStore) -> bool | None:
    """Whether the stored targets were found on another segmentation than the stored one
    (a TextGrid imported or an alignment run since): a target's phone interval is not in it.

    Returns None when there are no targets or no segmentation.
    """
    targets = store.get_targets()
    seg = store.get_segmentation()
    if not targets or not seg:
        return None
    phones = {(round(float(a), 6), round(float(b), 6), str(lab)) for a, b, lab in
              seg.get("phones", [])}
    return any((round(float(t.get("start_s", -1)), 6), round(float(t.get("end_s", -1)), 6),
                str(t.get("phone"))) not in phones for t in targets)


def _details(store: ProjectStore, views, session=None) -> dict[str, str]:
    """One line of figures per computed result (what a person checks first)."""
    out: dict[str, str] = {}
    cals = []
    for view in views:
        cal = store.get_calibration(view)
        if cal and "rms_px" in cal:
            held = cal.get("heldout_rms_px")
            cals.append(f"{view} RMS {cal['rms_px']:.2f} px"
                        + (f" (held out {held:.2f})" if held is not None else "")
                        + f", frame {cal.get('frame')}")
    if cals:
        out["calibration"] = "; ".join(cals)
    tracks = []
    for view in views:
        got = store.get_tracks(view)
        if got is not None:
            uv, flags, meta = got
            tracks.append(f"{view} {uv.shape[0]} frames x {uv.shape[1]} markers, "
                          f"{meta.get('observed', '?')} observed, {meta.get('filled', 0)} filled")
    if tracks:
        out["tracks"] = "; ".join(tracks)
        if session is not None:
            from analysis.capture.session_tracking import tracking_summary
            summary = tracking_summary(session, store)
            if summary is not None:
                out["tracks"] += "\n               " + "\n               ".join(summary.lines())
    traj = store.get_arrays("trajectories")
    if traj is not None:
        arrays, meta = traj
        head = arrays.get("head")
        if head is not None:
            out["trajectories"] = (f"{head.shape[0]} frames x {head.shape[1]} markers in the head "
                                   f"frame, {meta.get('frames_without_pose', 0)} frames without "
                                   f"head pose")
            if "imported" in meta:
                src = meta["imported"]
                out["trajectories"] += (f"; imported from {src.get('file')} ({src.get('format')}, "
                                        f"{src.get('rate', 0):g} samples/s)")
            stale = None if session is None else trajectories_out_of_date(session, store)
            if stale:
                out["trajectories"] += ("; OUT OF DATE: the tracks or the calibration changed "
                                        "since (run `visemes reconstruct`)")
            elif stale is None and session is not None:
                out["trajectories"] += ("; made before trajectories recorded their inputs: "
                                        "whether they are up to date is not known")
    seg = store.get_segmentation()
    if seg:
        words = sum(1 for w in seg.get("words", []) if str(w[2]).strip())
        phones = sum(1 for p in seg.get("phones", []) if str(p[2]).strip())
        out["segmentation"] = f"{words} words, {phones} phones"
        if seg.get("confidence"):
            from analysis.speech.segmentation import DOUBTFUL, Segmentation

            doubtful = len(Segmentation.from_dict(seg).doubtful())
            out["segmentation"] += (f", aligned by {seg.get('aligner', 'an aligner')}: "
                                    f"{doubtful} doubtful boundaries (confidence below "
                                    f"{DOUBTFUL:g}; check them first)")
    targets = store.get_targets()
    if targets:
        turning = sum(1 for t in targets if t.get("stationary", True))
        out["targets"] = (f"{len(targets)} phones, {turning} at a stationary point, "
                          f"{len(targets) - turning} at the least speed")
        if targets_out_of_date(store):
            out["targets"] += ("; OUT OF DATE: the segmentation was replaced since (run "
                               "`visemes targets`)")
    clustering = store.get_clustering()
    if clustering:
        from analysis.visemes.build import clustering_out_of_date

        ks = sum(1 for _ in clustering.get("visemes", []))
        out["clustering"] = f"{ks} visemes of {len(clustering.get('phonemes', {}))} phonemes"
        if targets_out_of_date(store):
            out["clustering"] += ("; OUT OF DATE: made from targets of a replaced "
                                  "segmentation (run `visemes targets`, then `visemes cluster`)")
        elif clustering_out_of_date(store):
            out["clustering"] += ("; OUT OF DATE: the targets changed since (run "
                                  "`visemes cluster`; the decisions are kept)")
    edits = store.viseme_edits()
    if edits or clustering:
        out["viseme_edits"] = f"{len(edits)} decisions by a person (`visemes decide SESSION list`)"
    db = store.get_visemes()
    if db:
        out["visemes"] = (f"database of {len(db.get('visemes', []))} visemes, "
                          f"{sum(len(v.get('members', [])) for v in db.get('visemes', []))} "
                          f"realisations")
    from analysis.visemes.tmj_centre import estimate_tmj_centre, load_tmj_centre

    tmj = load_tmj_centre(store)
    if tmj is not None:
        out["tmj"] = f"TMJ centre {tmj.describe()}"
    elif traj is not None and "head" in traj[0] and session is not None:
        try:
            est = estimate_tmj_centre(traj[0]["head"], traj[1].get("markers", session.markers),
                                      float(traj[1].get("fps", session.fps)))
            out["trajectories"] += (f"; TMJ centre not marked, estimated {est.describe()} "
                                    "(`visemes tmj`)")
        except WorkbenchError:
            pass
    return out


def session_info(folder: str) -> dict:
    """A summary of the session folder as a JSON-ready dict."""
    session = load_session(folder, missing_video_ok=True,       # info shows what it can
                           broken_helmet_ok=True)
    cameras = {}
    problems = []
    if session.helmet_problem:
        problems.append(f"helmet: {session.helmet_problem} (calibration, tracking and "
                        "reconstruction need it)")
    fields = session.extra.get("field_order", "top") if session.interlaced else None
    for name, cam in session.missing_cameras.items():
        problems.append(f"camera {name}: video not found: {cam.get('video')} (move it back or "
                        f"`visemes relocate SESSION {name} FILE`)")
    for name, cam in session.cameras.items():
        try:
            reader = VideoReader(cam.video, cache_size=0, fields=fields)
        except WorkbenchError as exc:
            problems.append(f"camera {name}: {cam.video.name} cannot be read: {exc.message}")
            continue
        video = reader.info
        reader.close()
        cameras[name] = {"video": cam.video.name, "start_frame": cam.start_frame,
                         "frames": video.n_frames, "fps": video.fps,
                         "size": [video.width, video.height], "codec": video.codec,
                         "session_frames": [cam.start_frame, cam.start_frame + video.n_frames - 1]}
    info = {
        "folder": str(session.folder),
        "fps": session.fps,
        "interlaced": session.interlaced,
        "cameras": cameras,
        "audio": session.audio.name if session.audio else None,
        "audio_duration_s": None,
        "helmet": session.helmet_path.name,
        "markers": list(session.markers),
        "prompts": list(session.prompts),
        "labels_file": session.labels_path.is_file(),
        "truth_file": session.truth_path.is_file(),
        "project": None,
        "problems": problems,
        "helmet_problem": session.helmet_problem,
    }
    if session.audio:
        try:
            info["audio_duration_s"] = _audio_duration(session.audio)
        except WorkbenchError as exc:
            problems.append(f"audio {session.audio.name} cannot be read: {exc.message}")
        if cameras and info["audio_duration_s"] is not None:
            ends = max(c["session_frames"][1] + 1 for c in cameras.values())
            try:
                import soundfile
                rate = int(soundfile.info(str(session.audio)).samplerate)
            except (RuntimeError, soundfile.LibsndfileError, OSError):
                rate = None
            mismatch = sound_video_mismatch(info["audio_duration_s"], ends / session.fps,
                                            rate, session.audio.name)
            if mismatch:
                problems.append(f"audio {mismatch}")
    if session.project_path.exists():
        store = ProjectStore(session.project_path, readonly=True)
        try:
            summary = store.summary()
            info["project"] = {"schema_version": store.schema_version, "results": summary,
                               "details": _details(store, (*session.views, *session.missing_cameras), session)}
        finally:
            store.close()
    return info


def run(args: argparse.Namespace) -> int:
    info = session_info(args.session)
    if args.json:
        print(json.dumps(info, indent=1, ensure_ascii=False))
        return _exit_code(info)
    print(f"session  {info['folder']}")
    print(f"fps      {info['fps']:g}")
    for name, cam in info["cameras"].items():
        w, h = cam["size"]
        unit = "fields" if info["interlaced"] else "frames"
        print(f"camera   {name}: {cam['video']} (starts at session frame {cam['start_frame']}); "
              f"{cam['frames']} {unit} {w}x{h} {cam['codec']} at {cam['fps']:g}/s, "
              f"session frames {cam['session_frames'][0]}-{cam['session_frames'][1]}")
    for problem in info["problems"]:
        print(f"PROBLEM  {problem}")
    if info["audio"]:
        duration = info["audio_duration_s"]
        print(f"audio    {info['audio']}"
              + (f" ({duration:.2f} s)" if duration is not None else " (cannot be read)"))
    else:
        print("audio    none" + (" (audio inside the videos, if any)" if info["cameras"] else ""))
    print(f"helmet   {info['helmet']}" + (" (cannot be read: see PROBLEM)"
                                           if session_helmet_broken(info) else ""))
    print(f"markers  {' '.join(info['markers'])}")
    print(f"prompts  {len(info['prompts'])}: {' '.join(info['prompts'][:12])}"
          + (" ..." if len(info["prompts"]) > 12 else ""))
    print(f"labels   {'labels.json' if info['labels_file'] else 'none'}")
    if info["truth_file"]:
        print("truth    truth.json (simulated session)")
    project = info["project"]
    if project is None:
        print("project  none yet (nothing computed)")
        return _exit_code(info)
    print(f"project  project.sqlite, schema {project['schema_version']}")
    results = project["results"]
    kinds = sorted(set(k.split("/")[0] for k in results), key=lambda k: (
        KNOWN_KINDS.index(k) if k in KNOWN_KINDS else len(KNOWN_KINDS), k))
    if not kinds:
        print("         nothing computed yet")
    details = project.get("details", {})
    for kind in kinds:
        if kind in details:
            print(f"  {kind:<13}{details[kind]}")
            continue
        parts = []
        for k, v in results.items():
            if k.split("/")[0] != kind:
                continue
            prefix = k.split("/", 1)[1] + " " if "/" in k else ""
            parts.append(prefix + ",".join(v))
        print(f"  {kind:<13}{'; '.join(parts)}")
    return _exit_code(info)


def session_helmet_broken(info: dict) -> bool:
    """Whether :func:`session_info` found ``helmet.json`` unreadable."""
    return info.get("helmet_problem") is not None


def _exit_code(info: dict) -> int:
    """2 when the session cannot be worked on as it is (its helmet file is broken), after
    everything else was shown; the problem's line is repeated last on stderr."""
    if session_helmet_broken(info):
        print(f"visemes info: error: {info['helmet_problem']}", file=sys.stderr)
        return 2
    return 0
