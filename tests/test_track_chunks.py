"""Tracks of a long recording are stored and read back a chunk at a time, unchanged."""

import numpy as np

from analysis.markers import TRACK_FLAGS
from analysis.session.store import ProjectStore


def test_chunked_tracks_read_back_equal(tmp_path):
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 700, (1000, 3, 2)).astype(np.float32)
    uv[rng.random((1000, 3)) < 0.1] = np.nan
    flags = rng.integers(0, 32, (1000, 3)).astype(np.uint8)
    with ProjectStore(tmp_path / "p.sqlite") as store:
        store.put_tracks("left", uv, flags, {"markers": ["P1", "P2", "P3"]}, chunk=300)
        store.put_correction("left", 650, "P2", 1.5, 2.5)
        names = store.summary()["tracks/left"]
        assert len(names) == 8 and "uv@000000600" in names        # 4 chunks of uv, of flags
        got, got_flags, meta = store.get_tracks("left", corrected=False)
        assert got.dtype == np.float64 and np.array_equal(got, uv, equal_nan=True)
        assert np.array_equal(got_flags, flags) and meta == {"markers": ["P1", "P2", "P3"]}
        fixed, fixed_flags, _ = store.get_tracks("left", dtype=np.float32)
        assert fixed.dtype == np.float32 and tuple(fixed[650, 1]) == (1.5, 2.5)
        assert fixed_flags[650, 1] == TRACK_FLAGS["manual"]
        # a shorter recording stored again replaces the chunks with one row each
        store.put_tracks("left", uv[:200], flags[:200], {"markers": ["P1", "P2", "P3"]},
                         chunk=300)
        assert sorted(store.summary()["tracks/left"]) == ["flags", "uv"]
        assert np.array_equal(store.get_tracks("left", corrected=False)[0], uv[:200],
                              equal_nan=True)
