"""Compiled kernel (numba) of the centroid refinement of :mod:`analysis.capture.detect`;
imported only by it.

:func:`refine_pass` is one re-centring of an image's dots
(:func:`~analysis.capture.detect.refine_centroids` calls it an image at a time), dot by
dot, pixel by pixel, with the arithmetic of the array version: the same float32
offsets, squared distances, ring medians, direction harmonics and weights, the sums and
the normal equations of the ring fit in float64. Only the order of the float64 sums
differs (numpy sums a row pairwise), so a centroid agrees to about 1e-12 px.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTIONS = dict(cache=True, boundscheck=False, nogil=True)


@njit(**_OPTIONS)
def _median(values, k):   # pragma: no cover (compiled)
    """Median of the first `k` of `values` (float32; 0 when k is 0), as the array version."""
    if k == 0:
        return np.float32(0.0)
    s = np.sort(values[:k])
    return (s[(k - 1) // 2] + s[k // 2]) / np.float32(2.0)


@njit(**_OPTIONS)
def _median_counts(counts, k):   # pragma: no cover (compiled)
    """:func:`_median` of `k` grey levels 0..255 given by their `counts` (256,), without a
    sort: the same float32 value."""
    if k == 0:
        return np.float32(0.0)
    want_lo, want_hi = (k - 1) // 2, k // 2
    seen = 0
    lo = -1
    for level in range(256):
        seen += counts[level]
        if lo < 0 and seen > want_lo:
            lo = level
        if seen > want_hi:
            return (np.float32(lo) + np.float32(level)) / np.float32(2.0)
    return np.float32(0.0)


@njit(**_OPTIONS)
def refine_pass(img, half, c, start, r2, ring2, first, level, harmonics, bg, peak, floor,
                coef, new, levels=False):   # pragma: no cover (compiled)
    """One re-centring of the `n` dots at `c` (n, 2) of image `img`, each in the square of
    ``2 half + 1`` pixels around its rounded centre (pixels outside the image are left out).

    Parameters
    ----------
    img : (h, w) uint8 or float32 ndarray
        The image the dots are in (any strides): one call per image, so no list of images
        is built (a typed list of a batch's frames cost more than their refinement's
        arithmetic in Python calls).
    start : (n, 2) float64 ndarray
        Where the harmonics' directions are taken from (the first pass's centres).
    r2, ring2 : (n,) float32 ndarray
        Squared radii of the window and of the ring's outer edge.
    first : bool
        The first pass: the ring medians `bg`, peaks `peak`, floors `floor` and (with
        `harmonics`) the ring fit `coef` (n, 1 + 2 harmonics) are taken, into the arrays
        given.
    new : (n, 2) float64 ndarray
        Written with the new centres (a dot without weight keeps its centre).
    levels : bool
        The image holds grey levels 0..255 (uint8): the ring medians are taken from the
        levels' counts rather than by sorting (the same values, a third of the work).
    """
    n = c.shape[0]
    h, w = img.shape
    p = q = 2 * half + 1
    m = 1 + 2 * harmonics
    rows = np.empty((1, p), np.int64)
    cols = np.empty((1, q), np.int64)
    c32 = np.zeros(max(m, 1), np.float32)
    lev = np.float32(level)
    ringv = np.empty(p * q, np.float32)
    counts = np.zeros(256, np.int64)
    ddx = np.empty(q, np.float32)
    ddy = np.empty(p, np.float32)
    sdx = np.empty(q, np.float32)
    sdy = np.empty(p, np.float32)
    basis = np.empty(2 * harmonics, np.float32)
    normal = np.empty((m, m))
    rhs = np.empty(m)
    per_row = np.empty(p)
    per_col = np.empty(q)
    one = np.float32(1.0)
    tiny = np.float32(1e-12)
    for i in range(n):
        new[i, 0] = c[i, 0]
        new[i, 1] = c[i, 1]
        iu = np.int64(np.rint(c[i, 0]))
        iv = np.int64(np.rint(c[i, 1]))
        for a in range(q):
            cols[0, a] = iu - half + a
            rows[0, a] = iv - half + a
        for a in range(q):
            ddx[a] = np.float32(cols[0, a] - c[i, 0])
            sdx[a] = np.float32(cols[0, a] - start[i, 0])
        for a in range(p):
            ddy[a] = np.float32(rows[0, a] - c[i, 1])
            sdy[a] = np.float32(rows[0, a] - start[i, 1])
        rr, ro = r2[i], ring2[i]
        # only the square that holds the dot's own ring (the patch fits the largest dot)
        own = min(half, np.int64(np.ceil(np.sqrt(np.float64(ro)) + 0.5)))
        a0, a1 = half - own, half + own + 1
        z = c[i, 0] - iu + half        # the column index a sits at ddx[a] = a - z
        xlo, xhi = half - iu, w - iu + half      # the columns inside the image
        if first:
            k = 0
            top = -np.inf
            any_inner = False
            if harmonics > 0:
                normal[:] = 0.0
                rhs[:] = 0.0
            for y in range(max(a0, half - iv), min(a1, h - iv + half)):
                x0, x1 = _span(ddy[y], ro, z, a0, a1)
                x0, x1 = max(x0, xlo), min(x1, xhi)
                # the ring's columns, and the disc's inside them: intervals, d2 being
                # unimodal along the row (the float32 test of each pixel as it was)
                p0, p1 = _within(ddx, ddy[y], ro, x0, x1)
                q0, q1 = _within(ddx, ddy[y], rr, p0, p1)
                if q1 > q0:
                    any_inner = True
                row = img[rows[0, y]]
                base = iu - half
                for x in range(q0, q1):
                    v = np.float32(row[base + x])
                    if v > top:
                        top = v
                for e in range(2):
                    for x in range(p0, q0) if e == 0 else range(max(q1, q0), p1):
                        v = np.float32(row[base + x])
                        if levels:
                            counts[np.int64(v)] += 1
                        else:
                            ringv[k] = v
                        k += 1
                        if harmonics > 0:      # the ring fit's sums, in the same pass
                            d2 = ddy[y] * ddy[y] + ddx[x] * ddx[x]
                            _harmonics(ddx[x], ddy[y], d2, harmonics, basis, tiny)
                            normal[0, 0] += 1.0
                            rhs[0] += np.float64(one * v)
                            for s in range(2 * harmonics):
                                normal[0, s + 1] += np.float64(one * basis[s])
                                rhs[s + 1] += np.float64(basis[s] * v)
                                for t in range(s, 2 * harmonics):
                                    normal[s + 1, t + 1] += np.float64(basis[s] * basis[t])
            if levels:
                b = _median_counts(counts, k)
                counts[:] = 0
            else:
                b = _median(ringv, k)
            bg[i] = b
            pk = np.float32(top) if any_inner else np.float32(-np.inf)
            peak[i] = pk
            f = b
            if level > 0 or harmonics > 0:
                f = b + lev * max(pk - b, np.float32(0.0))
            floor[i] = f
            if harmonics > 0:
                for s in range(m):
                    for t in range(s):
                        normal[s, t] = normal[t, s]
                count = normal[0, 0]
                if count >= 2 * m:
                    for s in range(1, m):
                        normal[s, s] += 1e-3 * count
                    sol = np.linalg.solve(normal, rhs)
                    for s in range(m):
                        coef[i, s] = sol[s]
                else:
                    coef[i, 0] = b
                    for s in range(1, m):
                        coef[i, s] = 0.0
        per_row[:] = 0.0
        per_col[:] = 0.0
        fl = floor[i]
        pk = peak[i]
        for s in range(m if harmonics > 0 else 0):
            c32[s] = np.float32(coef[i, s])
        for y in range(max(a0, half - iv), min(a1, h - iv + half)):
            x0, x1 = _span(ddy[y], rr, z, a0, a1)
            q0, q1 = _within(ddx, ddy[y], rr, max(x0, xlo), min(x1, xhi))
            row = img[rows[0, y]]
            base = iu - half
            for x in range(q0, q1):
                v = np.float32(row[base + x])
                if harmonics > 0:
                    e2 = sdy[y] * sdy[y] + sdx[x] * sdx[x]
                    _harmonics(sdx[x], sdy[y], e2, harmonics, basis, tiny)
                    back = c32[0] + c32[1] * basis[0]
                    for s in range(1, 2 * harmonics):
                        back += c32[s + 1] * basis[s]
                    span = max(pk - back, one)
                    wgt = max((v - back) / span - lev, np.float32(0.0))
                else:
                    wgt = max(v - fl, np.float32(0.0))
                per_row[y] += np.float64(wgt)
                per_col[x] += np.float64(wgt)
        total = 0.0
        sx = 0.0
        sy = 0.0
        for y in range(p):
            total += per_row[y]
            sy += per_row[y] * rows[0, y]
        for x in range(q):
            sx += per_col[x] * cols[0, x]
        if total > 0:
            new[i, 0] = sx / total
            new[i, 1] = sy / total


@njit(inline="always", **_OPTIONS)
def _within(ddx, dy, reach2, x0, x1):   # pragma: no cover (compiled)
    """The columns ``x0 <= a < x1`` of a patch row at offset `dy` whose squared distance
    ``dy * dy + ddx[a] * ddx[a]`` (float32) is within `reach2`, as ``(first, end)``: one
    interval, the distance falling and then rising along the row."""
    dy2 = dy * dy
    while x0 < x1 and dy2 + ddx[x0] * ddx[x0] > reach2:
        x0 += 1
    while x1 > x0 and dy2 + ddx[x1 - 1] * ddx[x1 - 1] > reach2:
        x1 -= 1
    return x0, x1


@njit(inline="always", **_OPTIONS)
def _span(dy, reach2, z, a0, a1):   # pragma: no cover (compiled)
    """The columns ``a0 <= a < a1`` of a patch row at offset `dy` that may lie within
    ``sqrt(reach2)`` of the centre (column offsets ``a - z``), with a pixel to spare on
    each side: the exact float32 test of each pixel in them then decides, and no pixel
    left out could have passed it."""
    s2 = np.float64(reach2) - np.float64(dy) * np.float64(dy)
    if s2 < -1.0:
        return a0, a0
    s = np.sqrt(max(s2, 0.0)) + 1.0
    return max(a0, np.int64(np.floor(z - s))), min(a1, np.int64(np.ceil(z + s)) + 1)


@njit(inline="always", **_OPTIONS)
def _harmonics(dx, dy, d2, order, out, tiny):   # pragma: no cover (compiled)
    """cos k theta, sin k theta (k = 1..order) of the direction (dx, dy) into `out`, by the
    recurrences of the array version (float32)."""
    rho = np.sqrt(max(d2, tiny))
    c1 = dx / rho
    s1 = dy / rho
    out[0] = c1
    out[1] = s1
    ck, sk = c1, s1
    for k in range(1, order):
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
        out[2 * k] = ck
        out[2 * k + 1] = sk


@njit(**_OPTIONS)
def _root(parent, a):   # pragma: no cover (compiled)
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(**_OPTIONS)
def _root_labels(parent, n_runs):   # pragma: no cover (compiled)
    """Each of the first `n_runs` runs' blob label, 0.. in the order of their roots, and
    the number of blobs."""
    label = np.empty(n_runs, np.int64)
    n = 0
    for i in range(n_runs):
        root = _root(parent, i)
        if root == i:
            label[i] = n
            n += 1
        else:
            label[i] = label[root]
    return label, n


@njit(**_OPTIONS)
def label_runs(xs, ys, image):   # pragma: no cover (compiled)
    """Blob labels of foreground pixels given in raster order, image by image, as
    :func:`analysis.capture.detect._label_pixels`: the pixels cut into runs (horizontal
    stretches of a row), a run joined to the runs of the row above that overlap it or meet
    it diagonally, the blobs numbered in the raster order of their first pixel.

    Parameters
    ----------
    xs, ys, image : (N,) int64 ndarrays
        Column, row and image of every foreground pixel.

    Returns
    -------
    lab : (N,) int64 ndarray
    n : int
    """
    total = xs.size
    run_of = np.empty(total, np.int64)
    parent = np.empty(total, np.int64)
    x0s = np.empty(total, np.int64)
    x1s = np.empty(total, np.int64)
    rys = np.empty(total, np.int64)
    r = -1
    above_a = above_b = 0          # runs of the row above the current row
    row_a = 0                      # the current row's first run
    for k in range(total):
        new_row = k == 0 or ys[k] != ys[k - 1] or image[k] != image[k - 1]
        if new_row or xs[k] != xs[k - 1] + 1:
            if r >= 0:
                _join(parent, x0s, x1s, r, above_a, above_b)
            r += 1
            if new_row:
                adjacent = (k > 0 and image[k] == image[k - 1] and ys[k] == ys[k - 1] + 1)
                if adjacent:
                    above_a, above_b = row_a, r
                else:
                    above_a = above_b = r
                row_a = r
            parent[r] = r
            x0s[r] = xs[k]
            rys[r] = ys[k]
        x1s[r] = xs[k]
        run_of[k] = r
    if r >= 0:
        _join(parent, x0s, x1s, r, above_a, above_b)
    label, n = _root_labels(parent, r + 1)
    lab = np.empty(total, np.int64)
    for k in range(total):
        lab[k] = label[run_of[k]]
    return lab, n


@njit(inline="always", **_OPTIONS)
def _join(parent, x0s, x1s, r, above_a, above_b):   # pragma: no cover (compiled)
    """Join run `r` to the runs ``above_a..above_b - 1`` of the row above that it touches."""
    for o in range(above_a, above_b):
        if x1s[o] >= x0s[r] - 1 and x0s[o] <= x1s[r] + 1:
            a = _root(parent, o)
            b = _root(parent, r)
            if a != b:
                if a < b:
                    parent[b] = a
                else:
                    parent[a] = b


@njit(**_OPTIONS)
def levels_at(image, ys, xs, out):   # pragma: no cover (compiled)
    """``out[k] = image[ys[k], xs[k]]`` (as float64), what numpy's fancy indexing gives."""
    for k in range(ys.size):
        out[k] = np.float64(image[ys[k], xs[k]])


