"""A small animation of the simulated speaker's markers, for the face tests."""

from __future__ import annotations

import numpy as np

from analysis.animation.lips import lower_lip_own, upper_lip
from analysis.animation.synthesis import Animation
from analysis.animation.tmj import rotation_x, tmj_from_chin
from analysis.simulate.geometry import default_face

FACE = default_face()
REST = FACE.rest[:4].copy()                 # P1..P4 at rest, head frame mm
CENTRE = FACE.tmj_centre.copy()


def jaw_points(points: np.ndarray, angle: np.ndarray, shift_yz: np.ndarray) -> np.ndarray:
    """Rest points ``(m, 3)`` moved by the jaw per frame: ``(n, m, 3)``."""
    shift = np.zeros((len(angle), 3))
    shift[:, 1:] = shift_yz
    return (np.einsum("nij,mj->nmi", rotation_x(angle), np.atleast_2d(points) - CENTRE)
            + (CENTRE + shift)[:, None])


def make_animation(n: int = 12, fps: float = 25.0, *, opening: float = 0.2, seed: int = 0,
                   audio: bool = True) -> Animation:
    """An animation whose jaw opens to `opening` rad and closes, with lip motion on top.

    P4 rides the jaw exactly (so the TMJ of Eqs. 2-4 reproduces it); P3 rides the jaw
    plus its own protrusion; P1 and P2 move on their own; frame 0 is the rest.
    """
    rng = np.random.default_rng(seed)
    s = np.sin(np.linspace(0, np.pi, n)) ** 2
    angle = opening * s
    shift = np.stack([-1.0 * s, 0.8 * s], axis=1)
    pos = np.repeat(REST[None], n, axis=0)
    pos[:, 3] = jaw_points(REST[3], angle, shift)[:, 0]
    pos[:, 2] = jaw_points(REST[2], angle, shift)[:, 0] + s[:, None] * np.array([0.3, -0.5, 2.5])
    pos[:, 0] += s[:, None] * np.array([0.2, 1.5, 2.0])
    pos[:, 1] += s[:, None] * np.array([-3.0, -1.0, 1.5])
    pos[1:-1] += rng.normal(0, 0.2, (n - 2, 4, 3)) * np.array([1, 1, 1, 0])[None, :, None]
    pos[:, 3] = jaw_points(REST[3], angle, shift)[:, 0]
    tmj = tmj_from_chin(pos[:, 3], CENTRE, REST[3])
    sr = 16000
    samples = None
    if audio:
        t = np.arange(int(sr * n / fps)) / sr
        samples = (0.2 * np.sin(2 * np.pi * 220 * t)).astype(np.float32)
    return Animation(fps=fps, times=np.arange(n) / fps, positions=pos, rest=REST.copy(), tmj=tmj,
                     lower_lip=lower_lip_own(pos[:, 2], tmj, REST[2]),
                     upper_lip=upper_lip(pos[:, 0], REST[0]),
                     audio=samples, sample_rate=sr if audio else 0)
