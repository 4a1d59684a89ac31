"""Computational core of the visual-speech workbench (no Qt here).

Subpackages follow the pipeline of De Martino et al. (2006): ``session``
(manifest, project store, media), ``capture`` (calibration, detection,
tracking, triangulation), ``speech`` (segmentation, alignment, TTS),
``visemes`` (targets, clustering, timing), ``animation`` and ``simulate``.
"""

__version__ = "0.1.0"
