"""``visemes simulate OUT``: write a synthetic recording session with its ground truth."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from analysis.settings import field_type
from analysis.simulate.options import SimulationOptions


# The options of SimulationOptions the command offers, by group: field -> option name.
# Type, default and help come from the field and its declaration (analysis.settings.setting);
# a bool field that defaults to True is offered as --no-NAME.
OPTIONS = {
    "cameras": {"scene": "--scene", "fps": "--fps", "image_size": "--size", "camera_distance_mm": "--distance",
                "focal_px": "--focal", "camera_angle_deg": "--angle",
                "distortion": "--distortion", "right_start_frame": "--offset"},
    "image quality": {"noise_sigma": "--noise", "blur_px": "--blur", "crf": "--crf",
                      "occlusion_rate": "--occlusions", "dot_mm": "--dot-mm",
                      "highlights": "--no-highlights"},
    "speaker": {"head_motion": "--no-head-motion", "head_rotation_deg": "--head-rotation",
                "head_translation_mm": "--head-translation", "rate_wpm": "--rate",
                "voice": "--voice", "realisation_noise": "--target-noise",
                "labels": "--no-labels", "audio_in_video": "--audio-in-video",
                "interlaced": "--interlaced"},
}


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def _add_option(group: argparse._ArgumentGroup, f: dataclasses.Field, option: str) -> None:
    """One option of a field of SimulationOptions: its type, default and help.

    An option not given leaves no attribute (``argparse.SUPPRESS``): the options given
    are known (:func:`options_from_args`), and the field's default is the dataclass's.
    """
    label = f.metadata.get("label") or f.name.replace("_", " ")
    unit = f.metadata.get("unit")
    kind = field_type(SimulationOptions, f.name)
    if kind is bool:
        if f.default:
            group.add_argument(option, dest=f.name, action="store_false", help=f"no {label}",
                               default=argparse.SUPPRESS)
        else:
            group.add_argument(option, dest=f.name, action="store_true", help=label,
                               default=argparse.SUPPRESS)
        return
    metavar = option.lstrip("-").replace("-", "_").upper()
    if kind == tuple[int, int]:
        default = "x".join(map(str, f.default))
        group.add_argument(option, dest=f.name, metavar=metavar, type=_size,
                           default=argparse.SUPPRESS, help=f"{label} WIDTHxHEIGHT{', ' + unit if unit else ''} "
                                f"(default {default})")
        return
    text = f"{f.default:g}" if isinstance(f.default, float) else str(f.default)
    group.add_argument(option, dest=f.name, metavar=metavar, type=kind,
                       default=argparse.SUPPRESS,
                       help=f"{label}{', ' + unit if unit else ''} (default {text})")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="write a synthetic session (stereo video, speech, ground truth)",
        description="Simulate a recording session: a speaker with painted dots and a helmet of "
                    "15 reference points, filmed by two cameras about 90 degrees apart, saying "
                    "the corpus with eSpeak NG. Writes session.json, left.mp4, right.mp4, "
                    "audio.wav, helmet.json, labels.json (unless --no-labels) and truth.json "
                    "into OUT. --scene N draws the rig, frame rate, lighting, mouth and "
                    "speaking rate from a seeded distribution; options given beside it win "
                    "over its draw.")
    p.add_argument("out", help="session folder to create (must not exist or be empty)")
    p.add_argument("--corpus", default="demo",
                   help="'demo' (a dozen words), 'full' (the paper's 102 stimuli in random "
                        "order) or words of the corpus separated by commas (default: demo)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true",
                   help="replace OUT if it is an existing session folder")
    by_name = {f.name: f for f in dataclasses.fields(SimulationOptions)}
    for title, options in OPTIONS.items():
        g = p.add_argument_group(title)
        for name, option in options.items():
            _add_option(g, by_name[name], option)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> SimulationOptions:
    """The :class:`SimulationOptions` the command line asks for (the others at their defaults).

    With ``--scene N`` the scene is drawn here and the options given beside it win over
    its draw (``--scene 7 --fps 30`` is scene 7 at 30 frames/s), so the session is what
    the command line says.
    """
    given = {name: getattr(args, name) for options in OPTIONS.values() for name in options
             if hasattr(args, name)}
    scene = given.pop("scene", None)
    if scene is None:
        return SimulationOptions(**given)
    from analysis.simulate.scenes import SCENE_FIELDS, scene_options

    drawn = {k: v for k, v in given.items() if k in SCENE_FIELDS}
    if "fps" in drawn and "interlaced" not in drawn and drawn["fps"] < 50:
        drawn["interlaced"] = False     # the scene draws fields only at 50 and 60 per second
    base = SimulationOptions(**{k: v for k, v in given.items() if k not in SCENE_FIELDS})
    return scene_options(scene, base=base, **drawn)


def run(args: argparse.Namespace) -> int:
    from analysis.simulate import simulate_session

    opts = options_from_args(args)
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=None, unit="frame", desc="simulate", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    t0 = time.perf_counter()
    try:
        out = simulate_session(args.out, corpus=args.corpus, seed=args.seed, options=opts,
                               progress=progress, overwrite=args.force)
    finally:
        if bar is not None:
            bar.close()
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0
