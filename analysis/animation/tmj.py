"""The temporomandibular joint (Section 4.1, Eqs. 2-4) and the jaw as a rigid motion.

The jaw rotates in the midsagittal plane about the TMJ centre at rest ``C(t0)`` and
the centre then translates within that plane. From the chin marker P4:

- Eq. 2, the angle ``theta4 = atan2(z4 - cz(t0), y4 - cy(t0))`` (the paper's arctan
  written with ``atan2`` so that Eq. 3 holds in every quadrant);
- Eq. 3, the translation ``ty = y4 - cy - r4 cos(theta4)``, ``tz = z4 - cz - r4 sin(theta4)``;
- Eq. 4, the radius ``r4 = |P4(t0) - C(t0)|`` in the midsagittal plane.

:func:`tmj_from_chin` computes them for arrays of frames, :func:`chin_from_tmj` is its
inverse, and :class:`JawPose` applies one frame's motion to points (the simulator's
renderer and the face deformation both move the jaw region with it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def midsagittal_radius(point: np.ndarray, centre: np.ndarray) -> float:
    """Distance from the TMJ centre to a point in the midsagittal (y, z) plane (Eqs. 4, 6), mm.

    Parameters
    ----------
    point : (3,) ndarray
        The marker at rest (P4 for ``r4``, P3 for ``r3``), head frame, mm.
    centre : (3,) ndarray
        The TMJ centre at rest, ``C(t0)``.
    """
    d = np.asarray(point, dtype=float)[1:] - np.asarray(centre, dtype=float)[1:]
    return float(np.hypot(*d))


def midsagittal_angle(point: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Angle of points about the TMJ centre in the (y, z) plane, ``atan2(z - cz, y - cy)`` (Eq. 2).

    Parameters
    ----------
    point : (..., 3) ndarray
    centre : (3,) ndarray

    Returns
    -------
    (...) ndarray, radians
    """
    p = np.asarray(point, dtype=float)
    c = np.asarray(centre, dtype=float)
    return np.arctan2(p[..., 2] - c[2], p[..., 1] - c[1])


@dataclass(frozen=True)
class TMJMotion:
    """The TMJ behaviour per frame (Section 4.1).

    Attributes
    ----------
    theta : (n,) ndarray
        Eq. 2: angle of P4 about ``C(t0)``, ``atan2(z4 - cz, y4 - cy)``, radians.
    ty, tz : (n,) ndarray
        Eq. 3: translation of the TMJ centre in the midsagittal plane, mm.
    centre : (3,) ndarray
        ``C(t0)``, the TMJ centre at rest, head frame, mm.
    r4 : float
        Eq. 4, mm.
    theta_rest : float
        ``theta4(t0)``, the angle at rest; the jaw's rotation in a frame is
        ``theta - theta_rest`` (positive opens the mouth: the chin moves down and
        back).
    """

    theta: np.ndarray
    ty: np.ndarray
    tz: np.ndarray
    centre: np.ndarray
    r4: float
    theta_rest: float

    @property
    def rotation_angle(self) -> np.ndarray:
        """``theta - theta_rest``: the jaw's rotation from rest per frame, radians."""
        return self.theta - self.theta_rest

    @property
    def translation(self) -> np.ndarray:
        """``(n, 2)`` translation (y, z) of the TMJ centre, mm."""
        return np.stack([self.ty, self.tz], axis=-1)

    def pose(self, k: int, *, upper: np.ndarray | None = None,
             lower: np.ndarray | None = None) -> "JawPose":
        """Frame `k` as a :class:`JawPose` (with the lips' own motion when given)."""
        return JawPose.from_angle(float(self.theta[k] - self.theta_rest), self.centre,
                                  np.array([self.ty[k], self.tz[k]]), upper=upper, lower=lower)

    def rotations(self) -> np.ndarray:
        """``(n, 3, 3)`` jaw rotations about the x axis by :attr:`rotation_angle`."""
        return rotation_x(self.rotation_angle)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Move rest points rigidly with the jaw in every frame.

        ``x -> R(theta - theta_rest) (x - C) + C + (0, ty, tz)``.

        Parameters
        ----------
        points : (m, 3) ndarray
            Points at rest, head frame, mm.

        Returns
        -------
        (n, m, 3) ndarray
        """
        p = np.asarray(points, dtype=float)
        c = np.asarray(self.centre, dtype=float)
        shift = np.zeros((len(self.theta), 3))
        shift[:, 1], shift[:, 2] = self.ty, self.tz
        return np.einsum("nij,mj->nmi", self.rotations(), p - c) + (c + shift)[:, None, :]


def rotation_x(angle: np.ndarray) -> np.ndarray:
    """Rotations about the x axis (the TMJ axis), ``(..., 3, 3)``; positive turns +y towards +z."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2] = c, -s
    R[..., 2, 1], R[..., 2, 2] = s, c
    return R