@njit(**_OPTIONS)
def blob_measures(lab, xs, ys, g, n, h, w):   # pragma: no cover (compiled)
    """Area, mean position, moment ellipse, circularity, mean and peak grey level and
    border contact of `n` blobs from their pixels (:func:`~analysis.capture.detect.measure_blobs`),
    with its arithmetic: sums over the pixels in their order, in float64.

    Returns
    -------
    area, mx, my, ecc, fill, circ, mean, peak : (n,) float64 ndarrays
    border : (n,) bool ndarray
    """
    area = np.zeros(n)
    sx = np.zeros(n)
    sy = np.zeros(n)
    sg = np.zeros(n)
    peak = np.zeros(n)
    border = np.zeros(n, np.bool_)
    for k in range(lab.size):
        b = lab[k]
        area[b] += 1.0
        sx[b] += xs[k]
        sy[b] += ys[k]
        sg[b] += g[k]
        if g[k] > peak[b]:
            peak[b] = g[k]
        if xs[k] == 0 or ys[k] == 0 or xs[k] == w - 1 or ys[k] == h - 1:
            border[b] = True
    mx = sx / area
    my = sy / area
    sxx = np.zeros(n)
    syy = np.zeros(n)
    sxy = np.zeros(n)
    inside = np.zeros(n)
    reach = area / np.pi
    for k in range(lab.size):
        b = lab[k]
        dx = xs[k] - mx[b]
        dy = ys[k] - my[b]
        sxx[b] += dx * dx
        syy[b] += dy * dy
        sxy[b] += dx * dy
        if dx * dx + dy * dy <= reach[b]:
            inside[b] += 1.0
    # the +1/12 is a pixel's own second moment: a one-pixel blob is a unit square
    cxx = sxx / area + 1 / 12
    cyy = syy / area + 1 / 12
    cxy = sxy / area
    half_tr = (cxx + cyy) / 2
    root = np.sqrt(((cxx - cyy) / 2) ** 2 + cxy ** 2)
    l1 = half_tr + root
    l2 = np.maximum(half_tr - root, 1e-12)
    ecc = np.sqrt(1 - l2 / l1)
    fill = area / (4 * np.pi * np.sqrt(l1 * l2))
    return area, mx, my, ecc, fill, inside / area, sg / area, peak, border


