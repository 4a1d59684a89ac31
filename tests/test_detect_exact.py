"""The faster centroid refinement gives the previous one's results to the last bit.

``_reference_refine`` is the array implementation (float32 patches gathered by fancy
indexing, each dot's ring median by a full sort), kept here as the known answer; the
detector now refines in a compiled loop over the dots and their pixels
(``analysis.capture._detect_kernels.refine_pass``, numba), and gives the same results to
the last bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture import detect as D
from _media_helpers import render_dots


def _reference_median(values, mask):
    k = mask.sum(axis=1)
    srt = np.sort(np.where(mask, values, np.inf), axis=1)
    rows = np.arange(values.shape[0])
    lo = srt[rows, np.maximum((k - 1) // 2, 0)]
    hi = srt[rows, np.maximum(k // 2, 0)]
    return np.where(k > 0, (lo + hi) / 2, 0.0)


def _reference_patches(images, which, rows, cols):
    out = np.empty((which.size, rows.shape[1], cols.shape[1]), np.float32)
    for k in np.unique(which):
        sel = np.flatnonzero(which == k)
        out[sel] = images[k][rows[sel][:, :, None], cols[sel][:, None, :]]
    return out


def _reference_refine(images, centres, radius, *, iterations, level, image_index, harmonics):
    n = centres.shape[0]
    h, w = images[0].shape
    which = np.asarray(image_index, dtype=np.int64)
    half = int(np.ceil(radius.max() + 2.5))
    offs = np.arange(-half, half + 1)
    c = centres.copy()
    r2 = (radius[:, None, None] ** 2).astype(np.float32)
    ring2 = ((radius[:, None, None] + 2) ** 2).astype(np.float32)
    for it in range(max(1, iterations)):
        iu = np.rint(c[:, 0]).astype(np.int64)
        iv = np.rint(c[:, 1]).astype(np.int64)
        cols = iu[:, None] + offs[None, :]
        rows = iv[:, None] + offs[None, :]
        inside = (((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :])
        patch = _reference_patches(images, which, np.clip(rows, 0, h - 1),
                                   np.clip(cols, 0, w - 1))
        ddx = (cols - c[:, 0, None]).astype(np.float32)
        ddy = (rows - c[:, 1, None]).astype(np.float32)
        d2 = ddy[:, :, None] ** 2 + ddx[:, None, :] ** 2
        inner = (d2 <= r2) & inside
        if it == 0:
            ring = (d2 > r2) & (d2 <= ring2) & inside
            bg = _reference_median(patch.reshape(n, -1), ring.reshape(n, -1))
            floor = bg
            if level > 0 or harmonics > 0:
                peak = np.where(inner, patch, -np.inf).reshape(n, -1).max(axis=1)
                floor = bg + level * np.maximum(peak - bg, 0)
        if harmonics > 0:
            if it == 0:
                start = c.copy()
                basis = D._ring_harmonics(ddx, ddy, d2, harmonics)
                coef = D._fit_ring(patch, ring, basis, bg)
            else:
                sdx = (cols - start[:, 0, None]).astype(np.float32)
                sdy = (rows - start[:, 1, None]).astype(np.float32)
                basis = D._ring_harmonics(sdx, sdy, sdy[:, :, None] ** 2 + sdx[:, None, :] ** 2,
                                          harmonics)
            back = D._eval_ring(coef, basis)
            span = np.maximum(peak[:, None, None].astype(np.float32) - back, 1.0)
            wgt = np.maximum((patch - back) / span - np.float32(level), 0)
        else:
            wgt = np.maximum(patch - floor[:, None, None].astype(np.float32), 0)
        wgt *= inner
        per_row = wgt.sum(axis=2, dtype=np.float64)
        per_col = wgt.sum(axis=1, dtype=np.float64)
        total = per_row.sum(axis=1)
        ok = total > 0
        new = c.copy()
        new[ok, 0] = (per_col * cols).sum(axis=1)[ok] / total[ok]
        new[ok, 1] = (per_row * rows).sum(axis=1)[ok] / total[ok]
        moved = np.abs(new - c).max()
        c = new
        if moved < 1e-3:
            break
    return c, bg


def _frames(n=4, shape=(180, 240)):
    """Dots of several sizes on a shading, a bar and noise; some at the image's edges; views
    into larger frames (as a detection region is)."""
    rng = np.random.default_rng(7)
    out = []
    for k in range(n):
        centres = np.column_stack([rng.uniform(2, shape[1] - 2, 30),
                                   rng.uniform(2, shape[0] - 2, 30)])
        img = render_dots(shape, centres, rng.uniform(2.0, 7.0, 30), noise=3.0, blur=0.7,
                          seed=k, distractors=True).astype(np.float64)
        img += np.linspace(-30, 30, shape[1])[None, :]          # a shading gradient
        img[60:66, :] += 60                                      # a bright bar
        full = np.zeros((shape[0] + 20, shape[1] + 30), np.uint8)
        full[10:-10, 12:-18] = np.clip(img, 0, 255).astype(np.uint8)
        out.append(full[10:-10, 12:-18])
    return out


@pytest.mark.parametrize("harmonics", [0, 1, 2])
@pytest.mark.parametrize("level", [0.0, 0.5, 0.3])
@pytest.mark.parametrize("iterations", [1, 3])
def test_refinement_is_the_previous_to_the_last_bit(harmonics, level, iterations):
    frames = _frames()
    blobs = D.measure_blobs([(f > 120).astype(np.uint8) * 255 for f in frames], frames)
    keep = (blobs.area >= 3) & ~blobs.border
    centres, area, image = blobs.centre[keep], blobs.area[keep], blobs.image[keep]
    assert len(np.unique(image)) == len(frames) and centres.shape[0] > 60
    radius = D.centroid_radii(area)
    got = D.refine_centroids(frames, centres, radius, iterations=iterations, level=level,
                             image_index=image, harmonics=harmonics)
    want = _reference_refine(frames, centres, radius, iterations=iterations, level=level,
                             image_index=image, harmonics=harmonics)
    for g, w in zip(got, want):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


def test_one_image_and_float_weights_are_the_previous_too():
    frames = _frames(n=1)
    blobs = D.measure_blobs([(frames[0] > 120).astype(np.uint8) * 255], frames)
    keep = blobs.area >= 3
    radius = D.centroid_radii(blobs.area[keep])
    smooth = D.centroid_weights(frames[0], smooth=1.0, background=4)    # float32 weights
    for image in (frames[0], smooth):
        got = D.refine_centroids(image, blobs.centre[keep], radius, iterations=2, level=0.5)
        want = _reference_refine([image], blobs.centre[keep], radius, iterations=2, level=0.5,
                                 image_index=np.zeros(int(keep.sum()), int), harmonics=0)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


def test_ring_median_of_grey_levels_is_the_sorted_median():
    rng = np.random.default_rng(0)
    values = rng.integers(0, 256, (300, 121)).astype(np.uint8)
    mask = rng.random((300, 121)) < rng.uniform(0, 0.6, (300, 1))
    mask[:5] = False                                   # rows without ring pixels: 0
    mask[5] = True
    got = D._masked_median_levels(values, mask)
    want = _reference_median(values.astype(np.float32), mask)
    assert got.dtype == want.dtype == np.float32
    np.testing.assert_array_equal(got, want)
    assert np.all(got[:5] == 0)


def _reference_labels(masks):
    """The previous blob labelling: the graph of runs and scipy's connected components."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h, w = masks[0].shape
    ys, xs, image = [], [], []
    for k, m in enumerate(masks):
        y, x = np.nonzero(m)
        ys.append(y), xs.append(x), image.append(np.full(y.size, k))
    xs, ys, image = (np.concatenate(a).astype(np.int64) for a in (xs, ys, image))
    if xs.size == 0:
        return xs, 0
    row = image * h + ys
    start = np.ones(xs.size, dtype=bool)
    start[1:] = (row[1:] != row[:-1]) | (xs[1:] != xs[:-1] + 1)
    first = np.flatnonzero(start)
    length = np.diff(np.append(first, xs.size))
    r_row, x0 = row[first], xs[first]
    x1 = x0 + length - 1
    stride = w + 3
    lo = np.searchsorted(r_row * stride + x1 + 1, (r_row - 1) * stride + x0, side="left")
    hi = np.searchsorted(r_row * stride + x0 + 1, (r_row - 1) * stride + x1 + 2, side="right")
    count = np.where(ys[first] > 0, np.maximum(hi - lo, 0), 0)
    below = np.repeat(np.arange(first.size), count)
    ends = np.cumsum(count)
    above = np.repeat(lo - ends + count, count) + np.arange(ends[-1] if ends.size else 0)
    graph = coo_matrix((np.ones(below.size, np.int8), (below, above)),
                       shape=(first.size, first.size))
    n, run_lab = connected_components(graph, directed=False)
    return np.repeat(run_lab.astype(np.int64), length), int(n)


