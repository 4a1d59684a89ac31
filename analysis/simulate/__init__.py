"""Synthetic recording sessions with ground truth (``visemes simulate``).

:func:`simulate_session` writes a session folder as two cameras and a
microphone would (``docs/formats.md``), plus ``truth.json``: the cameras,
every marker in the head frame and the world, its image in each view, the head
pose, the eSpeak NG segmentation, and the planted context-dependent viseme of
every phone realisation. :func:`read_truth` reads ``truth.json`` back as arrays;
:func:`plan_session` gives the same ground truth without rendering any video.

The heavy modules (OpenCV, PyAV) load on first use of these names.
"""

from analysis.simulate.options import SimulationOptions

__all__ = ["SimulationOptions", "simulate_session", "plan_session", "Truth", "read_truth"]


def __getattr__(name: str):
    if name in ("simulate_session", "plan_session"):
        from analysis.simulate import session
        return getattr(session, name)
    if name in ("Truth", "read_truth"):
        from analysis.simulate import truth
        return getattr(truth, name)
    raise AttributeError(f"module 'analysis.simulate' has no attribute {name!r}")
