"""Cost of the integrity check when a project store opens (``PRAGMA quick_check``).

Builds a store of about the size a long session reaches (2D tracks of two views and the
3D trajectories of a 4806-frame corpus, plus a few hundred megabytes of arrays standing in
for repeated results) and times opening it with and without the check, and a full
``integrity_check`` for comparison. Prints seconds and the ratio to a plain open.

    .venv/bin/python benchmarks/bench_store.py [--mb 300]
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.session.store import ProjectStore


def build(path: Path, mb: float) -> None:
    rng = np.random.default_rng(0)
    with ProjectStore(path) as store:
        for view in ("left", "right"):
            store.put_tracks(view, rng.random((4806, 20, 2)), np.zeros((4806, 20), np.uint8),
                             {"markers": [f"M{i}" for i in range(20)]})
        for k in range(300):
            store.put_correction("left", k, "P1", 1.0, 2.0)
        chunk = 8 * 1024 * 1024
        for i in range(int(mb * 1024 * 1024 // chunk)):
            store.put_arrays(f"bulk/{i}", {"a": rng.random(chunk // 8)})


def best_of(fn, n: int = 5) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=300, help="size of the store to build, MB")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "project.sqlite"
        build(path, args.mb)
        size = os.path.getsize(path) / 1e6
        plain = best_of(lambda: ProjectStore(path, readonly=True, check=False).close())
        checked = best_of(lambda: ProjectStore(path, readonly=True).close())

        def full():
            con = sqlite3.connect(path)
            con.execute("PRAGMA integrity_check").fetchall()
            con.close()
        integrity = best_of(full, 3)
    print(f"store {size:.0f} MB: open {plain * 1e3:.1f} ms; with quick_check "
          f"{checked * 1e3:.1f} ms (+{(checked - plain) * 1e3:.1f} ms, "
          f"{(checked - plain) / size * 1e5:.0f} ms per 100 MB); full integrity_check "
          f"{integrity * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
