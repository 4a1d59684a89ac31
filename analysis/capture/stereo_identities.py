"""Face marker identities that the two views give differently, found and set right.

Identification names each view's mouth dots by their layout in that view. Where a dot is
not detected in one view (a chin dot foreshortened below the least area, say), the dots
left are named by their layout as other markers: on simulated scenes without labels the
left view's P2, P3 became P3, P4 for the whole recording (scenes 1893, 8709), or P2
became P1 (scene 2913), while the right view named them right. Such a view's column
``a`` then triangulates consistently with the other view's column ``b`` (``b != a``) and
never with the other view's ``a``.

:func:`reidentify_face` finds such pairings (:func:`pair_shares`), decides which view named
them wrong from where the points lie on the face (:func:`layout_violations`, in the head
frame of ``docs/formats.md``: x towards the speaker's left, y up; P1, P3 and P4 near the
midsagittal plane, top to bottom; P2 on the speaker's left, P2b on the right), and renames
that view's positions in the frames where the pairing holds.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np
from scipy.ndimage import label

from analysis.capture.cameras import CameraGroup
from analysis.capture.headframe import to_head_frame
from analysis.capture.plausible import brief_sightings
from analysis.markers import FACE_MARKERS

__all__ = ["pair_shares", "layout_violations", "reidentify_face"]

MIDLINE_MM = 12.0
"""P1, P3 and P4 lie within this of the midsagittal plane (x = 0)."""
CORNER_MM = 10.0
"""P2 lies at least this far towards the speaker's left (x > 0), P2b towards the right."""
MIN_SHARE = 0.6
"""A pairing of two columns is consistent in at least this share of the frames both see."""
MAX_OWN_SHARE = 0.1
"""... while each column's own pairing is consistent in at most this share."""
RIGID_FACTOR = 6.0
"""A mouth corner takes a dot from a helmet point hidden behind it only where the dot lies
farther than this times the view's median helmet-point distance from the pose's projection
(about 0.07 px on the simulated scenes, 99 % under 0.35): a corner turns away behind the
cheek and the helmet point behind it comes into view on its own dot, at its projection
(scenes 1471, 5107), while a lip's dot is wherever the lip is (scene 1374's right R10 on
P2's dot at 0.5-3.2 px from where the pose puts R10, which that view never sees)."""
MIN_FRAMES = 10
"""Frames both views see a pairing in, at least, for a share to count."""
TYPICAL_FACTOR = 4.0
"""A pairing's median stereo residual (over the frames it agrees in) is at most this times
the typical residual of the face columns that both views name alike. Two dots at the same
height in both images lie on each other's epipolar lines and agree within the residual
limit: rig 309's left P2 with the right P2b (the far corner, which the left view never
sees) at a median 1.73 px, and scene 2913's left P1 with the right P2b at 0.94 px, where
the views' own pairings agree at 0.03-0.07 px and the renames that were right at 0.02-0.08."""

_MIDLINE = ("P1", "P3", "P4")


def pair_shares(group: CameraGroup, obs: np.ndarray, face: Sequence[int], limit_px: float,
                residuals) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per frame, which pairings of view 0's face column ``a`` with view 1's ``b`` agree.

    Parameters
    ----------
    group : CameraGroup
        Two views.
    obs : (2, n_frames, n_markers, 2) ndarray
        Measured positions, NaN elsewhere.
    face : sequence of int
        The face columns.
    limit_px : float
        Largest stereo residual of a consistent pairing.
    residuals : callable
        ``residuals(group, obs) -> (world, residual_px)``.

    Returns
    -------
    ok, both : (n_frames, n_face, n_face) bool ndarray
        The pairing ``[f, a, b]`` agrees; both positions are measured.
    world : (n_frames, n_face, n_face, 3) ndarray
        The pairings' triangulated points.
    res : (n_frames, n_face, n_face) ndarray
        Their stereo residuals, px (NaN where a view has no position).
    """
    a = obs[0][:, face]
    b = obs[1][:, face]
    nf = len(face)
    pairs = np.stack([np.repeat(a[:, :, None], nf, axis=2), np.repeat(b[:, None], nf, axis=1)])
    world, res = residuals(group, pairs)
    both = np.isfinite(res)
    return both & (res <= limit_px), both, world, res


def layout_violations(pos: dict[str, np.ndarray]) -> int:
    """How many of the face's layout rules the head-frame positions `pos` ``{name: (3,)}``
    break: P1, P3, P4 farther than :data:`MIDLINE_MM` from x = 0, P2 not :data:`CORNER_MM`
    towards the speaker's left (P2b right), P1 not above P3, P3 not above P4."""
    bad = sum(abs(pos[n][0]) > MIDLINE_MM for n in _MIDLINE if n in pos)
    bad += int("P2" in pos and pos["P2"][0] < CORNER_MM)
    bad += int("P2b" in pos and pos["P2b"][0] > -CORNER_MM)
    order = [n for n in _MIDLINE if n in pos]
    bad += sum(pos[u][1] <= pos[w][1] for u, w in zip(order, order[1:]))
    return int(bad)


