"""The two tasks of a batch, run on a worker: one session's steps, one speaker's database.

Each takes plain, picklable arguments (folders as strings) and returns a small summary
dict; everything large stays in the session's own ``project.sqlite``, which only the one
task running that session writes.
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SessionJob", "limit_threads", "run_session", "build_speaker", "session_figures"]

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


def limit_threads() -> None:
    """One OpenCV and one BLAS thread in this process (a worker: the pool gives parallelism)."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    try:
        import cv2
        cv2.setNumThreads(1)
    except ImportError:
        pass
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    except ImportError:
        pass


@dataclass(frozen=True)
class SessionJob:
    """What to do with one session.

    Attributes
    ----------
    name, folder, speaker : str
        The corpus entry.
    steps : tuple of str
        The steps wanted, in pipeline order.
    export_dir : str or None
        Where to write the exports (None: ``FOLDER/export``).
    settings : ClusteringSettings or None
        For the ``visemes`` step (None: the defaults).
    force : bool
        Run the wanted steps even when done.
    """

    name: str
    folder: str
    speaker: str
    steps: tuple[str, ...]
    export_dir: str | None = None
    settings: Any = None
    force: bool = False


def _tracking(session, store) -> tuple[float | None, int | None]:
    from analysis.capture.session_tracking import tracking_summary

    s = tracking_summary(session, store)
    if s is None:
        return None, None
    return (min(s.tracked_share.values()) if s.tracked_share else None), s.doubtful_runs


def session_figures(session, store) -> dict[str, Any]:
    """The corpus report's figures of one session (what a person checks first).

    Returns
    -------
    dict
        ``tracked_share`` (the lowest over the views, of the fiducials' frames between
        their first and last sighting), ``doubtful_runs``, ``calibration_rms_px`` (the
        largest over the views), ``words``, ``doubtful_boundaries`` (boundary confidence
        below :data:`analysis.speech.segmentation.DOUBTFUL`), ``targets``; None where the
        result is not there.
    """
    share, runs = _tracking(session, store) if session.cameras else (None, None)
    rms = [c["rms_px"] for v in session.views
           if (c := store.get_calibration(v)) and "rms_px" in c]
    seg = store.get_segmentation()
    words = doubtful = None
    if seg:
        words = sum(1 for w in seg.get("words", []) if str(w[2]).strip())
        if seg.get("confidence"):
            from analysis.speech.segmentation import Segmentation
            doubtful = len(Segmentation.from_dict(seg).doubtful())
    targets = store.get_targets()
    return {"tracked_share": share, "doubtful_runs": runs,
            "calibration_rms_px": max(rms) if rms else None, "words": words,
            "doubtful_boundaries": doubtful, "targets": len(targets) if targets else None}


