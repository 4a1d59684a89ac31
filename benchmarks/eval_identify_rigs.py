"""Identification without labels over a range of rigs, against truth.json.

    .venv/bin/python benchmarks/eval_identify_rigs.py [--words pipa,papa] [--keep DIR]
        [--rigs N,M,...] [--no-stereo] [--identify-only] [--edge]
        [--perturb EPS] [--shuffle] [--seed N]

Each rig of :data:`RIGS` (camera distance 0.8-1.8 m, focal length 1100-2200 px, cameras
60-120 degrees apart and set asymmetrically about the midline) is simulated over one of the
varied scenes' other draws (``scene_options(seed, ...)``, seeds 300 and up), without
labels, and a few words long. Each is then tracked (identification from the session's own
``helmet.json``), calibrated, re-tracked with the stereo check and reconstructed, as
``benchmarks/eval_tracking.py --scenes`` does, and scored against truth: identity swaps,
visible marker-frames tracked, P1..P4 head-frame RMS (not doubtful / all), the share of
wrong positions flagged. A rig whose identification fails prints the message a person
would read.

``--identify-only`` scores identification alone (each name within 1 px of its true dot,
and the same again when given the settings it proposed); ``--edge`` does so on
:data:`EDGE_RIGS`, past the tested range. The range documented in
``docs/identification.md`` is what this prints. ``--perturb EPS --seed N`` moves every
dot identification detects by up to EPS px (seeded, the same for the same image and
settings), and ``--shuffle`` shuffles their order: the names must not change
(``docs/identification.md``, "Robustness").
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

RIGS: tuple[tuple[int, float, float, float, float], ...] = (
    # seed, distance mm, focal px, angle between the cameras deg, offset deg (left - right)/2
    (300, 800.0, 1100.0, 60.0, 4.0),
    (301, 800.0, 2200.0, 120.0, -5.0),
    (302, 1000.0, 1800.0, 90.0, -3.0),
    (303, 1200.0, 1500.0, 100.0, 6.0),
    (304, 1400.0, 1700.0, 75.0, -6.0),
    (305, 1600.0, 1300.0, 110.0, 3.0),
    (306, 1800.0, 1100.0, 90.0, -4.0),
    (307, 1800.0, 2200.0, 60.0, 5.0),
    (308, 1600.0, 2000.0, 120.0, -3.0),
    (309, 1000.0, 1100.0, 110.0, 5.0),
    (310, 1300.0, 1300.0, 70.0, 0.0),
    (311, 1700.0, 1600.0, 100.0, -6.0),
    # rig 309's and 306's cameras over scenes 330 and 332: the head turned 18 degrees
    # away from the left camera (76 degrees off the face); helmet balls 3 px wide
    (330, 1000.0, 1100.0, 110.0, 5.0),
    (332, 1800.0, 1100.0, 90.0, -4.0),
)
"""The rigs swept: (scene seed, camera distance, focal length, angle between the cameras,
offset of the rig off the midline)."""

EDGE_RIGS: tuple[tuple[int, float, float, float, float], ...] = (
    # beyond RIGS' range, one way at a time (--edge, identification only)
    (320, 600.0, 1800.0, 90.0, 0.0),
    (321, 2200.0, 1800.0, 90.0, 0.0),
    (322, 1000.0, 900.0, 90.0, 0.0),
    (323, 1000.0, 2600.0, 90.0, 0.0),
    (324, 1000.0, 1800.0, 50.0, 0.0),
    (325, 1000.0, 1800.0, 130.0, 0.0),
    (326, 2200.0, 900.0, 90.0, 0.0),
    (327, 1000.0, 1800.0, 150.0, 0.0),
)
"""Rigs past the tested range: 0.6 and 2.2 m, f 900 and 2600 px, 50, 130 and 150 degrees
apart, and the smallest scale (2.2 m with f 900)."""


def rig_options(seed: int, distance: float, focal: float, angle: float, offset: float,
                **more):
    """The simulation options of one rig: scene `seed`'s other draws, no labels."""
    from analysis.simulate.scenes import scene_options

    return scene_options(seed, camera_distance_mm=distance, focal_px=focal,
                         camera_angle_deg=angle, camera_offset_deg=offset, labels=False,
                         **more)


def perturb_detections(eps: float, seed: int, shuffle: bool) -> None:
    """Make identification's dot detection (``analysis.capture.detect.detect_dots``, which
    ``identify`` looks up at each call) move every dot by up to `eps` px, uniformly in a
    disc, and with `shuffle` shuffle their order; seeded by `seed`, the image and the
    settings, so the same detection moves alike each time."""
    import hashlib
    import zlib
    from dataclasses import replace

    import numpy as np

    import analysis.capture.detect as detect

    original = detect.detect_dots

    def moved(gray, settings=None, **kw):
        out = original(gray, settings, **kw)
        if len(out) == 0:
            return out
        key = hashlib.md5(np.ascontiguousarray(gray).tobytes()).hexdigest() + repr(settings)
        rng = np.random.default_rng([seed, zlib.crc32((key + repr(kw)).encode())])
        if shuffle:
            out = out.subset(rng.permutation(len(out)))
        angle = rng.uniform(0, 2 * np.pi, len(out))
        r = eps * np.sqrt(rng.uniform(0, 1, len(out)))
        return replace(out, centroids=out.centroids + np.c_[r * np.cos(angle),
                                                           r * np.sin(angle)])

    detect.detect_dots = moved


