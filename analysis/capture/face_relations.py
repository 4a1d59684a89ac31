"""Each face marker predicted from the others: a check that sees what stereo cannot.

A wrong dot on the epipolar line of the other view's ray (a tooth, a glint, the other lip's
dot) triangulates with a small residual: the two views agree on a point that is not the
marker. What gives it away is the face: the lips, the mouth corners and the chin move
together (the jaw carries the lower lip and the chin, protrusion moves both lips and the
corners forward, the corners mirror each other). This module learns, from the session's own
frames where the stereo check found nothing wrong, a linear model of each face marker's
head-frame position from the others' (:func:`fit_face_relations`), and predicts each marker
in every frame from the markers judged good there (:func:`predict_face`).

The model is the session's own, so it holds for the speaker and the rig at hand; the
threshold of a marker is a multiple of its model's own typical error there, never less than
a floor in millimetres (a real face is less regular than any model).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

__all__ = ["FaceRelations", "fit_face_relations", "predict_face", "face_outliers"]

MIN_FRAMES = 30
"""Fewest training frames of one model (and at least three per unknown)."""


@dataclass
class FaceRelations:
    """Linear models of each face marker from subsets of the others (head frame, mm).

    Attributes
    ----------
    n_markers : int
    models : dict
        ``{(target, predictors): (B, scale)}``: ``B`` of shape ``(3 * len(predictors) + 1, 3)``
        maps ``[x_p1, y_p1, z_p1, ..., 1]`` to the target's position; ``scale`` is the
        median distance (mm) of the training frames from the model, NaN for a prior.
    """

    n_markers: int
    models: dict = field(default_factory=dict)


def fit_face_relations(head: np.ndarray, good: np.ndarray, *, trims: int = 2,
                       mirrors: tuple[tuple[int, int], ...] = ()) -> FaceRelations:
    """Models of every face marker from every subset of the others, on the `good` frames.

    A marker of a mirror pair that has too few frames for a model of its own from its
    mirror gets a prior one instead: its mirror reflected across the midsagittal plane
    (``x -> -x``), offset by their mean difference over the frames there are. A prior
    predicts (to tell which view is wrong) but flags nothing: its scale is NaN.

    Parameters
    ----------
    head : (n_frames, n_face, 3) ndarray
        Head-frame positions (mm), NaN where unknown: the models are affine, so whatever
        rigid frame gives them predicts alike, but the mirror prior takes x = 0 as the
        midsagittal plane (the head frame: the stereo check's helmet goes through
        :func:`~analysis.capture.helmet_frame.helmet_in_head_frame`).
    good : (n_frames, n_face) bool ndarray
        Positions to learn from (consistent in both views, no check failed).
    trims : int
        Refits, each without the training frames farther than five times the median
        distance from the model (a wrong position the checks missed).
    mirrors : tuple of (int, int)
        Columns of markers that mirror each other (P2 and P2b).

    Returns
    -------
    FaceRelations
    """
    n, m = good.shape
    good = good & np.isfinite(head[..., 0])
    out = FaceRelations(n_markers=m)
    for i in range(m):
        others = [j for j in range(m) if j != i]
        for size in range(1, len(others) + 1):
            for sub in combinations(others, size):
                rows = good[:, i] & good[:, list(sub)].all(axis=1)
                if rows.sum() < max(MIN_FRAMES, 3 * (3 * size + 1)):
                    continue
                A = _design(head[np.ix_(rows, sub)])     # no copy of every column
                Y = head[rows, i]
                keep = np.ones(len(Y), bool)
                for _ in range(trims + 1):
                    B, *_ = np.linalg.lstsq(A[keep], Y[keep], rcond=None)
                    r = np.linalg.norm(A @ B - Y, axis=1)
                    scale = float(np.median(r[keep]))
                    keep = r <= 5.0 * max(scale, 1e-6)
                out.models[(i, sub)] = (B, scale)
    for a, b in mirrors if head.shape[-1] == 3 else ():
        for i, j in ((a, b), (b, a)):
            if (i, (j,)) in out.models:
                continue
            B = np.zeros((4, 3))
            B[:3] = np.diag([-1.0, 1.0, 1.0])
            both = good[:, i] & good[:, j]
            if both.any():
                B[3] = np.mean(head[both, i] - head[both, j] @ B[:3], axis=0)
            out.models[(i, (j,))] = (B, float("nan"))
    return out


def _design(x: np.ndarray) -> np.ndarray:
    """``(n, k, 3)`` predictor positions as rows ``[x1, y1, z1, ..., 1]``."""
    return np.c_[x.reshape(len(x), -1), np.ones(len(x))]


def predict_face(rel: FaceRelations, head: np.ndarray, usable: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Each marker's position predicted from the usable others, by the model with the most
    predictors that every frame offers.

    Parameters
    ----------
    rel : FaceRelations
    head : (n_frames, n_face, 3) ndarray
    usable : (n_frames, n_face) bool ndarray
        Positions that may predict the others.

    Returns
    -------
    pred : (n_frames, n_face, 3) ndarray
        NaN where no model's predictors are all usable.
    scale : (n_frames, n_face) ndarray
        The chosen model's typical error (mm), NaN where there is no prediction or it is
        a prior's.
    """
    n, m = usable.shape
    pred = np.full((n, m, head.shape[-1]), np.nan)
    scale = np.full((n, m), np.nan)
    usable = usable & np.isfinite(head[..., 0])
    done = np.zeros((n, m), bool)
    # models with more predictors first: the first that a frame can use is taken
    for (i, sub), (B, sc) in sorted(rel.models.items(),
                                    key=lambda kv: (-len(kv[0][1]), np.isnan(kv[1][1]))):
        rows = ~done[:, i] & usable[:, list(sub)].all(axis=1)
        if not rows.any():
            continue
        pred[rows, i] = _design(head[rows][:, list(sub)]) @ B
        scale[rows, i] = sc
        done[rows, i] = True
    return pred, scale


