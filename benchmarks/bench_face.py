"""Face deformation and rendering speed (Section 4.4), as ratios to baselines of the same run.

- deformation per frame for the shipped face (canonical mesh opened, refined twice around
  the mouth, fitted) and for one refined to about 50k vertices, against one numpy add over
  the same ``(n, 3)`` float32 vertex array, ``np.add(a, b, out=c)`` and ``a + b`` (target:
  at most 2): a ``Deformer`` step (the preview's call), one ``deform()`` call per frame
  (a new array, and into ``out=``), frames in one batched call (into ``out=``, and into a
  new array, whose first touch of fresh memory is counted), by the compiled kernel and by
  the matrix product; the fit and weights, computed once per mesh, are timed too. The
  baseline and the candidates are timed in turns, round after round; each figure is the
  fastest round (wall clock and CPU time of this process), the ratio the fastest over the
  baseline's fastest, with the median of the rounds' own ratios beside it (the machine is
  shared: CPU time leaves out the time other processes held the core);
- MP4 export per frame: rendering (640 x 480) and encoding, against encoding alone.

    .venv/bin/python benchmarks/bench_face.py [--frames 200] [--video-frames 40] [--rounds 40]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.animation import face_mesh as fm                       # noqa: E402
from analysis.animation.deform import Deformer, deform                # noqa: E402
from analysis.animation.face import face_for                         # noqa: E402
from analysis.animation.render import iter_frames, write_mp4          # noqa: E402
from tests._face_helpers import CENTRE, REST, make_animation          # noqa: E402


def _once(fn, number: int) -> tuple[float, float]:
    fn()                                  # warm: the other cases' work has left the caches
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(number):
        fn()
    return (time.perf_counter() - w0) / number, (time.process_time() - c0) / number


def in_turns(cases: dict, rounds: int) -> dict:
    """Time `cases` (name: (fn, calls per timing, frames per call)) in turns for `rounds`
    rounds: per case the fastest wall and CPU time per frame, s, and each round's wall
    time per frame (to set against the baseline's in the same round)."""
    out = {name: {"wall": np.inf, "cpu": np.inf, "rounds": []} for name in cases}
    for _ in range(rounds):
        for name, (fn, number, frames) in cases.items():
            wall, cpu = _once(fn, number)
            r = out[name]
            r["wall"], r["cpu"] = min(r["wall"], wall / frames), min(r["cpu"], cpu / frames)
            r["rounds"].append(wall / frames)
    return out


def load() -> str:
    return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def mesh_near(target: int) -> fm.FaceMesh:
    """An opened canonical mesh refined everywhere three times, then around the mouth to
    about `target` vertices."""
    base = fm.open_mouth(fm.load_canonical())
    whole = fm.refine(base, fm.mouth_centre(base), np.inf, levels=3)
    best_mesh = whole
    for radius in (30, 40, 50, 60, 70, 80, 90):
        m = fm.refine(whole, fm.mouth_centre(base), radius, levels=1)
        if abs(m.n_vertices - target) < abs(best_mesh.n_vertices - target):
            best_mesh = m
    return best_mesh


def bench_deform(name: str, mesh: fm.FaceMesh, n_frames: int, rounds: int) -> None:
    t0 = time.perf_counter()
    fitted, weights = face_for(REST, CENTRE, mesh=mesh)
    t_weights = time.perf_counter() - t0
    anim = make_animation(n=n_frames, audio=False)
    disp, tmj = anim.displacements(), anim.tmj
    rows = np.stack([tmj.rotation_angle, tmj.ty, tmj.tz], axis=1)
    n = fitted.n_vertices
    d1, r1, d1s, r1s = disp[7], rows[7], disp[7:8], rows[7:8]
    some = min(n_frames, 4)                       # the matrix product's batch is slow
    out = np.empty((n_frames, 3, n), dtype=np.float32)
    one = np.empty((1, 3, n), dtype=np.float32)
    a = fitted.vertices.astype(np.float32)
    b = np.ones_like(a)
    c = np.empty_like(a)
    step = Deformer(weights)
    calls = max(5, int(2e5 // n))                 # calls per timing of the one-frame cases
    few = max(1, calls // 20)
    cases = {
        "np.add(a, b, out=c)": (lambda: np.add(a, b, out=c), calls, 1),
        "a + b": (lambda: a + b, calls, 1),
        "Deformer step": (lambda: step(d1, r1), calls, 1),
        "deform(), one frame": (lambda: deform(weights, d1, r1), calls, 1),
        "deform(), one frame, out=": (lambda: deform(weights, d1s, r1s, out=one), calls, 1),
        f"deform(), {n_frames} frames, out=": (lambda: deform(weights, disp, rows, out=out), 1, n_frames),
        f"deform(), {n_frames} frames, new array": (lambda: deform(weights, disp, rows), 1, n_frames),
        "matrix product, one frame": (lambda: deform(weights, d1, r1, compiled=False), few, 1),
        f"matrix product, {some} frames, out=": (
            lambda: deform(weights, disp[:some], rows[:some], out=out[:some], compiled=False),
            1, some),
    }
    for fn, _, _ in cases.values():
        fn()                                              # compile (or load) once
    print(f"{name}: {n} vertices, {len(fitted.faces)} triangles; "
          f"fit + weights once {t_weights * 1e3:.0f} ms; {load()}")
    res = in_turns(cases, rounds)
    base = res["np.add(a, b, out=c)"]
    for label, r in res.items():
        ratio = r["wall"] / base["wall"]
        per_round = np.median(np.asarray(r["rounds"]) / np.asarray(base["rounds"]))
        print(f"  {label:>34}: wall {r['wall'] * 1e6:8.1f} us/frame = {ratio:5.2f} x the add "
              f"(median of rounds {per_round:5.2f} x); CPU {r['cpu'] * 1e6:8.1f} us "
              f"= {r['cpu'] / base['cpu']:5.2f} x")
    print(f"  ({load()})")


def bench_video(n_frames: int) -> None:
    anim = make_animation(n=n_frames, audio=False)
    mesh, weights = face_for(REST, CENTRE)
    frames = deform(weights, anim.displacements(), anim.tmj)
    size = (640, 480)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        images = list(iter_frames(mesh, frames, size=size))
        t_render = (time.perf_counter() - t0) / n_frames
        t0 = time.perf_counter()
        write_mp4(Path(tmp) / "face.mp4", images, fps=anim.fps, size=size)
        t_encode = (time.perf_counter() - t0) / n_frames
        still = [images[0]] * n_frames
        t0 = time.perf_counter()
        write_mp4(Path(tmp) / "still.mp4", still, fps=anim.fps, size=size)
        t_still = (time.perf_counter() - t0) / n_frames
    cv2.imwrite(str(Path(tempfile.gettempdir()) / "bench_face_frame.png"),
                cv2.cvtColor(images[n_frames // 2], cv2.COLOR_RGB2BGR))
    print(f"MP4 640x480, shipped face ({mesh.n_vertices} vertices), {n_frames} frames:")
    print(f"  render {t_render * 1e3:.1f} ms/frame, encode {t_encode * 1e3:.1f} ms/frame "
          f"(render + encode = {(t_render + t_encode) / t_encode:.1f} x encoding alone; "
          f"encoding a still: {t_still * 1e3:.1f} ms/frame)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--video-frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=40, help="timing rounds per figure")
    args = ap.parse_args()
    opened = fm.open_mouth(fm.load_canonical())
    shipped = fm.refine(opened, fm.mouth_centre(opened), 30.0, levels=2)
    bench_deform("shipped face", shipped, args.frames, args.rounds)
    bench_deform("refined face", mesh_near(50_000), args.frames, args.rounds)
    bench_video(args.video_frames)


if __name__ == "__main__":
    main()
