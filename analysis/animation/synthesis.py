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

from analysis.animation.choice import Substitution, choose_visemes
from analysis.animation.coarticulation import (CohenMassaro, cm_segments, cm_trajectory,
                                               fit_cohen_massaro, paper_knots, paper_trajectory)
from analysis.animation.lips import lower_lip_own, upper_lip
from analysis.animation.timeline import TimedPhone, Timeline
from analysis.animation.tmj import TMJMotion, tmj_from_chin
from analysis.animation.visemedb import VisemeSet
from analysis.errors import WorkbenchError
from analysis.markers import FIDUCIALS

MARKERS = FIDUCIALS
"""The fiducial points of Fig. 2 that the database's 12-D targets hold, in this order."""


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


MODELS = ("paper", "cohen-massaro")
"""The trajectory models :func:`synthesize` offers."""


def synthesize(timeline: Timeline, db: VisemeSet, *, fps: float = 50.0, model: str = "paper",
               cohen_massaro: CohenMassaro | None = None) -> Animation:
    """Animate P1..P4 for a timeline of phones with a viseme database.

    Parameters
    ----------
    timeline : Timeline
        Timed phones and their audio (:mod:`analysis.animation.timeline`).
    db : VisemeSet
        The viseme database (:func:`analysis.animation.visemedb.load_database`).
    fps : float
        Output frame rate; frame ``k`` is at ``k / fps`` s on the audio clock.
    model : str
        ``"paper"``: context-dependent visemes joined by Hermite cubics (Section 3.7);
        ``"cohen-massaro"``: the dominance-function baseline
        (:mod:`analysis.animation.coarticulation`).
    cohen_massaro : CohenMassaro, optional
        Fitted parameters for the baseline; by default fitted to the database
        (:func:`fit_cohen_massaro_to_database`).

    Returns
    -------
    Animation

    Raises
    ------
    WorkbenchError
        For a bad frame rate or model, or when no phone has a viseme.
    """
    if not np.isfinite(fps) or not 1.0 <= fps <= 1000.0:
        raise WorkbenchError(f"the frame rate must be between 1 and 1000 frames/s, got {fps!r}")
    if model not in MODELS:
        raise WorkbenchError(f"unknown model {model!r} (use {' or '.join(MODELS)})")
    phones, subs = choose_visemes(timeline, db)
    n = max(1, int(np.ceil(timeline.duration * fps - 1e-9)))
    times = np.arange(n) / fps
    if model == "paper":
        positions = paper_trajectory(phones, db, times)
    else:
        cm = cohen_massaro if cohen_massaro is not None else fit_cohen_massaro_to_database(db)
        paper_knots(phones, db)     # the same refusal when nothing has a viseme
        positions = cm_trajectory(cm, cm_segments(phones, db), times)
    return animation_from_positions(positions, db, fps=fps, phones=phones, substitutions=subs,
                                    timeline=timeline, model=model)


def animation_from_positions(positions: np.ndarray, db: VisemeSet, *, fps: float,
                             phones: list[TimedPhone] | None = None,
                             substitutions: list[Substitution] | None = None,
                             timeline: Timeline | None = None, model: str = "paper") -> Animation:
    """An :class:`Animation` from P1..P4 trajectories: the TMJ (Eqs. 2-4) from P4, the lower
    lip's own motion (Eqs. 5-7) from P3, the upper lip (Section 4.3) from P1."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 4, 3)
    tmj = tmj_from_chin(positions[:, 3], db.tmj_centre, db.rest[3])
    return Animation(fps=float(fps), times=np.arange(len(positions)) / fps, positions=positions,
                     rest=db.rest.copy(), tmj=tmj,
                     lower_lip=lower_lip_own(positions[:, 2], tmj, db.rest[2]),
                     upper_lip=upper_lip(positions[:, 0], db.rest[0]),
                     phones=list(phones or []), substitutions=list(substitutions or []),
                     audio_path=timeline.audio_path if timeline else None,
                     audio=timeline.samples if timeline else None,
                     sample_rate=timeline.sample_rate if timeline else 0, model=model)


def fit_cohen_massaro_to_database(db: VisemeSet, *, phone_s: float = 0.1, fps: float = 50.0,
                                  max_nfev: int = 8) -> CohenMassaro:
    """Cohen-Massaro parameters fitted to a database alone (no recorded trajectories).

    Every context of every viseme becomes a short word ``[left] phone [right]`` (phones of
    `phone_s` each, rest around); the paper's method animates it from the database, and
    the baseline is fitted by least squares to those trajectories: the same data, the
    context-dependent targets, seen through dominance functions instead.
    """
    examples = []
    for v in db.visemes.values():
        for left, right in v.contexts:
            seq = [x for x in (left, v.phones[0], right) if x]
            t = 0.3
            phones = [TimedPhone("", 0.0, t)]
            for ph in seq:
                phones.append(TimedPhone(ph, t, t + phone_s, 0))
                t += phone_s
            phones.append(TimedPhone("", t, t + 0.3))
            line = Timeline(phones, ["w"], duration=t + 0.3)
            chosen, _ = choose_visemes(line, db)
            times = np.arange(int((t + 0.3) * fps)) / fps
            examples.append((cm_segments(chosen, db), times,
                             paper_trajectory(chosen, db, times).reshape(-1, 12)))
    if not examples:
        raise WorkbenchError("the database lists no contexts to fit the Cohen-Massaro model to")
    return fit_cohen_massaro(examples, db, max_nfev=max_nfev)