def face_outliers(rel: FaceRelations, head: np.ndarray, usable: np.ndarray, *,
                  factor: float, floor_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Usable positions the others contradict, found one at a time per frame (the worst
    first, then the others predicted again without it), and every marker's prediction
    from the positions left.

    Parameters
    ----------
    rel : FaceRelations
    head : (n_frames, n_face, 3) ndarray
    usable : (n_frames, n_face) bool ndarray
    factor, floor_mm : float
        A position is contradicted farther than ``max(floor_mm, factor * scale)`` from its
        prediction (``scale``: its model's typical error).

    Returns
    -------
    outlier : (n_frames, n_face) bool ndarray
    pred : (n_frames, n_face, 3) ndarray
        From the usable positions that are not outliers (NaN: no model applies).
    limit : (n_frames, n_face) ndarray
        The threshold (mm) of each prediction (inf for a prior's).
    """
    n, m = usable.shape
    ok = usable & np.isfinite(head[..., 0])
    outlier = np.zeros((n, m), bool)
    for _ in range(max(m - 2, 1)):
        pred, scale = predict_face(rel, head, ok)
        limit = np.where(np.isnan(scale), np.inf, np.maximum(floor_mm, factor * scale))
        with np.errstate(invalid="ignore"):
            ratio = np.linalg.norm(head - pred, axis=-1) / limit
        ratio = np.where(ok & np.isfinite(ratio), ratio, 0.0)
        worst = np.argmax(ratio, axis=1)
        hit = ratio[np.arange(n), worst] > 1.0
        if not hit.any():
            break
        outlier[np.flatnonzero(hit), worst[hit]] = True
        ok[np.flatnonzero(hit), worst[hit]] = False
    pred, scale = predict_face(rel, head, ok)
    return outlier, pred, np.where(np.isnan(scale) & np.isfinite(pred[..., 0]), np.inf,
                                   np.maximum(floor_mm, factor * scale))
