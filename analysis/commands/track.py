"""``visemes track SESSION``: detect and track the dots of both views."""

from __future__ import annotations

import argparse
import signal
import sys
from dataclasses import replace

import numpy as np

from analysis.capture.detect import ENHANCE_MODES, THRESHOLD_MODES
from analysis.commands import project_removed_if_unused
from analysis.errors import WorkbenchError
from analysis.markers import FACE_MARKERS
from analysis.session.manifest import load_session
from analysis.session.store import open_store

_DETECTION_OPTIONS = {  # option dest -> DetectionSettings field
    "threshold": "threshold", "threshold_mode": "threshold_mode", "enhance": "enhance",
    "min_area": "min_area", "max_area": "max_area", "dilate": "dilate", "erode": "erode",
    "min_contrast": "min_contrast", "max_eccentricity": "max_eccentricity",
    "background_radius": "background_radius",
}
_TRACKING_OPTIONS = {"gate": "gate", "max_fill_gap": "max_fill_gap", "snap": "snap"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track", help="detect and track the dots in both views",
        description="Detect the painted dots in every frame (grey, contrast enhancement, "
                    "threshold, dilation, erosion, pruning, sub-pixel centroids), follow each "
                    "marker from the labelled frame (labels.json or the project) and store the "
                    "tracks in project.sqlite. A person's corrections are kept. Settings not "
                    "given are the project's saved ones, else the defaults.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--view", action="append", dest="views", metavar="VIEW",
                   help="track only this view (repeatable)")
    d = p.add_argument_group("detection")
    d.add_argument("--threshold", type=float, help="threshold level (grey levels above the "
                                                   "local background)")
    d.add_argument("--threshold-mode", choices=THRESHOLD_MODES)
    d.add_argument("--enhance", choices=ENHANCE_MODES, help="contrast enhancement")
    d.add_argument("--invert", action="store_true", default=None, help="dark dots on light skin")
    d.add_argument("--min-area", type=float, help="smallest dot area, pixels")
    d.add_argument("--max-area", type=float, help="largest dot area, pixels")
    d.add_argument("--dilate", type=int, help="dilation radius, pixels (0: none)")
    d.add_argument("--erode", type=int, help="erosion radius, pixels (0: none)")
    d.add_argument("--min-contrast", type=float, help="least dot peak above its surround")
    d.add_argument("--max-eccentricity", type=float, help="0 circle .. 1 line")
    d.add_argument("--background-radius", type=int,
                   help="structures larger than this radius are background")
    d.add_argument("--roi", action="append", default=[], metavar="VIEW:X,Y,W,H",
                   help="region of interest of a view (repeatable)")
    t = p.add_argument_group("tracking")
    t.add_argument("--gate", type=float, help="largest jump from the prediction, pixels")
    t.add_argument("--max-fill-gap", type=int, help="longest gap filled by a spline, frames")
    t.add_argument("--snap", type=float, help="labels snap to a dot within this distance")
    p.add_argument("--no-identify", action="store_true",
                   help="refuse a view without labels instead of identifying its markers "
                        "automatically (helmet geometry for R1..R15, layout for P1..P4, P2b)")
    d.add_argument("--settings-from-labels", action="store_true",
                   help="propose the detection settings from the labelled dots (their "
                        "polarity, contrast, size and shape) and track with them; options "
                        "given beside it still win")
    p.add_argument("--restart", action="store_true",
                   help="start over instead of resuming from what an interrupted run kept")
    p.add_argument("--save-settings", action="store_true",
                   help="keep these settings in the project for the next runs and the GUI")
    p.add_argument("--export", metavar="DIR", help="also write DIR/markers2d.csv")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _parse_roi(text: str) -> tuple[str, tuple[int, int, int, int]]:
    try:
        view, rest = text.split(":", 1)
        x, y, w, h = (int(v) for v in rest.split(","))
    except ValueError:
        raise WorkbenchError(f"--roi must be VIEW:X,Y,W,H, got {text!r}") from None
    return view, (x, y, w, h)


