"""``visemes align WAV TEXT -o OUT.TextGrid``: automatic word and phone alignment of a file."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path


DEFAULT_VOICE = "pt-br"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser("align", help="align the words and phones of a recording to its text",
                       description="Synthesize TEXT with eSpeak NG, warp it onto the recording "
                                   "WAV (MFCC + dynamic time warping) and write the word and "
                                   "phone boundaries as a Praat TextGrid. A recording of any "
                                   "length is cut at its pauses and aligned piece by piece.")
    p.add_argument("wav", help="audio file (WAV, FLAC, ... or a video with sound)")
    p.add_argument("text", help="what was said, or a .txt file holding it")
    p.add_argument("-o", "--output", required=True, metavar="OUT.TextGrid",
                   help="TextGrid to write (tiers words, phones)")
    p.add_argument("--voice", default=None,
                   help="eSpeak NG voice of the language spoken (default: pt-br, with a "
                        "warning when another language fits the speech better; en-us, en...)")
    p.add_argument("--first-pass-only", action="store_true",
                   help="keep the eSpeak NG + DTW alignment: do not train phone models (HMMs) "
                        "on the recording's own speech and re-align with them")
    p.add_argument("--pretrained", choices=("off", "boundaries", "first-pass", "flag"),
                   default="off",
                   help="English voices: what PocketSphinx's pretrained English model does after "
                        "the first pass (needs pip install pocketsphinx): its boundaries, the "
                        "first pass the speaker's models start from, or a flag where it "
                        "disagrees (default: off)")
    p.add_argument("--form", choices=("long", "short"), default="long",
                   help="TextGrid text form (default: long)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.errors import WorkbenchError
    from analysis.session.audio import read_audio
    from analysis.speech.align import AlignSettings, align
    from analysis.speech.language import check_voice
    from analysis.speech.sphinx import PretrainedSkipped
    from analysis.speech.textgrid import write_textgrid

    text = args.text
    if text.endswith(".txt") and Path(text).is_file():
        text = Path(text).read_text(encoding="utf-8").strip()
    out = Path(args.output)
    if not out.parent.is_dir():
        raise WorkbenchError("output folder does not exist", path=out.parent)
    samples, rate = read_audio(args.wav)

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\raligned {done} of {total} pieces", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PretrainedSkipped)
            seg = align(samples, rate, text, voice=args.voice or DEFAULT_VOICE,
                        progress=progress, learn=not args.first_pass_only,
                        settings=AlignSettings(pretrained=args.pretrained))
        for w in caught:
            if issubclass(w.category, PretrainedSkipped):
                print(f"warning: {w.message}", file=sys.stderr)
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        warning = check_voice(samples, rate, text, args.voice or DEFAULT_VOICE,
                              compare=args.voice is None)
    except WorkbenchError as exc:
        from analysis.speech.espeak import EspeakError

        if exc.path is not None or isinstance(exc, EspeakError):
            raise
        raise WorkbenchError(exc.message, path=args.wav) from None
    write_textgrid(out, seg, form=args.form)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    words = [w for w in seg.words if w.label]
    phones = [p for p in seg.phones if p.label]
    doubtful = len(seg.doubtful())
    print(f"{out}: {len(words)} words, {len(phones)} phones over {seg.duration:.3f} s "
          f"({seg.aligner}; {doubtful} doubtful boundaries)")
    return 0
