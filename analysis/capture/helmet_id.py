"""Which detected dot is which reference point: R1..R15 found among candidate centroids.

Start from a rough camera (the rig's nominal placement, or one fitted to a
few hand-given correspondences), then alternate: project the helmet, assign
dots to projections by optimal assignment (Hungarian method) within a gate,
refit the camera to the assigned pairs, and narrow the gate. A large pan or
tilt error of the nominal camera is first taken out by the image offset that
lines up the most projected points with dots; a head turned away from its
nominal orientation by trying a few turns, keeping the start that explains
the most dots.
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
    """Alternate assignment and camera refit over narrowing gates."""
    for gate in gates:
        idx = _assign(cam.project(helmet), cands, gate)
        idx[fixed >= 0] = fixed[fixed >= 0]
        cam = _refit(cam, helmet, cands, idx, gate=gate, allow_dlt=gate <= 3 * gate_px)
    idx = _assign(cam.project(helmet), cands, gate_px)
    idx[fixed >= 0] = fixed[fixed >= 0]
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
        key = (n, -rms)
        if best is None or key > best[0]:
            best = (key, idx, cam)
    idx, cam = (best[1], best[2]) if best is not None else (fixed, camera)
    if (idx >= 0).sum() < MIN_POINTS:
        raise WorkbenchError(f"only {(idx >= 0).sum()} of {len(helmet)} reference points could be "
                             f"identified among {len(cands)} dots: give a few correspondences "
                             f"by hand or check the detection")
    pts = np.full((len(helmet), 2), np.nan)
    pts[idx >= 0] = cands[idx[idx >= 0]]
    res = np.linalg.norm(cam.project(helmet) - pts, axis=1)
    return Identification(points2d=pts, index=idx, residual=res, camera=cam, names=names)
