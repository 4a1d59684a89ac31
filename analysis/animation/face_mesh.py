"""The synthetic face: MediaPipe's canonical face mesh, opened, refined and fitted.

The mesh (``resources/face-mesh/``, Apache-2.0, see its NOTICE) comes closed: a strip
of triangles joins the inner contours of the lips. Preparing it for the face
manipulation of Section 4.4 takes four steps, each a function on a :class:`FaceMesh`:

1. :func:`load_canonical`: the OBJ in millimetres, axes as the head frame (x towards
   the speaker's left, y up, z forward; the canonical model already has them);
2. :func:`open_mouth`: the triangles between the lips removed, the inner lip contours
   kept as two vertex loops from corner to corner, and the lips closed at rest (the
   canonical lips are about 5 mm apart: they are brought together, leaving `gap` mm,
   by a smooth local correction);
3. :func:`refine`: midpoint subdivision of the triangles near the mouth, with the
   neighbours split so that no edge carries a hanging vertex (red-green refinement);
4. :func:`fit_to_markers`: a similarity transform of the mesh's landmark vertices onto
   the speaker's rest markers, then a smooth local correction that puts each landmark
   exactly on its marker.

The two lips stay joined at the mouth corners (the corner vertex belongs to both
inner contours): the lips part along the contour between them, as a real mouth does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from analysis.errors import WorkbenchError
from analysis.markers import FACE_MARKERS

RESOURCES = Path(__file__).resolve().parents[2] / "resources" / "face-mesh"
CANONICAL_OBJ = RESOURCES / "canonical_face_model.obj"

UPPER_INNER = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308)
"""Inner contour of the upper lip, from the speaker's right corner (x < 0) to the left."""
LOWER_INNER = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308)
"""Inner contour of the lower lip, same corners and order."""
UPPER_OUTER = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291)
"""Outer (vermilion) contour of the upper lip."""
LOWER_OUTER = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291)
"""Outer (vermilion) contour of the lower lip."""

LANDMARKS = {
    "P1": 0,          # upper lip, midline of the vermilion border
    "P2": 291,        # mouth corner on the speaker's left (x > 0)
    "P3": 17,         # lower lip, midline of the vermilion border
    "P4": 199,        # chin: the most forward midline vertex below the cleft (pogonion)
    "P2b": 61,        # mouth corner on the speaker's right
    "nose_base": 2,   # subnasale, where the columella meets the upper lip
    "cleft": 18,      # labiomental cleft: the deepest midline vertex below the lower lip
}
"""Canonical vertices standing for the fiducial points of Fig. 2 and for the limits of
Section 4.4 (F1: nose base; F3: halfway between the cleft and the chin tip P4)."""

MARKER_NAMES = FACE_MARKERS


