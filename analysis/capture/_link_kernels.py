"""Compiled kernels (numba) of the 2D linker of :mod:`analysis.capture.tracking`; imported
only by it.

:func:`link_frames` is the linker's frame step over a chunk of consecutive rows (the
prediction, the gates, the anchors, the costs, the dots seen in the frame before, the
assignment, the state updates and the ``uncertain`` flag); :func:`linear_sum_assignment`
is its solver, the algorithm of :func:`scipy.optimize.linear_sum_assignment` (the
shortest augmenting path of Crouse 2016, as scipy's ``rectangular_lsap.cpp`` implements
it: the same visiting order, tie rule and dual updates, on the costs as given, which
scipy 1.17 no longer shifts by their least entry), so that it picks scipy's assignment
whenever several are optimal. Each reproduces the array version's arithmetic
(the same products, sums and square roots in the same order), so that the results are
the array version's to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.markers import TRACK_FLAGS

_OPTIONS = dict(cache=True, boundscheck=False, nogil=True)

_BIG = 1e9
"""The cost of a pair the linker forbids (as :data:`analysis.capture.tracking._BIG`)."""

_UNCERTAIN = TRACK_FLAGS["uncertain"]


@njit(**_OPTIONS)
def _distances_into(last, pred, followed, points, error, dist):   # pragma: no cover (compiled)
    """:func:`match_distances` into ``error[:m, :n]`` and ``dist[:m, :n]``."""
    m, n = pred.shape[0], points.shape[0]
    for i in range(m):
        ax, ay = last[i, 0], last[i, 1]
        bx, by = pred[i, 0] - ax, pred[i, 1] - ay
        ab2 = max(bx * bx + by * by, 1e-300)
        for k in range(n):
            ex, ey = pred[i, 0] - points[k, 0], pred[i, 1] - points[k, 1]
            e = np.sqrt(ex * ex + ey * ey)
            error[i, k] = e
            if followed[i]:
                px, py = points[k, 0] - ax, points[k, 1] - ay
                t = min(max((px * bx + py * by) / ab2, 0.0), 1.0)
                dx, dy = px - t * bx, py - t * by
                dist[i, k] = np.sqrt(dx * dx + dy * dy)
            else:
                dist[i, k] = e


@njit(**_OPTIONS)
def match_distances(last, pred, followed, points):   # pragma: no cover (compiled)
    """``(error, dist)``, both ``(len(pred), len(points))`` float64: each point's distance to
    each marker's prediction, and the distance the marker matches on: to the segment from its
    last position to its prediction where `followed` (it was matched in the frame before),
    else to the prediction."""
    error = np.empty((pred.shape[0], points.shape[0]))
    dist = np.empty((pred.shape[0], points.shape[0]))
    _distances_into(last, pred, followed, points, error, dist)
    return error, dist


@njit(**_OPTIONS)
def _solver(nr, nc):   # pragma: no cover (compiled)
    """Work arrays for :func:`_assign` of up to `nr` rows and `nc` columns."""
    return (np.empty(nr), np.empty(nc), np.empty(nc),
            np.empty(nc, np.int64), np.empty(nc, np.int64), np.empty(nc, np.int64),
            np.empty(nr, np.bool_), np.empty(nc, np.bool_))


@njit(**_OPTIONS)
def _assign(cost, nr, nc, work, col4row):   # pragma: no cover (compiled)
    """The least-cost assignment of the rows of ``cost[:nr, :nc]`` (``nr <= nc``, finite
    entries) to distinct columns, into ``col4row[:nr]``; scipy's algorithm step by step.

    Returns
    -------
    bool
        False when no assignment of finite cost exists (scipy raises then).
    """
    u, v, spc, path, row4col, remaining, sr, sc = work
    if nr == 0 or nc == 0:
        return True
    for i in range(nr):
        u[i] = 0.0
        col4row[i] = -1
    for j in range(nc):
        v[j] = 0.0
        path[j] = -1
        row4col[j] = -1
    for cur in range(nr):
        # the shortest augmenting path from row `cur`
        n_left = nc
        for it in range(nc):
            # in reverse: a constant cost matrix gives the identity (scipy #11602)
            remaining[it] = nc - it - 1
        sr[:nr] = False
        sc[:nc] = False
        spc[:nc] = np.inf
        min_val = 0.0
        i = cur
        sink = -1
        while sink == -1:
            index = -1
            lowest = np.inf
            sr[i] = True
            for it in range(n_left):
                j = remaining[it]
                r = min_val + cost[i, j] - u[i] - v[j]
                if r < spc[j]:
                    path[j] = i
                    spc[j] = r
                # among equal costs, one that is a new sink (a free column)
                if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1):
                    lowest = spc[j]
                    index = it
            min_val = lowest
            if min_val == np.inf:
                return False
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            sc[j] = True
            n_left -= 1
            remaining[index] = remaining[n_left]
        # the dual variables
        u[cur] += min_val
        for i in range(nr):
            if sr[i] and i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in range(nc):
            if sc[j]:
                v[j] -= min_val - spc[j]
        # the augmentation
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            j, col4row[i] = col4row[i], j
            if i == cur:
                break
    return True


@njit(**_OPTIONS)
def linear_sum_assignment(cost):   # pragma: no cover (compiled)
    """``(rows, cols)`` of :func:`scipy.optimize.linear_sum_assignment` for a cost matrix
    with at least as many columns as rows and finite entries (the same assignment, ties
    included).

    Raises
    ------
    ValueError
        When `cost` has more rows than columns, or no assignment of finite cost exists.
    """
    nr, nc = cost.shape
    if nr > nc:
        raise ValueError("the cost matrix has more rows than columns")
    col4row = np.empty(nr, np.int64)
    if not _assign(np.ascontiguousarray(cost), nr, nc, _solver(nr, nc), col4row):
        raise ValueError("cost matrix is infeasible")
    return np.arange(nr), col4row


@njit(**_OPTIONS)
def link_frames(points, offsets, rows, anchor_ptr, anchor_marker, anchor_uv,
                last, vel, miss, own, matched, previous, previous_held, n_previous,
                prior_decay, max_coast, gate, gate_growth, max_gate, gate_margin, least_gate,
                keep, snap, persist_radius, ambiguity, out_uv, out_flags):   # pragma: no cover
    """The linker's frame step (:func:`analysis.capture.tracking._link_one_way`) over a chunk
    of rows, the linker's state updated in place.

    Parameters
    ----------
    points : (N, 2) float64 ndarray
        The dots of the frames the chunk reads, frame after frame.
    offsets : (n_frames + 1,) int64 ndarray
        Frame ``f``'s dots are ``points[offsets[f]:offsets[f + 1]]``.
    rows : (L,) int64 ndarray
        The frames (indices into `offsets`) linked, in the pass's order.
    anchor_ptr : (L + 1,) int64 ndarray
        Step ``p``'s positions set by a person are entries ``anchor_ptr[p]..anchor_ptr[p + 1]
        - 1`` of `anchor_marker` (marker index) and `anchor_uv` (``(u, v)``, NaN: absent),
        in the order the linker takes them.
    last, vel : (m, 2) float64 ndarray
        Each marker's last position and velocity.
    miss : (m,) int64 ndarray
        Frames each marker has been lost.
    own : (m,) float64 ndarray
        Each marker's fading largest prediction error.
    matched : (m,) float64 ndarray
        Frames each marker has been matched in.
    previous : (capacity, 2) float64 ndarray
        The dots of the frame before (its first `n_previous[0]`), at least as many as a frame
        of the chunk has.
    previous_held : (capacity,) bool ndarray
        Which of them a marker held.
    n_previous : (1,) int64 ndarray
    prior_decay : (K,) float64 ndarray
        The own gate's prior after ``f`` matched frames (index ``min(f, K - 1)``, the last
        entry the value for every later frame).
    max_coast, gate, gate_growth, max_gate, gate_margin, keep, snap, persist_radius, ambiguity
        As the linker's settings (`keep`: the own gate's fading factor a frame).
    least_gate : float
        ``min_gate_share * gate``.
    out_uv : (L, m, 2) float64 ndarray
        Written where a marker is found in step ``p`` (NaN before).
    out_flags : (L, m) uint8 ndarray
        0 where a marker is found, with ``uncertain`` for an ambiguous match (``missing``
        before).
    """
    m = last.shape[0]
    cap = 1
    for p in range(rows.shape[0]):
        cap = max(cap, offsets[rows[p] + 1] - offsets[rows[p]])
    work = _solver(m, cap + m)
    cost = np.empty((m, cap + m))
    error = np.empty((m, cap))
    dist = np.empty((m, cap))
    col4row = np.empty(m, np.int64)
    pred = np.empty((m, 2))
    gates = np.empty(m)
    fixed = np.empty(m, np.bool_)
    absent = np.empty(m, np.bool_)
    found = np.empty(m, np.bool_)
    active = np.empty(m, np.int64)
    last_a = np.empty((m, 2))
    pred_a = np.empty((m, 2))
    followed = np.empty(m, np.bool_)
    free = np.empty(cap, np.bool_)
    cand = np.empty(cap, np.int64)
    points_c = np.empty((cap, 2))
    seen = np.empty(cap, np.bool_)
    held = np.empty(cap, np.bool_)
    one = np.empty((1, cap))
    for p in range(rows.shape[0]):
        d = points[offsets[rows[p]]:offsets[rows[p] + 1]]
        n = d.shape[0]
        for i in range(m):
            coast = min(miss[i] + 1, max_coast + 1)
            pred[i, 0] = last[i, 0] + vel[i, 0] * coast
            pred[i, 1] = last[i, 1] + vel[i, 1] * coast
            scale = max(own[i], prior_decay[min(int(matched[i]), prior_decay.shape[0] - 1)])
            base = min(max(gate_margin * scale, least_gate), gate)
            gates[i] = min(base + gate_growth * min(miss[i], 1000), max_gate)
            fixed[i] = False
            absent[i] = False
            found[i] = False
        free[:n] = True
        for q in range(anchor_ptr[p], anchor_ptr[p + 1]):
            j = anchor_marker[q]
            u, v = anchor_uv[q, 0], anchor_uv[q, 1]
            fixed[j] = True
            if np.isnan(u):
                absent[j] = True
                continue
            # snapped to the nearest free dot within `snap` (tracking._snap)
            n_free = 0
            for k in range(n):
                if free[k]:
                    ex, ey = u - d[k, 0], v - d[k, 1]
                    e = np.sqrt(ex * ex + ey * ey)
                    one[0, n_free] = _BIG if e > snap else e
                    cand[n_free] = k
                    n_free += 1
            if np.isfinite(u) and n_free:
                _assign(one, 1, n_free, work, col4row)
                if one[0, col4row[0]] < _BIG:
                    k = cand[col4row[0]]
                    free[k] = False
                    u, v = d[k, 0], d[k, 1]
                    out_uv[p, j, 0], out_uv[p, j, 1] = u, v
                    out_flags[p, j] = 0
            last[j, 0], last[j, 1] = u, v
            vel[j, 0] = vel[j, 1] = 0.0
            miss[j] = 0
        n_a = 0
        returning = False
        for i in range(m):
            own[i] *= keep
            if not fixed[i] and np.isfinite(pred[i, 0]):
                active[n_a] = i
                last_a[n_a] = last[i]
                pred_a[n_a] = pred[i]
                followed[n_a] = miss[i] == 0
                returning |= miss[i] > 0
                n_a += 1
        n_c = 0
        for k in range(n):
            if free[k]:
                cand[n_c] = k
                points_c[n_c] = d[k]
                n_c += 1
        if n_a and n_c:
            _distances_into(last_a[:n_a], pred_a[:n_a], followed[:n_a], points_c[:n_c],
                            error, dist)
            for a in range(n_a):
                g = gates[active[a]]
                for c in range(n_c):
                    cost[a, c] = dist[a, c] if dist[a, c] <= g else _BIG
            if n_previous[0] and returning:
                # dots seen in the frame before, and those a marker held there
                for c in range(n_c):
                    seen[c] = held[c] = False
                    for q in range(n_previous[0]):
                        ex = points_c[c, 0] - previous[q, 0]
                        ey = points_c[c, 1] - previous[q, 1]
                        if np.sqrt(ex * ex + ey * ey) <= persist_radius:
                            seen[c] = True
                            held[c] |= previous_held[q]
                for a in range(n_a):
                    if miss[active[a]] > 0:
                        for c in range(n_c):
                            if (seen[c] and dist[a, c] > gate) or held[c]:
                                cost[a, c] = _BIG
            for a in range(n_a):
                for b in range(n_a):
                    cost[a, n_c + b] = max_gate + 1.0 if a == b else _BIG
            if not _assign(cost, n_a, n_c + n_a, work, col4row):
                raise ValueError("cost matrix is infeasible")
            for a in range(n_a):
                c = col4row[a]
                if c >= n_c or not cost[a, c] < _BIG:
                    continue
                j = active[a]
                k = cand[c]
                free[k] = False
                if miss[j] == 0:
                    own[j] = max(own[j], error[a, c])
                    vel[j, 0] = d[k, 0] - last[j, 0]
                    vel[j, 1] = d[k, 1] - last[j, 1]
                else:
                    # a return from a gap is held still (a wrong return must not carry
                    # the marker off at a wrong velocity)
                    vel[j, 0] = vel[j, 1] = 0.0
                matched[j] += 1
                last[j, 0], last[j, 1] = d[k, 0], d[k, 1]
                miss[j] = 0
                out_uv[p, j, 0], out_uv[p, j, 1] = d[k, 0], d[k, 1]
                out_flags[p, j] = 0
                found[j] = True
                if n_c > 1:
                    # another dot almost as near as the matched one (inside the gate)
                    first = second = np.inf
                    for b in range(n_c):
                        x = dist[a, b] if dist[a, b] <= gates[j] else np.inf
                        if x < first:
                            first, second = x, first
                        elif x < second:
                            second = x
                    if second < ambiguity * dist[a, c]:
                        out_flags[p, j] |= _UNCERTAIN
        for i in range(m):
            if (not found[i] and not fixed[i]) or absent[i]:
                miss[i] += 1
            if miss[i] > max_coast:
                vel[i, 0] = vel[i, 1] = 0.0
        for k in range(n):
            previous[k] = d[k]
            previous_held[k] = not free[k]
        n_previous[0] = n
