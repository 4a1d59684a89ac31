"""Stepping the face preview, as a ratio to the baseline that bounds it: one deformation
of the mesh (the analysis ``Deformer`` step, which every shown frame needs).

Measured on the preview's own objects: ``backend.FacePicture`` (the shipped face fitted to
the animation's rest markers, the Deformer and the software rasteriser) and the panel's
``step_to``, for an animation of typed text when eSpeak NG is installed (else a synthetic
one), on both of the panel's paths:

- software: deformation, raster, overlays, QImage, scaled pixmap, events;
- OpenGL (where there is a context: run it on a display, e.g. under ``xvfb-run -a``, which
  gives Mesa's software OpenGL, llvmpipe): deformation, normals, upload of the vertices and
  normals, the GL draw (``repaint`` then ``glFinish``, so the frame is really drawn).

Each figure is the fastest of several rounds (the machine is shared), in wall and CPU time
(``time.process_time``: the GL draw of llvmpipe runs on threads of this process, so it is
counted).

    xvfb-run -a .venv/bin/python benchmarks/bench_face_preview.py [--frames 40]
    QT_QPA_PLATFORM=offscreen .venv/bin/python benchmarks/bench_face_preview.py  (software only)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def best(fn, frames, repeat: int = 5) -> tuple[float, float]:
    """Smallest mean wall and CPU time per frame of ``fn(k)`` over `frames`, over `repeat`
    rounds, s."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        for k in frames:
            fn(k)
        wall.append((time.perf_counter() - t0) / len(frames))
        cpu.append((time.process_time() - c0) / len(frames))
    return min(wall), min(cpu)


def line(name: str, t: tuple[float, float], base: tuple[float, float]) -> str:
    return (f"  {name}: {t[0] * 1e3:8.3f} ms/frame = {t[0] / base[0]:7.1f} x the baseline "
            f"(CPU {t[1] * 1e3:.3f} ms = {t[1] / base[1]:.1f} x; {1 / t[0]:.0f} frames/s)")


def _animation():
    from capture_app import backend
    db, _ = backend.preview_database(None)
    try:
        return backend.text_animation("papa tite lulo", db), "eSpeak NG text 'papa tite lulo'"
    except Exception:
        from tests._face_helpers import make_animation
        return make_animation(), "synthetic animation"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames stepped per round")
    args = ap.parse_args()

    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])
    from capture_app import backend
    from capture_app.context import AppContext
    from capture_app.models.messages import MessageLog
    from capture_app.models.session import SessionModel
    from capture_app.models.timeline import FrameModel
    from capture_app.panels.face import FacePanel
    from capture_app.workers import WorkerPool
    from PySide6.QtGui import QUndoStack

    anim, what = _animation()
    picture = backend.FacePicture(anim)
    frames = [k % anim.n_frames for k in range(args.frames)]
    deform = best(lambda k: picture.vertices(k), frames, repeat=20)
    image = best(lambda k: picture.image(k), frames)
    ctx = AppContext(SessionModel(), FrameModel(), MessageLog(), QUndoStack(), WorkerPool())
    panel = FacePanel(ctx)
    panel.resize(640, 520)
    panel.show()
    panel.set_animation(anim)
    panel.show_markers.setChecked(True)
    panel.show_tmj.setChecked(True)

    def step(k):
        panel.step_to(k)
        app.processEvents()

    gl_ok = panel.gl_view is not None
    panel.use_gl.setChecked(False)
    app.processEvents()
    stepped = best(step, frames)
    n = picture.weights.n_vertices
    w, h = picture.camera.size
    print(f"face preview, {what}: {anim.n_frames} frames; mesh {n} vertices, "
          f"{len(picture.mesh.faces)} triangles; picture {w} x {h}; "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"  baseline, one deformation (Deformer step): {deform[0] * 1e3:8.3f} ms/frame "
          f"(CPU {deform[1] * 1e3:.3f} ms)")
    print(line("deformation + software raster (FacePicture.image)", image, deform))
    print(line("software panel step (+ markers, TMJ axis, QImage, scaled pixmap, events)",
               stepped, deform))
    if not gl_ok:
        from capture_app.widgets.face_gl import gl_available
        print(f"  OpenGL panel step: not measured ({gl_available()[1]}; run under xvfb-run -a)")
        return
    from OpenGL import GL
    panel.use_gl.setChecked(True)
    app.processEvents()
    view = panel.gl_view

    def gl_step(k):
        panel.step_to(k)
        view.repaint()
        view.makeCurrent()
        GL.glFinish()
        view.doneCurrent()

    def upload(k):
        view.show_frame(k, markers=True, tmj=True)

    gl_step(0)
    prepared = best(upload, frames)
    drawn = best(gl_step, frames)
    vw, vh = view.width(), view.height()
    from capture_app.widgets.face_gl import gl_available
    print(f"  OpenGL ({gl_available()[1]}), view {vw} x {vh}:")
    print(line("deformation + normals + vertex arrays for the GL view", prepared, deform))
    print(line("OpenGL panel step (+ upload, draw, glFinish)", drawn, deform))
    app.processEvents()


if __name__ == "__main__":
    main()