def identified_names(folder: Path, *, twice: bool = False) -> str:
    """Identification alone against truth: per view the frame, the markers named, and those
    more than 1 px from their true dot (or the message a person would read); with `twice`,
    whether a second run with the settings the first proposed gives the same."""
    import numpy as np

    from analysis.capture.identify import identify_session_settings
    from analysis.errors import WorkbenchError
    from analysis.session.manifest import load_session
    from analysis.simulate import read_truth

    session, truth = load_session(folder), read_truth(folder)
    try:
        found = identify_session_settings(session)
    except WorkbenchError as exc:
        return f"FAILED: {exc}"
    out = []
    for view, points in found.labels.points.items():
        frame = found.labels.frame[view]
        wrong = [n for n, p in points.items()
                 if not np.linalg.norm(np.array(p) - truth.image[view][frame, truth.index(n)]) < 1]
        face = [n for n in points if n.startswith("P")]
        out.append(f"{view} frame {frame}: {len(points) - len(face)} helmet points, "
                   f"{'/'.join(face)}, wrong: {', '.join(wrong) or 'none'}")
    if twice:
        again = identify_session_settings(session, settings=found.settings)
        same = (again.labels.points == found.labels.points
                and again.labels.frame == found.labels.frame)
        out.append("again with its settings: " + ("the same" if same else "DIFFERENT"))
    return "; ".join(out)


def main() -> None:
    from eval_tracking import score_scene, _summary

    from analysis.simulate import simulate_session

    ap = argparse.ArgumentParser()
    ap.add_argument("--words", default="pipa,papa,tata")
    ap.add_argument("--rigs", default=None, help="seeds of RIGS to run (default: all)")
    ap.add_argument("--keep", default=None, metavar="DIR")
    ap.add_argument("--no-stereo", action="store_true")
    ap.add_argument("--identify-only", action="store_true",
                    help="identification alone, names against truth (and run twice)")
    ap.add_argument("--edge", action="store_true",
                    help="the rigs past the tested range (EDGE_RIGS), identification only")
    ap.add_argument("--perturb", type=float, default=0.0, metavar="EPS",
                    help="move every dot identification detects by up to EPS px")
    ap.add_argument("--shuffle", action="store_true",
                    help="shuffle the order of the dots identification detects")
    ap.add_argument("--seed", type=int, default=0, help="of --perturb and --shuffle")
    args = ap.parse_args()
    if args.perturb or args.shuffle:
        perturb_detections(args.perturb, args.seed, args.shuffle)
    chosen = {int(s) for s in args.rigs.split(",")} if args.rigs else None
    only = args.identify_only or args.edge
    with tempfile.TemporaryDirectory() as tmp:
        for seed, dist, f, angle, offset in (EDGE_RIGS if args.edge else RIGS):
            if chosen is not None and seed not in chosen:
                continue
            name = (f"rig {seed}: {dist / 1000:.1f} m, f {f:.0f}, {angle:.0f} deg apart "
                    f"({angle / 2 + offset:.0f}/{angle / 2 - offset:.0f})")
            folder = Path(tmp) / f"rig{seed}"
            kept = Path(args.keep) / f"rig{seed}" if args.keep else None
            t0 = time.perf_counter()
            cpu0 = time.process_time()
            if kept is None or not (kept / "truth.json").exists():
                simulate_session(kept or folder, corpus=args.words, seed=seed,
                                 options=rig_options(seed, dist, f, angle, offset))
            if kept is not None:
                shutil.copytree(kept, folder, ignore=shutil.ignore_patterns("project.sqlite*"))
            if only:
                print(f"{name}: {identified_names(folder, twice=True)}  "
                      f"({time.perf_counter() - t0:.0f} s, {time.process_time() - cpu0:.0f} "
                      f"CPU-s)", flush=True)
                continue
            try:
                r = score_scene(folder, stereo=not args.no_stereo)
            except Exception as exc:            # the message a person would read
                print(f"{name}: FAILED: {type(exc).__name__}: {exc}", flush=True)
                continue
            none = "  NO P1..P4 POSITION (the face's dots not found)" if not r["head_n"] else ""
            print(_summary(name, r) + none + f"  ({time.perf_counter() - t0:.0f} s, "
                  f"{time.process_time() - cpu0:.0f} CPU-s)", flush=True)


if __name__ == "__main__":
    main()