@dataclass(frozen=True)
class FaceMesh:
    """A triangle mesh of the face in the head frame (mm).

    Attributes
    ----------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int32 ndarray
        Counter-clockwise seen from outside (normals point out of the face).
    uv : (n, 2) float64 ndarray
        Texture coordinates of the canonical model (interpolated for new vertices).
    landmarks : dict of str to int
        Vertex indices of :data:`LANDMARKS`.
    upper_lip, lower_lip : (k,) int ndarray
        Inner lip contours from the right corner to the left one (both start and end
        at the same corner vertices); empty while the mouth is closed.
    lip_outline : (k,) int ndarray
        The outer (vermilion) contour of both lips as a closed polygon
        (:data:`UPPER_OUTER`, then :data:`LOWER_OUTER` back), for colouring the lips.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    landmarks: dict[str, int] = field(default_factory=dict)
    upper_lip: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    lower_lip: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    lip_outline: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return len(self.vertices)

    def marker_vertices(self) -> np.ndarray:
        """Indices of the vertices of P1, P2, P3, P4, P2b, ``(5,)``."""
        return np.array([self.landmarks[m] for m in MARKER_NAMES])

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Unique undirected edges ``(e, 2)`` (sorted pairs) and how many faces use each."""
        e = np.sort(self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        uniq, counts = np.unique(e, axis=0, return_counts=True)
        return uniq, counts


def load_canonical(path: str | Path = CANONICAL_OBJ) -> FaceMesh:
    """The canonical face mesh as shipped, in millimetres, mouth still closed.

    Parameters
    ----------
    path : str or Path
        A Wavefront OBJ with ``v``, ``vt`` and triangular ``f v/vt`` records (units cm).

    Returns
    -------
    FaceMesh
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise WorkbenchError(f"cannot read the face mesh: {exc.strerror}", path=path) from None
    v, vt, f = [], [], []
    try:
        for line in text.splitlines():
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                v.append([float(x) for x in parts[1:4]])
            elif parts[0] == "vt":
                vt.append([float(x) for x in parts[1:3]])
            elif parts[0] == "f":
                if len(parts) != 4:
                    raise ValueError("only triangles are supported")
                f.append([[int(x or 0) for x in (p.split("/") + ["0"])[:2]] for p in parts[1:]])
    except ValueError as exc:
        raise WorkbenchError(f"not a triangle mesh OBJ: {exc}", path=path) from None
    vertices = 10.0 * np.array(v, dtype=float)                      # cm -> mm
    f = np.array(f, dtype=np.int64) - 1
    if len(vertices) == 0 or len(f) == 0 or f[..., 0].min() < 0 or f[..., 0].max() >= len(vertices):
        raise WorkbenchError("the OBJ has no valid triangles", path=path)
    uv = np.zeros((len(vertices), 2))
    if len(vt) and f[..., 1].min() >= 0:
        uv[f[..., 0].ravel()] = np.array(vt, dtype=float)[f[..., 1].ravel()]
    missing = [k for k, i in LANDMARKS.items() if i >= len(vertices)]
    if max(UPPER_OUTER + LOWER_OUTER + UPPER_INNER + LOWER_INNER) >= len(vertices):
        missing.append("lip contours")
    if missing:
        raise WorkbenchError(f"the mesh lacks the canonical landmarks {missing}", path=path)
    return FaceMesh(vertices=vertices, faces=f[..., 0].astype(np.int32), uv=uv,
                    landmarks=dict(LANDMARKS),
                    lip_outline=np.concatenate([UPPER_OUTER, LOWER_OUTER[::-1][1:-1]]))


def wendland_correction(points: np.ndarray, controls: np.ndarray, displacements: np.ndarray,
                        radius: float) -> np.ndarray:
    """A smooth, local displacement field that moves each control point exactly.

    ``delta(x) = sum_j c_j phi(|x - p_j| / radius)`` with Wendland's compactly supported
    ``phi(q) = (1 - q)^4 (4 q + 1)`` (zero for ``q >= 1``, positive definite in 3D), the
    coefficients solved so that ``delta(p_j)`` equals the given displacements.

    Parameters
    ----------
    points : (n, 3) ndarray
        Where to evaluate the field.
    controls : (k, 3) ndarray
        Distinct control points.
    displacements : (k, 3) ndarray
        Wanted displacement at each control point.
    radius : float
        Support radius, mm: points farther than this from every control do not move.

    Returns
    -------
    (n, 3) ndarray
    """
    def phi(d: np.ndarray) -> np.ndarray:
        q = np.clip(d / radius, 0.0, 1.0)
        return (1.0 - q) ** 4 * (4.0 * q + 1.0)

    controls = np.asarray(controls, dtype=float)
    gram = phi(np.linalg.norm(controls[:, None] - controls[None], axis=-1))
    coef = np.linalg.solve(gram, np.asarray(displacements, dtype=float))
    return phi(np.linalg.norm(np.asarray(points, float)[:, None] - controls[None], axis=-1)) @ coef


def open_mouth(mesh: FaceMesh, *, gap: float = 0.4, radius: float = 12.0) -> FaceMesh:
    """Remove the triangles between the lips and close the lips at rest.

    The triangles removed are those whose three vertices all lie on the inner lip
    contours (:data:`UPPER_INNER`, :data:`LOWER_INNER`) with at least one on each lip:
    the strip that fills the mouth. What remains has a hole whose boundary is exactly
    the two contours; the function checks this, and that the upper contour lies above
    the lower one, and refuses a mesh where either fails.

    Parameters
    ----------
    mesh : FaceMesh
        The canonical mesh (:func:`load_canonical`).
    gap : float
        Distance left between facing inner-lip vertices at rest, mm (the lips are
        brought together by a smooth correction of support `radius` mm; the corners
        do not move). None leaves the canonical opening.
    radius : float

    Returns
    -------
    FaceMesh
        With `upper_lip` and `lower_lip` set.
    """
    up, lo = np.array(UPPER_INNER), np.array(LOWER_INNER)
    on_up, on_lo = np.isin(mesh.faces, up), np.isin(mesh.faces, lo)
    on_lip = on_up | on_lo
    strip = on_lip.all(axis=1) & on_up.any(axis=1) & on_lo.any(axis=1)
    faces = mesh.faces[~strip]
    opened = replace(mesh, faces=faces, upper_lip=up.copy(), lower_lip=lo.copy())
    _check_mouth(opened)
    if gap is None:
        return opened
    v = opened.vertices
    mid = 0.5 * (v[up[1:-1]] + v[lo[1:-1]])
    half = np.array([0.0, 0.5 * gap, 0.0])
    controls = np.concatenate([v[up[1:-1]], v[lo[1:-1]], v[up[[0, -1]]]])
    targets = np.concatenate([mid + half, mid - half, v[up[[0, -1]]]])
    moved = v + wendland_correction(v, controls, targets - controls, radius)
    return replace(opened, vertices=moved)


def _check_mouth(mesh: FaceMesh) -> None:
    """The hole's boundary is the two inner lip contours, the upper above the lower."""
    edges, counts = mesh.edges()
    boundary = {tuple(e) for e in edges[counts == 1]}
    loop = np.concatenate([mesh.upper_lip, mesh.lower_lip[::-1][1:]])
    lip_edges = {tuple(sorted(p)) for p in zip(loop[:-1], loop[1:])}
    if not lip_edges <= boundary:
        raise WorkbenchError("the face mesh's inner lip contours do not bound the mouth")
    v = mesh.vertices
    if not np.all(v[mesh.upper_lip[1:-1], 1] > v[mesh.lower_lip[1:-1], 1]):
        raise WorkbenchError("the face mesh's upper inner lip is not above the lower one")


def refine(mesh: FaceMesh, centre: np.ndarray, radius: float, *, levels: int = 1) -> FaceMesh:
    """Midpoint subdivision of the triangles near a point, keeping the mesh conforming.

    Each level splits every triangle with a vertex within `radius` of `centre` into four
    (edge midpoints); a neighbouring triangle with one split edge is halved, one with
    two or three split edges is split into four (its third edge split as well, repeated
    until stable), so every edge is split on both sides or on neither: no vertex hangs
    on an edge, and the boundary (outline, mouth) stays a closed chain.

    Parameters
    ----------
    mesh : FaceMesh
    centre : (3,) ndarray
        Head frame, mm (the mouth centre, say).
    radius : float
        mm; ``inf`` refines the whole mesh.
    levels : int
        Number of successive subdivisions.

    Returns
    -------
    FaceMesh
        The old vertices keep their indices; the lip contours include the new vertices
        on their edges.
    """
    for _ in range(int(levels)):
        mesh = _refine_once(mesh, np.asarray(centre, dtype=float), float(radius))
    return mesh


def _refine_once(mesh: FaceMesh, centre: np.ndarray, radius: float) -> FaceMesh:
    v, f = mesh.vertices, mesh.faces.astype(np.int64)
    n = len(v)
    near = np.linalg.norm(v - centre, axis=1) <= radius
    # face edges in order (0-1, 1-2, 2-0) as indices into the unique edge list
    fe = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 3, 2), axis=2)
    edges, inverse = np.unique(fe.reshape(-1, 2), axis=0, return_inverse=True)
    fe_idx = inverse.reshape(-1, 3)
    split = np.zeros(len(edges), dtype=bool)
    split[fe_idx[near[f].any(axis=1)].ravel()] = True
    while True:                                  # closure: 2 split edges -> split the third
        count = split[fe_idx].sum(axis=1)
        grow = count == 2
        if not grow.any():
            break
        split[fe_idx[grow].ravel()] = True
    mid_of = np.full(len(edges), -1, dtype=np.int64)
    mid_of[split] = n + np.arange(split.sum())
    e = edges[split]
    new_v = np.concatenate([v, 0.5 * (v[e[:, 0]] + v[e[:, 1]])])
    new_uv = np.concatenate([mesh.uv, 0.5 * (mesh.uv[e[:, 0]] + mesh.uv[e[:, 1]])])
    m = mid_of[fe_idx]                            # (faces, 3): midpoint of edge k or -1
    count = (m >= 0).sum(axis=1)
    keep = f[count == 0]
    a, b, c = f[count == 3].T
    mab, mbc, mca = m[count == 3].T
    red = np.concatenate([np.stack([a, mab, mca], 1), np.stack([mab, b, mbc], 1),
                          np.stack([mca, mbc, c], 1), np.stack([mab, mbc, mca], 1)])
    one = count == 1
    k = np.argmax(m[one] >= 0, axis=1)           # which edge is split; rotate it to edge 0-1
    fo = f[one]
    rows = np.arange(len(fo))
    p0, p1, p2 = fo[rows, k], fo[rows, (k + 1) % 3], fo[rows, (k + 2) % 3]
    mm = m[one][rows, k]
    green = np.concatenate([np.stack([p0, mm, p2], 1), np.stack([mm, p1, p2], 1)])
    faces = np.concatenate([keep, red, green]).astype(np.int32)

    def with_midpoints(loop: np.ndarray) -> np.ndarray:
        if len(loop) < 2:
            return loop
        pairs = np.sort(np.stack([loop[:-1], loop[1:]], 1), axis=1)
        pos = np.searchsorted(edges[:, 0] * (n + 1) + edges[:, 1], pairs[:, 0] * (n + 1) + pairs[:, 1])
        mids = mid_of[pos]
        out = np.stack([loop[:-1], mids], 1).ravel()
        out = np.append(out[out >= 0], loop[-1])
        return out

    return replace(mesh, vertices=new_v, faces=faces, uv=new_uv,
                   upper_lip=with_midpoints(mesh.upper_lip),
                   lower_lip=with_midpoints(mesh.lower_lip))


