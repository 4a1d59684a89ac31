"""Synthetic recording sessions with ground truth (``visemes simulate``).

:func:`simulate_session` writes a session folder as two cameras and a
microphone would (DESIGN "Conventions"), plus ``truth.json``: the cameras,
every marker in the head frame and the world, its image in each view, the head
pose, the eSpeak NG segmentation, and the planted context-dependent viseme of
every phone realisation.
"""

from analysis.simulate.options import SimulationOptions
from analysis.simulate.session import simulate_session
from analysis.simulate.truth import Truth, read_truth

__all__ = ["SimulationOptions", "simulate_session", "Truth", "read_truth"]