def run_session(job: SessionJob) -> dict[str, Any]:
    """Run the wanted steps of one session in order, skipping those done, then export.

    A step is skipped when :func:`~analysis.batch.state.step_state` says ``'done'`` and no
    earlier step ran in this call (a step re-run makes the later ones re-run). Every step
    stores its result when it ends, so a run stopped half-way resumes at the first step not
    done. Errors do not escape: the summary says ``status: "failed"`` and why.

    Returns
    -------
    dict
        ``name, speaker, folder, status ('ok' | 'failed'), error, ran, skipped,
        seconds ({step: s}), exported (count)`` and :func:`session_figures`.
    """
    from analysis.batch.state import step_state
    from analysis.errors import WorkbenchError
    from analysis.pipeline import STEPS
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    out: dict[str, Any] = {"name": job.name, "speaker": job.speaker, "folder": job.folder,
                           "status": "ok", "error": None, "ran": [], "skipped": [],
                           "seconds": {}, "exported": 0}
    step = "load"
    try:
        session = load_session(job.folder)
        with open_store(session) as store:
            rerun = job.force
            for s in STEPS:
                if s.name not in job.steps:
                    continue
                step = s.name
                if not rerun and step_state(session, store, s.name) == "done":
                    out["skipped"].append(s.name)
                    continue
                rerun = True
                t0 = time.perf_counter()
                if not session.cameras and s.name in ("track", "calibrate"):
                    raise WorkbenchError("no video and no imported trajectories")
                if s.name == "visemes" and job.settings is not None:
                    from analysis.visemes.build import visemes_session
                    visemes_session(session, store, settings=job.settings)
                else:
                    s.run(session, store, None)
                store.log(s.name, "done by 'visemes batch'")
                out["ran"].append(s.name)
                out["seconds"][s.name] = round(time.perf_counter() - t0, 3)
            step = "export"
            export_dir = Path(job.export_dir) if job.export_dir else session.folder / "export"
            if out["ran"] or not export_dir.is_dir():
                from analysis.exports import export_results
                t0 = time.perf_counter()
                out["exported"] = len(export_results(session, store, export_dir).written)
                out["seconds"]["export"] = round(time.perf_counter() - t0, 3)
            out.update(session_figures(session, store))
    except (WorkbenchError, Exception) as exc:  # a failing session must not stop the others
        out["status"] = "failed"
        msg = str(exc) if isinstance(exc, WorkbenchError) else \
            f"{type(exc).__name__}: {exc} ({traceback.extract_tb(exc.__traceback__)[-1].name})"
        out["error"] = f"{step}: {msg}"
    return out


def build_speaker(speaker: str, folders: list[str], out_dir: str, settings: Any = None,
                  *summaries: dict[str, Any]) -> dict[str, Any]:
    """One speaker's viseme database from the sessions of `folders` that ended well.

    `summaries` are the :func:`run_session` results of those sessions (on Dask they are
    the futures, so this task depends on them); a session failed or without targets is
    left out. Writes ``OUT_DIR/SPEAKER/visemes.json`` and ``visemes_table.csv``; it is
    rebuilt only when a session ran a step or the file is missing.

    Returns
    -------
    dict
        ``speaker, status, error, sessions (names used), rebuilt, visemes ([{name,
        phoneme, members, spread_mm}])`` where the spread is the RMS over x, y, z and the
        four markers of the members' standard deviation about the viseme's target.
    """
    from analysis.session.manifest import load_session
    from analysis.visemes.database import read_database, write_database, write_table_csv

    out: dict[str, Any] = {"speaker": speaker, "status": "ok", "error": None, "sessions": [],
                           "rebuilt": False, "visemes": []}
    by_folder = {s["folder"]: s for s in summaries}
    usable = [f for f in folders if by_folder.get(f, {}).get("status", "ok") == "ok"
              and by_folder.get(f, {}).get("targets")]
    names = [by_folder[f]["name"] for f in usable]
    out["sessions"] = names
    target = Path(out_dir) / _safe(speaker)
    path = target / "visemes.json"
    try:
        if not usable:
            raise ValueError("no session of this speaker has targets")
        ran = any(by_folder[f]["ran"] for f in usable)
        if ran or not path.is_file():
            from analysis.visemes.build import sessions_database
            target.mkdir(parents=True, exist_ok=True)
            db = sessions_database([load_session(f) for f in usable], speaker=speaker,
                                   settings=settings)
            write_database(path, db)
            write_table_csv(target / "visemes_table.csv", db)
            out["rebuilt"] = True
        else:
            db = read_database(path)
    except Exception as exc:  # one speaker failing must not hide the others
        out["status"] = "failed"
        out["error"] = str(exc)
        return out
    for v in db["visemes"]:
        std = np.asarray(v.get("target_std", []), dtype=float)
        out["visemes"].append({"name": v["name"], "phoneme": v["phoneme"],
                               "members": len(v.get("members", [])),
                               "spread_mm": float(np.sqrt(np.mean(std ** 2))) if std.size else
                               float("nan")})
    out["database"] = str(path)
    return out


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "speaker"
