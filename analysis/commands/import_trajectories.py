"""``visemes import-trajectories``: 3D marker trajectories from another capture system (C3D, CSV)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "import-trajectories",
        help="import 3D marker trajectories from C3D or CSV (Vicon, Qualisys, Optotrak, EMA)",
        description="Store a C3D or CSV file's marker trajectories as the session's head-frame "
                    "trajectories, so that segment, targets and the viseme steps run without "
                    "video. The markers are mapped onto P1..P4 (--map), resampled to the "
                    "session's frame rate (cubic spline; gaps longer than --max-gap-ms stay "
                    "empty) and taken into the head frame: as given, or fitted per frame to "
                    "reference markers rigid with the head (--reference). SESSION is a session "
                    "folder, or a new (absent or empty) folder that becomes a session without "
                    "video. CSV: a 'frame' or 'time_s' column and NAME_x, NAME_y, NAME_z per "
                    "marker, or the long layout frame/time_s, marker, x, y, z (as our "
                    "trajectories.csv). Nothing is written when the file or a marker is wrong.")
    p.add_argument("session", help="session folder, or a new folder to create")
    p.add_argument("file", help="the trajectories: FILE.c3d or FILE.csv")
    p.add_argument("--map", required=True, metavar="P1=NAME,...",
                   help="our markers from the file's: P1 (upper lip), P2 (mouth corner), P3 "
                        "(lower lip), P4 (chin) required, P2b optional, e.g. "
                        "P1=UL,P2=LC,P3=LL,P4=CH")
    p.add_argument("--reference", default=None, metavar="NAME[=FILE_NAME],...",
                   help="markers rigid with the head, at least three: R1=LFHD uses our helmet's "
                        "R1 (helmet.json); a bare name uses the markers' own layout at the first "
                        "frame that shows them all (the head frame then has the capture "
                        "system's axes). Without it the file must already be in the head frame "
                        "(mm; x lateral, y up, z forward)")
    p.add_argument("--fps", type=float, default=None,
                   help="session frame rate for a new session (default 50); checked against an "
                        "existing one")
    p.add_argument("--rate", type=float, default=None,
                   help="the file's sampling rate, samples/s (C3D and CSV with time_s say it)")
    p.add_argument("--units", choices=("mm", "cm", "m"), default=None,
                   help="units of a CSV file's coordinates (default mm)")
    p.add_argument("--start-s", type=float, default=0.0,
                   help="session time of the file clock's zero, s (default 0: the capture "
                        "started with the audio)")
    p.add_argument("--max-gap-ms", type=float, default=None,
                   help="interpolate across missing samples spanning up to this long, ms "
                        "(flagged 'filled'; default: never across a missing sample)")
    p.add_argument("--audio", default=None, help="audio file for a new session (copied in)")
    p.add_argument("--prompts", default="", help="the prompts of a new session, comma-separated")
    p.add_argument("--helmet", default=None,
                   help="helmet geometry for a new session (default the workbench's helmet.json)")
    p.add_argument("--replace", action="store_true",
                   help="replace the trajectories an existing session has")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.capture.trajectory_import import import_trajectories, parse_mapping
    from analysis.markers import TRACK_FLAGS

    mapping = parse_mapping(args.map)
    reference = parse_mapping(args.reference, what="--reference") if args.reference else None
    prompts = [p.strip() for p in args.prompts.split(",") if p.strip()]
    session, imported = import_trajectories(
        args.session, args.file, mapping, reference=reference, fps=args.fps, rate=args.rate,
        units=args.units, start_s=args.start_s,
        max_gap_s=None if args.max_gap_ms is None else args.max_gap_ms / 1000.0,
        audio=args.audio, prompts=prompts, helmet=args.helmet, replace=args.replace)
    src = imported.meta["imported"]
    print(f"imported {src['file']} ({src['format']}, {src['rate']:g} samples/s) into "
          f"{session.folder}: {imported.n_frames} frames at {session.fps:g}/s, markers "
          f"{' '.join(imported.markers)}")
    print(f"head frame: {src['head_frame']}")
    gaps = [f"{n} {k}" for n, k in imported.missing.items() if k]
    if gaps:
        print(f"frames without a position: {', '.join(gaps)} (of {imported.n_frames})")
    filled = int(((imported.arrays['flags'] & TRACK_FLAGS['filled']) > 0).sum())
    if filled:
        print(f"{filled} positions interpolated across missing samples (flagged 'filled')")
    if not session.audio:
        print("no audio: segment from a TextGrid (`visemes segment SESSION --from-textgrid "
              "FILE`) or give --audio when creating the session")
    return 0