def permute(mesh: FaceMesh, order: np.ndarray) -> FaceMesh:
    """The same mesh with its vertices in a new order: new vertex k is old ``order[k]``.

    Faces, landmarks and lip contours are renumbered; the surface is unchanged.
    """
    order = np.asarray(order, dtype=np.int64)
    if sorted(order.tolist()) != list(range(mesh.n_vertices)):
        raise ValueError("order must be a permutation of the vertex indices")
    new_of = np.empty_like(order)
    new_of[order] = np.arange(len(order))
    return replace(mesh, vertices=mesh.vertices[order], uv=mesh.uv[order],
                   faces=new_of[mesh.faces].astype(np.int32),
                   landmarks={k: int(new_of[i]) for k, i in mesh.landmarks.items()},
                   upper_lip=new_of[mesh.upper_lip], lower_lip=new_of[mesh.lower_lip],
                   lip_outline=new_of[mesh.lip_outline])


def similarity_fit(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale, rotation and translation minimising ``sum |s R x + t - y|^2`` (Umeyama).

    Parameters
    ----------
    source, target : (k, 3) ndarray
        Corresponding points, ``k >= 3`` not collinear.

    Returns
    -------
    s : float
    R : (3, 3) ndarray
        A rotation (determinant +1).
    t : (3,) ndarray
    """
    x, y = np.asarray(source, float), np.asarray(target, float)
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    u, sv, vt = np.linalg.svd(yc.T @ xc)
    d = np.sign(np.linalg.det(u @ vt))
    dmat = np.diag([1.0, 1.0, d])
    R = u @ dmat @ vt
    s = float(np.trace(np.diag(sv) @ dmat) / np.sum(xc ** 2))
    return s, R, my - s * R @ mx


def fit_to_markers(mesh: FaceMesh, rest: np.ndarray, *, radius: float = 15.0) -> FaceMesh:
    """Fit the mesh to the speaker's markers at rest.

    A similarity transform (:func:`similarity_fit`) takes the landmark vertices of
    P1, P2, P3, P4, P2b to the markers in the least-squares sense; then a Wendland
    correction (:func:`wendland_correction`, support `radius` mm) moves each landmark
    exactly onto its marker, leaving the mesh unchanged farther than `radius` from them.

    Parameters
    ----------
    mesh : FaceMesh
    rest : (5, 3) ndarray
        P1, P2, P3, P4, P2b at rest, head frame, mm. A ``(4, 3)`` array (P1..P4) gets
        P2b as the mirror image of P2 in the plane ``x = 0``.
    radius : float

    Returns
    -------
    FaceMesh
    """
    rest = _five_markers(rest)
    idx = mesh.marker_vertices()
    s, R, t = similarity_fit(mesh.vertices[idx], rest)
    v = s * mesh.vertices @ R.T + t
    v = v + wendland_correction(v, v[idx], rest - v[idx], radius)
    return replace(mesh, vertices=v)


def _five_markers(rest: np.ndarray, mirror_x: float = 0.0) -> np.ndarray:
    rest = np.asarray(rest, dtype=float)
    if rest.shape == (4, 3):
        p2b = rest[1].copy()
        p2b[0] = 2.0 * mirror_x - p2b[0]
        rest = np.concatenate([rest, p2b[None]])
    if rest.shape != (5, 3) or not np.all(np.isfinite(rest)):
        raise WorkbenchError(f"rest markers must be finite (4, 3) or (5, 3) mm, got shape {rest.shape}")
    return rest


def mouth_centre(mesh: FaceMesh) -> np.ndarray:
    """Midpoint of the two mouth corners P2 and P2b, head frame, mm."""
    return 0.5 * (mesh.vertices[mesh.landmarks["P2"]] + mesh.vertices[mesh.landmarks["P2b"]])


def prepare_face(rest: np.ndarray, *, mesh: FaceMesh | None = None, levels: int = 2,
                 refine_radius: float = 30.0) -> FaceMesh:
    """The canonical mesh opened, refined around the mouth and fitted to `rest`.

    Parameters
    ----------
    rest : (4, 3) or (5, 3) ndarray
        Markers at rest (see :func:`fit_to_markers`).
    mesh : FaceMesh, optional
        An already opened mesh to refine and fit instead of the canonical one.
    levels : int
        Subdivision levels near the mouth.
    refine_radius : float
        mm, in the canonical mesh's scale.

    Returns
    -------
    FaceMesh
    """
    if mesh is None:
        mesh = open_mouth(load_canonical())
    if levels:
        mesh = refine(mesh, mouth_centre(mesh), refine_radius, levels=levels)
    return fit_to_markers(mesh, rest)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, ``(..., n, 3)`` for vertices ``(..., n, 3)``."""
    v = np.asarray(vertices)
    a, b, c = v[..., faces[:, 0], :], v[..., faces[:, 1], :], v[..., faces[:, 2], :]
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(v)
    for k in range(3):
        n[..., :, :] += _scatter(fn, faces[:, k], v.shape[-2])
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def _scatter(values: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """Sum ``values[..., j, :]`` into row ``index[j]`` of an ``(..., n, 3)`` array."""
    flat = values.reshape(-1, values.shape[-2], 3)
    out = np.empty((flat.shape[0], n, 3), dtype=values.dtype)
    for b in range(flat.shape[0]):
        for c in range(3):
            out[b, :, c] = np.bincount(index, weights=flat[b, :, c], minlength=n)
    return out.reshape(values.shape[:-2] + (n, 3))


def closest_vertex(mesh: FaceMesh, points: np.ndarray) -> np.ndarray:
    """Index of the mesh vertex nearest each point, ``(k,)``."""
    return cKDTree(mesh.vertices).query(np.asarray(points, float))[1]