def tmj_from_chin(p4: np.ndarray, centre: np.ndarray, p4_rest: np.ndarray) -> TMJMotion:
    """TMJ rotation and translation from the chin marker's trajectory (Eqs. 2-4).

    Parameters
    ----------
    p4 : (n, 3) ndarray
        P4 per frame, head frame, mm.
    centre : (3,) ndarray
        ``C(t0)``, the TMJ centre at rest.
    p4_rest : (3,) ndarray
        ``P4(t0)``, the chin at rest (mouth closed).

    Returns
    -------
    TMJMotion

    Examples
    --------
    >>> c = np.array([0.0, -4.0, 10.0]); rest = np.array([0.0, -74.0, 86.0])
    >>> m = tmj_from_chin(rest[None], c, rest)
    >>> bool(np.allclose([m.ty[0], m.tz[0], m.rotation_angle[0]], 0.0))
    True
    """
    p4 = np.atleast_2d(np.asarray(p4, dtype=float))
    c = np.asarray(centre, dtype=float)
    r4 = midsagittal_radius(p4_rest, c)                                   # Eq. 4
    theta = midsagittal_angle(p4, c)                                      # Eq. 2
    ty = p4[:, 1] - c[1] - r4 * np.cos(theta)                             # Eq. 3
    tz = p4[:, 2] - c[2] - r4 * np.sin(theta)
    return TMJMotion(theta=theta, ty=ty, tz=tz, centre=c.copy(), r4=r4,
                     theta_rest=float(midsagittal_angle(p4_rest, c)))


def chin_from_tmj(theta: np.ndarray, translation: np.ndarray, centre: np.ndarray,
                  r4: float) -> np.ndarray:
    """The chin's (y, z) from the TMJ angle and translation: Eqs. 2-3 inverted.

    Parameters
    ----------
    theta : (n,) ndarray
        Angle of P4 about ``C(t0)``, radians.
    translation : (n, 2) ndarray
        (ty, tz) of the TMJ centre, mm.
    centre : (3,) ndarray
    r4 : float

    Returns
    -------
    (n, 2) ndarray
        y4, z4 in the head frame, mm.
    """
    c = np.asarray(centre, dtype=float)
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return c[1:] + r4 * u + translation


@dataclass(frozen=True)
class JawPose:
    """The moving parts of the face in one frame (head frame, mm).

    The jaw moves rigidly, ``x -> R @ (x - centre) + centre + shift``; the upper
    lip translates by `upper`; the lower lip moves with the jaw and then by `lower`.
    """

    R: np.ndarray
    centre: np.ndarray
    shift: np.ndarray
    upper: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lower: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_angle(cls, delta: float, centre: np.ndarray, shift_yz: np.ndarray,
                   upper: np.ndarray | None = None, lower: np.ndarray | None = None) -> "JawPose":
        """Rotation by `delta` (radians, opening positive) about the x axis through `centre`."""
        c, s = np.cos(delta), np.sin(delta)
        R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        return cls(R=R, centre=np.asarray(centre, float), shift=np.array([0.0, *shift_yz]),
                   upper=np.zeros(3) if upper is None else np.asarray(upper, float),
                   lower=np.zeros(3) if lower is None else np.asarray(lower, float))

    def to_rest(self, points: np.ndarray, moves: str) -> np.ndarray:
        """Where points of a shape that `moves` so were before the motion, ``(..., 3)`` float32."""
        if moves == "upper":
            return points - self.upper.astype(np.float32)
        if moves in ("jaw", "lower"):
            off = self.centre + self.shift + (self.lower if moves == "lower" else 0.0)
            return (points - off.astype(np.float32)) @ self.R.astype(np.float32) \
                + self.centre.astype(np.float32)
        return points

    def rotation(self, moves: str) -> np.ndarray | None:
        """Rotation of a shape that `moves` so (None when it only translates)."""
        return self.R.astype(np.float32) if moves in ("jaw", "lower") else None
