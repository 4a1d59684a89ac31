"""Regions of the face and their weights (Section 4.4, Eqs. 8-11), computed once per mesh.

- **Jaw region**: below the plane through the TMJ rotation axis (the x axis through
  ``C(t0)``) and the mouth corners, lower lip included. Across the mouth (between the
  inner lip corners) the cut follows the mouth line, midway between the inner lip
  contours, so the lower lip is in the jaw region and the upper lip is not, wherever
  the plane passes. The canonical mask has no neck: its lower outline is the jaw's lower
  bound. The weight is 1 below the cut and 0 above; with ``band > 0`` it is blended
  harmonically (graph Laplacian) across the cut on the cheeks, outside both lip
  regions, so the skin stretches over a few triangles instead of one.
- **Upper and lower lip regions**: the vertices above and below the same cut, each
  deformed by its spheroid model. The internal spheroid (Eq. 8) is centred between the
  mouth corners P2 and P2b, its major axis through them (``a`` half their distance),
  ``b_i`` such that P_i lies on it (the distance from the major axis to P_i, exactly so
  when P_i is in the midsagittal plane of the corners); the external one scaled by
  ``F_i``, with ``F1`` putting the nose base (columella-labial junction) on it and
  ``F3`` the point halfway between the labiomental cleft and the chin tip (P4).
  ``S_i`` is the left side of Eq. 8 at a vertex, ``R_i`` the fall-off of Eq. 11,
  ``D_i`` the interpolation factor of Eq. 10; the displacement is Eq. 9,
  ``R_i [D_i dP2 + (1 - D_i) dP_i]``, with P2b standing for P2 on the speaker's right.

:class:`FaceWeights` holds all of it per vertex; :func:`face_weights` computes it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from analysis.animation.face_mesh import FaceMesh, MARKER_NAMES
from analysis.errors import WorkbenchError

UPPER_SOURCES = ("P1", "P2", "P2b")
"""The markers driving the upper region (columns of ``FaceWeights.lips_upper``)."""
LOWER_SOURCES = ("P3", "P2", "P2b")
"""The markers driving the lower region (columns of ``FaceWeights.lips_lower``): their
displacements relative to the jaw."""


@dataclass(frozen=True)
class Spheroid:
    """An internal spheroid of Eq. 8 and its external scale.

    Attributes
    ----------
    centre : (3,) ndarray
        The mouth centre, midpoint of P2 and P2b at rest (head frame, mm).
    axis : (3,) ndarray
        Unit direction of the major axis, from P2b to P2.
    a : float
        Semi-major axis, half the distance between the corners, mm.
    b : float
        Semi-minor axis, mm.
    F : float
        Scale of the external spheroid.
    """

    centre: np.ndarray
    axis: np.ndarray
    a: float
    b: float
    F: float

    def S(self, points: np.ndarray) -> np.ndarray:
        """Left side of Eq. 8 at points ``(..., 3)``: 1 on the internal spheroid, F^2 on the external."""
        d = np.asarray(points, dtype=float) - self.centre
        along = d @ self.axis
        across2 = np.sum(d * d, axis=-1) - along ** 2
        return along ** 2 / self.a ** 2 + across2 / self.b ** 2

    def R(self, points: np.ndarray) -> np.ndarray:
        """Fall-off factor of Eq. 11: 1 on the internal spheroid, 0 at its centre and
        on or beyond the external one."""
        return falloff(self.S(points), self.F)


def falloff(S: np.ndarray, F: float) -> np.ndarray:
    """Eq. 11: ``cos((1 - S) pi/2)`` inside (S < 1), ``cos((S - 1)/(F^2 - 1) pi/2)`` outside,
    0 beyond the external spheroid (``S >= F^2``)."""
    S = np.asarray(S, dtype=float)
    inside = np.cos((1.0 - np.clip(S, 0.0, 1.0)) * np.pi / 2)
    outside = np.cos(np.clip((S - 1.0) / (F * F - 1.0), 0.0, 1.0) * np.pi / 2)
    return np.where(S < 1.0, inside, np.where(S >= F * F, 0.0, outside))


def interpolation_factor(d2: np.ndarray, di: np.ndarray) -> np.ndarray:
    """Eq. 10: ``D = [cos(d2 / (d2 + di) pi) + 1] / 2`` (1 at P2, 0 at P_i)."""
    d2, di = np.asarray(d2, dtype=float), np.asarray(di, dtype=float)
    return (np.cos(d2 / np.maximum(d2 + di, 1e-12) * np.pi) + 1.0) / 2.0


@dataclass(frozen=True)
class FaceWeights:
    """Everything the face deformation needs, per vertex of one rest mesh.

    Attributes
    ----------
    rest : (n, 3) ndarray
        The vertices at rest, head frame, mm.
    faces : (m, 3) int ndarray
    centre : (3,) ndarray
        The TMJ centre at rest ``C(t0)``.
    jaw : (n,) ndarray
        Jaw weight in [0, 1]: 1 moves rigidly with the TMJ.
    upper : (n,) bool ndarray
        Above the cut (upper lip region); the others are in the lower region.
    right : (n,) bool ndarray
        On the speaker's right of the mouth centre, where P2b stands for P2.
    S_upper, R_upper, D_upper, S_lower, R_lower, D_lower : (n,) ndarray
        Eqs. 8, 11 and 10 for each spheroid at every vertex (R and D of the other
        region are still computed; the lip coefficients use each vertex's own region).
    lips_upper, lips_lower : (n, 3) ndarray
        Eq. 9 as coefficients of the displacements of :data:`UPPER_SOURCES` and
        :data:`LOWER_SOURCES`: ``R_i (1 - D_i)`` for P_i and ``R_i D_i`` for the corner
        on the vertex's side; zero outside the region. A vertex with a nonzero lower
        coefficient has jaw weight 1 and one with an upper coefficient jaw weight 0
        (the cheek band is outside both spheroids), which :mod:`deform` relies on.
    markers : (5,) int ndarray
        Vertices of P1, P2, P3, P4, P2b.
    marker_rest : (5, 3) ndarray
    upper_spheroid, lower_spheroid : Spheroid
    basis : (12, n) float32 ndarray
        The same, arranged so that a frame is one matrix product (:mod:`deform`).
    group : (n,) int8 ndarray
        What moves a vertex: 0 nothing, 1 the jaw alone, 2 and 3 the upper region left
        and right of the mouth centre (P1 and P2, P1 and P2b), 4 and 5 the lower region
        (P3 and P2, P3 and P2b; with the jaw). When it is non-decreasing (a mesh from
        :func:`analysis.animation.face.face_for`, sorted so) :mod:`deform` takes its
        compiled path over contiguous groups.
    columns : (6, n) float32 ndarray
        x, y, z at rest, jaw weight, Eq. 9 coefficient of the vertex's own lip marker
        ``R_i (1 - D_i)`` and of its corner ``R_i D_i``: the compiled path's input.
    """

    rest: np.ndarray
    faces: np.ndarray
    centre: np.ndarray
    jaw: np.ndarray
    upper: np.ndarray
    right: np.ndarray
    S_upper: np.ndarray
    R_upper: np.ndarray
    D_upper: np.ndarray
    S_lower: np.ndarray
    R_lower: np.ndarray
    D_lower: np.ndarray
    lips_upper: np.ndarray
    lips_lower: np.ndarray
    markers: np.ndarray
    marker_rest: np.ndarray
    upper_spheroid: Spheroid
    lower_spheroid: Spheroid
    basis: np.ndarray
    group: np.ndarray
    columns: np.ndarray

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return len(self.rest)

    @cached_property
    def sorted(self) -> bool:
        """Whether the vertices come in :attr:`group` order (the compiled path applies)."""
        return bool(np.all(np.diff(self.group) >= 0))

    @cached_property
    def starts(self) -> np.ndarray:
        """``(7,)`` first vertex of each group and the end, for sorted vertices."""
        return np.searchsorted(self.group, np.arange(7), side="left").astype(np.int64)

    @property
    def marker_jaw(self) -> np.ndarray:
        """Jaw weights at P1, P2, P3, P4, P2b, ``(5,)``."""
        return self.jaw[self.markers]


def spheroids(marker_rest: np.ndarray, nose_base: np.ndarray, cleft: np.ndarray
              ) -> tuple[Spheroid, Spheroid]:
    """The upper and lower spheroids of Eq. 8 from the rest markers.

    Parameters
    ----------
    marker_rest : (5, 3) ndarray
        P1, P2, P3, P4, P2b at rest.
    nose_base : (3,) ndarray
        The columella-labial junction: on the upper external spheroid (F1).
    cleft : (3,) ndarray
        The labiomental cleft: the point halfway between it and P4 is on the lower
        external spheroid (F3).

    Returns
    -------
    upper, lower : Spheroid
    """
    p1, p2, p3, p4, p2b = np.asarray(marker_rest, dtype=float)
    centre = 0.5 * (p2 + p2b)
    axis = p2 - p2b
    a = 0.5 * float(np.linalg.norm(axis))
    if a <= 0:
        raise WorkbenchError("the mouth corners P2 and P2b coincide at rest")
    axis = axis / (2 * a)

    def make(p: np.ndarray, limit: np.ndarray, name: str, fname: str) -> Spheroid:
        d = p - centre
        along = float(d @ axis)
        across2 = float(d @ d) - along ** 2
        if across2 <= 0 or abs(along) >= a:
            raise WorkbenchError(f"{name} at rest is not between the mouth corners")
        b = float(np.sqrt(across2 / (1.0 - along ** 2 / a ** 2)))     # P_i on the spheroid
        s = Spheroid(centre, axis, a, b, 1.0)
        F2 = float(s.S(limit))
        if F2 <= 1.0:
            raise WorkbenchError(f"{fname} is inside the {name} spheroid: its region would be empty")
        return Spheroid(centre, axis, a, b, float(np.sqrt(F2)))

    upper = make(p1, np.asarray(nose_base, float), "P1", "the nose base")
    lower = make(p3, 0.5 * (np.asarray(cleft, float) + p4), "P3", "the cleft-chin midpoint")
    return upper, lower


def jaw_cut(mesh: FaceMesh, centre: np.ndarray) -> np.ndarray:
    """Signed distance-like value of each vertex to the jaw cut, ``(n,)``: > 0 above.

    The plane through the TMJ axis (x through `centre`) and the mouth corners; between
    the inner lip corners, the height above the mouth line (the mean of the two inner
    lip contours), so the lower lip is below and the upper lip above.
    """
    v = mesh.vertices
    c = np.asarray(centre, dtype=float)
    corners = 0.5 * (v[mesh.landmarks["P2"]] + v[mesh.landmarks["P2b"]])
    n = np.cross(np.array([1.0, 0.0, 0.0]), corners - c)
    n = -n if n[1] < 0 else n
    n /= np.linalg.norm(n)
    f = (v - c) @ n
    if len(mesh.upper_lip) > 2:
        up, lo = v[mesh.upper_lip], v[mesh.lower_lip]
        lo_x, hi_x = up[[0, -1], 0].min(), up[[0, -1], 0].max()
        iu, il = np.argsort(up[:, 0]), np.argsort(lo[:, 0])
        line = 0.5 * (np.interp(v[:, 0], up[iu, 0], up[iu, 1])
                      + np.interp(v[:, 0], lo[il, 0], lo[il, 1]))
        span = (v[:, 0] > lo_x) & (v[:, 0] < hi_x)
        f = np.where(span, (v[:, 1] - line) * n[1], f)
        f[mesh.upper_lip] = np.maximum(f[mesh.upper_lip], 1e-6)      # corners: upper
        f[mesh.lower_lip[1:-1]] = np.minimum(f[mesh.lower_lip[1:-1]], -1e-6)
    return f


def _harmonic_blend(mesh: FaceMesh, values: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Replace `values` at the `free` vertices by the harmonic interpolation of the rest."""
    if not free.any():
        return values
    e, _ = mesh.edges()
    n = mesh.n_vertices
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                        shape=(n, n)).tocsr()
    lap = sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj
    fi, fx = np.where(free)[0], np.where(~free)[0]
    a = lap[fi][:, fi].tocsc()
    rhs = -lap[fi][:, fx] @ values[fx]
    out = values.copy()
    out[fi] = spla.spsolve(a, rhs)
    return np.clip(out, 0.0, 1.0)