@njit(**_OPTIONS)
def _dilate_row(y, h, w, dilate, bstart, bx0, bx1, heads, out_x0, out_x1, at):
    # pragma: no cover (compiled)
    """Row `y` of the dilation: the union of the runs of rows ``y - r..y + r`` (each row's
    already sorted), each widened by its element row's half-width and clipped to
    ``0..w-1``, as sorted, disjoint, non-touching runs written from `at` on; returns the
    new end. The rows' lists are merged by their smallest start."""
    rd = (dilate.size - 1) // 2
    for i in range(2 * rd + 1):
        yy = y + i - rd
        heads[i] = bstart[yy] if 0 <= yy < h else 0
    start = at
    while True:
        best = -1
        bx = 0
        for i in range(2 * rd + 1):
            yy = y + i - rd
            if yy < 0 or yy >= h or heads[i] >= bstart[yy + 1]:
                continue
            x = bx0[heads[i]] - dilate[i]
            if best < 0 or x < bx:
                best = i
                bx = x
        if best < 0:
            return at
        r = heads[best]
        heads[best] += 1
        a = max(bx, 0)
        b = min(bx1[r] + dilate[best], w - 1)
        if at > start and a <= out_x1[at - 1] + 1:
            if b > out_x1[at - 1]:
                out_x1[at - 1] = b
        else:
            out_x0[at] = a
            out_x1[at] = b
            at += 1


