"""Hermite cubic interpolation between articulatory targets (Section 3.7, Eq. 1).

Between consecutive targets ``I`` (at ``t_j``) and ``F`` (at ``t_{j+1}``) the value is

    ``I (2s^3 - 3s^2 + 1) + F (-2s^3 + 3s^2)``,  ``s = (t - t_j) / (t_{j+1} - t_j)``,

the Hermite basis of Eq. (1) with both tangents zero: the curve passes through every
target with zero derivative there, so each target is a stationary point of the
trajectory (as Section 3.4 finds them). Outside the knots the first or last value holds.
"""

from __future__ import annotations

import numpy as np


def _spans(knot_t: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    j = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, len(knot_t) - 2)
    span = knot_t[j + 1] - knot_t[j]
    return j, span, (t - knot_t[j]) / span


def hermite(knot_t: np.ndarray, knot_v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise Hermite cubic through targets with zero derivative at each (Eq. 1).

    Parameters
    ----------
    knot_t : (n_knots,) ndarray
        Strictly increasing target instants, s (at least two).
    knot_v : (n_knots, d) ndarray
        Target values.
    t : (n,) ndarray
        Query instants, s.

    Returns
    -------
    (n, d) ndarray

    Examples
    --------
    >>> hermite(np.array([0.0, 1.0]), np.array([[0.0], [2.0]]), np.array([0.0, 0.5, 1.0, 2.0]))[:, 0]
    array([0., 1., 2., 2.])
    """
    knot_t = np.asarray(knot_t, dtype=float)
    knot_v = np.asarray(knot_v, dtype=float)
    j, _, s = _spans(knot_t, t)
    s = np.clip(s, 0.0, 1.0)[:, None]
    h0 = 2 * s ** 3 - 3 * s ** 2 + 1
    return knot_v[j] * h0 + knot_v[j + 1] * (1 - h0)


def hermite_derivative(knot_t: np.ndarray, knot_v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`hermite` at `t`, ``(n, d)`` (units of `knot_v` per second).

    ``d/dt = (F - I) (6s - 6s^2) / (t_{j+1} - t_j)``: zero at every knot, and zero
    outside the knots where the curve holds its end values.
    """
    knot_t = np.asarray(knot_t, dtype=float)
    knot_v = np.asarray(knot_v, dtype=float)
    j, span, s = _spans(knot_t, t)
    inside = (s >= 0.0) & (s <= 1.0)
    s = np.clip(s, 0.0, 1.0)
    rate = np.where(inside, (6 * s - 6 * s ** 2) / span, 0.0)[:, None]
    return (knot_v[j + 1] - knot_v[j]) * rate


def check_knots(knot_t: np.ndarray) -> None:
    """Raise ``ValueError`` unless `knot_t` holds at least two strictly increasing finite instants."""
    k = np.asarray(knot_t, dtype=float)
    if k.ndim != 1 or len(k) < 2:
        raise ValueError(f"Hermite interpolation needs at least two knots, got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise ValueError("knot instants must be finite")
    if np.any(np.diff(k) <= 0):
        bad = int(np.argmax(np.diff(k) <= 0))
        raise ValueError(f"knot instants must increase: knot {bad + 1} at {k[bad + 1]!r} s "
                         f"is not after knot {bad} at {k[bad]!r} s")
