"""The result of synthesis: marker trajectories, jaw and lip behaviour, phones and audio.

:class:`Animation` is what the synthesis step hands to the exports and to the face
deformation (Section 4.4): P1..P4 in the head frame per output frame, their rest
positions, the TMJ rotation and translation (Eqs. 2-4), the lips' own motion (Eqs. 5-7,
Section 4.3), the timed phones with the viseme chosen for each, and the audio.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.animation.tmj import TMJMotion
from analysis.markers import FIDUCIALS

MARKERS = FIDUCIALS
"""The fiducial points of Fig. 2 that the database's 12-D targets hold, in this order."""


@dataclass(frozen=True)
class TimedPhone:
    """One phone on the output clock, with the viseme chosen for it.

    Attributes
    ----------
    phone : str
        IPA label as it came (TextGrid, segmentation, eSpeak NG); ``""`` for a pause.
    start_s, end_s : float
        Acoustic interval, s.
    word : str
        The word it belongs to (``""`` when unknown).
    viseme : str
        Name of the database viseme that drives it (``"rest"`` for a pause).
    target_s : float
        Instant of its articulatory target: ``start_s + timing * (end_s - start_s)``
        (Section 3.6; NaN for a pause).
    how : str
        How the viseme was chosen: ``"exact"`` (its (left, right) context is in the
        database), ``"nearest"``, ``"largest"``, ``"group"`` (a phone outside the
        database, through its viseme group) or ``"rest"``.
    """

    phone: str
    start_s: float
    end_s: float
    word: str = ""
    viseme: str = ""
    target_s: float = float("nan")
    how: str = ""


@dataclass(frozen=True)
class Substitution:
    """A phone the database does not hold as such, and what drives it instead.

    Attributes
    ----------
    phone : str
        The phone as it came.
    start_s : float
        Its start, s (to find it in the output).
    used : str
        The database phoneme that stands for it (``""`` when it was left at rest).
    viseme : str
        The viseme used (``"rest"`` when none could be found).
    reason : str
        In words, e.g. ``"[b] not in the database: viseme group p b m -> [p]"``.
    """

    phone: str
    start_s: float
    used: str
    viseme: str
    reason: str


@dataclass
class Animation:
    """A synthesized animation of the four fiducial points (head frame, mm).

    Attributes
    ----------
    fps : float
        Output frame rate.
    times : (n,) ndarray
        Frame instants, s (``k / fps``), on the audio clock.
    positions : (n, 4, 3) ndarray
        P1..P4 (:data:`MARKERS`) per frame, head frame (x lateral towards the speaker's
        left, y up, z forward), mm.
    rest : (4, 3) ndarray
        P1..P4 at rest (mouth closed): ``P(t0)``.
    tmj : TMJMotion
        Per frame: ``theta`` (Eq. 2), ``ty``, ``tz`` (Eq. 3), with ``centre`` = C(t0),
        ``r4`` (Eq. 4) and ``theta_rest``; ``tmj.apply(points)`` moves rest points with
        the jaw, ``tmj.pose(k)`` gives one frame's :class:`~analysis.animation.tmj.JawPose`.
    lower_lip : (n, 3) ndarray
        The lower lip's own motion ``P3 - R3 - C(t0)`` (Eqs. 5-7), zero at rest, mm.
    upper_lip : (n, 3) ndarray
        The upper lip's behaviour, ``P1 - P1(t0)`` (Section 4.3), mm.
    phones : list of TimedPhone
        The timeline, with the viseme chosen for each phone.
    substitutions : list of Substitution
        Phones the database does not hold as such, and what was used instead.
    audio_path : Path or None
        The audio file the animation is synchronised with (a recording, or the
        synthesized speech once written).
    audio : (m,) ndarray or None
        Audio samples (float32 in [-1, 1]) when held in memory (synthesized speech).
    sample_rate : int
        Of `audio` (0 when there is none).
    model : str
        ``"paper"`` (context-dependent visemes, Hermite, Section 3.7) or
        ``"cohen-massaro"`` (dominance functions).
    markers : tuple of str
        Names of the columns of `positions`, ``("P1", "P2", "P3", "P4")``.
    """

    fps: float
    times: np.ndarray
    positions: np.ndarray
    rest: np.ndarray
    tmj: TMJMotion
    lower_lip: np.ndarray
    upper_lip: np.ndarray
    phones: list[TimedPhone] = field(default_factory=list)
    substitutions: list[Substitution] = field(default_factory=list)
    audio_path: Path | None = None
    audio: np.ndarray | None = None
    sample_rate: int = 0
    model: str = "paper"
    markers: tuple[str, ...] = MARKERS

    @property
    def n_frames(self) -> int:
        """Number of output frames."""
        return len(self.times)

    @property
    def duration(self) -> float:
        """Length of the animation, s (the last frame's instant plus one frame)."""
        return self.n_frames / self.fps

    def displacements(self) -> np.ndarray:
        """``(n, 4, 3)`` displacement of P1..P4 from rest, mm (the input of Eq. 9)."""
        return self.positions - self.rest[None]

    def mirrored_corner(self) -> np.ndarray:
        """``(n, 3)`` the other mouth corner: P2 mirrored in the midsagittal plane
        (``x = cx`` of the TMJ centre; x = 0 for a symmetric speaker)."""
        p = self.positions[:, 1].copy()
        p[:, 0] = 2.0 * float(self.tmj.centre[0]) - p[:, 0]
        return p
