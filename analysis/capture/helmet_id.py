"""Which detected dot is which reference point: R1..R15 found among candidate centroids.

Start from a rough camera (the rig's nominal placement, or one fitted to a
few hand-given correspondences), then alternate: project the helmet, assign
dots to projections by optimal assignment (Hungarian method) within a gate,
refit the camera to the assigned pairs, and narrow the gate. A large pan or
tilt error of the nominal camera is first taken out by the image offset that
lines up the most projected points with dots; a head turned away from its
nominal orientation by trying a few turns, keeping the start that explains
the most dots (:func:`_rank`: those within a quarter of the gate of their projection,
then those facing the camera, all, and the RMS).

Without a rough camera (:func:`identify_on_any_rig`), the start is searched
for: a grid of camera placements (azimuth -80..80 degrees about the head,
elevation -8 or 8, image scale 0.6..4.5 px per mm), each scored by the image
shift that lines up the most projected points with dots, the best refined as
above, ending with a full DLT. :func:`identify_view` tries the nominal rig
first and searches when it does not explain the dots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from analysis.capture.calibration import MIN_POINTS, camera_from_projection, dlt
from analysis.capture.cameras import IMAGE_SIZE, Camera, rotation_vector, rodrigues
from analysis.errors import WorkbenchError
from analysis.markers import REFERENCE_POINTS


@dataclass
class Identification:
    """Reference points found among the candidate dots.

    Attributes
    ----------
    points2d : (n_points, 2) ndarray
        Pixel position of each reference point, NaN where none was found.
    index : (n_points,) ndarray of int
        Row of the candidate assigned to each point, -1 where none.
    residual : (n_points,) ndarray
        Distance (px) from the final camera's projection to the assigned dot.
    camera : Camera
        The camera fitted to the assignment (distortion-free).
    names : list of str
    """

    points2d: np.ndarray
    index: np.ndarray
    residual: np.ndarray
    camera: Camera
    names: list[str]

    @property
    def n_found(self) -> int:
        """Number of reference points identified."""
        return int((self.index >= 0).sum())

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{name: (u, v)}`` of the points found (for ``store.put_labels``)."""
        return {n: (float(p[0]), float(p[1])) for n, p, i in
                zip(self.names, self.points2d, self.index) if i >= 0}


def nominal_cameras(*, distance_mm: float = 1000.0, focal_px: float = 1800.0,
                    angle_deg: float = 90.0, elevation_deg: float = 0.0,
                    size: tuple[int, int] = IMAGE_SIZE) -> dict[str, Camera]:
    """The lab's nominal rig: two cameras aimed at the head, `angle_deg` apart.

    World = head frame at rest (x towards the speaker's left, y up, z
    forward); the ``"left"`` camera stands on the speaker's left.
    """
    out = {}
    for name, sign in (("left", 1.0), ("right", -1.0)):
        az = np.radians(sign * angle_deg / 2)
        el = np.radians(elevation_deg)
        centre = distance_mm * np.array([np.sin(az) * np.cos(el), np.sin(el),
                                         np.cos(az) * np.cos(el)])
        z = -centre / np.linalg.norm(centre)
        down = np.array([0.0, -1.0, 0.0])
        y = down - z * (down @ z)
        y /= np.linalg.norm(y)
        R = np.stack([np.cross(y, z), y, z])
        K = np.array([[focal_px, 0, size[0] / 2], [0, focal_px, size[1] / 2], [0, 0, 1]])
        out[name] = Camera(name=name, K=K, R=R, t=-R @ centre, size=size)
    return out


def _best_offsets(pred: np.ndarray, cands: np.ndarray, radius: float, k: int) -> np.ndarray:
    """The `k` most different image shifts lining up the most projections with candidates."""
    offsets = (cands[None, :, :] - pred[:, None, :]).reshape(-1, 2)
    shifted = pred[None, :, :] + offsets[:, None, :]                    # (n_off, n_pred, 2)
    d = np.linalg.norm(shifted[:, :, None, :] - cands[None, None], axis=-1).min(axis=2)
    support = (d < radius).sum(axis=1) - np.where(d < radius, d, 0).sum(axis=1) / (radius * 1e3)
    chosen: list[np.ndarray] = []
    for i in np.argsort(-support):
        if all(np.linalg.norm(offsets[i] - c) > 2 * radius for c in chosen):
            chosen.append(offsets[i])
            if len(chosen) == k:
                break
    return np.array(chosen).reshape(-1, 2)