@njit(**_OPTIONS)
def _grown(a, size):   # pragma: no cover (compiled)
    out = np.empty(size, a.dtype)
    out[:a.size] = a
    return out


@njit(**_OPTIONS)
def closed_runs(px, bounds, h, w, dilate, erode):   # pragma: no cover (compiled)
    """The labelled runs of foreground pixels of binary images after a dilation and then an
    erosion by symmetric structuring elements, from the images' foreground pixels alone: what
    ``cv2.dilate`` then ``cv2.erode`` (their default borders: nothing outside the image for
    the dilation, everything for the erosion), ``cv2.findNonZero`` and :func:`label_runs`
    give, computed on runs (horizontal stretches of a row) instead of whole images.

    Parameters
    ----------
    px : (N, 2) int32 ndarray
        (x, y) of every foreground pixel, in raster order image by image (``cv2.findNonZero``).
    bounds : (m + 1,) int64 ndarray
        Image k's pixels are ``px[bounds[k]:bounds[k + 1]]``.
    h, w : int
        The images' size.
    dilate, erode : (2 r + 1,) int64 ndarrays
        Each structuring element as the half-width of its centred row at offsets
        ``-r..r`` (``[0]``: the step does nothing).

    Returns
    -------
    ry, rx0, rx1 : (R,) int64 ndarrays
        Row, first and last column of every run of the result, in raster order image by
        image.
    first : (m + 1,) int64 ndarray
        Image k's runs are ``first[k]:first[k + 1]``.
    label : (R,) int64 ndarray
        The blob of each run: 8-connected, numbered in the raster order of their first
        pixel.
    n : int
        Number of blobs.
    """
    m = bounds.size - 1
    total = px.shape[0]
    rd = (dilate.size - 1) // 2
    re = (erode.size - 1) // 2
    most = 1                       # the most pixels of one image
    for k in range(m):
        most = max(most, bounds[k + 1] - bounds[k])
    # an image's runs, by row
    bx0 = np.empty(most, np.int64)
    bx1 = np.empty(most, np.int64)
    bstart = np.zeros(h + 1, np.int64)
    # its dilated runs, by row (each source run adds at most one to 2 rd + 1 rows)
    cap = most * (2 * rd + 1) + 1
    dx0 = np.empty(cap, np.int64)
    dx1 = np.empty(cap, np.int64)
    dstart = np.zeros(h + 1, np.int64)
    heads = np.empty(2 * rd + 1, np.int64)
    # a row's intersections (of runs: at most as many as its inputs together)
    ax0 = np.empty(cap, np.int64)
    ax1 = np.empty(cap, np.int64)
    cx0 = np.empty(cap, np.int64)
    cx1 = np.empty(cap, np.int64)
    # the result's runs, grown as needed
    ey = np.empty(total + 16, np.int64)
    ex0 = np.empty(total + 16, np.int64)
    ex1 = np.empty(total + 16, np.int64)
    eimg = np.empty(m + 1, np.int64)
    ne = 0
    for k in range(m):
        eimg[k] = ne
        a, b = bounds[k], bounds[k + 1]
        if b <= a:
            continue
        # runs of the input, counted by row
        bstart[:] = 0
        nb = 0
        for i in range(a, b):
            x = np.int64(px[i, 0])
            y = np.int64(px[i, 1])
            if i == a or y != px[i - 1, 1] or x != px[i - 1, 0] + 1:
                bx0[nb] = x
                bstart[y + 1] += 1
                nb += 1
            bx1[nb - 1] = x
        for y in range(h):
            bstart[y + 1] += bstart[y]
        # the dilation, row by row
        nd = 0
        for y in range(h):
            dstart[y] = nd
            if bstart[min(y + rd + 1, h)] > bstart[max(y - rd, 0)]:
                nd = _dilate_row(y, h, w, dilate, bstart, bx0, bx1, heads, dx0, dx1, nd)
        dstart[h] = nd
        # room for the image's result, so that no array is rebound in the rows' loop (in
        # numba that costs every row, one with no run too): a row's runs are pieces of its
        # own eroded runs cut by its element rows', at most 2 re + 1 times the dilated runs
        if ne + (2 * re + 1) * nd > ey.size:
            grown = max(2 * ey.size, ne + (2 * re + 1) * nd)
            ey = _grown(ey, grown)
            ex0 = _grown(ex0, grown)
            ex1 = _grown(ex1, grown)
        # the erosion: a row's runs, eroded along the row by each element row's
        # half-width, intersected over the element's rows (rows outside the image, and
        # columns outside it, count as foreground); a row without dilated runs has none
        for y in range(h):
            if dstart[y + 1] == dstart[y]:
                continue
            na = 0
            for r in range(dstart[y], dstart[y + 1]):
                lo = dx0[r] + erode[re] if dx0[r] > 0 else np.int64(0)
                hi = dx1[r] - erode[re] if dx1[r] < w - 1 else np.int64(w - 1)
                if lo <= hi:
                    ax0[na] = lo
                    ax1[na] = hi
                    na += 1
            for dy in range(-re, re + 1):
                yy = y + dy
                if na == 0:
                    break
                if dy == 0 or yy < 0 or yy >= h:
                    continue
                hw = erode[dy + re]
                nc = 0
                i = 0
                for r in range(dstart[yy], dstart[yy + 1]):
                    lo = dx0[r] + hw if dx0[r] > 0 else np.int64(0)
                    hi = dx1[r] - hw if dx1[r] < w - 1 else np.int64(w - 1)
                    if lo > hi:
                        continue
                    while i < na and ax1[i] < lo:
                        i += 1
                    j = i
                    while j < na and ax0[j] <= hi:
                        s = max(ax0[j], lo)
                        t = min(ax1[j], hi)
                        if s <= t:
                            cx0[nc] = s
                            cx1[nc] = t
                            nc += 1
                        j += 1
                na = nc
                for i in range(nc):
                    ax0[i] = cx0[i]
                    ax1[i] = cx1[i]
            for i in range(na):
                ey[ne] = y
                ex0[ne] = ax0[i]
                ex1[ne] = ax1[i]
                ne += 1
    eimg[m] = ne
    # 8-connected blobs of the result's runs, as label_runs joins them
    parent = np.empty(ne, np.int64)
    for k in range(m):
        above_a = above_b = eimg[k]
        row_a = eimg[k]
        for r in range(eimg[k], eimg[k + 1]):
            parent[r] = r
            if r == eimg[k] or ey[r] != ey[r - 1]:
                if r > eimg[k] and ey[r] == ey[r - 1] + 1:
                    above_a, above_b = row_a, r
                else:
                    above_a = above_b = r
                row_a = r
            _join(parent, ex0, ex1, r, above_a, above_b)
    label, n = _root_labels(parent, ne)
    return ey[:ne], ex0[:ne], ex1[:ne], eimg, label, n


