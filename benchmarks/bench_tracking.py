"""Speed of tracking both views against merely decoding them, in one run; its peak memory.

    .venv/bin/python benchmarks/bench_tracking.py [SESSION] [--corpus WORDS] [--synthetic]
                                                 [--repeat N] [--harmonics K]

Without SESSION a simulated session (``analysis.simulate``, 720x576 H.264, both
cameras) is written to a temporary folder; ``--synthetic`` writes plain moving
dots instead. Decoding both views and tracking both views (decode, detect,
link, fill, check, store) are timed in interleaved runs; prints wall and CPU time
per frame (CPU: ``time.process_time``, every thread of the process), the load
average, and the ratio tracking / decoding by wall time (best and median of the
pairs) and by CPU time (target <= 1.5: decoding is the floor). ``--harmonics K``
tracks with ``centroid_harmonics=K`` (the decoding baseline is the same). Then the CPU of
each step against decoding: the image steps, the blobs (labelling, measures, centroids),
the detections' spool into the project and back, linking with recovery and fills (of
which the gap closing), and the one-view checks (what a view's tracks show alone, before
calibration).

    .venv/bin/python benchmarks/bench_tracking.py --memory [--calibrated] [--minutes 5,15,30]
                                                 [--tiled [--trace]] [--size 160x128]
                                                 [--keep DIR [--write-only]]

runs ``visemes track`` on synthetic two-camera sessions of increasing length (50
frames/s, 20 dots per view), each in its own process, and prints the command's peak
resident memory (``ru_maxrss`` of the child) and CPU time against the length, the
growth per frame (least squares) and the estimate for a 1-hour session (180,000
frames per view; target < 1 GB). Before and after each length's track, in the same run, the
same session is decoded alone (:func:`decode_only`: the same decoder and modules, no
tracking; with ``--tiled`` each view's first 250 frames, as the tiled track reads them):
its peak (the lower of the two runs), what it holds once its decoders are closed, and the
growth of tracking minus decoding, tracking's own, are printed beside the totals. The first
length is preceded by a warm-up (:func:`warm_up`) that fills numba's cache, whose compiler
would otherwise add about 110 MB to that length's run. Long recordings are written at a
small frame size (``--size``; what the frame size changes is the decoder's and detector's buffers,
the same for every length: ``--size 720x576`` on a short length shows it) and with
motion that repeats every 250 frames, so that an hour is written in minutes. With
``--keep DIR`` each session is written into ``DIR`` once and reused by later runs
(``--write-only``: write them and stop). ``--calibrated`` measures the path of a re-track
after calibration: sessions whose 20 dots are R1..R15 on a rigid helmet and P1..P4, P2b on
it, seen by two cameras (``stereo_session``; with ``--keep`` the shorter ones are cut
from the longest), calibrated from their labels (``visemes calibrate``) before the
measured ``visemes track``, which then runs the stereo check. ``--tiled`` detects only
the first 250 frames of each view and repeats their detections (the motion repeats), so
that what grows with the length (linking, the checks, storing, the summary) is measured
at an hour in minutes; the detection's own memory does not grow (it is spooled).
``--trace`` (with ``--tiled``) also prints, under each length, the traced memory
(tracemalloc) before, after and at the peak of each stage of that run: a stage whose
figures grow with the length holds something for the whole recording.

    .venv/bin/python benchmarks/bench_tracking.py --stage-cpu FOLDER

runs that tiled track (``--tiled``) of session FOLDER (one of ``--keep``'s; calibrated
first, ``visemes calibrate FOLDER``, for the stereo check) in this process and prints the
CPU of each stage (:data:`CPU_STAGES`: ``time.thread_time`` of the thread that runs it,
so the two views' linking, in their own threads, are counted apart), the stereo check's by
pass, and the process's CPU and wall time. Nested stages are in their callers' figures too.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

PERIOD = 250
"""Frames after which the motion of a synthetic session repeats (divisible by every period)."""


def synthetic_session(folder: Path, n_frames: int, *, size: tuple[int, int] = (720, 576),
                      fast: bool = False) -> Path:
    """A two-camera session of 20 plain dots on a shaded background, moving on sines.

    Parameters
    ----------
    folder : Path
    n_frames : int
        Frames per view (50 frames/s).
    size : (width, height)
        Of the frames; the dot grid and the motion scale with the width.
    fast : bool
        Render one period (:data:`PERIOD` frames) and repeat it, encoded with x264's
        ultrafast preset (for long sessions); else every frame afresh.
    """
    import json

    import av

    rng = np.random.default_rng(0)
    w, h = size
    gx, gy = np.meshgrid(np.linspace(w / 6, 5 * w / 6, 5), np.linspace(0.21 * h, 0.73 * h, 4))
    base = np.column_stack([gx.ravel(), gy.ravel()])
    amplitude = max(2.0, 8.0 * w / 720)
    yy, xx = np.mgrid[0:h, 0:w]
    skin = 90 + 40 * np.exp(-(((xx - w / 2) / (0.36 * w)) ** 2 + ((yy - h / 2) / (0.38 * h)) ** 2))
    labels = {"frame": 0}
    for view in ("left", "right"):
        period = rng.choice([25, 50, 125, 250], (1, 20, 2)) if fast else \
            rng.uniform(20, 40, (1, 20, 2))
        phase = rng.uniform(0, 6, (1, 20, 2))

        def paths(t):
            return base[None] + amplitude * np.sin(2 * np.pi * t[:, None, None] / period + phase)

        def render(k):
            img = skin.copy()
            for u, v in paths(np.array([k]))[0]:
                y0, x0 = int(v) - 8, int(u) - 8
                d = np.hypot(xx[y0:y0 + 17, x0:x0 + 17] - u, yy[y0:y0 + 17, x0:x0 + 17] - v)
                img[y0:y0 + 17, x0:x0 + 17] += 120 * np.clip(4.5 - d, 0, 1)
            img += rng.normal(0, 2, img.shape)
            return np.clip(img, 0, 255).astype(np.uint8)

        cycle = [render(k) for k in range(min(PERIOD, n_frames))] if fast else None
        with av.open(str(folder / f"{view}.mp4"), "w") as out:
            vs = out.add_stream("libx264", rate=50,
                                options={"preset": "ultrafast"} if fast else {})
            vs.width, vs.height, vs.pix_fmt = w, h, "yuv420p"
            vs.codec_context.gop_size = 12
            vs.codec_context.max_b_frames = 0 if fast else 2
            for k in range(n_frames):
                img = cycle[k % PERIOD] if fast else render(k)
                frame = av.VideoFrame.from_ndarray(np.repeat(img[:, :, None], 3, axis=2),
                                                   format="rgb24")
                for packet in vs.encode(frame):
                    out.mux(packet)
            for packet in vs.encode():
                out.mux(packet)
        labels[view] = {f"M{j}": [float(x) for x in paths(np.zeros(1))[0, j]]
                        for j in range(20)}
    (folder / "labels.json").write_text(json.dumps(labels))
    helmet = {"units": "mm", "points": {f"R{i}": [float(i), float(i % 4), float(i % 3)]
                                        for i in range(1, 16)}}
    (folder / "helmet.json").write_text(json.dumps(helmet))
    (folder / "session.json").write_text(json.dumps({
        "version": 1, "fps": 50.0, "helmet": "helmet.json",
        "markers": [f"M{j}" for j in range(20)],
        "cameras": {v: {"video": f"{v}.mp4", "start_frame": 0} for v in ("left", "right")}}))
    return folder


STEREO_LAYOUT = (
    ("R1", -60, 45), ("R2", -30, 45), ("R3", 0, 45), ("R4", 30, 45), ("R5", 60, 45),
    ("R6", -60, 15), ("R7", -30, 15), ("R8", 0, 15), ("R9", 30, 15), ("R10", 60, 15),
    ("R11", -60, -15), ("P2", -30, -15), ("P1", 0, -15), ("P2b", 30, -15), ("R12", 60, -15),
    ("R13", -60, -45), ("R14", -30, -45), ("P3", 0, -45), ("P4", 30, -45), ("R15", 60, -45))
"""The markers of :func:`stereo_session`: name, head-frame x and y (mm)."""


def stereo_session(folder: Path, n_frames: int, *, size: tuple[int, int] = (160, 128)) -> Path:
    """A two-camera session that can be calibrated: R1..R15 on a rigid helmet that turns and
    shifts a little, P1..P4 and P2b moving on it, seen by two pinhole cameras 70 degrees
    apart (50 frames/s); plain dots, motion repeating every :data:`PERIOD` frames, x264's
    ultrafast preset. ``labels.json`` places all 20 markers in frame 0 and ``helmet.json``
    holds R1..R15's true positions, so ``visemes calibrate`` works from the labels;
    ``truth.json`` holds the cameras."""
    import json

    import av

    from analysis.capture.cameras import camera_to_dict
    from analysis.simulate.cameras import look_at

    rng = np.random.default_rng(1)
    w, h = size
    names = [n for n, _, _ in STEREO_LAYOUT]
    xy = np.array([(x, y) for _, x, y in STEREO_LAYOUT], float)
    model = np.c_[xy, 30.0 - 0.004 * xy[:, 0] ** 2]                 # (20, 3) head frame, mm
    face = np.array([n.startswith("P") for n in names])
    t = np.arange(PERIOD, dtype=float)[:, None]
    periods = np.array([25.0, 50.0, 125.0, 250.0])
    face_move = np.zeros((PERIOD, 20, 3))
    for c in range(3):
        per = rng.choice(periods, 20)
        face_move[:, :, c] = 2.5 * np.sin(2 * np.pi * t / per + rng.uniform(0, 6, 20))
    face_move[:, ~face] = 0.0
    yaw = np.radians(4.0) * np.sin(2 * np.pi * t[:, 0] / 250.0)
    shift = 3.0 * np.sin(2 * np.pi * t / np.array([125.0, 250.0, 50.0]) + 1.0)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((PERIOD, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1.0, -s, c
    world = np.einsum("fij,fpj->fpi", rot, model[None] + face_move) + shift[:, None]
    f = 440.0 * w / 160.0
    K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    yy, xx = np.mgrid[0:h, 0:w]
    skin = 90 + 40 * np.exp(-(((xx - w / 2) / (0.36 * w)) ** 2 + ((yy - h / 2) / (0.38 * h)) ** 2))
    labels: dict = {"frame": 0}
    truth = {"cameras": {}}
    for view, sign in (("left", 1.0), ("right", -1.0)):
        az = np.radians(35.0 * sign)
        centre = 500.0 * np.array([np.sin(az), 0.0, np.cos(az)])
        R = look_at(centre, np.zeros(3))
        tv = -R @ centre
        cam = np.einsum("ij,fpj->fpi", R, world) + tv
        uv = np.einsum("ij,fpj->fpi", K, cam)
        uv = uv[..., :2] / uv[..., 2:]                                 # (PERIOD, 20, 2)
        truth["cameras"][view] = camera_to_dict(K, np.zeros(5), R, tv, (w, h))

        def render(k):
            img = skin.copy()
            for u, v in uv[k]:
                y0, x0 = int(v) - 8, int(u) - 8
                d = np.hypot(xx[y0:y0 + 17, x0:x0 + 17] - u, yy[y0:y0 + 17, x0:x0 + 17] - v)
                img[y0:y0 + 17, x0:x0 + 17] += 120 * np.clip(4.5 - d, 0, 1)
            img += rng.normal(0, 2, img.shape)
            return np.clip(img, 0, 255).astype(np.uint8)

        cycle = [render(k) for k in range(min(PERIOD, n_frames))]
        with av.open(str(folder / f"{view}.mp4"), "w") as out:
            vs = out.add_stream("libx264", rate=50, options={"preset": "ultrafast"})
            vs.width, vs.height, vs.pix_fmt = w, h, "yuv420p"
            vs.codec_context.gop_size = 12
            vs.codec_context.max_b_frames = 0
            for k in range(n_frames):
                frame = av.VideoFrame.from_ndarray(np.repeat(cycle[k % PERIOD][:, :, None], 3,
                                                             axis=2), format="rgb24")
                for packet in vs.encode(frame):
                    out.mux(packet)
            for packet in vs.encode():
                out.mux(packet)
        labels[view] = {n: [float(a), float(b)] for n, (a, b) in zip(names, uv[0])}
    (folder / "labels.json").write_text(json.dumps(labels))
    (folder / "truth.json").write_text(json.dumps(truth))
    helmet = {"units": "mm", "points": {n: model[j].tolist() for j, n in enumerate(names)
                                        if n.startswith("R")}}
    (folder / "helmet.json").write_text(json.dumps(helmet))
    (folder / "session.json").write_text(json.dumps({
        "version": 1, "fps": 50.0, "helmet": "helmet.json", "markers": names,
        "cameras": {v: {"video": f"{v}.mp4", "start_frame": 0} for v in ("left", "right")}}))
    return folder


def cut_session(src: Path, dst: Path, n_frames: int) -> Path:
    """The first `n_frames` of session `src` as session `dst`: its videos' packets copied
    (no re-encoding; the sessions of :func:`stereo_session` have no B-frames), the other
    files as they are."""
    import shutil

    import av

    dst.mkdir(parents=True, exist_ok=True)
    for p in src.iterdir():
        if p.suffix == ".json":
            shutil.copy(p, dst / p.name)
    for view in ("left", "right"):
        with av.open(str(src / f"{view}.mp4")) as inp, \
                av.open(str(dst / f"{view}.mp4"), "w") as out:
            stream = inp.streams.video[0]
            ostream = out.add_stream_from_template(stream)
            k = 0
            for packet in inp.demux(stream):
                if packet.dts is None:
                    continue
                if k >= n_frames:
                    break
                packet.stream = ostream
                out.mux(packet)
                k += 1
    return dst


def load_average() -> str:
    """The 1-minute load average and the CPUs, as text."""
    try:
        return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    except OSError:
        return "load average unknown"


def main() -> None:
    from analysis.capture.session_tracking import load_tracking_settings, track_session
    from analysis.session.manifest import load_session
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    ap = argparse.ArgumentParser()
    ap.add_argument("session", nargs="?")
    ap.add_argument("--frames", type=int, default=250, help="frames of --synthetic")
    ap.add_argument("--corpus", default="papa,tite,lhalhe", help="words of the simulation")
    ap.add_argument("--synthetic", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--harmonics", type=int, default=None,
                    help="track with this centroid_harmonics (default: the settings')")
    ap.add_argument("--memory", action="store_true", help="peak memory against the length")
    ap.add_argument("--minutes", default="5,15,30",
                    help="lengths of --memory, minutes at 50 frames/s")
    ap.add_argument("--size", default="160x128", help="frame size of --memory, WxH")
    ap.add_argument("--keep", default=None,
                    help="with --memory: write each session into DIR once and reuse it")
    ap.add_argument("--write-only", action="store_true",
                    help="with --memory --keep: only write the sessions")
    ap.add_argument("--calibrated", action="store_true",
                    help="with --memory: sessions that calibrate (stereo_session), calibrated "
                         "from their labels before the measured track (the stereo check runs)")
    ap.add_argument("--tiled", action="store_true",
                    help="with --memory: detect only the first 250 frames of each view and "
                         "repeat their detections (the motion repeats every 250 frames): "
                         "what grows with the length (linking, checks, stereo check, "
                         "storing, summary) in minutes")
    ap.add_argument("--trace", action="store_true",
                    help="with --memory --tiled: also the traced memory (tracemalloc) before, "
                         "after and at the peak of each stage, per length (slower)")
    ap.add_argument("--rss", action="store_true",
                    help="with --memory --tiled: also each stage's peak resident memory "
                         "(the kernel's high-water mark, reset as each stage begins; Linux)")
    ap.add_argument("--tiled-child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--decode-child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--warm-child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--stage-cpu", default=None, metavar="FOLDER",
                    help="the CPU of each stage of the tiled track of session FOLDER")
    args = ap.parse_args()
    if args.warm_child:
        return warm_up(args.warm_child)
    if args.decode_child:
        return decode_only(args.decode_child, tiled=args.tiled)
    if args.tiled_child:
        return tiled_track(args.tiled_child, trace=args.trace, rss=args.rss)
    if args.stage_cpu:
        return stage_cpu(args.stage_cpu)
    if args.memory:
        w, h = (int(x) for x in args.size.lower().split("x"))
        return memory([float(m) for m in args.minutes.split(",")], (w, h), keep=args.keep,
                      write_only=args.write_only, calibrated=args.calibrated, tiled=args.tiled,
                      trace=args.trace, rss=args.rss)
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
    with open_store(session) as store:
        settings = load_tracking_settings(store)
    if args.harmonics is not None:
        from dataclasses import replace
        settings = replace(settings, detection=replace(settings.detection,
                                                       centroid_harmonics=args.harmonics))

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
            track_session(session, store, settings=settings, opencv_threads=1, resume=False)

    track()                                     # imports and caches warm, not timed
    best: dict[str, float] = {}
    cpu: dict[str, float] = {}
    ratios, cpu_ratios, loads = [], [], []
    for _ in range(args.repeat):  # interleaved, so both see the same machine load
        pair, pair_cpu = {}, {}
        for name, fn in (("decode", decode), ("decode2", decode_parallel), ("track", track)):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            pair[name] = time.perf_counter() - t0
            pair_cpu[name] = time.process_time() - c0
            cpu[name] = min(cpu.get(name, np.inf), pair_cpu[name])
            best[name] = min(best.get(name, np.inf), pair[name])
        ratios.append(pair["track"] / pair["decode"])
        cpu_ratios.append(pair_cpu["track"] / pair_cpu["decode"])
        loads.append(os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"))
    harm = settings.detection.centroid_harmonics
    print(f"{folder.name}: {n} frames (both views), centroid_harmonics={harm}, "
          f"{args.repeat} interleaved runs, load average {min(loads):.1f}-{max(loads):.1f} "
          f"on {os.cpu_count()} CPUs")
    for name, sec in best.items():
        print(f"{name:7s} {sec:7.3f} s  {1000 * sec / n:6.2f} ms/frame wall, "
              f"{1000 * cpu[name] / n:6.2f} ms/frame CPU (best)")
    print(f"RATIO track/decode, wall: {best['track'] / best['decode']:.2f} (best times), "
          f"{np.median(ratios):.2f} (median of {len(ratios)} interleaved pairs)  (target <= 1.5)")
    print(f"RATIO track/decode, CPU:  {cpu['track'] / cpu['decode']:.2f} (best times), "
          f"{np.median(cpu_ratios):.2f} (median of pairs)")
    print(f"ratio track/decode2 (decode-only baseline also running the views in parallel) = "
          f"{best['track'] / best['decode2']:.2f} (best wall times)")
    stages(session, n, settings)
    if tmp is not None:
        tmp.cleanup()


def run_measured(cmd: list[str]) -> dict:
    """Run `cmd`; its peak resident memory (MB), CPU and wall seconds, and its output."""
    import subprocess

    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        log.seek(0)
        out = log.read()
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{out}")
    scale = 1024 * 1024 if sys.platform == "darwin" else 1024
    return {"peak_mb": usage.ru_maxrss / scale, "cpu": usage.ru_utime + usage.ru_stime,
            "wall": time.perf_counter() - t0, "out": out}


def tiled_track(folder: str, trace: bool = False, rss: bool = False) -> None:
    """``visemes track FOLDER --quiet`` with each view's decoding and detection replaced by
    the detections of its first :data:`PERIOD` frames, repeated (spooled into the project
    as real ones are). With `trace`, each stage's traced memory is printed
    (:func:`trace_stages`); with `rss`, each stage's peak resident memory
    (:func:`rss_stages`)."""
    import analysis.capture.session_tracking as st
    from analysis.capture.tracking import detect_all
    from analysis.cli import main as cli

    def repeated(frames, det, *, view=None, progress=None, total=0, out=None, on_batch=None,
                 **_):
        first = detect_all((g for _, g in zip(range(PERIOD), frames)), det, view=view)
        # the decoder is done with, as a real run's is once it has read every frame: its
        # open container holds the video's index (about 47 bytes a frame) until closed
        getattr(frames, "close", lambda: None)()
        cycle = [first[k] for k in range(len(first))]
        n = total // 2                      # both views of these sessions have every frame
        for a in range(len(out), n, 16):
            out.extend(cycle[k % PERIOD] for k in range(a, min(n, a + 16)))
            on_batch(out)
            if progress is not None:
                progress(len(out), total)
        return out

    st.detect_all = repeated
    if trace:
        trace_stages()
    if rss:
        rss_stages()
    raise SystemExit(cli(["track", folder, "--quiet"]))


def warm_up(folder: str) -> None:
    """Detect the first frames of session FOLDER's first view, so that numba's cache holds
    the detection's compiled kernels before any measured run: a run that compiles them
    holds the compiler's memory too (about 110 MB more at every stage of a tiled track)."""
    from analysis.capture.session_tracking import load_tracking_settings
    from analysis.capture.tracking import detect_all
    from analysis.session.manifest import load_session
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    session = load_session(folder)
    with open_store(session) as store:
        settings = load_tracking_settings(store)
    with StereoMedia(session) as media:
        view = session.views[0]
        lo, hi = media.frame_range(view)
        frames = [g for _, (_, g) in zip(range(4), media.iter_gray(view, lo, hi))]
    detect_all(iter(frames), settings.detection, view=view)