def face_weights(mesh: FaceMesh, tmj_centre: np.ndarray, *, band: float = 6.0) -> FaceWeights:
    """Regions and weights of Section 4.4 for a fitted mesh.

    Parameters
    ----------
    mesh : FaceMesh
        Opened and fitted (:func:`analysis.animation.face_mesh.prepare_face`): its
        landmark vertices are the rest markers.
    tmj_centre : (3,) ndarray
        ``C(t0)``, head frame, mm.
    band : float
        Half-width in mm of the cheek band over which the jaw weight goes from 1 to 0
        (0: the paper's hard region).

    Returns
    -------
    FaceWeights
    """
    v = np.asarray(mesh.vertices, dtype=float)
    c = np.asarray(tmj_centre, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise WorkbenchError(f"the TMJ centre must be a finite point (3,), got {c!r}")
    markers = mesh.marker_vertices()
    mrest = v[markers]
    up_s, lo_s = spheroids(mrest, v[mesh.landmarks["nose_base"]], v[mesh.landmarks["cleft"]])
    cut = jaw_cut(mesh, c)
    upper = cut >= 0
    upper[markers[[1, 4]]] = True                # the corners belong to the upper region
    jaw = (~upper).astype(float)
    S_u, S_l = up_s.S(v), lo_s.S(v)
    R_u, R_l = falloff(S_u, up_s.F), falloff(S_l, lo_s.F)
    if band > 0:
        free = (np.abs(cut) < band) & (R_u == 0) & (R_l == 0)
        free[markers] = False
        jaw = _harmonic_blend(mesh, jaw, free)
    p1, p2, p3, _, p2b = mrest
    right = (v - up_s.centre) @ up_s.axis < 0
    d2 = np.where(right, np.linalg.norm(v - p2b, axis=1), np.linalg.norm(v - p2, axis=1))
    D_u = interpolation_factor(d2, np.linalg.norm(v - p1, axis=1))
    D_l = interpolation_factor(d2, np.linalg.norm(v - p3, axis=1))

    def eq9(R: np.ndarray, D: np.ndarray, region: np.ndarray) -> np.ndarray:
        k = np.zeros((len(v), 3))
        k[:, 0] = R * (1 - D)
        k[:, 1] = np.where(right, 0.0, R * D)
        k[:, 2] = np.where(right, R * D, 0.0)
        return np.where(region[:, None], k, 0.0)

    lips_upper, lips_lower = eq9(R_u, D_u, upper), eq9(R_l, D_l, ~upper)
    basis = np.concatenate([v, jaw[:, None] * v[:, 1:], lips_upper, lips_lower, jaw[:, None]],
                           axis=1).astype(np.float32)
    group = np.zeros(len(v), dtype=np.int8)
    in_up, in_lo = np.abs(lips_upper).sum(axis=1) > 0, np.abs(lips_lower).sum(axis=1) > 0
    group[(jaw > 0) & ~in_lo] = 1
    group[in_up] = np.where(right[in_up], 3, 2)
    group[in_lo] = np.where(right[in_lo], 5, 4)
    own = np.where(in_up, lips_upper[:, 0], lips_lower[:, 0])
    corner = np.where(in_up, lips_upper[:, 1] + lips_upper[:, 2], lips_lower[:, 1] + lips_lower[:, 2])
    soa = np.stack([v[:, 0], v[:, 1], v[:, 2], jaw, own, corner]).astype(np.float32)
    return FaceWeights(rest=v, faces=np.asarray(mesh.faces), centre=c, jaw=jaw, upper=upper,
                       right=right, S_upper=S_u, R_upper=R_u, D_upper=D_u, S_lower=S_l,
                       R_lower=R_l, D_lower=D_l, lips_upper=lips_upper,
                       lips_lower=lips_lower, markers=markers, marker_rest=mrest,
                       upper_spheroid=up_s, lower_spheroid=lo_s,
                       basis=np.ascontiguousarray(basis.T), group=group,
                       columns=np.ascontiguousarray(soa))


def permuted(weights: FaceWeights, order: np.ndarray) -> FaceWeights:
    """The weights of the same mesh with its vertices reordered (new k is old ``order[k]``,
    as :func:`analysis.animation.face_mesh.permute`)."""
    order = np.asarray(order, dtype=np.int64)
    new_of = np.empty_like(order)
    new_of[order] = np.arange(len(order))
    per_vertex = {name: getattr(weights, name)[order] for name in (
        "rest", "jaw", "upper", "right", "S_upper", "R_upper", "D_upper", "S_lower", "R_lower",
        "D_lower", "lips_upper", "lips_lower", "group")}
    return replace(weights, **per_vertex, faces=new_of[weights.faces].astype(np.int32),
                   markers=new_of[weights.markers],
                   basis=np.ascontiguousarray(weights.basis[:, order]),
                   columns=np.ascontiguousarray(weights.columns[:, order]))


__all__ = ["FaceWeights", "Spheroid", "UPPER_SOURCES", "LOWER_SOURCES", "face_weights", "falloff",
           "interpolation_factor", "jaw_cut", "permuted", "spheroids", "MARKER_NAMES"]