def _turned(camera: Camera, yaw_deg: float) -> Camera:
    """`camera` looking at the helmet turned by `yaw_deg` about the head's vertical axis."""
    if yaw_deg == 0:
        return camera
    R = rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))
    return Camera(name=camera.name, K=camera.K, R=camera.R @ R, t=camera.t, size=camera.size)


def _iterate(cam: Camera, helmet: np.ndarray, cands: np.ndarray, fixed: np.ndarray,
             gates: Sequence[float], gate_px: float) -> tuple[np.ndarray, Camera]:
    """Alternate assignment and camera refit over narrowing gates, then
    :func:`_pruned_refit`."""
    for gate in gates:
        idx = _assign(cam.project(helmet), cands, gate)
        idx[fixed >= 0] = fixed[fixed >= 0]
        cam = _refit(cam, helmet, cands, idx, gate=gate, allow_dlt=gate <= 3 * gate_px)
    idx = _assign(cam.project(helmet), cands, gate_px)
    idx[fixed >= 0] = fixed[fixed >= 0]
    return _pruned_refit(cam, helmet, cands, idx, fixed, gate_px)


PRUNE_MIN_POINTS = 8
""":func:`_pruned_refit` keeps at least this many points in a DLT (11 parameters)."""


def _pruned_refit(cam: Camera, helmet: np.ndarray, cands: np.ndarray, idx: np.ndarray,
                  fixed: np.ndarray, gate_px: float, *, rounds: int = 4
                  ) -> tuple[np.ndarray, Camera]:
    """An assignment freed of the wrong points a DLT fits through, and reassigned.

    The alternation of :func:`_iterate` ends wherever its gates left it: a DLT fitted
    through one or two wrong points (a hidden point on a face dot) moves the other
    projections by a pixel or more, and the right dot of a visible point then falls
    outside the gate. Which start ends so is chaotic: rig 332's left view (3 px helmet
    balls) was right from one start in 78, and moving every dot by 1e-6 px sent that one
    elsewhere too (R13, on the far side of the helmet, on P2's dot; R4 lost). So each
    result is pruned: while more than :data:`PRUNE_MIN_POINTS` are left, the point its
    DLT predicts worst from the others (:func:`_loo_errors`; hand-given points are
    kept) is set aside if that error is over a quarter of `gate_px`; the DLT of the
    rest reassigns every point within `gate_px`. The new assignment is kept when it
    ranks higher (:func:`_rank`), and the round repeated (at most `rounds`).
    """
    seen = {tuple(idx)}
    for _ in range(rounds):
        m = np.flatnonzero(idx >= 0)
        if m.size < PRUNE_MIN_POINTS:
            break
        while m.size > PRUNE_MIN_POINTS:
            loo = np.where(fixed[m] >= 0, -np.inf, _loo_errors(helmet[m], cands[idx[m]]))
            worst = int(np.argmax(loo))
            if not loo[worst] > gate_px / 4:
                break
            m = np.delete(m, worst)
        core = camera_from_projection(dlt(helmet[m], cands[idx[m]]), name=cam.name,
                                      size=cam.size)
        new = _assign(core.project(helmet), cands, gate_px)
        new[fixed >= 0] = fixed[fixed >= 0]
        if tuple(new) in seen or (new >= 0).sum() < MIN_POINTS:
            break
        seen.add(tuple(new))
        on = new >= 0
        refit = camera_from_projection(dlt(helmet[on], cands[new[on]]), name=cam.name,
                                       size=cam.size)
        if not _rank(refit, helmet, cands, new, gate_px) > _rank(cam, helmet, cands, idx,
                                                                 gate_px):
            break
        idx, cam = new, refit
    return idx, cam