def settings_from_args(args: argparse.Namespace, base):
    """`base` (TrackingSettings) with the options given on the command line."""
    det = {field: getattr(args, dest) for dest, field in _DETECTION_OPTIONS.items()
           if getattr(args, dest, None) is not None}
    if args.invert:
        det["invert"] = True
    if args.roi:
        rois = dict(base.detection.rois)
        rois.update(_parse_roi(r) for r in args.roi)
        det["rois"] = rois
    trk = {field: getattr(args, dest) for dest, field in _TRACKING_OPTIONS.items()
           if getattr(args, dest, None) is not None}
    return replace(base, detection=replace(base.detection, **det), **trk)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from analysis.capture.session_tracking import (export_markers2d, load_tracking_settings,
                                                   save_tracking_settings, track_session)
    from analysis.capture.tracking import FILLED, MISSING

    session = load_session(args.session)
    if not session.cameras:
        raise WorkbenchError("the session has no video to track (its trajectories are "
                             "imported: `visemes import-trajectories`)", path=session.manifest_path)
    views = args.views or None
    for v in views or ():
        if v not in session.views:
            raise WorkbenchError(f"'{v}' is not a view of this session "
                                 f"(views: {', '.join(session.views)})")
    for roi in args.roi:        # every argument checked before anything starts
        _parse_roi(roi)
    interrupted = []
    # a bar only on a terminal: in a log it would be hundreds of lines (the summary says it all)
    bar = None if args.quiet or not sys.stderr.isatty() else tqdm(
        total=0, unit="frame", file=sys.stderr, leave=False, desc="tracking")

    def progress(done: int, total: int) -> bool:
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()
        return not interrupted

    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    try:
        with project_removed_if_unused(session), open_store(session) as store:
            store.check_writable("tracking")    # before the work, not on the write at the end
            base = load_tracking_settings(store)
            stored = base.detection
            if args.settings_from_labels:
                from analysis.capture.propose_settings import propose_session_settings
                proposed, report = propose_session_settings(session, store, base=base.detection)
                for line in report.lines():
                    print(line)
                base = replace(base, detection=proposed)
            settings = settings_from_args(args, base)
            result = track_session(session, store, settings=settings, progress=progress,
                                   views=views, identify=not args.no_identify,
                                   opencv_threads=1, resume=not args.restart)
            proposed = load_tracking_settings(store).detection
            if proposed != stored:             # identification proposed them, and kept them
                from analysis.capture.propose_settings import changed_settings
                print("detection settings proposed from the helmet's scale (the face's dots "
                      "were lost), kept in the project: " + "; ".join(
                          c.text() for c in changed_settings(settings.detection, proposed)))
            elif args.save_settings:
                save_tracking_settings(store, settings)
            written = export_markers2d(session, store, args.export) if args.export else []
    finally:
        signal.signal(signal.SIGINT, previous)
        if bar is not None:
            bar.close()
    faces_found, tracked_views = False, list(result)
    for view, tracks in result.items():
        # the stored tracks read a chunk at a time: per marker, over the frames with any
        # position, its observed, filled and missing frames
        m = len(tracks.markers)
        cols = np.zeros(m, bool)
        n_rows, n_obs, n_fill, n_miss = 0, np.zeros(m, int), np.zeros(m, int), np.zeros(m, int)
        for _, uv, flags in tracks.blocks():
            has = np.isfinite(uv[..., 0])
            cols |= has.any(axis=0)
            rows = has.any(axis=1)
            n_rows += int(rows.sum())
            sub = flags[rows]
            n_obs += ((sub & (MISSING | FILLED)) == 0).sum(axis=0)
            n_fill += ((sub & FILLED) != 0).sum(axis=0)
            n_miss += ((sub & MISSING) != 0).sum(axis=0)
        faces_found |= any(c for name, c in zip(tracks.markers, cols) if name in FACE_MARKERS)
        unseen = [name for name, c in zip(tracks.markers, cols) if not c]
        print(f"{view}: {int(cols.sum())} markers over {n_rows} frames: {int(n_obs[cols].sum())} "
              f"positions observed, {int(n_fill[cols].sum())} filled, "
              f"{int(n_miss[cols].sum())} missing"
              + (f"; never found: {', '.join(unseen)}" if unseen else ""))
    result = tracks = uv = flags = has = sub = None
    from analysis.capture.session_tracking import tracking_summary
    with open_store(session, readonly=True) as store:
        summary = tracking_summary(session, store)
        from analysis.session.labels import load_labels
        label_frames = sorted({int(f) for f in load_labels(session, store).frame.values()})
    for line in summary.lines() if summary is not None else ():
        print(line)
    for path in written:
        print(path)
    face = [m for m in session.markers if m in FACE_MARKERS]
    if face and tracked_views and not faces_found:
        from analysis.capture.identify import RIG_RANGE
        raise WorkbenchError(
            f"no face marker ({', '.join(face)}) was found in any view: the trajectories, "
            f"targets and visemes need them. They are not labelled, or the detector does not "
            f"find their dots: label them in the window (the Tracking panel's 'Label by "
            f"clicking'"
            + (f", in frame {', '.join(map(str, label_frames))}" if label_frames else "")
            + ") or in labels.json (docs/formats.md), then track again; dots that look small "
            f"in the picture (a far or wide-angle camera) need a smaller least dot area than "
            f"{settings.detection.min_area:g} px: --min-area. Identification without labels "
            f"is tested on {RIG_RANGE} (docs/identification.md); `visemes identify "
            f"{session.folder}` shows what it finds", path=session.folder)
    return 0