def decode_only(folder: str, tiled: bool = True) -> None:
    """``visemes track FOLDER --quiet`` with ``track_session`` replaced by its decoding
    alone: the same session opened (:class:`~analysis.session.stereo.StereoMedia`), each
    view decoded in its own thread by the same iterator (``iter_gray``, the tracking
    settings' ``prefetch``), its first :data:`PERIOD` frames with `tiled` (as
    :func:`tiled_track` does), every frame without, then the decoder closed. Its peak
    resident memory is the baseline of a track's: what decoding alone holds (the videos'
    indexes, the decoder's buffers, the same modules loaded)."""
    import analysis.capture.session_tracking as st
    from concurrent.futures import ThreadPoolExecutor
    from analysis.allocator import limit_arenas
    from analysis.cli import main as cli
    from analysis.session.stereo import StereoMedia

    def decode(session, store, *, settings=None, progress=None, views=None, identify=True,
               opencv_threads=None, resume=True, **_):
        limit_arenas(1)
        s = settings if settings is not None else st.load_tracking_settings(store)
        views = tuple(views) if views is not None else session.views
        with StereoMedia(session) as media:
            ranges = {v: media.frame_range(v) for v in views}

            def one_view(view: str) -> int:
                lo, hi = ranges[view]
                frames = (g for _, g in media.iter_gray(view, lo, hi, prefetch=s.prefetch))
                count = sum(1 for _ in zip(range(PERIOD if tiled else hi - lo), frames))
                frames.close()
                return count

            with ThreadPoolExecutor(max_workers=max(1, len(views))) as pool:
                list(pool.map(one_view, views))
        st.release_memory()
        print(f"decode: held {_vm('VmRSS'):.1f} MB once closed", flush=True)
        return {}

    st.track_session = decode
    raise SystemExit(cli(["track", folder, "--quiet"]))