def reidentify_face(group: CameraGroup, obs: np.ndarray, markers: Sequence[str],
                    face: Sequence[int], poses, limit_px: float, residuals
                    ) -> tuple[int, list[tuple[int, int]], np.ndarray] | None:
    """Face columns one view names differently from the other, and which view is wrong.

    Parameters
    ----------
    group, obs, face, limit_px, residuals
        As :func:`pair_shares`.
    markers : sequence of str
        Column names.
    poses : callable
        ``poses() -> (R, t)``, the head poses ``(n_frames, 3, 3)``, ``(n_frames, 3)`` (NaN
        where none), asked for only when some pairing disagrees.

    Returns
    -------
    (view, renames, frames) or None
        None when the views agree (or it cannot be decided). Else the index of the view
        that named them wrong, its renames ``[(from_column, to_column), ...]`` and, per
        rename, the frames ``(n_renames, n_frames)`` bool where the pairing holds.
    """
    if len(face) < 2:
        return None
    ok, both, world, res = pair_shares(group, obs, face, limit_px, residuals)
    count = both.sum(axis=0)
    share = ok.sum(axis=0) / np.maximum(count, 1)
    enough = count >= MIN_FRAMES
    own = np.diag(share) * np.diag(enough)
    nf = len(face)
    cand = enough & (share >= MIN_SHARE) & ~np.eye(nf, dtype=bool)
    cand &= (own[:, None] <= MAX_OWN_SHARE) & (own[None, :] <= MAX_OWN_SHARE)
    # as consistent as the pairings both views name alike (not two dots that merely share
    # an epipolar line)
    diag = np.arange(nf)
    alike = res[:, diag, diag][ok[:, diag, diag]]
    if alike.size and cand.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.where(ok, res, np.nan), axis=0)
        # (a tenth of the residual limit at least: noiseless pairings set no scale)
        cand &= med <= max(TYPICAL_FACTOR * float(np.median(alike)), 0.1 * limit_px)
    pairs = []
    for a, b in sorted(zip(*np.nonzero(cand)), key=lambda p: -share[p]):
        if all(a != p[0] and b != p[1] for p in pairs):
            pairs.append((int(a), int(b)))
    if not pairs:
        return None
    names = [markers[j] for j in face]
    R, t = poses()
    head = {}
    for a, b in pairs:
        f = np.flatnonzero(ok[:, a, b] & np.isfinite(R[:, 0, 0]))
        if f.size == 0:
            return None
        head[a, b] = np.median(to_head_frame(world[f, a, b][:, None], R[f], t[f])[:, 0], axis=0)
    kept = {}
    for c in range(nf):
        f = np.flatnonzero(ok[:, c, c] & np.isfinite(R[:, 0, 0]))
        if enough[c, c] and share[c, c] >= MIN_SHARE and f.size:
            kept[names[c]] = np.median(to_head_frame(world[f, c, c][:, None], R[f],
                                                     t[f])[:, 0], axis=0)
    # view 1 right: the point of (a, b) is b; view 0 right: it is a
    by1 = dict(kept, **{names[b]: p for (a, b), p in head.items()})
    by0 = dict(kept, **{names[a]: p for (a, b), p in head.items()})
    cost1, cost0 = layout_violations(by1), layout_violations(by0)
    if cost1 == cost0:
        return None
    k = 0 if cost1 < cost0 else 1          # view 0 wrong: its column a is the marker b
    frames = []
    for a, b in pairs:
        src = a if k == 0 else b
        # the whole run of the track that the pairing confirms somewhere and its own name
        # nowhere (frames where the other view did not see the marker included)
        runs, count = label(np.isfinite(obs[k][:, face[src], 0]))
        confirmed = np.zeros(count + 1, bool)
        confirmed[runs[ok[:, a, b]]] = True
        confirmed[runs[ok[:, src, src]]] = False
        confirmed[0] = False
        frames.append(confirmed[runs] | ok[:, a, b])
    if k == 0:
        return 0, [(face[a], face[b]) for a, b in pairs], np.stack(frames)
    return 1, [(face[b], face[a]) for a, b in pairs], np.stack(frames)


