"""Lip behaviour decoupled from the jaw (Sections 4.2 and 4.3, Eqs. 5-7).

The lower lip P3 is carried by the jaw: its jaw-driven position about ``C(t0)`` is
``R3(t) = r3 [cos theta3, sin theta3] + t(t)`` (Eq. 5) with ``r3 = |P3(t0) - C(t0)|``
(Eq. 6) and ``theta3 = theta4 - theta4(t0) + atan2(P3(t0) - C(t0))`` (Eq. 7). What is
left, ``P3 - R3 - C(t0)``, is the lower lip's own motion (protrusion, eversion). The
upper lip P1 is not entangled with the jaw: its behaviour is its displacement from rest
(Section 4.3).
"""

from __future__ import annotations

import numpy as np

from analysis.animation.tmj import TMJMotion, midsagittal_angle, midsagittal_radius


def lower_lip_jaw(tmj: TMJMotion, p3_rest: np.ndarray) -> np.ndarray:
    """``R3(t)``, the lower lip's motion due to the jaw, in the midsagittal plane (Eqs. 5-7).

    Parameters
    ----------
    tmj : TMJMotion
        From :func:`analysis.animation.tmj.tmj_from_chin`.
    p3_rest : (3,) ndarray
        ``P3(t0)``, head frame, mm.

    Returns
    -------
    (n, 2) ndarray
        ``(r3y, r3z)`` per frame, relative to ``C(t0)``, mm.
    """
    c = tmj.centre
    r3 = midsagittal_radius(p3_rest, c)                                       # Eq. 6
    theta3 = tmj.theta - tmj.theta_rest + midsagittal_angle(p3_rest, c)       # Eq. 7
    return np.stack([r3 * np.cos(theta3) + tmj.ty,                            # Eq. 5
                     r3 * np.sin(theta3) + tmj.tz], axis=-1)


def lower_lip_own(p3: np.ndarray, tmj: TMJMotion, p3_rest: np.ndarray) -> np.ndarray:
    """The lower lip's own motion, ``P3(t) - R3(t) - C(t0)`` (Section 4.2).

    Parameters
    ----------
    p3 : (n, 3) ndarray
        P3 per frame, head frame, mm.
    tmj : TMJMotion
    p3_rest : (3,) ndarray

    Returns
    -------
    (n, 3) ndarray
        The part of P3's motion the jaw does not explain, mm; zero at rest. The jaw
        moves in the midsagittal plane only, so x is P3's lateral displacement from rest.
    """
    p3 = np.atleast_2d(np.asarray(p3, dtype=float))
    own = p3 - tmj.centre
    own[:, 0] = p3[:, 0] - float(np.asarray(p3_rest, dtype=float)[0])
    own[:, 1:] -= lower_lip_jaw(tmj, p3_rest)
    return own


def lower_lip_from_own(own: np.ndarray, tmj: TMJMotion, p3_rest: np.ndarray) -> np.ndarray:
    """P3 from the jaw and the lower lip's own motion: :func:`lower_lip_own` inverted.

    Parameters
    ----------
    own : (n, 3) ndarray
    tmj : TMJMotion
    p3_rest : (3,) ndarray

    Returns
    -------
    (n, 3) ndarray
    """
    own = np.atleast_2d(np.asarray(own, dtype=float))
    p3 = own + tmj.centre
    p3[:, 0] = own[:, 0] + float(np.asarray(p3_rest, dtype=float)[0])
    p3[:, 1:] += lower_lip_jaw(tmj, p3_rest)
    return p3


def upper_lip(p1: np.ndarray, p1_rest: np.ndarray) -> np.ndarray:
    """The upper lip's behaviour, its displacement from rest (Section 4.3), ``(n, 3)`` mm."""
    return np.atleast_2d(np.asarray(p1, dtype=float)) - np.asarray(p1_rest, dtype=float)