def _wrap_stages(stages: dict[str, tuple[str, ...]], wrap) -> None:
    """Replace each of `stages` (module: functions, or class.method) by ``wrap(name, fn)``."""
    import importlib

    for module, names in stages.items():
        mod = importlib.import_module(module)
        for name in names:
            owner, _, attr = name.rpartition(".")
            where = getattr(mod, owner) if owner else mod
            setattr(where, attr, wrap(name, getattr(where, attr)))


TRACED_STAGES = {
    "analysis.capture.track_passes": ("link_rows", "close_gaps_rows",
                                      "unlink_off_the_helmet_rows",
                                      "recover_reference_points_rows", "fill_gaps_rows"),
    "analysis.capture.session_tracking": ("_refuse_empty", "_one_view_checks", "_stereo_pass",
                                          "tracking_summary"),
    "analysis.capture.stereo_blocks": ("check_stereo", "_face_model"),
    "analysis.session.store": ("ProjectStore.put_track_rows",),
}
"""The stages whose traced memory ``--trace`` prints (module: functions, or class.method)."""


def trace_stages() -> None:
    """Start tracemalloc and wrap each of :data:`TRACED_STAGES` so that it prints, as it
    returns, the traced memory (MB) before and after it and its peak in between: what a
    stage holds for the whole recording shows as growth of those figures with the length."""
    import functools
    import tracemalloc

    def wrapped(name, fn):
        @functools.wraps(fn)
        def call(*a, **k):
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            try:
                return fn(*a, **k)
            finally:
                after, peak = tracemalloc.get_traced_memory()
                stop = getattr(k.get("_block"), "stop", "")
                print(f"trace: {name + (':' + str(stop) if stop else ''):34s} before "
                      f"{before / 2**20:7.1f} after {after / 2**20:7.1f} peak "
                      f"{peak / 2**20:7.1f} MB", flush=True)
        return call

    _wrap_stages(TRACED_STAGES, wrapped)
    tracemalloc.start()


