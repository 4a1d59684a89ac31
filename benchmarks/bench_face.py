"""Face deformation and rendering speed (Section 4.4), as ratios to baselines of the same run.

- deformation per frame for the shipped face (canonical mesh opened, refined twice around
  the mouth, fitted) and for one refined to about 50k vertices, against one numpy add over
  the same ``(n, 3)`` float32 vertex array (target: at most 2); frames in one batched call
  and one call per frame, by the compiled kernel and by the matrix product, and a
  Deformer stepping frame by frame into its buffer; the fit and
  weights, computed once per mesh, are timed too. Each figure is the fastest of many runs
  (the machine is shared);
- MP4 export per frame: rendering (640 x 480) and encoding, against encoding alone.

    .venv/bin/python benchmarks/bench_face.py [--frames 200] [--video-frames 40]
"""

from __future__ import annotations

import argparse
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


def best(fn, repeat: int = 7, number: int = 1) -> float:
    """Smallest mean time of `number` calls over `repeat` rounds, s."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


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


def bench_deform(name: str, mesh: fm.FaceMesh, n_frames: int) -> None:
    t0 = time.perf_counter()
    fitted, weights = face_for(REST, CENTRE, mesh=mesh)
    t_weights = time.perf_counter() - t0
    anim = make_animation(n=n_frames, audio=False)
    disp, tmj = anim.displacements(), anim.tmj
    rows = np.stack([tmj.rotation_angle, tmj.ty, tmj.tz], axis=1)
    n = fitted.n_vertices
    deform(weights, disp[:1], rows[:1])                           # compile (or load) once
    out = np.empty((n_frames, 3, n), dtype=np.float32)
    one = np.empty((1, 3, n), dtype=np.float32)
    a = fitted.vertices.astype(np.float32)
    b = np.ones_like(a)
    c = np.empty_like(a)
    add = best(lambda: np.add(a, b, out=c), repeat=300)
    print(f"{name}: {n} vertices, {len(fitted.faces)} triangles; "
          f"fit + weights once {t_weights * 1e3:.0f} ms")
    print(f"  one numpy add (n, 3) float32: {add * 1e6:.1f} us")
    for label, compiled in (("compiled", True), ("matrix product", False)):
        batched = best(lambda: deform(weights, disp, tmj, out=out, compiled=compiled),
                       repeat=9) / n_frames
        single = best(lambda: deform(weights, disp[7:8], rows[7:8], out=one, compiled=compiled),
                      repeat=300)
        print(f"  {label:>14}: {n_frames} frames in one call {batched * 1e6:8.1f} us/frame "
              f"= {batched / add:5.2f} x the add; one frame per call {single * 1e6:8.1f} us "
              f"= {single / add:5.2f} x")
    step = Deformer(weights)
    stream = best(lambda: step(disp[7], rows[7]), repeat=300)
    print(f"  Deformer (one frame per call into its buffer): {stream * 1e6:8.1f} us "
          f"= {stream / add:5.2f} x the add")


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
    args = ap.parse_args()
    opened = fm.open_mouth(fm.load_canonical())
    shipped = fm.refine(opened, fm.mouth_centre(opened), 30.0, levels=2)
    bench_deform("shipped face", shipped, args.frames)
    bench_deform("refined face", mesh_near(50_000), args.frames)
    bench_video(args.video_frames)


if __name__ == "__main__":
    main()