def _assign(pred: np.ndarray, cands: np.ndarray, gate: float) -> np.ndarray:
    """Candidate index per projection (-1 if none within `gate`), one-to-one."""
    idx = np.full(len(pred), -1)
    ok = np.all(np.isfinite(pred), axis=1)
    if not np.any(ok) or len(cands) == 0:
        return idx
    cost = np.linalg.norm(pred[ok, None, :] - cands[None], axis=-1)
    big = gate * 10.0 + cost.max()
    rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
    keep = cost[rows, cols] <= gate
    idx[np.flatnonzero(ok)[rows[keep]]] = cols[keep]
    return idx


def _refit(camera: Camera, helmet: np.ndarray, cands: np.ndarray, idx: np.ndarray,
           gate: float, *, allow_dlt: bool) -> Camera:
    m = idx >= 0
    if m.sum() >= 8 and allow_dlt:
        return camera_from_projection(dlt(helmet[m], cands[idx[m]]), name=camera.name,
                                      size=camera.size)
    if m.sum() >= 4:
        obj = helmet[m].astype(np.float64)
        img = cands[idx[m]].astype(np.float64)
        rv, tv = rotation_vector(camera.R).reshape(3, 1), camera.t.reshape(3, 1).copy()
        ok, rv, tv, inliers = cv2.solvePnPRansac(
            obj, img, camera.K, None, rvec=rv, tvec=tv, useExtrinsicGuess=True,
            reprojectionError=float(gate), iterationsCount=200, flags=cv2.SOLVEPNP_ITERATIVE)
        if ok and inliers is not None and len(inliers) >= 4:
            return Camera(name=camera.name, K=camera.K, R=rodrigues(rv.ravel()), t=tv.ravel(),
                          size=camera.size)
    return camera


def _loo_errors(points3d: np.ndarray, points2d: np.ndarray) -> np.ndarray:
    """Each point's distance (px) from its projection by a DLT of the others."""
    from analysis.capture.identify import batched_dlt

    n = len(points3d)
    P = batched_dlt(points3d, np.broadcast_to(points2d, (n, n, 2)), ~np.eye(n, dtype=bool))
    h = np.einsum("kij,kj->ki", P, np.c_[points3d, np.ones(n)])
    with np.errstate(all="ignore"):
        err = np.linalg.norm(h[:, :2] / h[:, 2:3] - points2d, axis=1)
    return np.where(np.isfinite(err), err, np.inf)


def _dlt_rms(points3d: np.ndarray, points2d: np.ndarray) -> float:
    P = dlt(points3d, points2d)
    h = np.c_[points3d, np.ones(len(points3d))] @ P.T
    return float(np.sqrt(np.mean(np.sum((h[:, :2] / h[:, 2:3] - points2d) ** 2, axis=1))))


def exchanged_points(candidates: np.ndarray, helmet: np.ndarray, index: np.ndarray,
                     camera: Camera, *, gate_px: float = 4.0, gain: float = 0.7
                     ) -> tuple[np.ndarray, Camera]:
    """An identification with a dot handed to the point not found whose projection lies
    on it, when the DLT then fits clearly better.

    A hidden point's projection can fall on a visible one's dot, and the assignment then
    gives it that dot (rig 332's right view: R7, on the far side of the helmet, took
    R4's dot 0.8 px from its projection; the DLT fitted 0.32 px RMS with it and 0.12
    with R4). Each exchange of an identified point's dot to a point not identified
    whose projection (by the DLT of the identified points) is within `gate_px` of it is
    tried; the best that brings the RMS
    under `gain` times the current one is made, and the search repeated.

    Returns
    -------
    index : (n_points,) ndarray of int
    camera : Camera
        The DLT of the points kept, when an exchange was made.
    """
    idx = np.asarray(index).copy()
    changed = False
    for _ in range(len(idx)):
        m = idx >= 0
        if m.sum() <= MIN_POINTS:
            break
        base = _dlt_rms(helmet[m], candidates[idx[m]])
        h = np.c_[helmet, np.ones(len(helmet))] @ dlt(helmet[m], candidates[idx[m]]).T
        with np.errstate(all="ignore"):
            proj = h[:, :2] / h[:, 2:3]
        best = None
        for u in np.flatnonzero(~m & np.all(np.isfinite(proj), axis=1)):
            on = np.flatnonzero(m)
            near = on[np.linalg.norm(candidates[idx[on]] - proj[u], axis=1) <= gate_px]
            for a in near:
                trial = idx.copy()
                trial[u], trial[a] = idx[a], -1
                t = trial >= 0
                r = _dlt_rms(helmet[t], candidates[trial[t]])
                if r < gain * base and (best is None or r < best[0]):
                    best = (r, trial)
        if best is None:
            break
        idx, changed = best[1], True
        m = idx >= 0
        camera = camera_from_projection(dlt(helmet[m], candidates[idx[m]]), name=camera.name,
                                        size=camera.size)
    return idx, camera