def _vm(field: str) -> float:
    """``/proc/self/status``'s `field` (``VmRSS``, ``VmHWM``), MB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def rss_stages() -> None:
    """Wrap each of :data:`CPU_STAGES` (and the appearance check and the reference points'
    check) so that the peak resident memory (MB) of each stage's calls is printed at the
    end, with the resident memory when it began: the kernel's high-water mark
    (``VmHWM``) is reset as a stage begins (``/proc/self/clear_refs``), its value folded
    into every stage then running as one begins or ends. Unlike tracemalloc this sees
    the C allocator's memory, numpy's and SQLite's alike (Linux only). The resets hide the
    run's peak from its parent (``ru_maxrss``): the line ``(whole run)`` is it."""
    import atexit
    import collections
    import functools
    import threading

    active: list[list] = [["(whole run)", 0.0]]  # [name, peak] of the stages running
    peak: dict[str, float] = collections.defaultdict(float)
    start: dict[str, float] = {}
    calls: collections.Counter = collections.Counter()

    lock = threading.Lock()                     # the views' threads run stages too

    def fold() -> None:
        with lock:
            hwm = _vm("VmHWM")
            for rec in active:
                rec[1] = max(rec[1], hwm)
            with open("/proc/self/clear_refs", "w") as fh:
                fh.write("5")

    def wrapped(name, fn):
        @functools.wraps(fn)
        def call(*a, **k):
            stop = getattr(k.get("_block"), "stop", "")
            key = name + (":" + str(stop) if stop else "")
            fold()
            rec = [key, _vm("VmRSS")]
            with lock:
                start.setdefault(key, rec[1])
                active.append(rec)
            try:
                return fn(*a, **k)
            finally:
                fold()
                with lock:
                    del active[next(i for i, r in enumerate(active) if r is rec)]
                    peak[key] = max(peak[key], rec[1])
                    calls[key] += 1
        return call

    def report() -> None:
        fold()
        peak["(whole run)"], start["(whole run)"], calls["(whole run)"] = active[0][1], 0.0, 1
        for key, mb in sorted(peak.items(), key=lambda kv: -kv[1]):
            print(f"rss: {key:34s} peak {mb:7.1f} MB (first call began at "
                  f"{start[key]:7.1f}), {calls[key]:5d} calls", flush=True)

    stages = dict(CPU_STAGES)
    stages["analysis.capture.appearance"] += ("doubtful_looks",)
    stages["analysis.capture.session_tracking"] += ("nonrigid_reference_points",
                                                    "_refuse_empty", "release_memory")
    _wrap_stages(stages, wrapped)
    atexit.register(report)


