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

__all__ = ["WARM_MODULES", "warm_up", "dynamic_malloc", "worker_malloc"]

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
    """Import :data:`WARM_MODULES` and load the compiled kernels (the alignment's and the
    dot detection's), once per process.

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
    _detection_kernels()
    return {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}


def _detection_kernels() -> None:
    """The dot detection's compiled kernels loaded (:mod:`analysis.capture._detect_kernels`,
    about 0.5 CPU-s from numba's cache, 12 when it compiles them): two small frames of two
    dots each through :func:`~analysis.capture.detect.detect_batch`, as the tracking
    calls it. A warm-up that fails here leaves them to the first session."""
    try:
        import cv2
        import numpy as np

        from analysis.capture.detect import DetectionSettings, detect_batch
    except ImportError:
        return
    img = np.zeros((48, 48), np.uint8)
    for x in (12, 34):
        cv2.circle(img, (x, 20), 4, 255, -1)
    try:
        detect_batch([img, img.copy()], DetectionSettings(min_area=5))
    except Exception:  # noqa: BLE001 - the warm-up is an optimisation, never a failure
        pass


MMAP_THRESHOLD = 32 << 20
"""Bytes: a batch worker's allocations below this come from the heap (glibc's own ceiling)."""
TRIM_THRESHOLD = 64 << 20
"""Bytes of free heap a batch worker keeps rather than hand back to the system."""


def worker_malloc() -> bool:
    """A batch worker's allocator: large thresholds fixed from the start (Linux, glibc):
    True when set.

    glibc maps every allocation above its mmap threshold afresh and unmaps it when freed;
    the threshold starts at 128 KiB and rises only as such blocks are freed, and the heap
    is trimmed whenever more than twice that is free at its top. A session's video frames
    and arrays are mapped, zeroed page by page and unmapped over and over: a full 102-word
    session took 478,000 page faults and 4.9 s of system time with glibc's dynamic
    thresholds, 70,000 and 3.3 s with these (50.5 against 52.0 CPU-s in all, measured
    side by side), and the freed pages are memory traffic a second worker shares. This
    sets the mmap threshold to :data:`MMAP_THRESHOLD` (32 MiB, the ceiling glibc's
    dynamic threshold can reach) and the trim threshold to :data:`TRIM_THRESHOLD`
    (64 MiB): a worker keeps up to that much freed memory for its next allocations.
    Every engine sets it: the pool's forkserver (whose workers inherit it), a Dask
    worker's preload, and the serial engine in its own process (the baseline the
    workers' speed-up is measured against).
    """
    from analysis.allocator import set_thresholds

    return set_thresholds(MMAP_THRESHOLD, TRIM_THRESHOLD)


def dynamic_malloc() -> bool:
    """Undo a fixed glibc trim threshold in this process (Linux, glibc): True when done.

    A Dask nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also fixes
    glibc's mmap threshold at 128 KiB: every video frame and array above it is then mapped
    and unmapped afresh, and a session took 14 times the page faults and about 30 % more
    CPU (measured: 4.5 against 3.5 CPU-seconds for a 4-word session). This sets the
    thresholds of :func:`worker_malloc`. Nothing is done where the variable is not set.
    """
    import os

    if "MALLOC_TRIM_THRESHOLD_" not in os.environ:
        return False
    return worker_malloc()
