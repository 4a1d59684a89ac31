"""The face mesh: loading, the opened mouth, refinement and the fit to the rest markers."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from analysis.animation import face_mesh as fm
from analysis.errors import WorkbenchError
from tests._face_helpers import REST


def _area(v, f):
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def _directed_edges(f):
    return f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def test_canonical_mesh_loads_in_mm_with_head_frame_axes():
    m = fm.load_canonical()
    assert m.vertices.shape == (468, 3) and m.faces.shape == (898, 3)
    width = np.ptp(m.vertices[:, 0])
    assert 140 < width < 170                                     # a face, in mm
    v = m.vertices
    assert v[m.landmarks["P2"], 0] > 0 > v[m.landmarks["P2b"], 0]   # P2 on the speaker's left
    assert v[4, 2] == v[:, 2].max()                              # the nose tip looks along +z
    assert v[m.landmarks["P1"], 1] > v[m.landmarks["P3"], 1] > v[m.landmarks["P4"], 1]
    normals = np.cross(v[m.faces[:, 1]] - v[m.faces[:, 0]], v[m.faces[:, 2]] - v[m.faces[:, 0]])
    assert np.mean(normals[:, 2] > 0) > 0.95                     # counter-clockwise from outside
    assert ((m.uv >= 0) & (m.uv <= 1)).all() and np.ptp(m.uv[:, 0]) > 0.5


def test_bad_obj_is_a_clear_error(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nf 1 2 3 4\n")
    with pytest.raises(WorkbenchError, match="triangles"):
        fm.load_canonical(p)
    with pytest.raises(WorkbenchError, match="cannot read"):
        fm.load_canonical(tmp_path / "missing.obj")


def test_lip_contours_bound_the_mouth_and_no_triangle_crosses_it():
    closed = fm.load_canonical()
    opened = fm.open_mouth(closed, gap=None)
    assert len(closed.faces) - len(opened.faces) == 2 * (len(fm.UPPER_INNER) - 1) - 2
    v = opened.vertices
    up, lo = opened.upper_lip, opened.lower_lip
    # the contours: same corners, the lateral-most points of the mouth, upper above lower
    assert up[0] == lo[0] and up[-1] == lo[-1]
    assert np.all(np.diff(v[up, 0]) > 0) and np.all(np.diff(v[lo, 0]) > 0)
    assert np.all(v[up[1:-1], 1] > v[lo[1:-1], 1])
    # the mouth is a hole bounded exactly by the two contours
    edges, counts = opened.edges()
    loop = np.concatenate([up, lo[::-1][1:]])
    ring = {tuple(sorted(p)) for p in zip(loop[:-1], loop[1:])}
    boundary = {tuple(e) for e in edges[counts == 1]}
    assert ring <= boundary
    in_ring = np.isin(edges, loop).all(axis=1) & (counts == 1)
    assert in_ring.sum() == len(ring)
    # no remaining triangle joins the two lips: none has a vertex inside each contour
    inner_up, inner_lo = np.isin(opened.faces, up[1:-1]), np.isin(opened.faces, lo[1:-1])
    assert not (inner_up.any(axis=1) & inner_lo.any(axis=1)).any()
    assert not np.isin(opened.faces, loop).all(axis=1).any()
    # what was removed is the strip filling the opening, seen from the front
    from analysis.animation.render import _inside_polygon
    kept = set(map(tuple, opened.faces))
    removed = np.array([f for f in map(tuple, closed.faces) if f not in kept])
    assert _inside_polygon(v[removed].mean(axis=1)[:, :2], v[loop, :2]).all()


def test_lips_closed_at_rest_with_the_gap_asked_and_corners_fixed():
    closed = fm.load_canonical()
    m = fm.open_mouth(closed, gap=0.4)
    v = m.vertices
    d = v[m.upper_lip[1:-1]] - v[m.lower_lip[1:-1]]
    np.testing.assert_allclose(d, np.tile([0.0, 0.4, 0.0], (len(d), 1)), atol=1e-9)
    np.testing.assert_allclose(v[m.upper_lip[[0, -1]]], closed.vertices[m.upper_lip[[0, -1]]])
    far = np.linalg.norm(closed.vertices - fm.mouth_centre(closed), axis=1) > 60
    np.testing.assert_array_equal(v[far], closed.vertices[far])


@pytest.mark.parametrize("radius", [30.0, np.inf])
def test_refinement_is_conforming_and_keeps_the_surface(radius):
    m = fm.open_mouth(fm.load_canonical())
    r = fm.refine(m, fm.mouth_centre(m), radius, levels=2)
    assert r.n_vertices > 3 * m.n_vertices if np.isinf(radius) else r.n_vertices > m.n_vertices + 500
    np.testing.assert_array_equal(r.vertices[:m.n_vertices], m.vertices)
    assert abs(_area(r.vertices, r.faces).sum() - _area(m.vertices, m.faces).sum()) < 1e-6
    # every edge in one or two faces, oriented oppositely in the two: no hanging vertex
    de = _directed_edges(r.faces)
    assert len(np.unique(de, axis=0)) == len(de)
    edges, counts = r.edges()
    assert counts.max() == 2
    interior = {tuple(e) for e in edges[counts == 2]}
    directed = set(map(tuple, de))
    assert all((b, a) in directed for a, b in interior)
    # boundary: closed chains (two boundary edges at every boundary vertex)
    b = edges[counts == 1]
    assert np.all(np.bincount(b.ravel())[np.unique(b)] == 2)
    # lip contours still bound the mouth, with the new midpoints in them
    fm._check_mouth(r)
    assert len(r.upper_lip) == 4 * (len(m.upper_lip) - 1) + 1
    if not np.isinf(radius):
        far = np.linalg.norm(m.vertices - fm.mouth_centre(m), axis=1) > radius + 40
        far_faces = far[m.faces].all(axis=1)
        kept = set(map(tuple, r.faces))
        assert all(tuple(f) in kept for f in m.faces[far_faces])


def test_fitted_markers_are_exactly_on_the_mesh():
    mesh = fm.prepare_face(REST)
    idx = mesh.marker_vertices()
    want = fm._five_markers(REST)
    np.testing.assert_allclose(mesh.vertices[idx], want, atol=1e-9)
    # the correction is local: far from the markers the mesh is the similarity image
    base = fm.refine(fm.open_mouth(fm.load_canonical()), fm.mouth_centre(fm.open_mouth(fm.load_canonical())), 30.0, levels=2)
    s, R, t = fm.similarity_fit(base.vertices[idx], want)
    sim = s * base.vertices @ R.T + t
    far = np.min(np.linalg.norm(sim[:, None] - sim[idx][None], axis=-1), axis=1) > 15.0
    assert far.sum() > 400
    np.testing.assert_allclose(mesh.vertices[far], sim[far], atol=1e-9)
    assert 0.8 < s < 1.2


def test_similarity_fit_recovers_a_known_transform():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 3))
    a = 0.4
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    y = 1.7 * x @ R.T + [1.0, -2.0, 3.0]
    s, R2, t = fm.similarity_fit(x, y)
    assert s == pytest.approx(1.7) and np.allclose(R2, R) and np.allclose(t, [1, -2, 3])


def test_rest_markers_must_be_finite():
    mesh = fm.open_mouth(fm.load_canonical())
    bad = REST.copy()
    bad[0, 0] = np.nan
    with pytest.raises(WorkbenchError, match="finite"):
        fm.fit_to_markers(mesh, bad)
    with pytest.raises(WorkbenchError):
        fm.fit_to_markers(replace(mesh), REST[:3])
