"""Simulation speed: frames per second of `simulate_session`, against merely encoding
the same number of frames with the same encoder, measured in the same run.

    .venv/bin/python benchmarks/bench_simulate.py            # the demo corpus (12 words)
    .venv/bin/python benchmarks/bench_simulate.py --quick    # two words
    .venv/bin/python benchmarks/bench_simulate.py --full     # also the 102-word corpus
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import av
import numpy as np
from scipy import ndimage

from analysis.simulate import SimulationOptions, plan_session, read_truth, simulate_session
from analysis.simulate.video import VideoEncoder


def encode_only(folder: Path, n_frames: int, opts: SimulationOptions) -> float:
    """Seconds to encode `n_frames` noisy frames like the simulator's, nothing else rendered."""
    w, h = opts.image_size
    rng = np.random.default_rng(0)
    base = np.clip(60 + 80 * np.hanning(w)[None, :] * np.hanning(h)[:, None], 0, 255)
    frames = [np.concatenate([np.clip(base + rng.normal(0, opts.noise_sigma, (h, w)), 0, 255),
                              np.full((h // 2, w), 128.0)]).astype(np.uint8) for _ in range(6)]
    t0 = time.perf_counter()
    with VideoEncoder(folder / "encode_only.mp4", fps=opts.fps, size=(w, h), crf=opts.crf) as enc:
        for i in range(n_frames):
            enc.write(frames[i % len(frames)])
    return time.perf_counter() - t0


def centroid_errors(folder: Path, step: int = 5) -> dict[str, np.ndarray]:
    """Distance (px) between each visible marker's truth image position and the
    intensity-weighted centroid of the bright blob there in the decoded video,
    every `step`-th frame, for face dots ("P") and helmet points ("R")."""
    truth = read_truth(folder)
    out: dict[str, list] = {"P": [], "R": []}
    half = 9
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1]
    for view, s0 in truth.start_frame.items():
        with av.open(str(folder / f"{view}.mp4")) as c:
            for i, f in enumerate(c.decode(video=0)):
                if i % step:
                    continue
                g = f.to_ndarray(format="gray").astype(float)
                for j, uv in enumerate(truth.image[view][i + s0]):
                    if not np.isfinite(uv[0]):
                        continue
                    x0, y0 = int(round(uv[0])), int(round(uv[1]))
                    p = g[y0 - half:y0 + half + 1, x0 - half:x0 + half + 1]
                    thr = 0.5 * (np.median(p) + p.max())
                    lab, _ = ndimage.label(p > thr)
                    ids = lab[half - 2:half + 3, half - 2:half + 3]
                    ids = ids[ids > 0]
                    if not len(ids):
                        continue
                    w = np.where(lab == np.bincount(ids).argmax(), p - thr, 0.0)
                    c_uv = np.array([(w * xx).sum(), (w * yy).sum()]) / w.sum() + (x0, y0)
                    out[truth.markers[j][0]].append(np.linalg.norm(c_uv - uv))
    return {k: np.array(v) for k, v in out.items()}


def bench(corpus: str, label: str, opts: SimulationOptions, *, accuracy: bool = False) -> None:
    root = Path(tempfile.mkdtemp(prefix="bench_simulate_"))
    try:
        t0 = time.perf_counter()
        out = simulate_session(root / "s", corpus=corpus, seed=1, options=opts)
        total = time.perf_counter() - t0
        truth = read_truth(out)
        frames = sum(truth.n_frames - s for s in truth.start_frame.values())
        enc = encode_only(root, frames, opts)
        print(f"{label:<24} {truth.n_frames / opts.fps:6.1f} s of session, {frames} video frames: "
              f"simulate {total:6.1f} s = {frames / total:6.1f} frames/s; "
              f"encoding alone {frames / enc:6.1f} frames/s; "
              f"simulate / encode-only time ratio {total / enc:4.2f}")
        if accuracy:
            for kind, e in centroid_errors(out).items():
                print(f"{'':<24} {kind} dots in decoded frames vs truth: n={len(e)}, median "
                      f"{np.median(e):.3f} px, 95th percentile {np.percentile(e, 95):.3f} px, "
                      f"max {e.max():.3f} px")
    finally:
        shutil.rmtree(root, ignore_errors=True)


def bench_plan(corpus: str, label: str) -> None:
    """Ground truth alone (speech, articulation, cameras, visibility), no video."""
    t0 = time.perf_counter()
    plan = plan_session(corpus=corpus, seed=1)
    truth = plan.truth()
    dt = time.perf_counter() - t0
    print(f"{label:<24} ground truth only (plan_session): {plan.n_frames} frames, "
          f"{len(truth['realisations'])} realisations in {dt:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two words only")
    ap.add_argument("--full", action="store_true", help="also the full 102-word corpus")
    args = ap.parse_args()
    opts = SimulationOptions()
    if args.quick:
        bench("papa,tite", "two words", opts, accuracy=True)
        return
    bench("demo", "demo (12 words)", opts, accuracy=True)
    bench("demo", "demo, no head motion", SimulationOptions(head_motion=False))
    bench_plan("full", "full (102 words)")
    if args.full:
        bench("full", "full (102 words)", opts)


if __name__ == "__main__":
    main()
