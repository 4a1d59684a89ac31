"""``visemes segment SESSION``: words and phones of the session audio, stored in the project."""

from __future__ import annotations

import argparse
import sys

from analysis.commands import open_session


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
    p.add_argument("--voice", default=None,
                   help="eSpeak NG voice (default: session.json's 'language', else pt-br)")
    p.add_argument("--first-pass-only", action="store_true",
                   help="keep the eSpeak NG + DTW alignment: do not train phone models (HMMs) "
                        "on the session's own speech and re-align with them")
    p.add_argument("--from-textgrid", metavar="FILE", default=None,
                   help="import this TextGrid (tiers words, phones) or Audacity label file "
                        "instead of aligning")
    p.add_argument("--words-tier", default=None,
                   help="name of the word tier to import (default: found by name: words, "
                        "word, ...; '' for none)")
    p.add_argument("--phones-tier", default=None,
                   help="name of the phone tier to import (default: found by name: phones, "
                        "phone, phons, ...; a file with another tier and none of these is "
                        "refused; '' to import the words alone)")
    p.set_defaults(func=run)


def _audio_duration(session) -> float | None:
    """Length (s) of the session's sound (audio file, else the first video's), None if none."""
    source = session.audio
    if source is None:
        source = next((c.video for c in session.cameras.values()), None)
    if source is None:
        return None
    try:
        import soundfile

        return float(soundfile.info(str(source)).duration)
    except (RuntimeError, OSError, ValueError):
        from analysis.session.audio import has_audio, read_audio

        if session.audio is None and not has_audio(source):
            return None
        x, rate = read_audio(source)
        return len(x) / rate


def _check_duration(path: str, textgrid_s: float, audio_s: float, fps: float) -> None:
    """Refuse a hand-made segmentation that runs past the end of the session's sound."""
    from analysis.errors import WorkbenchError

    if textgrid_s > audio_s + max(0.05, 1.0 / fps):
        raise WorkbenchError(f"the segmentation runs to {textgrid_s:.3f} s but the session's "
                             f"sound lasts {audio_s:.3f} s: is it the file of another recording?",
                             path=path)
    if textgrid_s < audio_s - 0.5:
        print(f"warning: {path} ends at {textgrid_s:.3f} s, the session's sound at "
              f"{audio_s:.3f} s (the rest is taken as silence)", file=sys.stderr)


def _voice_warning(session, voice: str, *, compare: bool) -> str | None:
    """:func:`analysis.speech.language.check_voice` on the start of the session's sound."""
    from analysis.session.audio import read_audio
    from analysis.speech.language import check_voice

    source = session.audio or next((c.video for c in session.cameras.values()), None)
    x, rate = read_audio(source)
    return check_voice(x, rate, " ".join(session.prompts), voice, compare=compare)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.speech.inventory import language_of
    from analysis.speech.segmentation import save_segmentation

    from analysis.commands.info import session_sound_problem

    with open_session(args.session) as (session, store):
        sound_problem = session_sound_problem(session)
        if sound_problem:
            print(f"warning: {sound_problem}", file=sys.stderr)
        if args.from_textgrid:
            from analysis.speech.textgrid import import_segmentation

            from analysis.speech.segmentation import Segmentation

            seg = import_segmentation(args.from_textgrid, words_tier=args.words_tier,
                                      phones_tier=args.phones_tier)
            audio_s = _audio_duration(session)
            if audio_s is not None:
                _check_duration(args.from_textgrid, seg.duration, audio_s, session.fps)
                if audio_s > seg.duration:      # the rest of the sound is silence
                    seg = Segmentation.from_dict(seg.to_dict(), duration=audio_s)
            how = f"imported from {args.from_textgrid}"
            save_segmentation(store, seg, log=f"segmentation {how}")
        else:
            from analysis.speech.align import segment_session

            voice = args.voice or session.language or "pt-br"
            if args.voice is None and session.language is None:
                print("warning: session.json names no language: aligned with eSpeak NG voice "
                      "pt-br (set 'language' or give --voice)", file=sys.stderr)
            seg = segment_session(session, store, voice=voice, learn=not args.first_pass_only)
            how = (f"aligned with eSpeak NG voice {voice} by {seg.aligner}, "
                   f"{len(seg.doubtful())} doubtful boundaries")
            warning = _voice_warning(session, voice, compare=args.voice is None)
            if warning:
                print(f"warning: {warning}", file=sys.stderr)
        from analysis.commands.info import targets_out_of_date

        stale = targets_out_of_date(store)
    words = [w for w in seg.words if w.label]
    phones = [p for p in seg.phones if p.label]
    missing = len(session.prompts) - len(words)
    print(f"{len(words)} words, {len(phones)} phones ({how}); stored in "
          f"{session.project_path.name}")
    if not args.from_textgrid and missing > 0:
        print(f"warning: {missing} of the {len(session.prompts)} prompts were not heard "
              "(the last ones got no word)", file=sys.stderr)
    try:
        language = language_of(args.voice or session.language or "pt-br")
    except ValueError:
        language = None
    for problem in seg.problems(language=language):
        print(f"warning: {problem}", file=sys.stderr)
    if stale:
        print("warning: the targets (and what is made from them: the clustering) were found "
              "on the segmentation this one replaces: run `visemes targets` again",
              file=sys.stderr)
    return 0
