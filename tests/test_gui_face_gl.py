"""The face preview's OpenGL view on a virtual screen (Xvfb, Mesa's software OpenGL): it draws
a face, its mouth opens between the rest frame and the open one, and its camera is the
software picture's. The window runs in a child process on the Xvfb display (the tests' own
Qt runs offscreen, where there is no OpenGL and the panel draws the software picture)."""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.animation.render import BACKGROUND

pytestmark = pytest.mark.gui
HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def xvfb_display():
    """A display number of an Xvfb started for these tests (skipped without Xvfb)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("no Xvfb (Debian package xvfb; ./dev.sh setup installs it)")
    read, write = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(write), "-screen", "0", "1024x768x24",
                             "-nolisten", "tcp", "-noreset"], pass_fds=(write,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(write)
    said = b""
    while not said.endswith(b"\n"):     # the number and its newline may come in two writes
        ready, _, _ = select.select([read], [], [], 60)
        got = os.read(read, 64) if ready else b""
        if not got:
            break
        said += got
    number = said.decode().strip()
    if not said.endswith(b"\n") or not number.isdigit():
        proc.kill()
        os.close(read)
        err = proc.communicate()[1].decode(errors="replace")[-300:]
        pytest.skip(f"Xvfb did not start: {err or 'no display number within 60 s'}")
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=30)
    os.close(read)      # only now: a write to a closed pipe would end Xvfb (SIGPIPE)


@pytest.fixture(scope="module")
def grabs(xvfb_display, tmp_path_factory):
    """The child's result (skipped when the display has no OpenGL)."""
    out = tmp_path_factory.mktemp("face_gl")
    env = {k: v for k, v in os.environ.items() if k not in ("QT_QPA_PLATFORM", "WAYLAND_DISPLAY")}
    env.update(DISPLAY=xvfb_display, QT_QPA_PLATFORM="xcb")
    done = subprocess.run([sys.executable, str(HERE / "_face_gl_child.py"), str(out)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((out / "result.json").read_text())
    if not result["gl"]:
        pytest.skip(f"no OpenGL on the Xvfb display ({result['why']}): Mesa's libgl1-mesa-dri "
                    "and libglx-mesa0 are needed")
    result["out"] = out
    return result


def _face_pixels(rgb: np.ndarray) -> np.ndarray:
    return np.abs(rgb.astype(float) - BACKGROUND * 255).max(axis=-1) > 12


def test_the_panel_draws_with_opengl_where_there_is_a_context(grabs):
    assert grabs["platform"] == "xcb"
    assert grabs["gl_shown"] and grabs["software_hidden"]
    assert "llvmpipe" in grabs["why"] or "OpenGL" in grabs["why"]


def test_the_gl_view_draws_a_face_whose_mouth_opens(grabs):
    closed = np.load(grabs["out"] / "closed.npy")
    opened = np.load(grabs["out"] / "open.npy")
    w, h = grabs["size"]
    assert closed.shape == opened.shape == (h, w, 3)
    # a face: a large blob of skin in the middle of the view, background around it
    face = _face_pixels(closed)
    assert 0.15 < face.mean() < 0.8
    assert face[h // 2, w // 2] and not face[2, 2] and not face[-3, -3]
    skin = closed[face].astype(float).mean(axis=0)
    assert skin[0] > skin[1] > skin[2]          # skin: red over green over blue
    # the mouth: a box around the lips' projection; open, the dark cavity fills part of it
    lips = np.array(grabs["open"]["lips_px"] + grabs["closed"]["lips_px"])
    x0, y0 = np.floor(lips.min(axis=0)).astype(int) - 3
    x1, y1 = np.ceil(lips.max(axis=0)).astype(int) + 3
    assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
    box = np.s_[y0:y1, x0:x1]

    def dark(rgb):
        return (rgb.astype(float).mean(axis=-1) < 45).mean()

    assert dark(opened[box]) > 0.15 > 0.05 > dark(closed[box])
    moved = np.abs(opened.astype(int) - closed.astype(int)).max(axis=-1) > 30
    assert moved[box].mean() > 0.2
    assert moved[: y0 - 40].mean() < 0.01        # the forehead and the nose do not move


def test_the_gl_camera_is_the_software_pictures(grabs):
    """The markers land where the software picture puts them (in units of the height)."""
    w, h = grabs["size"]
    sw, sh = grabs["software_size"]
    for name in ("closed", "open"):
        gl = (np.array(grabs[name]["markers_px"]) - [w / 2, h / 2]) / h
        soft = (np.array(grabs[name]["software_markers_px"]) - [(sw - 1) / 2, (sh - 1) / 2]) / sh
        np.testing.assert_allclose(gl, soft, atol=0.01)
