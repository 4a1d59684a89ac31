"""``visemes simulate OUT``: write a synthetic recording session with its ground truth."""

from __future__ import annotations

import argparse
import sys
import time

from analysis.simulate.options import SimulationOptions


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def register(sub: argparse._SubParsersAction) -> None:
    d = SimulationOptions()
    p = sub.add_parser(
        "simulate", help="write a synthetic session (stereo video, speech, ground truth)",
        description="Simulate a recording session: a speaker with painted dots and a helmet of "
                    "15 reference points, filmed by two cameras about 90 degrees apart, saying "
                    "the corpus with eSpeak NG. Writes session.json, left.mp4, right.mp4, "
                    "audio.wav, helmet.json, labels.json and truth.json into OUT.")
    p.add_argument("out", help="session folder to create (must not exist or be empty)")
    p.add_argument("--corpus", default="demo",
                   help="'demo' (a dozen words), 'full' (the paper's 102 stimuli in random "
                        "order) or words of the corpus separated by commas (default: demo)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true",
                   help="replace OUT if it is an existing session folder")
    g = p.add_argument_group("cameras")
    g.add_argument("--fps", type=float, default=d.fps, help=f"frame rate (default {d.fps:g})")
    g.add_argument("--size", type=_size, default=d.image_size,
                   help="image size WIDTHxHEIGHT (default 720x576)")
    g.add_argument("--distance", type=float, default=d.camera_distance_mm,
                   help=f"camera distance, mm (default {d.camera_distance_mm:g})")
    g.add_argument("--focal", type=float, default=d.focal_px,
                   help=f"focal length, px (default {d.focal_px:g})")
    g.add_argument("--angle", type=float, default=d.camera_angle_deg,
                   help=f"angle between the cameras, degrees (default {d.camera_angle_deg:g})")
    g.add_argument("--distortion", type=float, default=d.distortion,
                   help=f"radial lens distortion, -k1 (default {d.distortion:g})")
    g.add_argument("--offset", type=int, default=d.right_start_frame,
                   help=f"session frame at which the right video starts (default {d.right_start_frame})")
    g = p.add_argument_group("image quality")
    g.add_argument("--noise", type=float, default=d.noise_sigma,
                   help=f"sensor noise, grey levels (default {d.noise_sigma:g})")
    g.add_argument("--blur", type=float, default=d.blur_px,
                   help=f"blur sigma, px (default {d.blur_px:g})")
    g.add_argument("--crf", type=int, default=d.crf,
                   help=f"H.264 quality, 0 best - 51 worst (default {d.crf})")
    g.add_argument("--occlusions", type=float, default=d.occlusion_rate,
                   help=f"dot occlusions per view and second (default {d.occlusion_rate:g})")
    g.add_argument("--dot-mm", type=float, default=d.dot_mm,
                   help=f"painted dot diameter, mm (default {d.dot_mm:g})")
    g.add_argument("--no-highlights", action="store_true", help="no specular highlights")
    g = p.add_argument_group("speaker")
    g.add_argument("--no-head-motion", action="store_true", help="keep the head still")
    g.add_argument("--head-rotation", type=float, default=d.head_rotation_deg,
                   help=f"peak head rotation, degrees (default {d.head_rotation_deg:g})")
    g.add_argument("--head-translation", type=float, default=d.head_translation_mm,
                   help=f"peak head translation, mm (default {d.head_translation_mm:g})")
    g.add_argument("--rate", type=float, default=d.rate_wpm,
                   help=f"speaking rate, words per minute (default {d.rate_wpm:g})")
    g.add_argument("--voice", default=d.voice, help=f"eSpeak NG voice (default {d.voice})")
    g.add_argument("--target-noise", type=float, default=d.realisation_noise,
                   help="scale of the realisation noise of planted targets (default 1)")
    g.add_argument("--no-labels", action="store_true",
                   help="do not write labels.json (exercise automatic identification)")
    g.add_argument("--audio-in-video", action="store_true",
                   help="also put the sound into each video file")
    g.add_argument("--interlaced", action="store_true",
                   help="interlaced video, two fields per frame (session frames are fields)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> SimulationOptions:
    """The :class:`SimulationOptions` the command line asks for."""
    return SimulationOptions(
        fps=args.fps, image_size=tuple(args.size), camera_distance_mm=args.distance,
        focal_px=args.focal, camera_angle_deg=args.angle, distortion=args.distortion,
        right_start_frame=args.offset, noise_sigma=args.noise, blur_px=args.blur, crf=args.crf,
        occlusion_rate=args.occlusions, dot_mm=args.dot_mm, highlights=not args.no_highlights,
        head_motion=not args.no_head_motion, head_rotation_deg=args.head_rotation,
        head_translation_mm=args.head_translation, rate_wpm=args.rate, voice=args.voice,
        realisation_noise=args.target_noise, labels=not args.no_labels,
        audio_in_video=args.audio_in_video, interlaced=args.interlaced)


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