def consistent_points(candidates: np.ndarray, helmet: np.ndarray, index: np.ndarray,
                      camera: Camera, *, keep: np.ndarray | None = None,
                      min_px: float = 2.0, ratio: float = 8.0) -> tuple[np.ndarray, Camera]:
    """An identification without the points the others do not confirm.

    A reference point hidden from the camera can find a dot within the gate of its
    projection: a mouth dot, a glint (issue 14's trial: R13, behind the head, took P3's
    dot 1.5 px from its projection, and the whole fit was 1.5-2.5 px off). Each
    identified point is predicted by a DLT of the others; while the worst is more than
    `min_px` and `ratio` times the others' typical error (each predicted without it)
    from its dot, it is set aside and the test repeated: the rule by which
    :func:`~analysis.capture.calibration.calibrate_camera` refuses an outlier, so that
    what is identified calibrates. The camera is then the DLT of the points kept.

    Parameters
    ----------
    candidates : (n, 2) ndarray
    helmet : (n_points, 3) ndarray
    index : (n_points,) ndarray of int
        Candidate row per point, -1 where none.
    camera : Camera
        The camera of the identification (returned when nothing is set aside).
    keep : (n_points,) bool ndarray, optional
        Points never set aside (correspondences given by hand).

    Returns
    -------
    index : (n_points,) ndarray of int
    camera : Camera
    """
    idx = np.asarray(index).copy()
    keep = np.zeros(len(idx), dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    dropped = False
    while True:
        m = np.flatnonzero(idx >= 0)
        if m.size <= MIN_POINTS + 1:
            break
        X, x = helmet[m], candidates[idx[m]]
        loo = np.where(keep[m], -np.inf, _loo_errors(X, x))
        worst = int(np.argmax(loo))
        if loo[worst] == -np.inf:      # every point left was given by hand
            break
        rest = np.arange(m.size) != worst
        typical = float(np.median(_loo_errors(X[rest], x[rest])))
        P = dlt(X[rest], x[rest])
        h = P @ np.append(X[worst], 1.0)
        err = float(np.linalg.norm(h[:2] / h[2] - x[worst]))
        if not (err > min_px and err > ratio * typical):
            break
        idx[m[worst]] = -1
        dropped = True
    if dropped:
        m = idx >= 0
        camera = camera_from_projection(dlt(helmet[m], candidates[idx[m]]), name=camera.name,
                                        size=camera.size)
    return idx, camera


def identify_reference_points(candidates: np.ndarray, helmet: np.ndarray, *,
                              camera: Camera | None = None,
                              correspondences: dict[str, int] | None = None,
                              names: Sequence[str] = REFERENCE_POINTS,
                              gate_px: float = 4.0, search_px: float = 120.0,
                              yaw_hypotheses_deg: Sequence[float] = (0.0, -12.0, 12.0, -24.0, 24.0),
                              offset_hypotheses: int = 3) -> Identification:
    """Identify the reference points among detected dot centroids of one image.

    Parameters
    ----------
    candidates : (n, 2) ndarray
        Centroids of the dots detected in the image (reference points,
        fiducials and spurious blobs alike).
    helmet : (n_points, 3) ndarray
        The reference points in the world frame (the helmet frame of the
        chosen image), mm.
    camera : Camera, optional
        A rough camera: the nominal placement (:func:`nominal_cameras`), or
        any previous calibration. Needed unless at least six
        `correspondences` are given; with four or five it supplies ``K``.
    correspondences : dict, optional
        ``{point name: candidate row}`` given by hand.
    names : sequence of str
        Names of the helmet rows.
    gate_px : float
        Final acceptance distance between a projection and its dot.
    search_px : float
        Largest initial error of the rough camera's projections.
    yaw_hypotheses_deg, offset_hypotheses : sequence of float, int
        Without correspondences, the search starts from the rough camera with
        the head turned by each of these angles about its vertical axis and,
        for each, the best few image shifts; the start that ends with the
        most points identified (then the smallest residual) wins.

    Returns
    -------
    Identification

    Raises
    ------
    WorkbenchError
        When there is neither a camera nor six correspondences, a
        correspondence names an unknown point or candidate, or fewer than
        six points could be identified.
    """
    cands = np.asarray(candidates, dtype=float).reshape(-1, 2)
    cands = cands[np.all(np.isfinite(cands), axis=1)]
    helmet = np.asarray(helmet, dtype=float)
    names = list(names)
    if len(names) != len(helmet):
        raise WorkbenchError(f"{len(names)} names for {len(helmet)} helmet points")
    corr = dict(correspondences or {})
    for n, j in corr.items():
        if n not in names:
            raise WorkbenchError(f"correspondence names '{n}', not a reference point")
        if not 0 <= int(j) < len(cands):
            raise WorkbenchError(f"correspondence {n} -> candidate {j}: only {len(cands)} candidates")
    fixed = np.full(len(helmet), -1)
    for n, j in corr.items():
        fixed[names.index(n)] = int(j)
    if (fixed >= 0).sum() >= MIN_POINTS:
        m = fixed >= 0
        cam = camera_from_projection(dlt(helmet[m], cands[fixed[m]]),
                                     name=camera.name if camera else "",
                                     size=camera.size if camera else IMAGE_SIZE)
        starts = [(cam, [3 * gate_px, gate_px])]
    elif camera is None:
        raise WorkbenchError("identifying the reference points needs a rough camera (the rig's "
                             f"nominal placement) or at least {MIN_POINTS} hand-given "
                             f"correspondences, got {len(corr)}")
    elif (fixed >= 0).sum() >= 4:
        cam = _refit(camera, helmet, cands, fixed, gate=search_px, allow_dlt=False)
        starts = [(cam, [6 * gate_px, 3 * gate_px, gate_px])]
    else:
        starts = []
        gates = [search_px / 4, search_px / 8, 6 * gate_px, 3 * gate_px, gate_px, gate_px]
        for yaw in yaw_hypotheses_deg:
            turned = _turned(camera, yaw)
            pred = turned.project(helmet)
            for shift in _best_offsets(pred, cands, radius=max(search_px / 8, 2 * gate_px),
                                       k=offset_hypotheses):
                idx = _assign(pred + shift, cands, search_px / 4)
                starts.append((_refit(turned, helmet, cands, idx, gate=search_px / 4,
                                      allow_dlt=False), gates))
    best = None
    for cam, gates in starts:
        idx, cam = _iterate(cam, helmet, cands, fixed, gates, gate_px)
        n = int((idx >= 0).sum())
        if n == 0:
            continue
        pts = cands[idx[idx >= 0]]
        rms = float(np.sqrt(np.mean(np.sum((cam.project(helmet[idx >= 0]) - pts) ** 2, axis=1))))
        key = _rank(cam, helmet, cands, idx, gate_px)
        if best is None or ranks_above(key, best[0]):
            best = (key, idx, cam)
    idx, cam = (best[1], best[2]) if best is not None else (fixed, camera)
    if (idx >= 0).sum() < MIN_POINTS:
        raise WorkbenchError(f"only {(idx >= 0).sum()} of {len(helmet)} reference points could be "
                             f"identified among {len(cands)} dots: give a few correspondences "
                             f"by hand or check the detection")
    idx, cam = consistent_points(cands, helmet, idx, cam, keep=fixed >= 0)
    if not (fixed >= 0).any():
        idx, cam = exchanged_points(cands, helmet, idx, cam, gate_px=gate_px)
    pts = np.full((len(helmet), 2), np.nan)
    pts[idx >= 0] = cands[idx[idx >= 0]]
    res = np.linalg.norm(cam.project(helmet) - pts, axis=1)
    return Identification(points2d=pts, index=idx, residual=res, camera=cam, names=names)


def facing(camera: Camera, helmet: np.ndarray, *, max_deg: float = 100.0) -> np.ndarray:
    """Helmet points whose outward direction (radial from the head's vertical axis, in the
    head frame) is within `max_deg` of the direction to the camera.

    A start's assignment is ranked by the points it gives that face its camera first: a
    point on the far side of the helmet takes a face dot or a glint under a camera fitted
    through it (rig 332's left view with loose settings: R11-R13, behind the head, on
    the mouth's dots, 11 points at 1.6 px RMS against the right 10 at 0.15 px).
    """
    centre = -camera.R.T @ camera.t
    out = helmet * [1.0, 0.0, 1.0]
    to_cam = centre - helmet
    with np.errstate(all="ignore"):
        cos = np.sum(out * to_cam, axis=1) / (np.linalg.norm(out, axis=1)
                                              * np.linalg.norm(to_cam, axis=1))
    return ~(cos < np.cos(np.radians(max_deg)))


def _rank(cam: Camera, helmet: np.ndarray, cands: np.ndarray, idx: np.ndarray,
          gate_px: float) -> tuple[int, int, int, float]:
    """How good an assignment is: the points within a quarter of `gate_px` of their
    projection, those that face the camera (:func:`facing`), all of them, less the RMS.

    With 11 parameters a DLT fits nine or ten points through a few wrong ones: rig 332's
    left view with loose settings had 11 points at 2.1 px RMS (two within 1 px) beside
    the right 9 at 0.12 px."""
    m = idx >= 0
    res = np.linalg.norm(cam.project(helmet[m]) - cands[idx[m]], axis=1)
    rms = float(np.sqrt(np.mean(res ** 2))) if res.size else float("inf")
    return (int((res <= gate_px / 4).sum()), int((m & facing(cam, helmet)).sum()),
            int(m.sum()), -rms)


RANK_RMS_PX = 1e-3
"""Two assignments alike in their counts (:func:`_rank`) rank apart only when their RMS
differ by more than this (px); else the one found first is kept."""


def ranks_above(key: tuple[int, int, int, float], other: tuple[int, int, int, float], *,
                rms_px: float = RANK_RMS_PX) -> bool:
    """Whether :func:`_rank` `key` is clearly above `other`: more points by the counts
    compared in order, or the same counts and an RMS lower by more than `rms_px`.

    The same assignment reached from two starts has RMS that differ in the last digits;
    the first found is then kept, so that which wins does not hang on rounding (the starts
    are tried in a fixed order: the rough camera given, then the placements by their
    support, the grid's order among equals)."""
    if key[:3] != other[:3]:
        return key[:3] > other[:3]
    return key[3] > other[3] + rms_px


RIG_AZIMUTHS_DEG = tuple(float(a) for a in np.arange(-80.0, 80.1, 10.0))
"""Camera azimuths (degrees from the head's midline, + towards the speaker's left) tried
by :func:`identify_on_any_rig`."""
RIG_SCALES_PX_PER_MM = tuple(float(s) for s in np.geomspace(0.6, 4.5, 11))
"""Image scales (focal length / distance, pixels per mm at the head) tried: 1 m with
f 600..4500 px, or 0.5 m with f 300..2250 px."""
RIG_ELEVATIONS_DEG = (-8.0, 8.0)
"""Camera elevations tried (degrees above the head's horizontal plane)."""


def camera_at(azimuth_deg: float, elevation_deg: float, *, scale_px_per_mm: float,
              size: tuple[int, int] = IMAGE_SIZE, distance_mm: float = 1000.0,
              name: str = "") -> Camera:
    """A camera aimed at the head's origin from `azimuth_deg`, `elevation_deg` (head frame:
    x towards the speaker's left, y up, z forward), its focal length ``scale * distance``."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    centre = distance_mm * np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    z = -centre / np.linalg.norm(centre)
    down = np.array([0.0, -1.0, 0.0])
    y = down - z * (down @ z)
    y /= np.linalg.norm(y)
    R = np.stack([np.cross(y, z), y, z])
    f = scale_px_per_mm * distance_mm
    K = np.array([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1]])
    return Camera(name=name, K=K, R=R, t=-R @ centre, size=size)


def _offset_support(pred: np.ndarray, cands: np.ndarray, radius: float, k: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The `k` best image shifts of `pred` onto `cands` and their support (points within
    `radius` of a candidate, less a little for their distances)."""
    pred = pred.astype(np.float32)
    cands = cands.astype(np.float32)
    offsets = (cands[None, :, :] - pred[:, None, :]).reshape(-1, 2)
    # point i shifted by offset o lands within `radius` of a candidate c when
    # |pred_i + o - c| < radius, i.e. o is near the offset (c - pred_i): compare offsets
    own = (cands[None, :, :] - pred[:, None, :])                    # (n_pred, n_c, 2)
    diff = offsets[:, None, None, :] - own[None]                     # (n_off, n_pred, n_c, 2)
    d2 = np.einsum("opcx,opcx->opc", diff, diff).min(axis=2)
    d = np.sqrt(d2)
    near = d < radius
    support = near.sum(axis=1) - np.where(near, d, 0).sum(axis=1) / (radius * 1e3)
    order = np.argsort(-support)
    chosen: list[int] = []
    for i in order:
        if all(np.linalg.norm(offsets[i] - offsets[c]) > 2 * radius for c in chosen):
            chosen.append(int(i))
            if len(chosen) == k:
                break
    return offsets[chosen], support[chosen]


def identify_on_any_rig(candidates: np.ndarray, helmet: np.ndarray, *,
                        size: tuple[int, int] = IMAGE_SIZE,
                        names: Sequence[str] = REFERENCE_POINTS, gate_px: float = 4.0,
                        azimuths_deg: Sequence[float] = RIG_AZIMUTHS_DEG,
                        scales: Sequence[float] = RIG_SCALES_PX_PER_MM,
                        elevations_deg: Sequence[float] = RIG_ELEVATIONS_DEG,
                        keep: int = 24, start: Camera | None = None) -> Identification:
    """Identify the reference points without knowing the rig.

    Every camera placement of a grid (azimuth about the head, elevation, image scale
    = focal length / distance) projects the helmet; the image shifts that line the
    most projections up with dots are scored for each (a vectorised vote over all
    point-to-dot offsets), and the `keep` best placements (plus `start`, e.g. the
    nominal rig's camera) are refined as :func:`identify_reference_points` refines a
    rough camera: assignment within narrowing gates, pose refit (PnP), then a full
    DLT (focal length and all) once the gate is small. The result identifying the
    most points, then with the smallest reprojection RMS, wins.

    The default grid covers cameras from 80 degrees to one side of the midline to
    80 to the other, 10 degrees above or below the head, and 0.6 to 4.5 pixels per
    mm at the head (at 1 m: focal lengths 600 to 4500 px), with the head's own turn
    and any aim off its centre taken up by the shift and the refinement.

    Parameters
    ----------
    candidates : (n, 2) ndarray
        Dot centroids of one image.
    helmet : (n_points, 3) ndarray
        The session's helmet points (its ``helmet.json``), mm.
    size : (int, int)
        Image width and height.

    Returns
    -------
    Identification

    Raises
    ------
    WorkbenchError
        When fewer than six points can be identified under any placement.
    """
    cands = np.asarray(candidates, dtype=float).reshape(-1, 2)
    cands = cands[np.all(np.isfinite(cands), axis=1)]
    helmet = np.asarray(helmet, dtype=float)
    if cands.shape[0] < MIN_POINTS:
        raise WorkbenchError(f"only {cands.shape[0]} dots detected: at least {MIN_POINTS} of "
                             f"the {len(helmet)} reference points must be visible")
    scored = []
    for el in elevations_deg:
        for az in azimuths_deg:
            for s in scales:
                cam = camera_at(az, el, scale_px_per_mm=s, size=size)
                pred = cam.project(helmet)
                extent = float(np.ptp(pred, axis=0).max())
                radius = max(2 * gate_px, 0.05 * extent)
                shifts, support = _offset_support(pred, cands, radius, 2)
                for shift, sup in zip(shifts, support):
                    scored.append((float(sup), cam, shift, radius))
    scored.sort(key=lambda r: -r[0])
    starts = [(start, np.zeros(2), 30.0)] if start is not None else []
    starts += [(cam, shift, radius) for _, cam, shift, radius in scored[:keep]]
    fixed = np.full(len(helmet), -1)
    best = None
    for cam, shift, radius in starts:
        wide = max(3 * radius, 8 * gate_px)
        idx = _assign(cam.project(helmet) + shift, cands, wide)
        cam = _refit(cam, helmet, cands, idx, gate=wide, allow_dlt=False)
        gates = [wide, wide / 2, 6 * gate_px, 3 * gate_px, gate_px, gate_px]
        idx, cam = _iterate(cam, helmet, cands, fixed, gates, gate_px)
        n = int((idx >= 0).sum())
        if n < 4:
            continue
        pts = cands[idx[idx >= 0]]
        rms = float(np.sqrt(np.mean(np.sum((cam.project(helmet[idx >= 0]) - pts) ** 2, axis=1))))
        key = _rank(cam, helmet, cands, idx, gate_px)
        if best is None or ranks_above(key, best[0]):
            best = (key, idx, cam)
    if best is None or best[0][2] < MIN_POINTS:
        got = 0 if best is None else best[0][2]
        raise WorkbenchError(f"only {got} of {len(helmet)} reference points could be identified "
                             f"among {len(cands)} dots under any camera placement tried")
    _, idx, cam = best
    idx, cam = consistent_points(cands, helmet, idx, cam)
    idx, cam = exchanged_points(cands, helmet, idx, cam, gate_px=gate_px)
    pts = np.full((len(helmet), 2), np.nan)
    pts[idx >= 0] = cands[idx[idx >= 0]]
    res = np.linalg.norm(cam.project(helmet) - pts, axis=1)
    return Identification(points2d=pts, index=idx, residual=res, camera=cam, names=list(names))


def identify_view(candidates: np.ndarray, helmet: np.ndarray, *, view: str,
                  size: tuple[int, int] = IMAGE_SIZE, names: Sequence[str] = REFERENCE_POINTS,
                  gate_px: float = 4.0, accept: int = 10, accept_rms: float = 1.5
                  ) -> Identification:
    """R1..R15 among one view's dots on any rig: the nominal rig first, else the search.

    A view named like one of the nominal rig's (``"left"``, ``"right"``) is first
    identified from its nominal camera (:func:`identify_reference_points`); when that
    finds fewer than `accept` points or leaves an RMS above `accept_rms` px, the
    placement search (:func:`identify_on_any_rig`) runs too, from the nominal result
    as one of its starts, and the better of the two (most points, then smallest RMS)
    is kept.

    Raises
    ------
    WorkbenchError
        When neither finds six points.
    """
    rough = nominal_cameras(size=size).get(view)
    first = None
    if rough is not None:
        try:
            first = identify_reference_points(candidates, helmet, camera=rough, names=names,
                                              gate_px=gate_px)
        except WorkbenchError:
            first = None
        if first is not None and first.n_found >= accept and _rms(first) <= accept_rms:
            return first
    try:
        other = identify_on_any_rig(candidates, helmet, size=size, names=names, gate_px=gate_px,
                                    start=None if first is None else first.camera)
    except WorkbenchError:
        if first is None:
            raise
        return first
    if first is None or ranks_above(found_rank(other, helmet), found_rank(first, helmet)):
        return other
    return first


def found_rank(found: Identification, helmet: np.ndarray, *, gate_px: float = 4.0
               ) -> tuple[int, int, int, float]:
    """:func:`_rank` of an identification: to choose between two of the same image."""
    m = found.index >= 0
    res = found.residual[m]
    rms = float(np.sqrt(np.mean(res ** 2))) if res.size else float("inf")
    return (int((res <= gate_px / 4).sum()), int((m & facing(found.camera, helmet)).sum()),
            int(m.sum()), -rms)


def _rms(found: Identification) -> float:
    r = found.residual[found.index >= 0]
    return float(np.sqrt(np.mean(r ** 2))) if r.size else float("inf")