@njit(**_OPTIONS)
def closed_pixels(px, bounds, h, w, dilate, erode):   # pragma: no cover (compiled)
    """The labelled foreground pixels of binary images after a dilation and then an erosion
    (:func:`closed_runs`, same arguments): what ``cv2.dilate``, ``cv2.erode``,
    ``cv2.findNonZero`` and :func:`label_runs` give.

    Returns
    -------
    lab, xs, ys, image : (M,) int64 ndarrays
        Blob label, column, row and image of every foreground pixel of the result, in
        raster order image by image.
    n : int
        Number of blobs.
    """
    ey, ex0, ex1, eimg, label, n = closed_runs(px, bounds, h, w, dilate, erode)
    m = eimg.size - 1
    npx = 0
    for i in range(ey.size):
        npx += ex1[i] - ex0[i] + 1
    lab = np.empty(npx, np.int64)
    xs = np.empty(npx, np.int64)
    ys = np.empty(npx, np.int64)
    image = np.empty(npx, np.int64)
    p = 0
    for k in range(m):
        for r in range(eimg[k], eimg[k + 1]):
            for x in range(ex0[r], ex1[r] + 1):
                lab[p] = label[r]
                xs[p] = x
                ys[p] = ey[r]
                image[p] = k
                p += 1
    return lab, xs, ys, image, n



