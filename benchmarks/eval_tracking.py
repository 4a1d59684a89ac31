"""Accuracy of detection and tracking on simulated sessions, against truth.json.

    .venv/bin/python benchmarks/eval_tracking.py [--corpus WORDS] [--seed N]
    .venv/bin/python benchmarks/eval_tracking.py --scenes tuning|held-back|issue|issue:N,M|N,M
        [--corpus WORDS] [--keep DIR] [--cache DIR]

Conditions (default): simulates the nominal scene (clean; noisy, blurred and
compressed), tracks it and prints, per condition and view: centroid RMS error,
identity swaps, share of visible marker-frames tracked, and positions accepted
where no marker is.

Scenes (``--scenes``): simulates each scene of the set
(:mod:`analysis.simulate.scenes`; ``held-back`` is the set no test or tuning uses;
``issue`` is issue 14's rig, scene 0 with :data:`~analysis.simulate.scenes.ISSUE_LIKE`;
``issue:N,M`` that rig over seeds N, M, ...: ``scene_options(N, **ISSUE_LIKE)``; seeds may
be ranges ``A-B``), then tracks, calibrates, reconstructs, re-tracks with the stereo check,
reconstructs again, and prints per scene and for the set, against truth: identity swaps (target 0),
visible marker-frames tracked (>= 99.5 %), centroid RMS (<= 0.1 px), P1..P4 head-frame
RMS (<= 0.25 mm) over the positions the trajectories do not flag doubtful (what
``trajectories.csv`` gives as measured or filled, and what targets and visemes are built
on: see :func:`score_stored`) with the share of positions that keeps, and over all of
them, doubtful ones included, and the frames it covers, the share of wrong positions (more than
3 px from the truth, or observed where the marker is not visible; a position filled over
an occlusion is not counted) flagged doubtful (100 %), with the unflagged ones counted as
filled, measured in one view only, or in both; and the share of the other (correct)
positions flagged doubtful (the false alarms: small).

With ``--keep DIR`` each scene is simulated into ``DIR/scene<N>`` once and reused by later
runs (the simulation is most of a scene's time); each run tracks a fresh copy of its media,
so nothing of an earlier run's project is reused. Delete the folder after changing the
simulator.

With ``--cache DIR`` each view's detections are kept in DIR and read back by later runs
of the same media, detection settings and detector source
(:mod:`detection_cache`): a change to what comes after detection (linking, the stereo
check, reconstruction) is then measured at 1-3 s a scene instead of 10-30.
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import tempfile
import time
from pathlib import Path

CONDITIONS = {
    "clean": dict(noise_sigma=0.0, blur_px=0.0, crf=0),
    "default": dict(),                                   # noise 2, blur 0.7 px, crf 18
    "noise5+blur1.2": dict(noise_sigma=5.0, blur_px=1.2),
    "crf28": dict(crf=28),
    "noise5+blur1.2+crf28": dict(noise_sigma=5.0, blur_px=1.2, crf=28),
    "no-labels": dict(labels=False),
}


def score_scene(folder: Path, *, stereo: bool = True) -> dict:
    """Track, calibrate, reconstruct (and re-track with the stereo check) one simulated
    session; its figures against truth (:func:`score_stored`)."""
    from analysis.capture.reconstruct import reconstruct_session
    from analysis.capture.session_calibration import calibrate_session
    from analysis.capture.session_tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import read_truth

    session = load_session(folder)
    truth = read_truth(folder)
    with open_store(session) as store:
        track_session(session, store, opencv_threads=1)
        calibrate_session(session, store)
        if stereo:
            track_session(session, store, opencv_threads=1)
        reconstruct_session(session, store)
        return score_stored(session, store, truth)


def score_stored(session, store, truth) -> dict:
    """The figures of a session's stored tracks and trajectories against `truth`.

    Head-frame RMS of P1..P4 is given twice: over every position the trajectories hold
    (``head_sq``/``head_n``, doubtful ones included) and over the positions they do not
    flag doubtful (``head_sq_kept``/``head_n_kept``): what ``trajectories.csv`` gives as
    ``measured`` or ``filled`` and what the targets and visemes are built on (a target
    near a doubtful position is held out of the clustering), with the share of P1..P4's
    positions that this keeps (``head_kept_share``).
    """
    import numpy as np

    from analysis.capture.evaluation import score_tracks
    from analysis.markers import DOUBTFUL, FIDUCIALS, FILLED, MISSING

    out = {"visible": 0, "right": 0, "swaps": 0, "sq": 0.0, "n_right": 0,
           "wrong": 0, "wrong_doubtful": 0, "doubtful": 0, "have": 0,
           "correct": 0, "correct_doubtful": 0, "missed_filled": 0, "missed_one_view": 0,
           "missed_two_views": 0}
    measured = {}
    for view in session.views:
        _, fl, _ = store.get_tracks(view)
        measured[view] = (fl & (MISSING | FILLED)) == 0
    for view in session.views:
        uv, flags, meta = store.get_tracks(view)
        sc = score_tracks(uv, flags, truth.image[view], truth.markers, meta["markers"],
                          match_px=3.0)
        order = [truth.markers.index(m) for m in meta["markers"]]
        t = truth.image[view][:len(uv), order]
        uv = uv[:len(t)]
        flags = flags[:len(t)]
        vis = np.isfinite(t[..., 0])
        have = np.isfinite(uv[..., 0])
        err = np.linalg.norm(uv - t, axis=-1)
        filled = (flags & FILLED) != 0
        # a filled position over an occlusion cannot be checked: not counted
        wrong = have & np.where(filled, vis & (err > 3.0), ~vis | (err > 3.0))
        doubt = (flags & DOUBTFUL) != 0
        out["visible"] += sc["visible"]
        out["right"] += sc["tracked_share"] * sc["visible"]
        out["swaps"] += sc["swaps"]
        n_right = sc["observed_share"] * sc["visible"]
        out["sq"] += (sc["rms_px"] ** 2) * n_right if n_right else 0.0
        out["n_right"] += n_right
        out["wrong"] += int(wrong.sum())
        out["wrong_doubtful"] += int((wrong & doubt).sum())
        out["doubtful"] += int(doubt.sum())
        out["have"] += int(have.sum())
        correct = have & ~wrong
        out["correct"] += int(correct.sum())
        out["correct_doubtful"] += int((correct & doubt).sum())
        # the wrong positions left unflagged: filled, measured in this view alone, in both
        missed = wrong & ~doubt
        other = [v for v in session.views if v != view]
        seen_other = (measured[other[0]][:len(t)] if other
                      else np.zeros_like(missed))
        out["missed_filled"] += int((missed & filled).sum())
        out["missed_one_view"] += int((missed & ~filled & ~seen_other).sum())
        out["missed_two_views"] += int((missed & ~filled & seen_other).sum())
    arrays, meta = store.get_arrays("trajectories")
    names = list(meta["markers"])
    cols = [names.index(m) for m in FIDUCIALS]
    th = truth.head[:, [truth.markers.index(m) for m in FIDUCIALS]]
    h = arrays["head"][:len(th), cols]
    e = np.linalg.norm(h - th[:len(h)], axis=-1)
    seen = np.isfinite(e)
    out["head_sq"] = float(np.sum(e[seen] ** 2))
    out["head_n"] = int(seen.sum())
    kept = seen & ((arrays["flags"][:len(e), cols] & DOUBTFUL) == 0)
    out["head_sq_kept"] = float(np.sum(e[kept] ** 2))
    out["head_n_kept"] = int(kept.sum())
    out["head_frames"] = float(seen.all(axis=1).mean())
    out["head_max"] = float(e[seen].max()) if seen.any() else float("nan")
    out["head_max_kept"] = float(e[kept].max()) if kept.any() else float("nan")
    return out


def _summary(name: str, r: dict) -> str:
    import numpy as np
    tracked = r["right"] / max(r["visible"], 1)
    rms = np.sqrt(r["sq"] / max(r["n_right"], 1))
    head = np.sqrt(r["head_sq"] / max(r["head_n"], 1))
    flagged = r["wrong_doubtful"] / r["wrong"] if r["wrong"] else float("nan")
    false = r["correct_doubtful"] / r["correct"] if r["correct"] else float("nan")
    kept = np.sqrt(r["head_sq_kept"] / max(r["head_n_kept"], 1))
    share = r["head_n_kept"] / max(r["head_n"], 1)
    return (f"{name:14s} swaps {r['swaps']:3d}  tracked {100 * tracked:6.2f} %  "
            f"rms {rms:.3f} px  P1..P4 head {kept:.3f} mm over the {100 * share:.2f} % not "
            f"doubtful (max {r['head_max_kept']:.2f}; {head:.3f} mm with the doubtful, max "
            f"{r['head_max']:.2f}; all four in {100 * r['head_frames']:.0f} % of frames)  "
            f"wrong {r['wrong']} "
            f"of which doubtful {100 * flagged:.1f} % (unflagged: {r['missed_filled']} filled, "
            f"{r['missed_one_view']} seen by one view, {r['missed_two_views']} by both)  "
            f"correct flagged doubtful {100 * false:.2f} % ({r['correct_doubtful']} of "
            f"{r['correct']})")


def _seeds(text: str) -> list[int]:
    """The seeds of ``"N,M,A-B"``: N, M and A to B inclusive."""
    seeds: list[int] = []
    for part in text.split(","):
        first, _, last = part.partition("-")
        seeds.extend(range(int(first), int(last or first) + 1))
    return seeds


def scenes_main(args) -> None:
    import numpy as np

    from analysis.simulate import simulate_session
    from analysis.simulate.scenes import (HELD_BACK_SCENES, ISSUE_LIKE, TUNING_SCENES,
                                          scene_options)

    from detection_cache import caching_detections

    sets = {"tuning": TUNING_SCENES, "held-back": HELD_BACK_SCENES, "issue": ("issue",)}
    issue_like = args.scenes.startswith("issue:")
    scenes = (sets.get(args.scenes)
              or tuple(f"issue{n}" if issue_like else n
                       for n in _seeds(args.scenes.removeprefix("issue:"))))
    total: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for scene in scenes:
            folder = Path(tmp) / f"scene{scene}"
            t0 = time.perf_counter()
            seed = 0 if scene == "issue" else int(str(scene).removeprefix("issue"))
            options = (scene_options(seed, **ISSUE_LIKE) if isinstance(scene, str)
                       else scene_options(scene))
            kept = (Path(args.keep) / (f"scene{scene}" if args.corpus == "demo"
                                       else f"scene{scene}-{args.corpus}")
                    if args.keep else None)
            if kept is None or not (kept / "truth.json").exists():
                simulate_session(kept or folder, corpus=args.corpus, seed=seed,
                                 options=options)
            if kept is not None:
                # the media only: a fresh project for every run
                shutil.copytree(kept, folder, ignore=shutil.ignore_patterns("project.sqlite*"))
            try:
                with (caching_detections(args.cache, folder) if args.cache
                      else contextlib.nullcontext()):
                    r = score_scene(folder, stereo=not args.no_stereo)
            except Exception as exc:            # a scene that fails is a figure too
                print(f"scene {scene!s:<8s} FAILED: {type(exc).__name__}: {exc}", flush=True)
                total["failed"] = total.get("failed", 0) + 1
                continue
            print(_summary(f"scene {scene}", r) + f"  ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
            for k, v in r.items():
                if k in ("head_frames",):
                    total.setdefault("frames_list", []).append(v)
                elif k in ("head_max", "head_max_kept"):
                    total[k] = np.fmax(total.get(k, np.nan), v)
                else:
                    total[k] = total.get(k, 0) + v
    if "visible" in total:
        total["head_frames"] = sum(total["frames_list"]) / len(total["frames_list"])
        print(_summary(f"{args.scenes} all", total)
              + (f"; {total['failed']} scenes failed" if total.get("failed") else ""))


def main() -> None:
    from analysis.capture.evaluation import score_tracks
    from analysis.capture.session_tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import SimulationOptions, read_truth, simulate_session

    ap = argparse.ArgumentParser()
    ap.add_argument("--corpus", default="demo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conditions", default=",".join(CONDITIONS))
    ap.add_argument("--scenes", default=None,
                    help="'tuning', 'held-back', 'issue' (issue 14's rig), 'issue:N,M' (that rig "
                         "over seeds N, M) or scene seeds N,M (A-B a range): scenes instead of "
                         "conditions")
    ap.add_argument("--no-stereo", action="store_true",
                    help="with --scenes: skip the re-track with the stereo check")
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="with --scenes: simulate each scene into DIR once and reuse it")
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="with --scenes: keep each view's detections in DIR and read them back "
                         "when media, detection settings and detector source are unchanged")
    args = ap.parse_args()
    if args.scenes:
        return scenes_main(args)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.conditions.split(","):
            folder = Path(tmp) / name
            simulate_session(folder, corpus=args.corpus, seed=args.seed,
                             options=SimulationOptions(**CONDITIONS[name]))
            session = load_session(folder)
            truth = read_truth(folder)
            t0 = time.perf_counter()
            with open_store(session) as store:
                track_session(session, store, opencv_threads=1)
                dt = time.perf_counter() - t0
                for view in session.views:
                    uv, flags, meta = store.get_tracks(view)
                    s = score_tracks(uv, flags, truth.image[view], truth.markers, meta["markers"])
                    print(f"{name:18s} {view:5s} rms {s['rms_px']:.4f} px (max {s['max_px']:.3f}, "
                          f"P {s['rms_fiducials_px']:.4f}, R {s['rms_helmet_px']:.4f}), "
                          f"tracked {100 * s['tracked_share']:.2f} % "
                          f"(observed {100 * s['observed_share']:.2f} %), "
                          f"swaps {s['swaps']}, wrong {s['wrong']}, "
                          f"false {s['false_positions']}, filled err {s['filled_rms_px']:.3f}, "
                          f"{s['visible']} visible marker-frames")
            print(f"{name:18s} tracking took {dt:.1f} s")


if __name__ == "__main__":
    main()
