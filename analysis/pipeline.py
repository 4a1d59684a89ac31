"""The whole measuring pipeline on one session, step by step, headless.

Each step reads what the previous ones stored in ``project.sqlite`` and stores
its own result there, so a step can be re-run alone (``visemes track``,
``visemes calibrate``, ...) and the GUI shows the same results.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from analysis.progress import Progress
from analysis.session.manifest import Session
from analysis.session.store import ProjectStore


@dataclass(frozen=True)
class Step:
    """One pipeline step: a name, what it does, and the function that runs it."""

    name: str
    help: str
    run: Callable[[Session, ProjectStore, Progress], object]


def _track(session: Session, store: ProjectStore, progress: Progress) -> object:
    from analysis.capture.session_tracking import track_session
    return track_session(session, store, progress=progress, opencv_threads=1)


def _calibrate(session: Session, store: ProjectStore, progress: Progress) -> object:
    from analysis.capture.session_calibration import calibrate_session
    return calibrate_session(session, store, progress=progress)


def _reconstruct(session: Session, store: ProjectStore, progress: Progress) -> object:
    from analysis.capture.reconstruct import reconstruct_session
    return reconstruct_session(session, store, progress=progress)


def _segment(session: Session, store: ProjectStore, progress: Progress) -> object:
    from analysis.speech.align import segment_session
    return segment_session(session, store, progress=progress)


def _targets(session: Session, store: ProjectStore, progress: Progress) -> object:
    from analysis.visemes.targets import targets_session
    return targets_session(session, store, progress=progress)


def _visemes(session: Session, store: ProjectStore, progress: Progress) -> object:
    from analysis.visemes.build import visemes_session
    return visemes_session(session, store, progress=progress)


STEPS: tuple[Step, ...] = (
    Step("track", "detect and track the dots in both views", _track),
    Step("calibrate", "calibrate both cameras from the helmet points", _calibrate),
    Step("reconstruct", "triangulate, remove head motion", _reconstruct),
    Step("segment", "segment the audio into words and phones", _segment),
    Step("targets", "find the articulatory targets (Section 3.4)", _targets),
    Step("visemes", "cluster the targets into visemes and time them (Sections 3.5-3.6)",
         _visemes),
)


def export_session(session: Session, store: ProjectStore, out_dir: str | Path) -> list[Path]:
    """Write every registered export whose result exists (:mod:`analysis.exports`,
    ``docs/formats.md``) into `out_dir`.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    WorkbenchError
        When nothing could be written.
    """
    from analysis.exports import export_session as export
    return export(session, store, out_dir)