def rename_columns(uv: np.ndarray, flags: np.ndarray, renames: list[tuple[int, int]],
                   frames: np.ndarray, missing: int, keep: np.ndarray | None = None
                   ) -> np.ndarray:
    """Move one view's positions and flags from column ``src`` to ``dst`` in the frames of
    each rename (in place); a source column no rename fills there becomes `missing`.
    Frames where `keep` ``(n_frames, n_markers)`` holds either column are left alone.
    Returns ``(n_frames, n_markers)`` bool, the positions renamed."""
    old_uv, old_fl = uv.copy(), flags.copy()
    moved = np.zeros(flags.shape, bool)
    use = []
    for (src, dst), f in zip(renames, frames):
        f = f.copy()
        if keep is not None:
            f &= ~keep[:, src] & ~keep[:, dst]
        use.append(f)
        uv[f, dst] = old_uv[f, src]
        flags[f, dst] = old_fl[f, src]
        moved[f, dst] = True
    for (src, _), f in zip(renames, use):
        empty = f & ~moved[:, src]
        uv[empty, src] = np.nan
        flags[empty, src] = missing
    return moved


def helmet_face_owners(group: CameraGroup, obs: np.ndarray, face: Sequence[int],
                       refs: Sequence[int], model: np.ndarray, R: np.ndarray, t: np.ndarray,
                       limit_px: float, *, hidden_mm: float, on_dot_px: float,
                       region_mm: float, swap_mm: float, held: np.ndarray | None = None,
                       fill_px: float = 6.0, min_run: int = 3,
                       names: Sequence[str] = FACE_MARKERS,
                       helmet_like: Callable[[int, np.ndarray, int], np.ndarray] | None = None
                       ) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """Dots a helmet point's track and a face marker's share, given to the one they are.

    Two cases, each seen by depth along the view's camera:

    - a helmet point's track on a dot that triangulates with the other view's P1, P3 or P4
      (the midline markers, which face both cameras; a mouth corner turns away behind the
      cheek, and a helmet point behind it comes into view: scenes 1471, 5107),
      where the head pose puts the helmet point more than `hidden_mm` farther from this
      camera than that point, the dot within `fill_px` of where the marker's median place
      puts it on the other view's ray (within twice `region_mm` of the face markers'
      middle, where the view never saw the marker consistently): the face marker hides it
      there, and the dot is the face marker's (scene 2913's left R13 held P1's dot for 29 frames, its residual with the
      right R13 under 1 px, since R13 lies right behind P1 there), unless the dot pairs
      with the other view's own helmet point better than with the marker (scene
      issue826's right R10, on its own dot 0.6 px off its projection, behind P2);
    - a face marker's track on a dot within `on_dot_px` of where the head pose projects a
      helmet point, the dot disagreeing with the other view's face marker (or agreeing at
      a point farther than `swap_mm` from the marker's median place) in at least
      `min_run` frames in a row (a single frame's disagreement is no evidence: tuning scene
      107's left P2, right on its dot, R13 hidden behind it), or in a sighting between
      gaps (:func:`~analysis.capture.plausible.brief_sightings`: no run of the track
      confirms it): the dot is the helmet point's (a helmet point behind the mouth corner coming into view, the
      corner's own dot undetected: scene 3301's right P2 on R10 for 19 frames); by runs
      only to a helmet point the view's track holds in a run of `min_run` frames
      somewhere (one it never holds is hidden from this camera), or, to one it never
      holds, by runs of frames where the dot looks like a helmet dot and not like the
      face marker's (`helmet_like`: scene issue957's right P2, back from a gap onto R10's
      dot as R10 came into view, 68 px in area against P2's 11-14, for 29 frames; P2's
      own dot undetected there or detected beside it); and, to any helmet point, by
      such runs where the dot pairs with the other view's face marker too (the helmet
      point right behind the marker on this camera's ray).

    Only where the receiving column holds no measured position, and for a face marker no
    fill either, unless the fill is within `fill_px` of the dot (a helmet point's own dot
    that happens to triangulate near a face marker the view did not detect is not the
    face marker's).

    Parameters
    ----------
    group : CameraGroup
    obs : (2, n_frames, n_markers, 2) ndarray
        Measured positions, NaN elsewhere.
    face, refs : sequence of int
        Face columns; helmet columns (rows of `model`).
    names : sequence of str
        The face columns' marker names.
    model : (n_refs, 3) ndarray
        Head-frame helmet points.
    R, t : (n_frames, 3, 3), (n_frames, 3) ndarray
        Head poses.
    limit_px : float
        Largest stereo residual of a consistent pairing.
    held : (2, n_frames, n_markers, 2) ndarray, optional
        Every position the tracks hold, fills included (default: `obs`).
    helmet_like : callable, optional
        ``helmet_like(view, frames, column)``: per frame, whether the face column's dot
        there looks like a helmet dot and not like its own (default: never).

    Returns
    -------
    list of (view, frames, from_columns, to_columns)
    """
    from analysis.capture.stereo_check import _closest_on_ray as closest_on_ray
    out = []
    midline = [q for q, name in enumerate(names) if name in _MIDLINE]
    held = obs if held is None else held
    posed = np.isfinite(R[:, 0, 0])
    helmet_world = np.einsum("nij,pj->npi", R, model) + t[:, None]       # (n, n_refs, 3)
    both, res = residuals_of(group, obs[:, :, face])
    heads = to_head_frame(np.where((res <= limit_px)[..., None], both, np.nan), R, t)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmedian(heads, axis=0)                               # (n_face, 3)
        mouth = np.nanmean(centre, axis=0)
    # a mouth corner the views never saw together is where its mirror corner's place puts
    # it (x -> -x), when that is known (tuning scene 117: the left view's R13 on a stray
    # dot, which triangulates with the right P2b 17 px from where P2's mirror puts it)
    for a, b in (("P2", "P2b"),):
        if a in names and b in names:
            ia, ib = list(names).index(a), list(names).index(b)
            for src, dst in ((ia, ib), (ib, ia)):
                if not np.isfinite(centre[dst, 0]) and np.isfinite(centre[src, 0]):
                    centre[dst] = centre[src] * np.array([-1.0, 1.0, 1.0])
    for k in range(2):
        o = 1 - k
        camera = group.cameras[k].center
        far_h = np.linalg.norm(helmet_world - camera, axis=-1)           # (n, n_refs)
        proj_h = group.cameras[k].project(helmet_world.reshape(-1, 3)).reshape(
            helmet_world.shape[:2] + (2,))
        free = ~np.isfinite(obs[k][..., 0])
        fr_all, src_all, dst_all = [], [], []
        claimed = np.zeros(free.shape, bool)
        # how far each helmet point's dot lies from where the pose projects it; a rigid
        # point's own dot within the pose fit's error, a lip's dot wherever the lip is
        off = np.linalg.norm(obs[k][:, refs] - proj_h, axis=-1)          # (n, n_refs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            loose = max(RIGID_FACTOR * float(np.nanmedian(off)), 0.1 * limit_px) \
                if np.isfinite(off).any() else np.inf
        for i, h in enumerate(refs):
            for q, j in enumerate(face):
                corner = q not in midline
                known = bool(np.isfinite(centre[q, 0]))
                if not known and not np.isfinite(mouth[0]):
                    continue
                where, radius = mouth, 2 * region_mm
                with np.errstate(invalid="ignore"):
                    fill_near = np.linalg.norm(held[k][:, j] - obs[k][:, h], axis=-1) <= fill_px
                open_j = ~np.isfinite(held[k][:, j, 0]) | (free[:, j] & fill_near)
                cand = posed & free[:, j] & open_j & ~claimed[:, j] & \
                    np.isfinite(obs[k][:, h, 0]) & np.isfinite(obs[o][:, j, 0])
                if corner:
                    with np.errstate(invalid="ignore"):
                        cand &= off[:, i] > loose
                f = np.flatnonzero(cand)
                if f.size == 0:
                    continue
                pair = np.stack([obs[k][f, h], obs[o][f, j]]) if k == 0 else \
                    np.stack([obs[o][f, j], obs[k][f, h]])
                world, res = residuals_of(group, pair)
                near = np.linalg.norm(world - camera, axis=-1)
                with np.errstate(invalid="ignore"):
                    if known:
                        # where the marker's place puts it on the other view's ray, seen here
                        expect = np.einsum("nij,j->ni", R[f], centre[q]) + t[f]
                        on_ray = closest_on_ray(group.cameras[o], obs[o][f, j], expect)
                        at = np.linalg.norm(group.cameras[k].project(on_ray) - obs[k][f, h],
                                            axis=-1) <= fill_px
                    else:
                        at = np.linalg.norm(to_head_frame(world[:, None], R[f], t[f])[:, 0] -
                                            where, axis=-1) <= radius
                # the dot pairs better with the other view's own helmet point: its own
                # (a corner turned away, the helmet point behind it on the same ray:
                # scene issue826's right R10 under P2, 0.3 px against 1.1-1.2 px)
                with np.errstate(invalid="ignore"):
                    theirs = residuals_of(group, obs[:, f, h])[1] < res
                f = f[(res <= limit_px) & (near + hidden_mm < far_h[f, i]) & at & ~theirs]
                claimed[f, j] = True
                fr_all.append(f), src_all.append(np.full(f.size, h)), dst_all.append(np.full(f.size, j))
        # a run of disagreement gives the dot to a helmet point this view's track holds in a
        # run somewhere, not to one it never does (a point the face marker hides from this
        # camera: issue845's left R13 behind P2, P2 on its own dot, the other view's P2 off
        # for 4 frames)
        held_in_runs = [_in_runs(np.flatnonzero(np.isfinite(obs[k][:, h, 0])), min_run).size > 0
                        for h in refs]
        for q, j in enumerate(face):
            on = np.linalg.norm(obs[k][:, j, None] - proj_h, axis=-1) < on_dot_px  # (n, refs)
            on &= free[:, refs] & posed[:, None]
            f = np.flatnonzero(on.any(axis=1))
            if f.size == 0:
                continue
            f_on = f
            pair = np.stack([obs[k][f, j], obs[o][f, j]]) if k == 0 else \
                np.stack([obs[o][f, j], obs[k][f, j]])
            world, res = residuals_of(group, pair)
            with np.errstate(invalid="ignore"):
                away = np.linalg.norm(to_head_frame(world[:, None], R[f], t[f])[:, 0] -
                                      centre[q], axis=-1) > swap_mm
            f = f[~(res <= limit_px) | away]
            # ... or in a sighting between gaps, which nothing in the track confirms
            # (issue810's right P2, its own dot undetected at a grazing angle, on R10's
            # in one frame between gaps of 8 frames, 7.2 px from the left P2's)
            brief = brief_sightings(np.isfinite(obs[k][:, [j], 0]))[:, 0]
            for i, h in enumerate(refs):
                g = f[on[f, i] & ~claimed[f, h]]
                if held_in_runs[i]:
                    by_runs = _in_runs(g, min_run)
                elif helmet_like is not None and g.size:
                    by_runs = _in_runs(g[helmet_like(k, g, j)], min_run)
                else:
                    by_runs = g[:0]
                g = np.union1d(by_runs, g[brief[g]])
                if g.size:
                    # the whole run of the track on the helmet point's dot, frames where
                    # it agrees with the other view by chance included (scene 3301's right
                    # P2 on R10 for 20 frames, 2 of them within the residual limit), and
                    # across the track's fills on it (scene 2819's return from a gap)
                    with np.errstate(invalid="ignore"):
                        bridge = (np.linalg.norm(held[k][:, j] - proj_h[:, i], axis=-1)
                                  < on_dot_px) & ~np.isfinite(obs[k][:, j, 0])
                    mine = on[:, i] & ~claimed[:, h]
                    runs, _ = label(mine | bridge)
                    hit = np.zeros(runs.max() + 1, bool)
                    hit[runs[g]] = True
                    hit[0] = False
                    g = np.flatnonzero(hit[runs] & mine)
                if helmet_like is not None:
                    # ... and where the dot looks like a helmet dot, not the marker's, in a
                    # run of frames, however well it pairs with the other view's marker: a
                    # helmet point right behind a mouth corner on this camera's ray pairs
                    # with it as well as the corner's own dot (issue1142's right P2, turned
                    # away, 7-10 px, then on R10's 47-50 px dot for 5 frames, 0.4-0.6 px
                    # with the left P2)
                    g_on = f_on[on[f_on, i] & ~claimed[f_on, h]]
                    if g_on.size:
                        g = np.union1d(g, _in_runs(g_on[helmet_like(k, g_on, j)], min_run))
                claimed[g, h] = True
                fr_all.append(g), src_all.append(np.full(g.size, j)), dst_all.append(np.full(g.size, h))
        fr = np.concatenate(fr_all) if fr_all else np.zeros(0, int)
        if fr.size:
            out.append((k, fr, np.concatenate(src_all), np.concatenate(dst_all)))
    return out


def _in_runs(frames: np.ndarray, min_run: int) -> np.ndarray:
    """The sorted frame numbers `frames` that lie in runs of at least `min_run` in a row."""
    if frames.size == 0 or min_run <= 1:
        return frames
    start = np.r_[True, np.diff(frames) != 1]
    run = np.cumsum(start)
    return frames[np.bincount(run)[run] >= min_run]


def residuals_of(group: CameraGroup, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated points and residuals of ``(2, n, 2)`` positions (NaN where either is)."""
    from analysis.capture.stereo_check import reproject_residuals
    with np.errstate(invalid="ignore"):
        return reproject_residuals(group, pair)
