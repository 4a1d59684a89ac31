"""Accuracy of detection and tracking on simulated sessions, against truth.json.

    .venv/bin/python benchmarks/eval_tracking.py [--frames-corpus WORDS] [--seed N]

Simulates sessions (clean; noisy, blurred and compressed), tracks them and
prints, per condition and view: centroid RMS error, identity swaps, share of
visible marker-frames tracked, and positions accepted where no marker is.
"""

from __future__ import annotations

import argparse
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
    args = ap.parse_args()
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
