"""benchmarks/detection_cache.py (eval_tracking --cache): detections read back from the cache
give the tracks detecting gives; other media, settings or detector source miss it."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from _media_helpers import moving_markers, write_dot_session
from analysis.capture import session_tracking
from analysis.session.manifest import load_session
from analysis.session.store import open_store

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cache_module():
    spec = importlib.util.spec_from_file_location("detection_cache",
                                                  ROOT / "benchmarks" / "detection_cache.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["detection_cache"] = mod
    spec.loader.exec_module(mod)
    return mod


def _session(tmp_path, name, seed):
    paths = {"left": moving_markers(40, seed=seed), "right": moving_markers(40, seed=seed + 1)}
    return write_dot_session(tmp_path / name, paths, start_frames=(0, 2), label_frame=3)


def _tracks(folder, cache_module, cache):
    """Tracks of a fresh project on `folder`'s media, with the cache, and its hit counts."""
    copy = folder.parent / f"{folder.name}_run"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("project.sqlite*"))
    s = load_session(copy)
    with cache_module.caching_detections(cache, copy) as counts, open_store(s) as store:
        session_tracking.track_session(s, store, resume=False)
        tracks = {v: store.get_tracks(v, corrected=False)[:2] for v in s.views}
    return tracks, dict(counts)


def test_cached_detections_give_the_same_tracks(tmp_path, cache_module):
    folder = _session(tmp_path, "a", 5)
    cache = tmp_path / "cache"
    real = session_tracking.detect_all
    first, c1 = _tracks(folder, cache_module, cache)
    assert c1 == {"hits": 0, "misses": 2} and len(list(cache.glob("*.npz"))) == 2
    again, c2 = _tracks(folder, cache_module, cache)
    assert c2 == {"hits": 2, "misses": 0}
    for v in first:
        np.testing.assert_array_equal(first[v][0], again[v][0])
        np.testing.assert_array_equal(first[v][1], again[v][1])
    assert session_tracking.detect_all is real          # put back after the block


def test_other_media_or_detector_source_miss_the_cache(tmp_path, cache_module, monkeypatch):
    cache = tmp_path / "cache"
    _tracks(_session(tmp_path, "a", 5), cache_module, cache)
    _, other = _tracks(_session(tmp_path, "b", 9), cache_module, cache)
    assert other == {"hits": 0, "misses": 2}
    monkeypatch.setattr(cache_module, "detector_fingerprint", lambda: "edited detector")
    _, edited = _tracks(_session(tmp_path, "a", 5), cache_module, cache)
    assert edited == {"hits": 0, "misses": 2}