@njit(**_OPTIONS)
def points_above(image, blocks, low, bound, xofs, alpha, yofs, beta, out):
    # pragma: no cover (compiled)
    """The pixels of an image brighter than `low` interpolated up 4 times, as
    ``cv2.compare(image, cv2.resize(low, ..., INTER_LINEAR), CMP_GT)`` then
    ``cv2.findNonZero`` give them, without the full-size interpolation.

    OpenCV interpolates grey levels in fixed point: along the row ``S = a0 alpha0 +
    a1 alpha1`` (weights of 11 bits), then across the rows ``((S0 >> 4) beta0 >> 16) +
    ((S1 >> 4) beta1 >> 16) + 2 >> 2``; each pair of weights sums to 2048, so the value
    is at least the least of the low pixels it weighs: `bound`, the 3 x 3 minimum of
    `low`, at each block of 4 x 4 pixels. Only in the blocks whose brightest pixel is
    above the block's bound are the pixels above it compared with their interpolated
    value; a frame of dots has few such blocks.

    Parameters
    ----------
    image : (h, w) uint8 ndarray
    blocks : (rows, cols) uint32 ndarray
        Each block's column maxima (over its 4 rows), one byte a column, as 4 bytes of a
        word (little-endian; 0 beyond the image).
    low, bound : (rows, cols) uint8 ndarrays
        ``rows * 4 >= h``, ``cols * 4 >= w``.
    xofs, alpha : (w, 2) int64 ndarrays
        The low columns and weights of every image column; `yofs`, `beta`: of every row.
    out : (h * w, 2) int32 ndarray
        Written with the (x, y) of the pixels found, in raster order.

    Returns
    -------
    int
        The number of pixels found.
    """
    h, w = image.shape
    rows, cols = blocks.shape
    hits = np.empty(cols, np.int64)
    byte = np.uint32(255)
    n = 0
    for j in range(rows):
        k = 0
        for c0 in range(0, cols, 16):   # 16 blocks at once, most of them with no hit
            c1 = min(c0 + 16, cols)
            some = np.uint32(0)
            for i in range(c0, c1):
                some |= _above(blocks[j, i], np.uint32(bound[j, i]), byte)
            if some == 0:
                continue
            for i in range(c0, c1):
                if _above(blocks[j, i], np.uint32(bound[j, i]), byte):
                    hits[k] = i
                    k += 1
        for y in range(4 * j, min(4 * j + 4, h) if k else 0):
            r0 = low[yofs[y, 0]]
            r1 = low[yofs[y, 1]]
            b0 = beta[y, 0]
            b1 = beta[y, 1]
            for c in range(k):
                i = hits[c]
                b = bound[j, i]
                for x in range(4 * i, min(4 * i + 4, w)):
                    g = image[y, x]
                    if g <= b:
                        continue
                    s0 = np.int64(r0[xofs[x, 0]]) * alpha[x, 0] + np.int64(r0[xofs[x, 1]]) * alpha[x, 1]
                    s1 = np.int64(r1[xofs[x, 0]]) * alpha[x, 0] + np.int64(r1[xofs[x, 1]]) * alpha[x, 1]
                    if g > ((((s0 >> 4) * b0) >> 16) + (((s1 >> 4) * b1) >> 16) + 2) >> 2:
                        out[n, 0] = x
                        out[n, 1] = y
                        n += 1
    return n


@njit(inline="always", **_OPTIONS)
def _above(v, b, byte):   # pragma: no cover (compiled)
    """1 if any of the 4 bytes of `v` is above `b`, else 0 (uint32)."""
    return (((v & byte) > b) | (((v >> np.uint32(8)) & byte) > b)
            | (((v >> np.uint32(16)) & byte) > b) | ((v >> np.uint32(24)) > b))
