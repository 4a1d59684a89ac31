"""Detections kept on disk between benchmark runs (``eval_tracking.py --cache DIR``).

Detection is most of a simulated scene's tracking time (10-30 s a scene, against 1-3 s for
linking, the stereo check and reconstruction). When a change touches only what comes after
detection, the same scenes' detections can be read back instead of recomputed:
:func:`caching_detections` replaces the detection step of
:func:`~analysis.capture.session_tracking.track_session` with one that looks each view's
detections up by a key of

- the scene's video files (their bytes),
- the view's detection settings and region,
- the source of the detector (``analysis/capture/detect.py``, ``_detect_kernels.py``,
  ``block_median.py`` and :func:`~analysis.capture.tracking.detect_batch`),

so a change of detector code or settings, or of the simulated media, is a miss and is
detected afresh. Each entry is one ``.npz`` file (the centroids, the dots per frame and
their appearance, :data:`~analysis.capture.detect.LOOK_DTYPE`). A run that resumes an
interrupted detection is never served from the cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
from collections.abc import Iterator
from pathlib import Path

import numpy as np

DETECTOR_MODULES = ("detect", "_detect_kernels", "block_median")


def detector_fingerprint() -> str:
    """A digest of the detector's source: it changes when detection can change."""
    import importlib

    from analysis.capture import tracking

    h = hashlib.sha1()
    for name in DETECTOR_MODULES:
        h.update(Path(importlib.import_module(f"analysis.capture.{name}").__file__).read_bytes())
    h.update(inspect.getsource(tracking.detect_batch).encode())
    return h.hexdigest()


def media_fingerprint(folder: Path) -> str:
    """A digest of a session folder's video files (``*.mp4``, ``*.avi``, ``*.mkv``)."""
    h = hashlib.sha1()
    for f in sorted(p for p in Path(folder).iterdir() if p.suffix in (".mp4", ".avi", ".mkv")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _key(media: str, detector: str, settings: dict, view) -> str:
    return hashlib.sha1(repr((media, detector, sorted(settings.items()), view))
                        .encode()).hexdigest()[:20]


@contextlib.contextmanager
def caching_detections(cache: Path, folder: Path) -> Iterator[dict]:
    """Within the block, :func:`~analysis.capture.session_tracking.track_session` on the
    session in `folder` reads each view's detections from `cache` when an earlier run left
    them there, and saves them there when it detects them.

    Yields a dict counting the views served (``"hits"``) and detected (``"misses"``).
    """
    from analysis.capture import session_tracking as st
    from analysis.capture.detect import LOOK_DTYPE

    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    media, detector = media_fingerprint(folder), detector_fingerprint()
    counts = {"hits": 0, "misses": 0}
    real = st.detect_all

    def detect_all(frames, settings, *, view=None, out=None, on_batch=None, **kw):
        f = cache / f"{_key(media, detector, settings.to_dict(), view)}.npz"
        if out is not None and len(out) == 0 and f.exists():
            with np.load(f) as z:
                looks = np.zeros(z["points"].shape[0], LOOK_DTYPE)
                for n in LOOK_DTYPE.names:
                    looks[n] = z[n]
                bounds = np.concatenate([[0], np.cumsum(z["counts"])])
                points = z["points"]
            for a in range(0, bounds.size - 1, 500):
                out.extend((points[bounds[i]:bounds[i + 1]], looks[bounds[i]:bounds[i + 1]])
                           for i in range(a, min(a + 500, bounds.size - 1)))
                if on_batch is not None:
                    on_batch(out)
            counts["hits"] += 1
            return out
        fresh = out is None or len(out) == 0
        out = real(frames, settings, view=view, out=out, on_batch=on_batch, **kw)
        if fresh:
            pts = [np.asarray(out[i]) for i in range(len(out))]
            lk = [np.asarray(out.looks(i)) for i in range(len(out))]
            points = np.concatenate(pts) if pts else np.zeros((0, 2))
            look = np.concatenate(lk) if lk else np.zeros(0, LOOK_DTYPE)
            tmp = f.with_suffix(".part.npz")
            np.savez(tmp, points=points, counts=np.array([p.shape[0] for p in pts]),
                     **{n: look[n] for n in LOOK_DTYPE.names})
            tmp.replace(f)
            counts["misses"] += 1
        return out

    st.detect_all = detect_all
    try:
        yield counts
    finally:
        st.detect_all = real
