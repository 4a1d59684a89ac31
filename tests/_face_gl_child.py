"""Run by ``test_gui_face_gl.py`` on an Xvfb display (Qt's xcb platform, Mesa's OpenGL): the
face panel with a small animation, its OpenGL view grabbed at the rest frame and at the
open-mouthed one. Writes ``result.json`` (and the grabs as .npy and .png) into argv[1]."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]


def main(out: Path) -> int:
    from PySide6.QtGui import QUndoStack
    from PySide6.QtWidgets import QApplication

    app = QApplication([])
    from capture_app.widgets.face_gl import gl_available
    ok, why = gl_available()
    result = {"platform": app.platformName(), "gl": ok, "why": why}
    if not ok:
        (out / "result.json").write_text(json.dumps(result))
        return 0
    from _face_helpers import make_animation
    from capture_app.context import AppContext
    from capture_app.models.messages import MessageLog
    from capture_app.models.session import SessionModel
    from capture_app.models.timeline import FrameModel
    from capture_app.panels.face import FacePanel
    from capture_app.workers import WorkerPool

    ctx = AppContext(SessionModel(), FrameModel(), MessageLog(), QUndoStack(), WorkerPool())
    panel = FacePanel(ctx)
    panel.resize(640, 560)
    panel.show()
    app.processEvents()
    animation = make_animation(opening=0.2)
    panel.set_animation(animation)
    app.processEvents()
    view = panel.gl_view
    result["gl_shown"] = panel.gl_shown
    result["software_hidden"] = not panel.view.isVisible()
    mesh = panel.picture.mesh
    lips = np.concatenate([mesh.upper_lip, mesh.lower_lip])
    frames = {"closed": 0, "open": int(np.argmax(animation.tmj.rotation_angle))}
    for name, k in frames.items():
        panel.step_to(k)
        rgb = view.rgb()
        np.save(out / f"{name}.npy", rgb)
        view.grabFramebuffer().save(str(out / f"{name}.png"))
        result[name] = {"frame": k,
                        "lips_px": view.project(panel.picture.vertices(k)[lips]).tolist(),
                        "markers_px": view.project(animation.positions[k]).tolist(),
                        "software_markers_px": panel.picture.markers(k).tolist()}
    result["size"] = [view.width(), view.height()]
    result["software_size"] = list(panel.picture.camera.size)
    (out / "result.json").write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1])))
