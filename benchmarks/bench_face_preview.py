"""Stepping the face preview, as a ratio to the baseline that bounds it: one deformation
of the mesh (the analysis ``Deformer`` step, which every shown frame needs).

Measured on the preview's own objects: ``backend.FacePicture`` (the shipped face fitted to
the animation's rest markers, the Deformer and the software rasteriser) and the panel's
``step_to`` (picture, overlays, QImage, scaled pixmap), for an animation of typed text when
eSpeak NG is installed (else a synthetic one). Each figure is the fastest of several
rounds (the machine is shared).

    QT_QPA_PLATFORM=offscreen .venv/bin/python benchmarks/bench_face_preview.py [--frames 40]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def best(fn, frames, repeat: int = 5) -> float:
    """Smallest mean time per frame of ``fn(k)`` over `frames`, over `repeat` rounds, s."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in frames:
            fn(k)
        times.append((time.perf_counter() - t0) / len(frames))
    return min(times)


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
    deform = best(lambda k: picture.vertices(k), frames)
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

    stepped = best(step, frames)
    n = picture.weights.n_vertices
    w, h = picture.camera.size
    print(f"face preview, {what}: {anim.n_frames} frames; mesh {n} vertices, "
          f"{len(picture.mesh.faces)} triangles; picture {w} x {h}")
    print(f"  baseline, one deformation (Deformer step): {deform * 1e3:8.3f} ms/frame")
    print(f"  deformation + software raster (FacePicture.image): {image * 1e3:8.2f} ms/frame "
          f"= {image / deform:7.1f} x the baseline")
    print(f"  panel step (+ markers, TMJ axis, QImage, scaled pixmap, events): "
          f"{stepped * 1e3:8.2f} ms/frame = {stepped / deform:7.1f} x the baseline "
          f"({1 / stepped:.0f} frames/s)")
    app.processEvents()


if __name__ == "__main__":
    main()
