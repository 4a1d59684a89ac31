"""The centre of the temporomandibular joint at rest, C(t0) of Section 4.1.

The synthesis rotates the jaw about C(t0) and translates it (Eqs. 2-4), and
decouples the lower lip from the jaw with it (Eqs. 5-7); the paper "measured
[it] from the video". Here it comes from one of three sources:

- ``marked``: a person marks the point in front of the ear in both views at a
  frame of closed mouth; it is triangulated and taken into the head frame with
  that frame's head pose (:func:`tmj_centre_from_clicks`, :func:`mark_tmj_centre`);
- ``entered``: typed in the head frame (mm), e.g. from a cephalogram;
- ``estimated``: :func:`estimate_tmj_centre` from the chin's motion, when
  nothing was marked or entered.

How good the estimate can be
----------------------------
Under Eqs. 2-4 every C explains the chin P4 exactly: Eq. 3 gives whatever
translation is needed, so the centre that "best explains" P4's midsagittal
motion is not determined by the model. Fitting a circle to P4 (the centre that
needs the least translation) does not work either: an opening of about 11 mm
on a radius of about 100 mm bends the path by only 0.6 mm, less than the
joint's own slide (1-1.5 mm along the jaw), so the fitted centre lands metres
away or on the wrong side (measured on the simulator, seeds 0-2). What P4 does
measure well is the *direction* to the centre: for small rotations the chin
moves perpendicular to its radius, so C lies on the normal to P4's principal
direction of motion through its rest position (0.8-3 degrees from the truth
on the simulator, i.e. 1.5-5 mm at 100 mm). The *distance* along that normal cannot be measured from P4:
it is a prior, ``radius_mm`` (default 100 mm, an adult's condyle-to-chin
distance to within about 15 mm). Adding P3 (the intersection of the normals of
P4's and P3's motions, as for two points of one rigid body) is a measurement,
but the lower lip's own motion (protrusion, Section 4.2) pulls it 11-19 mm off
on the simulator; it is reported in the estimate's note as a check, not used.
``error_mm`` of an estimate is therefore the radius prior's spread combined
with the direction's uncertainty, about 15 mm, and a marked or entered centre
should be preferred whenever the synthesis matters. On the simulator (one
planted face, 103.3 mm from P4, so the 100 mm prior is nearly right) the
estimate misses by 3.7-6.3 mm (``benchmarks/eval_tmj.py``, demo and full
corpora, seeds 0-3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError

__all__ = ["TMJCentre", "SOURCES", "store_tmj_centre", "load_tmj_centre",
           "tmj_centre_from_clicks", "mark_tmj_centre", "estimate_tmj_centre",
           "tmj_centre_for", "RADIUS_PRIOR_MM", "RADIUS_SPREAD_MM"]

SOURCES = ("marked", "entered", "estimated")
RADIUS_PRIOR_MM = 100.0
"""Default distance from the TMJ centre to the chin marker P4 for an estimate, mm."""
RADIUS_SPREAD_MM = 15.0
"""How far a speaker's radius may be from :data:`RADIUS_PRIOR_MM`, mm (one spread)."""

_DOC_KIND, _DOC_NAME = "tmj", "centre"