CPU_STAGES = {
    "analysis.capture.tracking": ("detect_all",),
    "analysis.capture.track_passes": ("link_rows", "close_gaps_rows",
                                      "unlink_off_the_helmet_rows",
                                      "recover_reference_points_rows", "fill_gaps_rows"),
    "analysis.capture.session_tracking": ("link_and_fill_rows", "_one_view_checks",
                                          "_stereo_pass", "tracking_summary"),
    "analysis.capture.stereo_blocks": ("check_stereo", "_face_model"),
    "analysis.capture.appearance": ("marker_looks", "typical_windows", "ViewLooks.__init__",
                                    "ViewLooks.odd"),
    "analysis.capture.track_checkpoint": ("DotSpool.checkpoint",),
    "analysis.session.store": ("ProjectStore.put_track_rows",),
}
"""The stages whose CPU ``--stage-cpu`` prints (module: functions, or class.method);
``detect_all`` is the detection of the first :data:`PERIOD` frames of each view."""


def stage_cpu(folder: str) -> None:
    """:func:`tiled_track` of session `folder` with each of :data:`CPU_STAGES` timed
    (``time.thread_time`` of the thread running it, summed over its calls; the stereo
    check's calls by pass), printed with the process's CPU and wall time."""
    import collections
    import functools

    cpu: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()

    def timed(name, fn):
        @functools.wraps(fn)
        def call(*a, **k):
            t0 = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                stop = getattr(k.get("_block"), "stop", "")
                key = name + (":" + str(stop) if stop else "")
                cpu[key] += time.thread_time() - t0
                calls[key] += 1
        return call

    _wrap_stages(CPU_STAGES, timed)
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        tiled_track(folder)
    except SystemExit as done:
        if done.code:
            raise
    print(f"{Path(folder).name}: process CPU {time.process_time() - c0:.1f} s, wall "
          f"{time.perf_counter() - w0:.1f} s, {load_average()}")
    for key, sec in sorted(cpu.items(), key=lambda kv: -kv[1]):
        print(f"  {key:34s} {sec:8.2f} CPU-s  {calls[key]:6d} calls")


