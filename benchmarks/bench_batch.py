"""``visemes batch`` on a simulated corpus: speed-up of local workers and of a Dask cluster.

Simulates N sessions (each its own scene of ``analysis/simulate/scenes.py``, seed and a
small corpus of words: the full 102-word corpus takes minutes per session on this machine,
so a session here says ``--words``, 4 words by default), then runs the whole pipeline
(track, calibrate, reconstruct, segment, targets, visemes, exports, one database per
speaker, two speakers) on fresh copies of them:

- ``serial``: one session after another in this process (the baseline, the same run);
- ``pool 1`` / ``pool 2``: the local process pool with 1 and 2 workers;
- ``dask 2``: a 2-worker ``LocalCluster`` (processes, 1 thread each), with and without the
  time to start the cluster.

Prints seconds, the speed-up against ``serial``, the time the steps took inside the tasks
(summed over sessions: when it grows with the workers, the cores are the limit, not the
engine), the Dask path's overhead against
``pool 2`` and the mean cost of each step per session (what a larger corpus extrapolates
from). The simulated sessions are kept in ``--cache`` and reused.

    .venv/bin/python benchmarks/bench_batch.py [--n 2,4,8] [--words papa,tite,lulo,pipe]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.batch.corpus import load_corpus  # noqa: E402
from analysis.batch.engines import run_dask, run_pool, run_serial  # noqa: E402
from analysis.pipeline import STEPS  # noqa: E402
from analysis.simulate.scenes import TUNING_SCENES  # noqa: E402

VISEMES = str(Path(sys.executable).parent / "visemes")


def simulate(cache: Path, n: int, words: str) -> list[Path]:
    """N simulated sessions in `cache` (made two at a time, kept for the next run)."""
    cache.mkdir(parents=True, exist_ok=True)
    folders = [cache / f"s{i:02d}-scene{TUNING_SCENES[i % len(TUNING_SCENES)]}"
               for i in range(n)]

    def make(i: int) -> None:
        folder = folders[i]
        if (folder / "truth.json").is_file():
            return
        shutil.rmtree(folder, ignore_errors=True)
        subprocess.run([VISEMES, "simulate", str(folder), "--corpus", words, "--seed", str(i),
                        "--scene", str(TUNING_SCENES[i % len(TUNING_SCENES)]), "--quiet"],
                       check=True)

    with ThreadPoolExecutor(2) as pool:
        list(pool.map(make, range(n)))
    return folders


def fresh_corpus(sessions: list[Path], where: Path) -> Path:
    """Copies of the sessions (nothing computed yet) and a corpus.json of two speakers."""
    if where.exists():
        shutil.rmtree(where)
    where.mkdir(parents=True)
    entries = []
    for i, s in enumerate(sessions):
        shutil.copytree(s, where / s.name, ignore=shutil.ignore_patterns("project.sqlite*",
                                                                         "export"))
        entries.append({"folder": s.name, "speaker": f"spk{i % 2 + 1}"})
    (where / "corpus.json").write_text(json.dumps({"sessions": entries}), encoding="utf-8")
    return where / "corpus.json"


def timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="2,4,8", help="corpus sizes (default 2,4,8)")
    ap.add_argument("--words", default="papa,tite,lulo,pipe",
                    help="the words each session says (default papa,tite,lulo,pipe)")
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "visemes-bench-batch"))
    args = ap.parse_args()
    sizes = [int(x) for x in args.n.split(",")]
    cache = Path(args.cache)
    t_sim, sessions = timed(lambda: simulate(cache / args.words.replace(",", "-"), max(sizes),
                                             args.words))
    print(f"{max(sizes)} simulated sessions ({args.words}) ready in {t_sim:.0f} s")
    steps = [s.name for s in STEPS]
    work = cache / "work"
    rows = []
    per_step: dict[str, list[float]] = {}
    for n in sizes:
        times: dict[str, float] = {}
        inside: dict[str, float] = {}
        failed: dict[str, list[str]] = {}

        def note(name, result, seconds):
            times[name] = seconds
            inside[name] = sum(sum(s["seconds"].values()) for s in result.sessions)
            bad = [s["name"] + ": " + str(s["error"]) for s in result.failed]
            if bad:
                failed[name] = bad

        c = load_corpus(fresh_corpus(sessions[:n], work))
        t, r = timed(lambda: run_serial(c, steps, str(work / "db")))
        note("serial", r, t)
        for s in r.sessions:
            for step, sec in s["seconds"].items():
                per_step.setdefault(step, []).append(sec)
        for w in (1, 2):
            c = load_corpus(fresh_corpus(sessions[:n], work))
            t, r = timed(lambda: run_pool(c, steps, str(work / "db"), workers=w))
            note(f"pool {w}", r, t)
        from dask.distributed import Client, LocalCluster

        c = load_corpus(fresh_corpus(sessions[:n], work))
        t0 = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            started = time.perf_counter() - t0
            t, r = timed(lambda: run_dask(c, steps, str(work / "db"), scheduler=client))
        note("dask 2", r, t + started)
        times["dask 2 (cluster up)"] = t
        inside["dask 2 (cluster up)"] = inside["dask 2"]
        base = times["serial"]
        for name, sec in times.items():
            extra = ""
            if name.startswith("dask"):
                extra = f"  overhead vs pool 2 {100 * (sec / times['pool 2'] - 1):+.0f} %"
            rows.append(f"N={n:<2} {name:<20} {sec:7.1f} s  speed-up {base / sec:4.2f}  "
                        f"(steps inside the tasks {inside[name]:6.1f} s){extra}")
            print(rows[-1], flush=True)
        for name, bad in failed.items():
            print(f"N={n} {name}: {len(bad)} failed: " + "; ".join(bad))
    print("\nmean cost per session and step (serial runs), s:")
    for step, secs in per_step.items():
        print(f"  {step:<12} {sum(secs) / len(secs):6.2f}  (n={len(secs)})")


if __name__ == "__main__":
    main()