@dataclass(frozen=True)
class TMJCentre:
    """The TMJ centre at rest, C(t0) of Section 4.1.

    Attributes
    ----------
    point : tuple of 3 float
        x, y, z in the head frame, mm. Eqs. 2-7 use y and z (the midsagittal plane).
    source : str
        ``'marked'`` (triangulated from both views), ``'entered'`` (typed in) or
        ``'estimated'`` (:func:`estimate_tmj_centre`).
    error_mm : float or None
        How far from the true centre it may be, mm: the triangulation's ray
        distance for a marked one, the estimate's uncertainty for an estimated
        one, None when not known (entered).
    frame : int or None
        The session frame it was marked at, or the rest frame an estimate used.
    note : str
        Anything a person should know (how it was found, its limits).
    """

    point: tuple[float, float, float]
    source: str
    error_mm: float | None
    frame: int | None
    note: str = ""

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise WorkbenchError(f"TMJ centre source must be one of {', '.join(SOURCES)}, "
                                 f"got {self.source!r}")
        try:
            p = tuple(float(v) for v in self.point)
        except (TypeError, ValueError):
            p = ()
        if len(p) != 3 or not all(math.isfinite(v) for v in p):
            raise WorkbenchError(f"TMJ centre must be 3 finite numbers (x, y, z in mm), "
                                 f"got {self.point!r}")
        object.__setattr__(self, "point", p)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the store document, and the database's ``tmj_centre``)."""
        record = asdict(self)
        record["point"] = list(self.point)
        record["units"] = "mm"
        record["frame_of_reference"] = "head"
        return record

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> "TMJCentre":
        """The inverse of :meth:`to_dict`."""
        try:
            return cls(point=tuple(record["point"]), source=record["source"],
                       error_mm=None if record.get("error_mm") is None else float(record["error_mm"]),
                       frame=None if record.get("frame") is None else int(record["frame"]),
                       note=str(record.get("note", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise WorkbenchError(f"stored TMJ centre is malformed: {exc!r}") from None

    def describe(self) -> str:
        """One line for a person: the point, where it came from, how good."""
        x, y, z = self.point
        how = f" ±{self.error_mm:.1f} mm" if self.error_mm is not None else ""
        at = f" at frame {self.frame}" if self.frame is not None else ""
        return f"({x:.1f}, {y:.1f}, {z:.1f}) mm, {self.source}{at}{how}"


def store_tmj_centre(store, centre: TMJCentre) -> None:
    """Store `centre` in the project (replacing any earlier one) and log it."""
    store.put_document(_DOC_KIND, _DOC_NAME, centre.to_dict())
    store.log("tmj", f"TMJ centre {centre.describe()}")


def load_tmj_centre(store) -> TMJCentre | None:
    """The stored TMJ centre (marked or entered), or None."""
    record = store.get_document(_DOC_KIND, _DOC_NAME)
    return None if record is None else TMJCentre.from_dict(record)


# -- marked in both views ----------------------------------------------------------------

def tmj_centre_from_clicks(uv: dict[str, Sequence[float]] | Sequence[Sequence[float]], cameras,
                           head_R: np.ndarray, head_t: np.ndarray, *,
                           frame: int | None = None) -> TMJCentre:
    """The TMJ centre from its image in two or more views at one frame.

    Parameters
    ----------
    uv : dict or sequence
        ``{view: (u, v)}`` or one ``(u, v)`` per camera of `cameras` in its order:
        distorted pixels, as a person clicks them.
    cameras : CameraGroup
        The calibrated views (world frame of the calibration).
    head_R, head_t : (3, 3), (3,) ndarray
        The head pose at that frame, ``world = head_R @ head + head_t`` (the
        ``head_R``, ``head_t`` arrays that reconstruct stores).
    frame : int, optional
        The session frame, recorded with the point.

    Returns
    -------
    TMJCentre
        ``source='marked'``, ``error_mm`` the RMS distance of the point from
        the views' rays (how well the two clicks agree).

    Raises
    ------
    WorkbenchError
        When a view is missing or a position is not finite, or the head pose is
        unknown at that frame.
    """
    from analysis.capture.headframe import to_head_frame
    from analysis.capture.triangulation import triangulate_with_residuals

    names = cameras.names
    if isinstance(uv, dict):
        missing = [n for n in names if n not in uv]
        if missing:
            raise WorkbenchError(f"TMJ centre: no position in view {', '.join(missing)}")
        obs = np.array([uv[n] for n in names], dtype=float)
    else:
        obs = np.asarray(uv, dtype=float)
    if obs.shape != (len(names), 2) or not np.isfinite(obs).all():
        raise WorkbenchError(f"TMJ centre: expected one finite (u, v) per view "
                             f"({', '.join(names)}), got {np.asarray(uv).tolist()!r}")
    R = np.asarray(head_R, dtype=float)
    t = np.asarray(head_t, dtype=float)
    if R.shape != (3, 3) or t.shape != (3,) or not (np.isfinite(R).all() and np.isfinite(t).all()):
        where = f" at frame {frame}" if frame is not None else ""
        raise WorkbenchError(f"TMJ centre: the head pose is unknown{where} "
                             "(too few helmet points); mark it at another frame")
    flat = cameras.undistort(obs[:, None, :])
    tri = triangulate_with_residuals(flat, cameras.P)
    world = tri.points[0]
    head = to_head_frame(world[None, None], R[None], t[None])[0, 0]
    return TMJCentre(point=tuple(head), source="marked", error_mm=float(tri.residual_mm[0]),
                     frame=frame, note=f"marked in {', '.join(names)}; reprojection "
                     f"{float(tri.residual_px[0]):.2f} px; Eqs. 2-7 use its y and z")


def mark_tmj_centre(session, store, frame: int, uv: dict[str, Sequence[float]]) -> TMJCentre:
    """:func:`tmj_centre_from_clicks` with the session's calibration and stored head pose.

    Raises
    ------
    WorkbenchError
        When the cameras are not calibrated, there are no trajectories (the head
        poses come from ``visemes reconstruct``), or `frame` is outside them.
    """
    from analysis.capture.reconstruct import load_cameras

    cameras = load_cameras(session, store)
    got = store.get_arrays("trajectories")
    if got is None or "head_R" not in got[0]:
        raise WorkbenchError("no head poses: run `visemes reconstruct` before marking the "
                             "TMJ centre", path=session.project_path)
    R, t = got[0]["head_R"], got[0]["head_t"]
    if not 0 <= frame < len(R):
        raise WorkbenchError(f"frame {frame} is outside the trajectories (0-{len(R) - 1})",
                             path=session.project_path)
    return tmj_centre_from_clicks(uv, cameras, R[frame], t[frame], frame=int(frame))


# -- estimated from the trajectories -------------------------------------------------------

def _principal_normal(points: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit normal (y > 0) to the principal direction of ``points - rest`` (n, 2), and
    how uncertain that direction is: the rms spread across the path over its length, rad."""
    d = points - rest
    _, s, vt = np.linalg.svd(d, full_matrices=False)
    along = vt[0]
    normal = np.array([-along[1], along[0]])
    if normal[0] < 0:
        normal = -normal
    spread = float(s[1]) / math.sqrt(len(points)) if len(s) > 1 else 0.0
    extent = max(float(np.ptp(d @ along)), 1e-9)
    return normal, math.atan(spread / extent)


def estimate_tmj_centre(head: np.ndarray, markers: Sequence[str], fps: float, *,
                        radius_mm: float = RADIUS_PRIOR_MM,
                        radius_spread_mm: float = RADIUS_SPREAD_MM,
                        rest_quantile: float = 0.05) -> TMJCentre:
    """An estimate of the TMJ centre at rest from the chin's midsagittal motion.

    Under the paper's model (Eqs. 2-4: rotation about C(t0), then a translation
    of the centre) the chin P4 moves, for small rotations, perpendicular to its
    radius. So:

    1. the rest position of P4 (mouth closed) is the median of the frames at
       the closed end of its principal direction of motion (the `rest_quantile`
       of frames least open; opening moves the chin down);
    2. C(t0) lies on the normal to that principal direction through the rest
       position, on the side of the head (y above the chin);
    3. its distance from P4 is `radius_mm`, a prior: the data cannot give it
       (see the module docstring: rotation and translation are confounded in
       Eqs. 2-4, and P4's path is too little curved to measure its radius);
    4. x is the mean x of the midsagittal markers (P1, P3, P4) at rest.

    Parameters
    ----------
    head : (n_frames, n_markers, 3) ndarray
        Head-frame trajectories, mm, NaN where missing.
    markers : sequence of str
        Names of the columns; P4 must be among them (P1, P3 help with x and the check).
    fps : float
        Frame rate (for the rest instant in the note).
    radius_mm : float
        Distance from the centre to P4 at rest, mm (Eq. 4's r4).
    radius_spread_mm : float
        How uncertain `radius_mm` is, mm.
    rest_quantile : float
        Share of the frames, least open, whose median is the rest position.

    Returns
    -------
    TMJCentre
        ``source='estimated'``; ``error_mm`` combines `radius_spread_mm` and the
        direction's uncertainty times the radius; ``frame`` the rest frame; the
        note gives the radius implied by P3's motion as a check, when P3 is there.

    Raises
    ------
    WorkbenchError
        When P4 is missing or fewer than 20 frames hold it, or it does not move.

    Examples
    --------
    >>> k = np.arange(200)
    >>> delta = 0.1 * (1 - np.cos(2 * np.pi * k / 50)) / 2      # jaw opening, rad
    >>> c, r, phi0 = np.array([-4.0, 10.0]), 100.0, np.radians(130)
    >>> head = np.zeros((200, 1, 3))
    >>> head[:, 0, 1] = c[0] + r * np.cos(phi0 + delta)
    >>> head[:, 0, 2] = c[1] + r * np.sin(phi0 + delta)
    >>> est = estimate_tmj_centre(head, ["P4"], 50.0)
    >>> est.source, round(float(np.linalg.norm(np.subtract(est.point, (0, -4, 10)))), 1)
    ('estimated', 4.2)

    The radius is right here (the prior is exact); the 4 mm are the direction:
    the chord of a 6-degree arc leans about 2 degrees off the tangent at rest.
    """
    head = np.asarray(head, dtype=float)
    markers = list(markers)
    if head.ndim != 3 or head.shape[2] != 3 or head.shape[1] != len(markers):
        raise WorkbenchError(f"trajectories must be (n_frames, {len(markers)}, 3), got {head.shape}")
    if "P4" not in markers:
        raise WorkbenchError("the TMJ centre is estimated from the chin P4, which the "
                             f"trajectories do not hold (markers: {', '.join(markers)})")
    if not radius_mm > 0:
        raise WorkbenchError(f"radius must be positive, got {radius_mm!r}")
    p4 = head[:, markers.index("P4"), :]
    ok = np.isfinite(p4).all(axis=1)
    if ok.sum() < 20:
        raise WorkbenchError(f"only {int(ok.sum())} frames hold P4: too few to estimate the "
                             "TMJ centre")
    frames = np.flatnonzero(ok)
    yz = p4[ok, 1:]
    _, _, vt = np.linalg.svd(yz - yz.mean(axis=0), full_matrices=False)
    opening = vt[0] if vt[0][0] < 0 else -vt[0]      # opening moves the chin down
    depth = (yz - yz.mean(axis=0)) @ opening
    closed = depth <= np.quantile(depth, rest_quantile)
    rest = np.median(yz[closed], axis=0)
    if float(np.ptp(depth)) < 1.0:
        raise WorkbenchError(f"the chin P4 moves only {float(np.ptp(depth)):.2f} mm: too little "
                             "to estimate the TMJ centre (mark or enter it)")
    normal, dtheta = _principal_normal(yz, rest)
    c_yz = rest + radius_mm * normal
    k_rest = int(frames[closed][np.argmin(np.linalg.norm(yz[closed] - rest, axis=1))])
    mid = [markers.index(m) for m in ("P1", "P3", "P4") if m in markers]
    x = float(np.nanmedian(head[frames[closed]][:, mid, 0]))
    error = math.hypot(radius_spread_mm, radius_mm * dtheta)
    note = (f"estimated from P4's motion ({len(frames)} frames): direction measured, "
            f"distance {radius_mm:g} mm assumed (not measurable from P4: rotation and "
            f"translation are confounded in Eqs. 2-4); rest at frame {k_rest} "
            f"({k_rest / fps:.2f} s)")
    if "P3" in markers:
        p3 = head[:, markers.index("P3"), 1:]
        both = ok & np.isfinite(p3).all(axis=1)
        closed3 = frames[closed][both[frames[closed]]]
        if both.sum() >= 20 and len(closed3):
            rest3 = np.median(p3[closed3], axis=0)
            n3, _ = _principal_normal(p3[both], rest3)
            try:
                a, _ = np.linalg.solve(np.c_[normal, -n3], rest3 - rest)
                note += (f"; P3's motion alone would put it {a:.0f} mm from P4 (biased by the "
                         "lower lip's own motion, not used)")
            except np.linalg.LinAlgError:
                pass
    return TMJCentre(point=(x, float(c_yz[0]), float(c_yz[1])), source="estimated",
                     error_mm=float(error), frame=k_rest, note=note)


def tmj_centre_for(session, store) -> TMJCentre:
    """The session's TMJ centre: the stored one (marked or entered), else an estimate
    from its stored trajectories (:func:`estimate_tmj_centre`).

    Raises
    ------
    WorkbenchError
        When none is stored and there are no trajectories to estimate it from.
    """
    stored = load_tmj_centre(store)
    if stored is not None:
        return stored
    got = store.get_arrays("trajectories")
    if got is None or "head" not in got[0]:
        raise WorkbenchError("no TMJ centre: mark or enter one (`visemes tmj`), or compute "
                             "trajectories to estimate it from", path=session.project_path)
    arrays, meta = got
    return estimate_tmj_centre(arrays["head"], meta.get("markers", session.markers),
                               float(meta.get("fps", session.fps)))