def memory(minutes: list[float], size: tuple[int, int], keep: str | None = None,
           write_only: bool = False, calibrated: bool = False, tiled: bool = False,
           trace: bool = False, rss: bool = False) -> None:
    """Peak memory of ``visemes track`` on synthetic sessions of `minutes`, each in a
    fresh process (and a fresh folder, or with `keep` a folder written once and reused,
    its ``project.sqlite`` deleted before each run). With `calibrated` the sessions are
    :func:`stereo_session`'s (a shorter one cut from a longer one kept in `keep`),
    calibrated from their labels (``visemes calibrate``, not measured) before the
    measured ``visemes track``, which then runs the stereo check: the path of a re-track
    after calibration. With `tiled` and `trace`, each stage's traced memory follows each
    length's line (the figures of that run, slowed by tracemalloc); with `tiled` and `rss`,
    each stage's peak resident memory (:func:`rss_stages`)."""
    visemes = str(Path(sys.executable).with_name("visemes"))
    print(f"peak memory of `visemes track` (both views, "
          f"{'calibrated: stereo check' if calibrated else 'not calibrated'}"
          f"{'; detections of the first 250 frames repeated' if tiled else ''}), "
          f"frames {size[0]}x{size[1]}, {load_average()}")
    rows = []
    prefix = "c" if calibrated else "s"
    with tempfile.TemporaryDirectory() as tmp:
        for m in sorted(minutes, reverse=calibrated and keep is not None):
            n = int(round(m * 60 * 50))
            folder = Path(keep or tmp) / f"{prefix}{n}-{size[0]}x{size[1]}"
            t0 = time.perf_counter()
            if not (folder / "session.json").exists():
                part = folder.with_name(folder.name + ".part")
                part.mkdir(parents=True, exist_ok=True)
                longer = sorted(p for p in Path(keep or tmp).glob(f"c*-{size[0]}x{size[1]}")
                                if (p / "session.json").exists()
                                and int(p.name[1:].split("-")[0]) > n) if calibrated else []
                if longer:
                    cut_session(longer[0], part, n)
                elif calibrated:
                    stereo_session(part, n, size=size)
                else:
                    synthetic_session(part, n, size=size, fast=True)
                part.rename(folder)
            made = time.perf_counter() - t0
            if write_only:
                print(f"{m:6.1f} min ({n:7d} frames/view): written in {made:.0f} s "
                      f"({folder})", flush=True)
                continue
            (folder / "project.sqlite").unlink(missing_ok=True)
            if not rows:
                run_measured([sys.executable, __file__, "--warm-child", str(folder)])
                (folder / "project.sqlite").unlink(missing_ok=True)
            if calibrated:
                cal = run_measured([visemes, "calibrate", str(folder)])
            # the baseline first, in the same run: the same session decoded alone
            base = run_measured([sys.executable, __file__, "--decode-child", str(folder)]
                                + (["--tiled"] if tiled else []))
            got = run_measured([sys.executable, __file__, "--tiled-child", str(folder)]
                               + (["--trace"] if trace else []) + (["--rss"] if rss else [])
                               if tiled else [visemes, "track", str(folder), "--quiet"])
            # and once more after it: the lower of the two (a decoding's peak varies, with
            # its threads' timing: the 15-minute calibrated session's once 224.5 MB, then
            # 140.6 and 142.1)
            again = run_measured([sys.executable, __file__, "--decode-child", str(folder)]
                                 + (["--tiled"] if tiled else []))
            base_peaks = (base["peak_mb"], again["peak_mb"])
            base = min(base, again, key=lambda r: r["peak_mb"])
            cpu = got["cpu"]
            for line in got["out"].splitlines() if rss else ():
                if line.startswith("rss: (whole run)"):        # the resets hid it from us
                    got["peak_mb"] = float(line.split("peak")[1].split()[0])
            rows.append((n, got["peak_mb"], base["peak_mb"]))
            checked = ""
            if calibrated:
                checked = (f"; stereo-checked: {_stereo_checked(folder)}, calibrate "
                           f"{cal['peak_mb']:.0f} MB")
            print(f"{m:6.1f} min ({n:7d} frames/view): peak RSS {got['peak_mb']:7.1f} MB, "
                  f"CPU {cpu:6.1f} s, wall {got['wall']:6.1f} s (written in {made:.0f} s; "
                  f"{load_average()}{checked})", flush=True)
            held = [line.split()[2] for line in base["out"].splitlines()
                    if line.startswith("decode: held")]
            print(f"{'':27s} decoding alone: peak RSS {base['peak_mb']:7.1f} MB "
                  f"(before / after the track {base_peaks[0]:.1f} / {base_peaks[1]:.1f}; "
                  f"{held[0] if held else '?'} MB held once closed), CPU {base['cpu']:5.1f} s; "
                  f"tracking minus decoding {got['peak_mb'] - base['peak_mb']:7.1f} MB",
                  flush=True)
            for line in got["out"].splitlines() if trace or rss else ():
                for tag in ("trace: ", "rss: "):
                    if line.startswith(tag):
                        print("    " + line[len(tag):])
            if keep is None:
                for p in folder.iterdir():
                    p.unlink()
                folder.rmdir()
    rows.sort()
    if not rows:
        return
    n = np.array([r[0] for r in rows], float)
    hour = 3600 * 50
    for what, col in (("tracking", 1), ("decoding alone", 2), ("tracking minus decoding", 0)):
        peak = np.array([r[1] - r[2] if col == 0 else r[col] for r in rows], float)
        slope, icept = np.polyfit(n, peak, 1) if n.size > 1 else (0.0, peak[0])
        print(f"{what}: growth {1024 * slope:.3f} KB per frame (both views), {icept:.0f} MB "
              f"at length 0; 1 hour at 50 frames/s ({hour} frames/view): about "
              f"{icept + slope * hour:.0f} MB" + (" (target < 1024 MB)" if col == 1 else ""))


