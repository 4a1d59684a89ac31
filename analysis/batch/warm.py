"""A worker's one-time costs paid before its first session: the step modules and the
libraries they import lazily, and the compiled (numba) kernels loaded from their disk cache.

A fresh Python process pays about 4 CPU-seconds for these on the first session it runs
(SciPy's signal and stats, scikit-learn, numba and the pipeline's own modules), against
about 3 CPU-seconds for the session's work itself (a 4-word simulated session). The local
pool pays them once, in its forkserver, whose forked workers inherit them; a Dask worker pays
them once when it starts (``--preload analysis.batch.preload``) or when the client warms it.
"""

from __future__ import annotations

import importlib
import time
from functools import lru_cache

__all__ = ["WARM_MODULES", "warm_up", "dynamic_malloc"]

WARM_MODULES: tuple[str, ...] = (
    "analysis.pipeline", "analysis.batch.state", "analysis.batch.tasks", "analysis.batch.lock",
    "analysis.batch.remote", "analysis.commands.info",
    "analysis.capture.session_tracking", "analysis.capture.session_calibration",
    "analysis.capture.bundle", "analysis.capture.reconstruct", "analysis.capture.stereo_check",
    "analysis.session.stereo", "analysis.session.video",
    "analysis.speech.align", "analysis.speech.long_audio", "analysis.speech.hmm",
    "analysis.speech.textgrid", "analysis.speech.espeak",
    "analysis.visemes.targets", "analysis.visemes.build", "analysis.visemes.clustering",
    "analysis.visemes.database", "analysis.visemes.decisions", "analysis.visemes.realisations",
    "analysis.visemes.timing", "analysis.visemes.tmj_centre", "analysis.exports",
    "scipy.signal", "scipy.stats", "sklearn.cluster", "threadpoolctl",
)
"""What a session's steps import: found by running one session in a fresh process and
listing the modules it added (``tests/test_batch_engines.py`` checks the list still holds
them)."""


@lru_cache(maxsize=1)
def warm_up() -> dict[str, float]:
    """Import :data:`WARM_MODULES` and load the compiled kernels, once per process.

    Returns
    -------
    dict
        ``cpu_s`` and ``wall_s`` spent (the first call; later calls return the same).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    for name in WARM_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:  # an optional library (numba, eSpeak's bindings) not installed
            pass
    import numpy as np

    from analysis.speech.dtw import dtw
    dtw(np.ones((3, 4)))  # numba: loads the kernel from its cache (or compiles it once)
    return {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}


def dynamic_malloc() -> bool:
    """Undo a fixed glibc trim threshold in this process (Linux, glibc): True when done.

    A Dask nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also fixes
    glibc's mmap threshold at 128 KiB: every video frame and array above it is then mapped
    and unmapped afresh, and a session took 14 times the page faults and about 30 % more
    CPU (measured: 4.5 against 3.5 CPU-seconds for a 4-word session). This sets the mmap
    threshold to 32 MiB and the trim threshold to 64 MiB, the ceilings glibc's dynamic
    thresholds reach on their own. Nothing is done where the variable is not set.
    """
    import ctypes
    import ctypes.util
    import os

    if "MALLOC_TRIM_THRESHOLD_" not in os.environ:
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(mallopt(m_mmap_threshold, 32 << 20)) and bool(mallopt(m_trim_threshold, 64 << 20))
