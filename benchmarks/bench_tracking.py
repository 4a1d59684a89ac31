"""Speed of tracking both views against merely decoding them, in one run.

    .venv/bin/python benchmarks/bench_tracking.py [SESSION] [--corpus WORDS] [--synthetic]

Without SESSION a simulated session (``analysis.simulate``, 720x576 H.264, both
cameras) is written to a temporary folder; ``--synthetic`` writes plain moving
dots instead. Decoding both views and tracking both views (decode, detect,
link, fill, store) are timed in interleaved runs; prints wall and CPU time per
frame and the ratio tracking / decoding (target <= 1.5: decoding is the floor).

    .venv/bin/python benchmarks/bench_tracking.py --memory [--lengths 500,1000,2000]

tracks synthetic sessions of increasing length, each in its own process, and
prints the peak resident memory of tracking (``ru_maxrss`` less the process's
before tracking) against the length, the growth per frame (least squares) and
the estimate for a 1-hour two-camera session at 50 frames/s (target < 1 GB).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def synthetic_session(folder: Path, n_frames: int) -> Path:
    import json

    from _media_helpers import write_video

    rng = np.random.default_rng(0)
    h, w = 576, 720
    gx, gy = np.meshgrid(np.linspace(120, 600, 5), np.linspace(120, 420, 4))
    base = np.column_stack([gx.ravel(), gy.ravel()])
    t = np.arange(n_frames)[:, None, None]
    yy, xx = np.mgrid[0:h, 0:w]
    labels = {"frame": 0}
    for view in ("left", "right"):
        paths = base[None] + 8 * np.sin(2 * np.pi * t / rng.uniform(20, 40, (1, 20, 2))
                                        + rng.uniform(0, 6, (1, 20, 2)))
        skin = (90 + 40 * np.exp(-(((xx - 360) / 260.0) ** 2 + ((yy - 288) / 220.0) ** 2)))

        def frames():
            for k in range(n_frames):
                img = skin.copy()
                for u, v in paths[k]:
                    y0, x0 = int(v) - 8, int(u) - 8
                    d = np.hypot(xx[y0:y0 + 17, x0:x0 + 17] - u, yy[y0:y0 + 17, x0:x0 + 17] - v)
                    img[y0:y0 + 17, x0:x0 + 17] += 120 * np.clip(4.5 - d, 0, 1)
                img += rng.normal(0, 2, img.shape)
                yield np.clip(img, 0, 255).astype(np.uint8)

        write_video(folder / f"{view}.mp4", frames(), codec="libx264")
        labels[view] = {f"M{j}": [float(x) for x in paths[0, j]] for j in range(20)}
    (folder / "labels.json").write_text(json.dumps(labels))
    helmet = {"units": "mm", "points": {f"R{i}": [float(i), float(i % 4), float(i % 3)]
                                        for i in range(1, 16)}}
    (folder / "helmet.json").write_text(json.dumps(helmet))
    (folder / "session.json").write_text(json.dumps({
        "version": 1, "fps": 50.0, "helmet": "helmet.json",
        "markers": [f"M{j}" for j in range(20)],
        "cameras": {v: {"video": f"{v}.mp4", "start_frame": 0} for v in ("left", "right")}}))
    return folder


def main() -> None:
    from analysis.capture.session_tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    ap = argparse.ArgumentParser()
    ap.add_argument("session", nargs="?")
    ap.add_argument("--frames", type=int, default=250, help="frames of --synthetic")
    ap.add_argument("--corpus", default="papa,tite,lhalhe", help="words of the simulation")
    ap.add_argument("--synthetic", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--memory", action="store_true", help="peak memory against the length")
    ap.add_argument("--lengths", default="500,1000,2000", help="frames per view of --memory")
    ap.add_argument("--measure-one", metavar="FOLDER", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure_one:
        return measure_one(Path(args.measure_one))
    if args.memory:
        return memory([int(n) for n in args.lengths.split(",")])
    tmp = None
    if args.session:
        folder = Path(args.session)
    else:
        tmp = tempfile.TemporaryDirectory()
        if args.synthetic:
            folder = synthetic_session(Path(tmp.name), args.frames)
        else:
            from analysis.simulate import simulate_session
            folder = simulate_session(Path(tmp.name) / "session", corpus=args.corpus, seed=0)
    session = load_session(folder)
    with StereoMedia(session) as media:
        n = sum(media.frame_range(v)[1] - media.frame_range(v)[0] for v in media.views)

    def decode() -> None:
        with StereoMedia(session) as media:
            for view in media.views:
                for _ in media.iter_gray(view, prefetch=4):
                    pass

    def decode_parallel() -> None:
        # the tracker runs the views side by side; so can a decode-only baseline
        from concurrent.futures import ThreadPoolExecutor
        with StereoMedia(session) as media, ThreadPoolExecutor(len(media.views)) as pool:
            list(pool.map(lambda v: sum(1 for _ in media.iter_gray(v, prefetch=4)), media.views))

    def track() -> None:
        with open_store(session) as store:
            track_session(session, store, opencv_threads=1)

    best: dict[str, float] = {}
    cpu: dict[str, float] = {}
    ratios = []
    for _ in range(args.repeat):  # interleaved, so both see the same machine load
        pair = {}
        for name, fn in (("decode", decode), ("decode2", decode_parallel), ("track", track)):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            pair[name] = time.perf_counter() - t0
            cpu[name] = min(cpu.get(name, np.inf), time.process_time() - c0)
            best[name] = min(best.get(name, np.inf), pair[name])
        ratios.append(pair["track"] / pair["decode"])
    for name, sec in best.items():
        print(f"{name:7s} {sec:7.3f} s  {1000 * sec / n:6.2f} ms/frame wall, "
              f"{1000 * cpu[name] / n:6.2f} ms/frame CPU  ({n} frames, both views)")
    print(f"CPU ratio track/decode = {cpu['track'] / cpu['decode']:.2f}")
    print(f"ratio track/decode = {best['track'] / best['decode']:.2f} (best times), "
          f"{np.median(ratios):.2f} (median of {len(ratios)} interleaved pairs)  (target <= 1.5)")
    print(f"ratio track/decode2 (decode-only baseline also running the views in parallel) = "
          f"{best['track'] / best['decode2']:.2f} (best times)")
    stages(session, n)
    if tmp is not None:
        tmp.cleanup()


def measure_one(folder: Path) -> None:
    """Track `folder` in this process; print JSON: RSS before, peak RSS after (MB), seconds."""
    import json
    import resource

    from analysis.capture.session_tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    session = load_session(folder)
    with open_store(session) as store:
        before = _rss_mb()
        t0 = time.perf_counter()
        track_session(session, store, opencv_threads=1)
        sec = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"before_mb": before, "peak_mb": after, "seconds": sec}))


def _rss_mb() -> float:
    """Resident memory now (MB; Linux), else the peak so far."""
    import resource

    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory(lengths: list[int]) -> None:
    """Peak memory of tracking synthetic sessions of `lengths` frames, each in a fresh process."""
    import json
    import subprocess

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in lengths:
            folder = Path(tmp) / f"s{n}"
            folder.mkdir()
            synthetic_session(folder, n)
            out = subprocess.run([sys.executable, __file__, "--measure-one", str(folder)],
                                 capture_output=True, text=True, check=True).stdout
            got = json.loads(out.strip().splitlines()[-1])
            rows.append((n, got["before_mb"], got["peak_mb"], got["seconds"]))
            print(f"{n:7d} frames/view: peak RSS {got['peak_mb']:7.1f} MB (before tracking "
                  f"{got['before_mb']:6.1f} MB; tracking {got['peak_mb'] - got['before_mb']:6.1f} MB)"
                  f"  {got['seconds']:6.1f} s")
    n = np.array([r[0] for r in rows], float)
    peak = np.array([r[2] for r in rows], float)
    slope, icept = np.polyfit(n, peak, 1) if n.size > 1 else (0.0, peak[0])
    hour = 3600 * 50
    print(f"growth {1024 * slope:.2f} KB per frame (both views); 1 hour at 50 frames/s "
          f"({hour} frames/view): about {icept + slope * hour:.0f} MB (target < 1024 MB)")


def stages(session, n: int) -> None:
    """CPU per frame of each step of the tracking of both views, against decoding."""
    from analysis.capture import detect as D
    from analysis.capture.session_tracking import load_tracking_settings
    from analysis.capture.tracking import detection_region, link_and_fill
    from analysis.session.labels import load_labels
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    with open_store(session) as store:
        s = load_tracking_settings(store)
        labels = load_labels(session, store)
    markers = tuple(session.markers)
    ref3d = np.array([session.helmet.get(m, (np.nan,) * 3) for m in markers], dtype=float)
    cpu: dict[str, float] = {}

    def timed(name, fn):
        c0 = time.process_time()
        out = fn()
        cpu[name] = cpu.get(name, 0.0) + time.process_time() - c0
        return out

    with StereoMedia(session) as media:
        for view in media.views:
            frames = timed("decode", lambda: [g for _, g in media.iter_gray(view)])
            first = labels.array(view, markers)
            det, key = detection_region(s, first, {}, view)
            shape = D._crop(frames[0], det, key)[0].shape
            t1, t2, masks = D._buffers(shape, 16)
            for i in range(0, len(frames), 16):   # as detect_batch: 16 frames' masks at a time
                steps = timed("image steps", lambda: [
                    D._steps(f, det, key, (masks[k], t1, t2))
                    for k, f in enumerate(frames[i:i + 16])])
                timed("blobs (label, measure, centroids)", lambda: D._measure(steps, det))
            dets = [d.centroids for i in range(0, len(frames), 16)
                    for d in D.detect_batch(frames[i:i + 16], det, view=key)]
            start = labels.frame[view] - media.frame_range(view)[0]
            timed("link, recover, fill", lambda: link_and_fill(dets, first, s, start=start,
                                                                 reference3d=ref3d))
    base = cpu["decode"]
    print("stages (CPU per frame, both views; share of decoding):")
    for name, sec in cpu.items():
        print(f"  {name:34s} {1000 * sec / n:6.3f} ms  {sec / base:5.2f}")


if __name__ == "__main__":
    main()