def test_blob_labels_are_the_previous_ones():
    rng = np.random.default_rng(3)
    for _ in range(150):
        h, w = (int(x) for x in rng.integers(1, 30, 2))
        masks = [((rng.random((h, w)) < rng.uniform(0.05, 0.7)) * 255).astype(np.uint8)
                 for _ in range(int(rng.integers(1, 4)))]
        lab, xs, ys, image, n = D._label_pixels(masks)
        want, n_want = _reference_labels(masks)
        assert n == n_want
        np.testing.assert_array_equal(lab, want)
        for k, m in enumerate(masks):                     # every foreground pixel, in order
            y, x = np.nonzero(m)
            np.testing.assert_array_equal(xs[image == k], x)
            np.testing.assert_array_equal(ys[image == k], y)


def test_blob_measures_are_the_previous_ones():
    """measure_blobs' compiled sums against the array formulas it replaced."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        h, w = (int(x) for x in rng.integers(1, 30, 2))
        masks = [((rng.random((h, w)) < rng.uniform(0.05, 0.7)) * 255).astype(np.uint8)
                 for _ in range(int(rng.integers(1, 4)))]
        grays = [rng.integers(0, 256, (h, w)).astype(np.uint8) for _ in masks]
        b = D.measure_blobs(masks, grays)
        lab, n = b.labels, b.area.size
        xs, ys = b.cols.astype(float), b.rows.astype(float)
        g = np.concatenate([gr[m > 0] for gr, m in zip(grays, masks)]).astype(float)
        area = np.bincount(lab, minlength=n).astype(float)
        mx, my = np.bincount(lab, xs, n) / area, np.bincount(lab, ys, n) / area
        dx, dy = xs - mx[lab], ys - my[lab]
        cxx = np.bincount(lab, dx * dx, n) / area + 1 / 12
        cyy = np.bincount(lab, dy * dy, n) / area + 1 / 12
        cxy = np.bincount(lab, dx * dy, n) / area
        half_tr = (cxx + cyy) / 2
        root = np.sqrt(((cxx - cyy) / 2) ** 2 + cxy ** 2)
        l1, l2 = half_tr + root, np.maximum(half_tr - root, 1e-12)
        peak = np.zeros(n)
        np.maximum.at(peak, lab, g)
        edge = (b.cols == 0) | (b.rows == 0) | (b.cols == w - 1) | (b.rows == h - 1)
        for got, want in ((b.area, area), (b.centre, np.column_stack([mx, my])),
                          (b.eccentricity, np.sqrt(1 - l2 / l1)),
                          (b.fill, area / (4 * np.pi * np.sqrt(l1 * l2))),
                          (b.circularity, np.bincount(lab, (dx * dx + dy * dy)
                                                      <= (area / np.pi)[lab], n) / area),
                          (b.mean, np.bincount(lab, g, n) / area), (b.peak, peak),
                          (b.border, np.bincount(lab, edge, n) > 0)):
            np.testing.assert_array_equal(got, want)