def _stereo_checked(folder: Path) -> bool:
    """Whether every view's tracks stored in session `folder` were stereo-checked."""
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    session = load_session(folder)
    with open_store(session) as store:
        metas = [store.get_tracks(v, corrected=False) for v in session.views]
    return all(m is not None and m[2].get("stereo_checked") for m in metas)


def stages(session, n: int, s) -> None:
    """CPU per frame of each step of the tracking of both views (settings `s`), against
    decoding."""
    from dataclasses import replace

    from analysis.capture import detect as D
    from analysis.capture import track_checkpoint
    from analysis.capture.session_tracking import _one_view_checks, gates_for_rate
    from analysis.capture.track_checkpoint import DotSpool
    from analysis.capture.tracking import (Tracks, close_gaps, detection_region, link,
                                           link_and_fill)
    from analysis.session.labels import load_labels
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    s = gates_for_rate(s, session.fps)
    with open_store(session) as store:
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
            for i in range(0, len(frames), 16):   # as detect_batch: 16 frames at a time
                steps = timed("image steps", lambda: [
                    D._steps(f, det, key, (masks[0], t1, t2), points=True)
                    for f in frames[i:i + 16]])
                timed("blobs (label, measure, centroids)", lambda: D._measure(steps, det))
            dets = [d.centroids for i in range(0, len(frames), 16)
                    for d in D.detect_batch(frames[i:i + 16], det, view=key)]
            start = labels.frame[view] - media.frame_range(view)[0]
            # the spool: the detections into the project in chunks, and read back once
            with open_store(session) as store:
                spool = DotSpool(store, view, "bench", every=500, resume=False)

                def spooled():
                    for i in range(0, len(dets), 16):
                        spool.extend(dets[i:i + 16])
                        spool.checkpoint()
                    spool.save()
                    return [spool[i] for i in range(len(spool))]
                timed("spool (into the project, read back)", spooled)
                track_checkpoint.clear(store, view)
            uv_f, flags_f = timed("link, recover, fill", lambda: link_and_fill(
                dets, first, s, start=start, reference3d=ref3d))
            uv, flags = link(dets, first, replace(s, close_gaps=0), start=start)
            timed("  of which gap closing", lambda: close_gaps(
                dets, uv, flags, start=start, gate=s.gate, ambiguity=s.ambiguity,
                max_gap=s.close_gaps, min_run=s.close_run))
            # before calibration the tracker flags what each view shows alone
            timed("one-view checks", lambda: _one_view_checks(
                {view: Tracks(uv=uv_f, flags=flags_f, markers=markers, first_frame=0)}))
    base = cpu["decode"]
    print("stages (CPU per frame, both views; share of decoding):")
    for name, sec in cpu.items():
        print(f"  {name:36s} {1000 * sec / n:6.3f} ms  {sec / base:6.3f}")


if __name__ == "__main__":
    main()
