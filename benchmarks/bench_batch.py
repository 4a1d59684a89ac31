"""``visemes batch`` on a simulated corpus: speed-up of local workers and of a Dask cluster.

Simulates N sessions (each its own scene of ``analysis/simulate/scenes.py``, seed and a
small corpus of words: the full 102-word corpus takes minutes per session on this machine,
so a session here says ``--words``, 4 words by default), then runs the whole pipeline
(track, calibrate, reconstruct, segment, targets, visemes, exports, one database per
speaker, two speakers) on fresh copies of them, each configuration in a fresh Python
process (so each pays its own imports and warm-up, as a real run does):

- ``serial``: one session after another in one process (the baseline: ``--workers 0``;
  each session's two views are still tracked side by side on two threads);
- ``serial 1 cpu``: the same, the process kept to one CPU (what one core does);
- ``pool 1`` / ``pool 2``: the local process pool with 1 and 2 workers;
- ``dask 2``: a 2-worker ``LocalCluster`` (processes, 1 thread each, started in the same
  process), its seconds with and without the cluster's start; ``dask 2 no profiler`` the
  same with the workers' statistical profiler off (``distributed.worker.profile.enabled``).

For each it prints the wall seconds and the speed-up against ``serial`` and ``serial 1
cpu``, and the CPU seconds spent inside the tasks (summed over sessions; when the sum grows
with the workers, the engine costs CPU). On a shared machine the wall seconds are noisy,
so it also prints the load average and a CPU-bound projection (``1-core x``): the CPU
seconds of ``serial 1 cpu`` (its whole process) over the warm-up's plus the busiest
worker's tasks' (what one free core per worker would give). Then the cold start: the
CPU of a worker's first session against its later ones, and of the warm-up alone, and the
mean cost per session of each step (what a larger corpus extrapolates from). The simulated
sessions are kept in ``--cache`` and reused.

    .venv/bin/python benchmarks/bench_batch.py [--n 2,4,8] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.simulate.scenes import TUNING_SCENES  # noqa: E402

VISEMES = str(Path(sys.executable).parent / "visemes")
CONFIGS = ("serial", "serial 1 cpu", "pool 1", "pool 2", "dask 2", "dask 2 no profiler")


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


def one(config: str, manifest: str) -> dict:
    """Run one configuration in this (fresh) process; the figures as a dict."""
    t_start = time.perf_counter()
    if config == "serial 1 cpu" and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from analysis.batch.corpus import load_corpus
    from analysis.batch.engines import run_dask, run_pool, run_serial
    from analysis.pipeline import STEPS

    steps = [s.name for s in STEPS]
    corpus = load_corpus(manifest)
    db = str(Path(manifest).parent / "db")
    extra: dict = {}
    t0 = time.perf_counter()
    if config.startswith("serial"):
        result = run_serial(corpus, steps, db)
    elif config.startswith("pool"):
        result = run_pool(corpus, steps, db, workers=int(config.split()[1]))
    else:
        import dask
        from dask.distributed import Client, LocalCluster

        if config.endswith("no profiler"):  # Dask's statistical profiler samples every 10 ms
            dask.config.set({"distributed.worker.profile.enabled": False})
        with LocalCluster(n_workers=int(config.split()[1]), threads_per_worker=1,
                          processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            extra["cluster_start_s"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            result = run_dask(corpus, steps, db, scheduler=client)
            extra["cluster_up_s"] = time.perf_counter() - t1
    wall = time.perf_counter() - t0
    return {"config": config, "wall_s": wall, "imports_s": t0 - t_start,
            "process_cpu_s": time.process_time(),
            "sessions": [{k: s.get(k) for k in ("name", "status", "error", "seconds",
                                                 "cpu_seconds", "pid")}
                         for s in result.sessions],
            "failed": [s.get("name", s.get("speaker")) + ": " + str(s["error"])
                       for s in result.failed], **extra}


def run_config(config: str, sessions: list[Path], work: Path) -> dict:
    manifest = fresh_corpus(sessions, work)
    out = subprocess.run([sys.executable, __file__, "--one", config, str(manifest)],
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{config} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def cold_start(session: Path, work: Path) -> dict:
    """CPU seconds of the warm-up alone in a fresh process, and of a session's steps cold
    (fresh process, no warm-up) and warm (after it)."""
    code = f"""
import json, sys, time, shutil
sys.path.insert(0, {str(ROOT)!r})
t0 = time.process_time()
from analysis.batch.tasks import run_session, SessionJob
from analysis.pipeline import STEPS
steps = tuple(s.name for s in STEPS)
def job(i):
    dst = {str(work)!r} + f"/cold{{i}}"
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree({str(session)!r}, dst, ignore=shutil.ignore_patterns("project.sqlite*", "export"))
    return SessionJob(f"c{{i}}", dst, "x", steps)
warm = None
if sys.argv[1] == "warm":
    from analysis.batch.warm import warm_up
    warm = warm_up()["cpu_s"]
s = run_session(job(0))
first = sum(s["cpu_seconds"].values())
s = run_session(job(1))
print(json.dumps({{"warm_up": warm, "first": first, "second": sum(s["cpu_seconds"].values()),
                  "process": time.process_time() - t0}}))
