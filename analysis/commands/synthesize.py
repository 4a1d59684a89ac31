"""``visemes synthesize [DB] (--text T | --textgrid F | --session S) -o OUT``: animate speech."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from analysis.commands import check_output_folder


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "synthesize", help="animate P1..P4 from a viseme database for text, a TextGrid or a session",
        description="Choose a context-dependent viseme for every phone (exact context, then the "
                    "nearest, then the phoneme's largest viseme; phones outside the database by "
                    "their viseme group, listed), place its target at its relative instant and "
                    "join the targets by Hermite cubics (Section 3.7), or use the Cohen-Massaro "
                    "baseline. OUT's suffix chooses the export: .csv (trajectories.csv columns), "
                    ".c3d, .tsv or .json (Rhubarb Lip Sync mouth cues).")
    p.add_argument("database", nargs="?", default=None,
                   help="viseme database visemes.json (default: the shipped "
                        "resources/default_visemes.json)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--text", help="text to speak with eSpeak NG")
    src.add_argument("--textgrid", metavar="F", help="Praat TextGrid with a phones tier (IPA)")
    src.add_argument("--session", metavar="S", help="session folder: its segmentation and audio")
    p.add_argument("--voice", default="pt-br", help="eSpeak NG voice for --text (default pt-br)")
    p.add_argument("--rate", type=int, default=175,
                   help="speaking rate for --text, words per minute (default 175)")
    p.add_argument("--audio", metavar="F", default=None,
                   help="the recording a --textgrid belongs to (named in the JSON cues)")
    p.add_argument("--wav", metavar="F", default=None,
                   help="also write the speech synthesized for --text to this WAV file")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output file; its suffix chooses the format")
    p.add_argument("--fps", type=float, default=50.0, help="output frame rate (default 50)")
    p.add_argument("--model", choices=("paper", "cohen-massaro"), default="paper",
                   help="trajectory model (default: the paper's context-dependent visemes)")
    p.add_argument("--cm-params", metavar="F", default=None,
                   help="fitted Cohen-Massaro parameters (JSON); default: fitted to the database")
    p.add_argument("--cm-save", metavar="F", default=None,
                   help="write the Cohen-Massaro parameters fitted to the database to F (JSON), "
                        "for --cm-params next time")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.animation import timeline as tl
    from analysis.animation.coarticulation import CohenMassaro
    from analysis.animation.export_formats import format_for
    from analysis.animation.synthesis import synthesize
    from analysis.animation.visemedb import load_database
    from analysis.errors import WorkbenchError

    out = Path(args.output)
    fmt = format_for(out)
    check_output_folder(out, out.name)
    if args.wav:
        if args.text is None:
            raise WorkbenchError("--wav writes the speech synthesized for --text; a TextGrid or "
                                 "a session has its own recording")
        check_output_folder(args.wav, Path(args.wav).name)
    if args.audio and not args.textgrid:
        raise WorkbenchError("--audio goes with --textgrid")
    if args.cm_save:
        if args.model != "cohen-massaro" or args.cm_params:
            raise WorkbenchError("--cm-save writes the parameters fitted with --model "
                                 "cohen-massaro (without --cm-params)")
        check_output_folder(args.cm_save, Path(args.cm_save).name)
    db = load_database(args.database)
    cm = CohenMassaro.load(args.cm_params) if args.cm_params else None
    if args.model == "cohen-massaro" and cm is None:
        from analysis.animation.synthesis import fit_cohen_massaro_to_database

        cm = fit_cohen_massaro_to_database(db)
    if args.text is not None:
        line = tl.from_text(args.text, voice=args.voice, rate=args.rate)
        if args.wav:
            line.audio_path = Path(args.wav).resolve()
    elif args.textgrid is not None:
        line = tl.from_textgrid(args.textgrid, audio_path=args.audio)
    else:
        line = tl.from_session(args.session)
    anim = synthesize(line, db, fps=args.fps, model=args.model, cohen_massaro=cm)
    written = fmt.write(anim, out)
    if args.wav:
        tl.write_audio(line, args.wav)
    if args.cm_save:
        cm.save(args.cm_save)
    how = Counter(p.how for p in anim.phones if not p.is_pause)
    print(f"{anim.n_frames} frames at {anim.fps:g} frames/s ({anim.duration:.2f} s), "
          f"{sum(how.values())} phones: " + ", ".join(f"{k} {v}" for k, v in how.most_common())
          + f"; model {anim.model}")
    for s in anim.substitutions:
        used = f"[{s.used}] ⟨{s.viseme}⟩" if s.viseme else "no viseme"
        print(f"substituted [{s.phone}] at {s.start_s:.3f} s by {used}: {s.reason}",
              file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in (written, args.wav, args.cm_save) if p))
    return 0
