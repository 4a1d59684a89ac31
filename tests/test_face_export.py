"""Exports of the animated face: glTF 2.0 binary (validated, exact) and MP4 with audio."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import av
import numpy as np
import pytest

from analysis.animation.deform import deform
from analysis.animation.face import face_for
from analysis.animation.gltf import evaluate_glb, export_glb, read_glb, target_names
from analysis.animation.render import export_mp4, face_camera, render_frames
from analysis.errors import WorkbenchError
from tests._face_helpers import CENTRE, REST, make_animation

TESTS = Path(__file__).resolve().parent
VALIDATOR = TESTS / "node_modules" / "gltf-validator" / "package.json"


@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    anim = make_animation(n=10)
    path = tmp_path_factory.mktemp("glb") / "face.glb"
    export_glb(anim, path, levels=1)
    return anim, path


def test_glb_reproduces_deform(glb):
    anim, path = glb
    mesh, weights = face_for(REST, CENTRE, levels=1)
    frames = deform(weights, anim.displacements(), anim.tmj)
    doc, _ = read_glb(path)
    assert len(doc["meshes"][0]["primitives"][0]["targets"]) == 18
    assert doc["meshes"][0]["extras"]["targetNames"] == target_names()
    for k in range(anim.n_frames):
        np.testing.assert_allclose(evaluate_glb(path, k), frames[k], atol=1e-4)
    # and it really moves: the open frame differs from rest by millimetres
    assert np.abs(evaluate_glb(path, 5) - evaluate_glb(path, 0)).max() > 5.0


def test_glb_passes_the_khronos_validator(glb):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the Khronos glTF validator runs on Node.js")
    if not VALIDATOR.exists():
        pytest.skip("the glTF validator is not installed: run ./dev.sh setup "
                    "(npm install in tests/)")
    _, path = glb
    out = subprocess.run([node, str(TESTS / "gltf_validate.js"), str(path)],
                         capture_output=True, text=True, timeout=120, check=True)
    report = json.loads(out.stdout)
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    assert report["info"]["animationCount"] == 1 and report["info"]["hasSkins"]
    assert report["info"]["hasMorphTargets"]


def test_glb_refuses_a_missing_folder_and_writes_nothing(tmp_path):
    with pytest.raises(WorkbenchError, match="folder"):
        export_glb(make_animation(n=3), tmp_path / "nope" / "face.glb", levels=0)
    assert list(tmp_path.iterdir()) == []


def test_mp4_has_every_frame_and_the_audio(tmp_path):
    anim = make_animation(n=12, fps=25.0)
    path = export_mp4(anim, tmp_path / "face.mp4", size=(320, 240), levels=1)
    with av.open(str(path)) as c:
        video = c.streams.video[0]
        assert (video.width, video.height) == (320, 240)
        assert len(c.streams.audio) == 1
        frames = sum(1 for _ in c.decode(video=0))
    assert frames == anim.n_frames
    assert [p.name for p in tmp_path.iterdir()] == ["face.mp4"]


def test_mp4_bad_size_is_refused(tmp_path):
    with pytest.raises(WorkbenchError, match="even"):
        export_mp4(make_animation(n=3), tmp_path / "x.mp4", size=(321, 240))
    assert list(tmp_path.iterdir()) == []


def test_rendered_mouth_opens():
    anim = make_animation(n=9, opening=0.25)
    mesh, weights = face_for(REST, CENTRE, levels=1)
    frames = deform(weights, anim.displacements()[[0, 4]], np.stack(
        [anim.tmj.rotation_angle, anim.tmj.ty, anim.tmj.tz], 1)[[0, 4]])
    cam = face_camera(mesh.vertices, (320, 240), yaw_deg=0.0, pitch_deg=0.0)
    rest, open_ = render_frames(mesh, frames, size=(320, 240), camera=cam)
    # the mouth region: around the projected mouth centre
    uv, _ = cam.project(weights.upper_spheroid.centre[None])
    x, y = np.round(uv[0]).astype(int)
    def dark(img):
        patch = img[y - 20:y + 30, x - 30:x + 30].astype(float)
        return int((patch.sum(axis=-1) < 150).sum())
    assert dark(open_) > dark(rest) + 100
    # the background is where no face is, the face is lit skin
    assert tuple(rest[2, 2]) == tuple(np.round(np.array([0.23, 0.25, 0.28]) * 255).astype(int))
    assert rest[y - 60, x].astype(int).sum() > 300


def test_compiled_and_numpy_rasterisers_agree():
    from analysis.animation.render import albedo, rasterise, shade
    mesh, weights = face_for(REST, CENTRE, levels=1)
    anim = make_animation(n=5, opening=0.2)
    verts = deform(weights, anim.displacements()[2], np.array(
        [anim.tmj.rotation_angle[2], anim.tmj.ty[2], anim.tmj.tz[2]])).astype(float)
    cam = face_camera(mesh.vertices, (200, 160))
    uv, z = cam.project(verts)
    front, back = shade(verts, mesh.faces, albedo(mesh), cam)
    args = (uv, z, mesh.faces, front.astype(np.float32), back.astype(np.float32), (200, 160))
    a, b = rasterise(*args), rasterise(*args, compiled=False)
    differ = np.abs(a - b).max(axis=-1) > 1e-3
    assert differ.mean() < 0.002
    assert (np.abs(a - np.array([0.23, 0.25, 0.28])).max(axis=-1) > 0.01).mean() > 0.3   # a face is drawn


def test_lips_are_coloured_on_the_sorted_mesh():
    from analysis.animation.render import LIPS, SKIN, albedo
    mesh, _ = face_for(REST, CENTRE, levels=1)
    colour = albedo(mesh)
    mid = mesh.upper_lip[len(mesh.upper_lip) // 2], mesh.lower_lip[len(mesh.lower_lip) // 2]
    np.testing.assert_allclose(colour[list(mid)], [LIPS, LIPS])
    for name in ("nose_base", "P4", "cleft"):
        np.testing.assert_allclose(colour[mesh.landmarks[name]], SKIN)
    assert 0.02 < np.mean(np.all(colour == LIPS, axis=1)) < 0.5
