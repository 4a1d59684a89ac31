"""Compiled kernels (numba) of :mod:`analysis.animation.deform`; imported only by it.

The constants of one mesh are a float64 array ``k``: P1, P2, P3, P4, P2b at rest
(``k[0:15]``), the TMJ centre at rest ``C`` (``k[15:18]``) and the first vertex of each of
the six vertex groups and the vertex count (``k[18:25]``, :attr:`FaceWeights.starts`).
``cols`` is :attr:`FaceWeights.columns` (x, y, z at rest, jaw weight, Eq. 9 coefficients
of the vertex's own lip marker and of its corner), possibly with a longer row stride.

Per frame, 40 float32 parameters: ``cos a, sin a`` of the jaw angle, the translation
``C - R C + T`` (its y and z), then for each group the displacements ``(a, b)`` of its own
lip marker and its corner (zero for groups 0 and 1): P1 and P2 or P2b from rest in the
upper region; in the lower region P3 and P2 or P2b minus where the jaw alone takes them,
``P(t) - J(P(t0))``. Every vertex is then
``v + w (R v + C - R C + T - v) + k_own a + k_corner b``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTIONS = dict(cache=True, fastmath=True, boundscheck=False, nogil=True)
N_PARAMS = 40


@njit(inline="always", **_OPTIONS)
def frame_parameters(k, d, t, p):   # pragma: no cover (compiled)
    """The 40 parameters of one frame into `p`, from displacements `d` (4, 3) of P1..P4
    and the jaw `t` (angle from rest, ty, tz)."""
    c64, s64 = np.cos(t[0]), np.sin(t[0])
    cy64 = k[16] - (c64 * k[16] - s64 * k[17]) + t[1]
    cz64 = k[17] - (s64 * k[16] + c64 * k[17]) + t[2]
    p[0], p[1], p[2], p[3] = c64, s64, cy64, cz64
    for j in range(4, 16):
        p[j] = 0.0
    for g in (2, 3):                                          # upper: P1, P2 (P2b mirrored)
        j = 4 + 6 * g
        p[j], p[j + 1], p[j + 2] = d[0, 0], d[0, 1], d[0, 2]
        p[j + 3] = d[1, 0] if g == 2 else -d[1, 0]
        p[j + 4], p[j + 5] = d[1, 1], d[1, 2]
    for g in (4, 5):                                          # lower: P3, P2 (P2b mirrored)
        j = 4 + 6 * g
        py, pz = k[7], k[8]
        p[j] = d[2, 0]
        p[j + 1] = py + d[2, 1] - (c64 * py - s64 * pz + cy64)
        p[j + 2] = pz + d[2, 2] - (s64 * py + c64 * pz + cz64)
        m = 1 if g == 4 else 4
        py, pz = k[3 * m + 1], k[3 * m + 2]
        p[j + 3] = d[1, 0] if g == 4 else -d[1, 0]
        p[j + 4] = py + d[1, 1] - (c64 * py - s64 * pz + cy64)
        p[j + 5] = pz + d[1, 2] - (s64 * py + c64 * pz + cz64)


@njit(inline="always", **_OPTIONS)
def _group(cols, lo, hi, p, g, ox, oy, oz):   # pragma: no cover (compiled)
    cs, sn, cy, cz = p[0], p[1], p[2], p[3]
    j = 4 + 6 * g
    ax, ay, az, bx, by, bz = p[j], p[j + 1], p[j + 2], p[j + 3], p[j + 4], p[j + 5]
    # slices with loops from 0: numba then knows no index is negative and the loop
    # vectorises. The terms that are zero in a group are left out (group 0: nothing
    # moves it; 1: no lip term; 2 and 3: jaw weight 0), which changes no bit: each is a
    # product by 0 added.
    X, Y, Z = cols[0, lo:hi], cols[1, lo:hi], cols[2, lo:hi]
    W, K0, K1 = cols[3, lo:hi], cols[4, lo:hi], cols[5, lo:hi]
    OX, OY, OZ = ox[lo:hi], oy[lo:hi], oz[lo:hi]
    if g == 0:
        for i in range(X.shape[0]):
            OX[i], OY[i], OZ[i] = X[i], Y[i], Z[i]
    elif g == 1:
        for i in range(X.shape[0]):
            x, y, z, w = X[i], Y[i], Z[i], W[i]
            OX[i] = x
            OY[i] = y + w * (cs * y - sn * z + cy - y)
            OZ[i] = z + w * (sn * y + cs * z + cz - z)
    elif g <= 3:
        for i in range(X.shape[0]):
            x, y, z, q0, q1 = X[i], Y[i], Z[i], K0[i], K1[i]
            OX[i] = x + q0 * ax + q1 * bx
            OY[i] = y + q0 * ay + q1 * by
            OZ[i] = z + q0 * az + q1 * bz
    else:
        for i in range(X.shape[0]):
            x, y, z, w, q0, q1 = X[i], Y[i], Z[i], W[i], K0[i], K1[i]
            OX[i] = x + q0 * ax + q1 * bx
            OY[i] = y + w * (cs * y - sn * z + cy - y) + q0 * ay + q1 * by
            OZ[i] = z + w * (sn * y + cs * z + cz - z) + q0 * az + q1 * bz


@njit(inline="always", **_OPTIONS)
def _frame(cols, k, p, ox, oy, oz):   # pragma: no cover (compiled)
    for g in range(6):
        _group(cols, int(k[18 + g]), int(k[19 + g]), p, g, ox, oy, oz)


@njit("void(f8[:, ::1], f8[::1], f8[::1], f4[:, ::1], f4[:, ::1])", **_OPTIONS)
def step(d, t, k, cols, out):   # pragma: no cover (compiled)
    """One frame: `d` (4, 3), `t` (3,), `out` (3, n or the padded row length of `cols`)
    float32, coordinates first.

    The signatures are explicit: other dtypes and layouts are a TypeError at once
    (the caller converts them), never a new compilation."""
    n = int(k[24])
    if (d.shape[0] != 4 or d.shape[1] != 3 or t.shape[0] != 3 or out.shape[0] != 3
            or (out.shape[1] != n and out.shape[1] != cols.shape[1]) or cols.shape[1] < n):
        raise ValueError("a frame takes displacements (4, 3) and the TMJ (angle, ty, tz)")
    p = np.empty(N_PARAMS, dtype=np.float32)
    frame_parameters(k, d, t, p)
    _frame(cols, k, p, out[0], out[1], out[2])


@njit("void(f8[:, :, ::1], f8[:, ::1], f8[::1], f4[:, ::1], f4[:, :, ::1])", **_OPTIONS)
def batch(d, t, k, cols, out):   # pragma: no cover (compiled)
    """Frames `d` (F, 4, 3), `t` (F, 3) into `out` (F, 3, n or padded) float32."""
    nf, n = d.shape[0], int(k[24])
    if (d.shape[1] != 4 or d.shape[2] != 3 or t.shape[0] != nf or t.shape[1] != 3
            or out.shape[0] != nf or out.shape[1] != 3
            or (out.shape[2] != n and out.shape[2] != cols.shape[1]) or cols.shape[1] < n):
        raise ValueError("shapes")
    p = np.empty(N_PARAMS, dtype=np.float32)
    for f in range(nf):
        frame_parameters(k, d[f], t[f], p)
        _frame(cols, k, p, out[f, 0], out[f, 1], out[f, 2])