"""
    got = {}
    for mode in ("cold", "warm"):
        out = subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True,
                             check=True)
        got[mode] = json.loads(out.stdout.strip().splitlines()[-1])
    return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="2,4,8", help="corpus sizes (default 2,4,8)")
    ap.add_argument("--words", default="papa,tite,lulo,pipe",
                    help="the words each session says (default papa,tite,lulo,pipe)")
    ap.add_argument("--configs", default=",".join(CONFIGS),
                    help=f"which to run (default {','.join(CONFIGS)})")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each (default 1)")
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "visemes-bench-batch"))
    ap.add_argument("--json", default=None, help="also write every figure to this file")
    ap.add_argument("--one", nargs=2, metavar=("CONFIG", "MANIFEST"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(*args.one)))
        return
    sizes = [int(x) for x in args.n.split(",")]
    configs = [c.strip() for c in args.configs.split(",")]
    cache = Path(args.cache)
    t0 = time.perf_counter()
    sessions = simulate(cache / args.words.replace(",", "-"), max(sizes), args.words)
    print(f"{max(sizes)} simulated sessions ({args.words}) ready in "
          f"{time.perf_counter() - t0:.0f} s; {os.cpu_count()} CPUs")
    work = cache / "work"
    work.mkdir(parents=True, exist_ok=True)
    cold = cold_start(sessions[0], work)
    warm_cpu = cold["warm"]["warm_up"]
    everything: dict = {"runs": [], "cold": cold}
    per_step: dict[str, list[float]] = {}
    print(f"\n{'N':>2} {'run':<13} {'wall s':>7} {'vs serial':>9} {'vs 1 cpu':>8} "
          f"{'task CPU s':>10} {'busiest worker':>14} {'1-core x':>8}  load")
    for n in sizes:
        for rep in range(args.repeat):
            got: dict[str, dict] = {}
            for config in configs:
                load = os.getloadavg()[0]
                r = run_config(config, sessions[:n], work)
                r["n"], r["repeat"], r["load_before"] = n, rep, load
                r["load_after"] = os.getloadavg()[0]
                got[config] = r
                everything["runs"].append(r)
                cpu = sum(sum(s["cpu_seconds"].values()) for s in r["sessions"])
                by_pid: dict = {}
                for s in r["sessions"]:
                    by_pid[s["pid"]] = by_pid.get(s["pid"], 0.0) + sum(s["cpu_seconds"].values())
                r["task_cpu_s"], r["busiest_cpu_s"] = cpu, max(by_pid.values())
                if config == "serial":
                    for s in r["sessions"]:
                        for step, sec in s["cpu_seconds"].items():
                            per_step.setdefault(step, []).append(sec)

                def ratio(base: str) -> str:
                    return f"{got[base]['wall_s'] / r['wall_s']:.2f}" if base in got else "-"
                # one core per worker: a serial run's whole CPU against the warm-up (once,
                # before the workers start) plus the busiest worker's tasks
                r["critical_cpu_s"] = (r["process_cpu_s"] if config.startswith("serial")
                                       else warm_cpu + r["busiest_cpu_s"])
                proj = (f"{got['serial 1 cpu']['critical_cpu_s'] / r['critical_cpu_s']:.2f}"
                        if "serial 1 cpu" in got else "-")
                print(f"{n:>2} {config:<13} {r['wall_s']:7.1f} {ratio('serial'):>9} "
                      f"{ratio('serial 1 cpu'):>8} {cpu:10.1f} {r['busiest_cpu_s']:14.1f} "
                      f"{proj:>8}  {r['load_before']:.1f}-{r['load_after']:.1f}", flush=True)
                if "cluster_up_s" in r:
                    over = (f"{100 * (r['cluster_up_s'] / got['pool 2']['wall_s'] - 1):+.0f} %"
                            if "pool 2" in got else "-")
                    print(f"{'':>2} {'  cluster up':<13} {r['cluster_up_s']:7.1f} (start "
                          f"{r['cluster_start_s']:.1f} s); overhead vs pool 2: {over} wall, "
                          f"task CPU {100 * (cpu / got['pool 2']['task_cpu_s'] - 1):+.0f} %"
                          if "pool 2" in got else "", flush=True)
                if not config.startswith("serial") and len(by_pid) < len(r["sessions"]):
                    first: dict = {}
                    later = []
                    for s in r["sessions"]:
                        c = sum(s["cpu_seconds"].values())
                        (later.append(c) if s["pid"] in first else
                         first.__setitem__(s["pid"], c))
                    print(f"{'':>2}   workers' first sessions {sum(first.values()) / len(first):.1f}"
                          f" CPU s each, later ones {sum(later) / len(later):.1f}", flush=True)
                for bad in r["failed"]:
                    print(f"   FAILED {bad}")
    print("\ncold start (CPU seconds; a fresh process, then the same warmed first):")
    print(f"  no warm-up: first session {cold['cold']['first']:.1f}, second "
          f"{cold['cold']['second']:.1f}")
    print(f"  warm-up {cold['warm']['warm_up']:.1f}, then first session "
          f"{cold['warm']['first']:.1f}, second {cold['warm']['second']:.1f}")
    print("\nmean CPU per session and step (serial runs), s:")
    for step, secs in per_step.items():
        print(f"  {step:<12} {sum(secs) / len(secs):6.2f}  (n={len(secs)})")
    if args.json:
        Path(args.json).write_text(json.dumps(everything, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
