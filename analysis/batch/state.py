"""Whether a pipeline step of a session is done, out of date, or still to do.

Defined from what the session's ``project.sqlite`` holds (the CLI's ``visemes batch`` skips
a step that is ``'done'``; the GUI checklist can show the same):

========== ===================================================================================
track      done: tracks of every view, none ``partial`` (a cancelled run); a session without
           video: done when it holds (imported) trajectories
calibrate  done: a calibration of every view (no video: as ``track``)
reconstruct done: trajectories; out of date: their input digest differs from the tracks and
           calibrations stored now (``trajectories_out_of_date``)
segment    done: a segmentation
targets    done: targets; out of date: a target's phone is not in the stored segmentation
           (``targets_out_of_date``)
visemes    done: a stored database and clustering; out of date: the clustering's digest
           differs from the targets stored now (``clustering_out_of_date``)
========== ===================================================================================

A step whose own result is there but one of whose inputs (:data:`DEPENDS`) is not
``'done'`` is ``'out of date'`` too.
"""

from __future__ import annotations

from typing import Literal

from analysis.errors import WorkbenchError

__all__ = ["State", "DEPENDS", "step_state", "session_states"]

State = Literal["done", "out of date", "to do"]

DEPENDS: dict[str, tuple[str, ...]] = {
    "track": (), "calibrate": ("track",), "reconstruct": ("track", "calibrate"),
    "segment": (), "targets": ("reconstruct", "segment"), "visemes": ("targets",),
}
"""The steps each step's result is made from."""


def _own_state(session, store, step: str) -> State:
    from analysis.capture.reconstruct import trajectories_out_of_date

    no_video = not session.cameras
    if step in ("track", "calibrate"):
        if no_video:
            return "done" if store.get_arrays("trajectories") is not None else "to do"
        for view in session.views:
            if step == "track":
                got = store.get_tracks(view)
                if got is None or got[2].get("partial"):
                    return "to do"
            elif store.get_calibration(view) is None:
                return "to do"
        return "done"
    if step == "reconstruct":
        if store.get_arrays("trajectories") is None:
            return "to do"
        return "out of date" if (not no_video and trajectories_out_of_date(session, store)) \
            else "done"
    if step == "segment":
        return "done" if store.get_segmentation() else "to do"
    if step == "targets":
        from analysis.commands.info import targets_out_of_date

        if not store.get_targets():
            return "to do"
        return "out of date" if targets_out_of_date(store) else "done"
    if step == "visemes":
        from analysis.visemes.build import clustering_out_of_date

        if not store.get_visemes() or store.get_clustering() is None:
            return "to do"
        return "out of date" if clustering_out_of_date(store) else "done"
    raise WorkbenchError(f"unknown step '{step}' (steps: {', '.join(DEPENDS)})")


def step_state(session, store, step: str) -> State:
    """The state of one step of a session, from what its project holds.

    Parameters
    ----------
    session : Session
    store : ProjectStore
        The session's project (read only is enough).
    step : str
        A step name of :data:`analysis.pipeline.STEPS`.

    Returns
    -------
    str
        ``'done'``, ``'out of date'`` or ``'to do'`` (see the module's table).

    Raises
    ------
    WorkbenchError
        For an unknown step.
    """
    own = _own_state(session, store, step)
    if own == "done" and any(step_state(session, store, up) != "done" for up in DEPENDS[step]):
        return "out of date"
    return own


def session_states(session, store) -> dict[str, State]:
    """:func:`step_state` of every step, in pipeline order."""
    return {step: step_state(session, store, step) for step in DEPENDS}
