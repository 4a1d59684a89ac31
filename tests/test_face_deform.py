"""Face deformation (Section 4.4): regions, Eqs. 8-11 at known points, and deform()."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.animation import face_mesh as fm
from analysis.animation.deform import deform
from analysis.animation.face import animate, face_for
from analysis.animation.regions import Spheroid, falloff, interpolation_factor
from analysis.animation.tmj import rotation_x
from analysis.errors import WorkbenchError
from tests._face_helpers import CENTRE, REST, jaw_points, make_animation


@pytest.fixture(scope="module")
def face():
    return face_for(REST, CENTRE)


def test_eq10_interpolation_factor():
    assert interpolation_factor(0.0, 5.0) == 1.0                  # at P2
    assert interpolation_factor(5.0, 0.0) == 0.0                  # at P_i
    assert interpolation_factor(3.0, 3.0) == pytest.approx(0.5)   # halfway
    d = interpolation_factor(np.linspace(0, 10, 11), np.linspace(10, 0, 11))
    assert np.all(np.diff(d) < 0)


def test_eq11_falloff_on_and_between_the_spheroids():
    s = Spheroid(centre=np.zeros(3), axis=np.array([1.0, 0, 0]), a=25.0, b=15.0, F=1.6)
    on_internal = np.array([[25.0, 0, 0], [0, 15.0, 0], [0, 0, -15.0],
                            [25 * np.cos(0.7), 15 * np.sin(0.7), 0]])
    np.testing.assert_allclose(s.S(on_internal), 1.0)
    np.testing.assert_allclose(s.R(on_internal), 1.0)
    on_external = 1.6 * on_internal
    np.testing.assert_allclose(s.S(on_external), 1.6 ** 2)
    np.testing.assert_allclose(s.R(on_external), 0.0, atol=1e-12)
    assert s.R(np.array([[0.0, 40.0, 0.0]]))[0] == 0.0               # beyond: no influence
    assert s.R(np.zeros((1, 3)))[0] == pytest.approx(0.0)             # centre: S = 0
    # Eq. 11 at S = 0.5 inside and halfway to F^2 outside
    assert falloff(0.5, 1.6) == pytest.approx(np.cos(0.5 * np.pi / 2))
    assert falloff(1 + 0.5 * (1.6 ** 2 - 1), 1.6) == pytest.approx(np.cos(0.5 * np.pi / 2))


def test_spheroids_from_the_markers(face):
    mesh, w = face
    p1, p2, p3, p4, p2b = w.marker_rest
    up, lo = w.upper_spheroid, w.lower_spheroid
    np.testing.assert_allclose(up.centre, 0.5 * (p2 + p2b))
    assert up.a == pytest.approx(0.5 * np.linalg.norm(p2 - p2b))
    # b_i: distance from the major axis (through the corners) to P_i
    axis_dist = lambda p: np.linalg.norm(np.cross(p - up.centre, up.axis))
    assert up.b == pytest.approx(axis_dist(p1)) and lo.b == pytest.approx(axis_dist(p3))
    # F1: the nose base on the external spheroid; F3: halfway between cleft and chin tip
    nose = mesh.vertices[mesh.landmarks["nose_base"]]
    mid = 0.5 * (mesh.vertices[mesh.landmarks["cleft"]] + p4)
    assert up.S(nose) == pytest.approx(up.F ** 2) and lo.S(mid) == pytest.approx(lo.F ** 2)
    assert up.F > 1 and lo.F > 1


def test_weights_at_the_markers(face):
    mesh, w = face
    i1, i2, i3, i4, i2b = w.markers
    assert w.D_upper[i2] == 1.0 and w.D_upper[i1] == 0.0 and w.D_lower[i3] == 0.0
    assert w.D_upper[i2b] == 1.0 and w.D_lower[i2] == 1.0
    for i in (i1, i2, i2b):
        assert w.R_upper[i] == pytest.approx(1.0)
    assert w.R_lower[i3] == pytest.approx(1.0)
    assert w.R_lower[i4] == 0.0                                    # the chin tip is excluded
    assert w.R_upper[mesh.landmarks["nose_base"]] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(w.marker_jaw, [0, 0, 1, 1, 0])


def test_regions(face):
    mesh, w = face
    assert np.all(w.jaw[mesh.lower_lip[1:-1]] == 1.0) and np.all(w.jaw[mesh.upper_lip] == 0.0)
    assert w.jaw[mesh.landmarks["nose_base"]] == 0.0
    forehead = mesh.vertices[:, 1] > mesh.vertices[mesh.landmarks["nose_base"], 1] + 30
    assert np.all(w.jaw[forehead] == 0.0)
    chin = mesh.vertices[:, 1] < w.marker_rest[3, 1]
    assert np.all(w.jaw[chin] == 1.0)
    # lip coefficients only where the jaw weight is 0 (upper) or 1 (lower)
    assert np.all(w.jaw[np.abs(w.lips_upper).sum(axis=1) > 0] == 0.0)
    assert np.all(w.jaw[np.abs(w.lips_lower).sum(axis=1) > 0] == 1.0)
    partial = (w.jaw > 0) & (w.jaw < 1)
    assert partial.any() and not partial[mesh.marker_vertices()].any()


def _reference(w, mesh, disp, angle, ty, tz):
    """Eqs. 8-11 and the jaw, one vertex at a time, from the markers alone."""
    p1, p2, p3, p4, p2b = w.marker_rest
    M = 0.5 * (p2 + p2b)
    a = 0.5 * np.linalg.norm(p2 - p2b)
    u = (p2 - p2b) / (2 * a)
    b1 = np.linalg.norm(np.cross(p1 - M, u))
    b3 = np.linalg.norm(np.cross(p3 - M, u))

    def S(p, b):
        x = (p - M) @ u
        return x * x / a ** 2 + (np.sum((p - M) ** 2) - x * x) / b ** 2

    F1 = np.sqrt(S(mesh.vertices[mesh.landmarks["nose_base"]], b1))
    F3 = np.sqrt(S(0.5 * (mesh.vertices[mesh.landmarks["cleft"]] + p4), b3))
    R = rotation_x(angle)
    T = np.array([0.0, ty, tz])
    C = w.centre
    d2 = disp[1]
    d2b = d2 * [-1, 1, 1]

    def jaw_relative(p, dp):
        return R.T @ (p + dp - C - T) + C - p

    out = np.zeros_like(w.rest)
    for i, v in enumerate(w.rest):
        right = (v - M) @ u < 0
        corner, dcorner = (p2b, d2b) if right else (p2, d2)
        if w.upper[i]:
            pi, b, F, dpi, dpc = p1, b1, F1, disp[0], dcorner
        else:
            pi, b, F = p3, b3, F3
            dpi, dpc = jaw_relative(p3, disp[2]), jaw_relative(corner, dcorner)
        s = S(v, b)
        if s < 1:
            r = np.cos((1 - s) * np.pi / 2)
        elif s < F * F:
            r = np.cos((s - 1) / (F * F - 1) * np.pi / 2)
        else:
            r = 0.0
        dd2, ddi = np.linalg.norm(v - corner), np.linalg.norm(v - pi)
        D = (np.cos(dd2 / (dd2 + ddi) * np.pi) + 1) / 2 if dd2 + ddi > 0 else 1.0
        moved = v + r * (D * dpc + (1 - D) * dpi)                         # Eq. 9
        out[i] = moved + w.jaw[i] * (R @ (moved - C) + C + T - moved)
    return out


def test_deform_equals_the_per_vertex_formula(face):
    mesh, w = face
    anim = make_animation(n=6)
    frames = deform(w, anim.displacements(), anim.tmj)
    assert frames.shape == (6, mesh.n_vertices, 3)
    for k in (0, 2, 4):
        ref = _reference(w, mesh, anim.displacements()[k], anim.tmj.rotation_angle[k],
                         anim.tmj.ty[k], anim.tmj.tz[k])
        np.testing.assert_allclose(frames[k], ref, atol=2e-4)
    # one frame at a time gives the same, and tmj given as (angle, ty, tz) rows too
    rows = np.stack([anim.tmj.rotation_angle, anim.tmj.ty, anim.tmj.tz], axis=1)
    np.testing.assert_allclose(deform(w, anim.displacements()[3], rows[3]), frames[3], atol=1e-5)


def test_markers_land_exactly_and_rest_is_rest(face):
    mesh, w = face
    anim = make_animation(n=8)
    frames = deform(w, anim.displacements(), anim.tmj)
    np.testing.assert_allclose(frames[:, w.markers[:4]], anim.positions, atol=1e-4)
    np.testing.assert_allclose(frames[:, w.markers[4]], anim.mirrored_corner(), atol=1e-4)
    np.testing.assert_allclose(frames[0], mesh.vertices, atol=1e-4)


def test_lips_separate_when_the_jaw_opens(face):
    mesh, w = face
    angle = np.array([0.0, 0.1, 0.2])
    shift = np.zeros((3, 2))
    pos = np.repeat(REST[None], 3, axis=0)
    pos[:, 2] = jaw_points(REST[2], angle, shift)[:, 0]
    pos[:, 3] = jaw_points(REST[3], angle, shift)[:, 0]
    frames = deform(w, pos - REST, np.stack([angle, shift[:, 0], shift[:, 1]], axis=1))
    up, lo = mesh.upper_lip[1:-1], mesh.lower_lip[1:-1]
    gap = np.linalg.norm(frames[:, up] - frames[:, lo], axis=-1)
    assert np.all(gap[1] > gap[0] + 0.1) and np.all(gap[2] > gap[1] + 0.1)
    mid = len(up) // 2
    assert gap[2, mid] > 10.0                                     # about 0.2 rad x 75 mm
    np.testing.assert_allclose(frames[:, mesh.upper_lip], np.repeat(mesh.vertices[None, mesh.upper_lip], 3, 0),
                               atol=1e-4)                         # the upper lip stays
    # the middle of the lower lip goes with the jaw, a little held back by the corners
    jaw_only = jaw_points(mesh.vertices[lo[mid]], angle, shift)[2, 0] - mesh.vertices[lo[mid]]
    moved = frames[2, lo[mid]] - mesh.vertices[lo[mid]]
    assert 0.8 < moved @ jaw_only / (jaw_only @ jaw_only) < 1.0


def test_animate_and_bad_shapes(face):
    mesh, w, frames = animate(make_animation(n=4), levels=1)
    assert frames.shape == (4, mesh.n_vertices, 3) and frames.dtype == np.float32
    _, w = face
    with pytest.raises(WorkbenchError, match="displacements"):
        deform(w, np.zeros((3, 5, 3)), np.zeros((3, 3)))
    with pytest.raises(WorkbenchError, match="frames"):
        deform(w, np.zeros((3, 4, 3)), np.zeros((2, 3)))
    with pytest.raises(WorkbenchError, match="TMJ centre"):
        face_for(REST, np.array([np.nan, 0, 0]))


def test_compiled_and_matrix_paths_agree_and_unsorted_meshes_work(face):
    mesh, w = face
    assert w.sorted
    anim = make_animation(n=5, seed=4)
    fast = deform(w, anim.displacements(), anim.tmj)
    slow = deform(w, anim.displacements(), anim.tmj, compiled=False)
    np.testing.assert_allclose(fast, slow, atol=1e-4)
    # the same face with its vertices in the fitted mesh's own order (not sorted by group)
    from analysis.animation.regions import face_weights
    raw = fm.prepare_face(REST)
    w_raw = face_weights(raw, CENTRE)
    assert not w_raw.sorted
    frames = deform(w_raw, anim.displacements(), anim.tmj)
    pos = {tuple(np.round(v, 6)) for v in raw.vertices[:50]}
    index = {tuple(np.round(v, 6)): i for i, v in enumerate(mesh.vertices)}
    for i, v in enumerate(raw.vertices[:50]):
        np.testing.assert_allclose(frames[:, i], fast[:, index[tuple(np.round(v, 6))]], atol=1e-4)
    assert len(pos) == 50


def test_deformer_steps_like_deform(face):
    from analysis.animation.deform import Deformer
    _, w = face
    anim = make_animation(n=6, seed=2)
    rows = np.stack([anim.tmj.rotation_angle, anim.tmj.ty, anim.tmj.tz], axis=1)
    frames = deform(w, anim.displacements(), anim.tmj)
    step = Deformer(w)
    for k in (1, 3, 5):
        np.testing.assert_allclose(step(anim.displacements()[k], rows[k]), frames[k], atol=1e-5)
    with pytest.raises(WorkbenchError, match="a frame takes"):
        step(np.zeros((3, 3)), rows[0])


def test_every_call_gives_the_same_bits(face):
    """The kernel on arrays as they come (a Deformer step, one frame, frames, into out=)
    and the long way round (other dtypes and layouts, lists, a TMJMotion) agree to the bit."""
    from analysis.animation.deform import Deformer
    mesh, w = face
    anim = make_animation(n=7, seed=5)
    disp = anim.displacements()
    rows = np.stack([anim.tmj.rotation_angle, anim.tmj.ty, anim.tmj.tz], axis=1)
    frames = np.array(deform(w, disp, anim.tmj))
    np.testing.assert_array_equal(deform(w, disp, rows), frames)
    out = np.full((7, 3, mesh.n_vertices), np.nan, dtype=np.float32)
    np.testing.assert_array_equal(deform(w, disp, rows, out=out), frames)
    np.testing.assert_array_equal(out.transpose(0, 2, 1), frames)
    np.testing.assert_array_equal(deform(w, disp[::2], rows[::2]), frames[::2])     # strided
    step = Deformer(w)
    for k in range(7):
        np.testing.assert_array_equal(deform(w, disp[k], rows[k]), frames[k])
        np.testing.assert_array_equal(deform(w, disp[k:k + 1], rows[k:k + 1]), frames[k:k + 1])
        np.testing.assert_array_equal(step(disp[k], rows[k]), frames[k])
    np.testing.assert_array_equal(step(disp[3].tolist(), rows[3].tolist()), frames[3])
    np.testing.assert_array_equal(step(disp[4].astype(np.float32), rows[4]), deform(
        w, disp[4].astype(np.float32).astype(float), rows[4]))
    np.testing.assert_array_equal(step(np.asfortranarray(disp[2]), rows[2]), frames[2])
    assert step.vertices.shape == (mesh.n_vertices, 3)
    np.testing.assert_array_equal(step.vertices, frames[2])


def test_bad_calls_are_said_on_every_path(face):
    from analysis.animation.deform import Deformer
    mesh, w = face
    n = mesh.n_vertices
    with pytest.raises(WorkbenchError, match="frames"):
        deform(w, np.zeros((4, 3)), np.zeros((2, 3)))
    with pytest.raises(WorkbenchError, match="out must be"):
        deform(w, np.zeros((2, 4, 3)), np.zeros((2, 3)), out=np.empty((2, 3, n + 1), np.float32))
    with pytest.raises(WorkbenchError, match="out must be"):
        deform(w, np.zeros((2, 4, 3)), np.zeros((2, 3)), out=np.empty((2, 3, n)))      # float64
    with pytest.raises(WorkbenchError, match="out must be"):
        deform(w, np.zeros((4, 3)), np.zeros(3), out=np.empty((2, 3, n), np.float32))
    with pytest.raises(WorkbenchError, match="displacements"):
        deform(w, np.zeros((2, 4, 2)), np.zeros((2, 3)))
    step = Deformer(w)
    with pytest.raises(WorkbenchError, match="a frame takes"):
        step(np.zeros((4, 3)), np.zeros(2))


def test_deformer_without_the_compiled_path(face):
    """Unsorted vertices (no compiled path): the Deformer steps by the matrix product."""
    from analysis.animation.deform import Deformer
    from analysis.animation.regions import face_weights
    w_raw = face_weights(fm.prepare_face(REST), CENTRE)
    anim = make_animation(n=3, seed=1)
    rows = np.stack([anim.tmj.rotation_angle, anim.tmj.ty, anim.tmj.tz], axis=1)
    frames = deform(w_raw, anim.displacements(), anim.tmj)
    step = Deformer(w_raw)
    np.testing.assert_allclose(step(anim.displacements()[2], rows[2]), frames[2], atol=1e-5)


def test_padded_rows():
    from analysis.animation.deform import _row_stride
    for n in (1, 15, 16, 2102, 47098, 1024 * 16):
        m = _row_stride(n)
        assert n <= m < n + 1040 and m % 16 == 0 and (4 * m) % 4096 == 576
