"""``visemes segment SESSION``: words and phones of the session audio, stored in the project."""

from __future__ import annotations

import argparse
import sys

from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser("segment", help="segment the session audio into words and phones",
                       description="Find the words of the session audio by speech/silence "
                                   "detection, give each the next prompt of session.json, and "
                                   "align its phones with eSpeak NG synthesis and dynamic time "
                                   "warping; or import a hand-made TextGrid or Audacity label "
                                   "file instead. The result goes into the project (the one it "
                                   "replaces is kept as 'previous').")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--voice", default="pt-br", help="eSpeak NG voice (default: pt-br)")
    p.add_argument("--from-textgrid", metavar="FILE", default=None,
                   help="import this TextGrid (tiers words, phones) or Audacity label file "
                        "instead of aligning")
    p.add_argument("--words-tier", default=None, help="name of the word tier to import")
    p.add_argument("--phones-tier", default=None, help="name of the phone tier to import")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.speech.inventory import language_of
    from analysis.speech.segmentation import save_segmentation

    session = load_session(args.session)
    with open_store(session) as store:
        if args.from_textgrid:
            from analysis.speech.textgrid import import_segmentation

            seg = import_segmentation(args.from_textgrid, words_tier=args.words_tier,
                                      phones_tier=args.phones_tier)
            how = f"imported from {args.from_textgrid}"
            save_segmentation(store, seg, log=f"segmentation {how}")
        else:
            from analysis.speech.align import segment_session

            seg = segment_session(session, store, voice=args.voice)
            how = f"aligned with eSpeak NG voice {args.voice}"
    words = [w for w in seg.words if w.label]
    phones = [p for p in seg.phones if p.label]
    missing = len(session.prompts) - len(words)
    print(f"{len(words)} words, {len(phones)} phones ({how}); stored in "
          f"{session.project_path.name}")
    if not args.from_textgrid and missing > 0:
        print(f"warning: {missing} of the {len(session.prompts)} prompts were not heard "
              "(the last ones got no word)", file=sys.stderr)
    try:
        language = language_of(args.voice)
    except ValueError:
        language = None
    for problem in seg.problems(language=language):
        print(f"warning: {problem}", file=sys.stderr)
    return 0
