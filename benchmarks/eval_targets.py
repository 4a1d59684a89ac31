"""Accuracy of the articulatory targets (Section 3.4) against the simulator's planted ones.

    .venv/bin/python benchmarks/eval_targets.py [--corpus demo,full] [--seed N]
                                                [--session DIR ...] [--keep DIR]

For each corpus, simulates a session (or takes ``--session`` folders already
simulated), then finds the targets three ways and scores them against
truth.json "realisations":

- truth: the truth head-frame trajectories and the truth segmentation;
- tracked: the pipeline's trajectories (track, calibrate, reconstruct) with the
  truth segmentation;
- pipeline: the whole pipeline (``visemes pipeline``: also the automatic segmentation).

Figures: share of realisations whose found instant is within 1 and 2 frames of the
planted one, median |dt|, median 12-D distance between found and planted targets,
and the share whose deciding marker and axis match a reference: for the truth row,
the coordinate that moves most between the previous planted target of the word and
this one ("planted move"); for the others, the truth row's choice.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.markers import target_component


def planted_moves(realisations: list[dict]) -> list[tuple[str, str] | None]:
    """Per realisation, the (marker, axis) of the largest change from the previous planted
    target of the same word (None for a word's first phone)."""
    out: list[tuple[str, str] | None] = []
    for i, r in enumerate(realisations):
        prev = realisations[i - 1] if i else None
        if prev is None or prev["word_index"] != r["word_index"]:
            out.append(None)
            continue
        c = int(np.argmax(np.abs(np.subtract(r["target"], prev["target"]))))
        out.append(target_component(c))
    return out


def row(label: str, score, seconds: float | None = None) -> str:
    took = f"  ({seconds:.1f} s)" if seconds is not None else ""
    return (f"  {label:9s} {score.n_matched:4d}/{score.n_planted:<4d} "
            f"{100 * score.within_1:6.1f} % {100 * score.within_2:6.1f} % "
            f"{1000 * score.median_dt_s:7.1f} ms {score.median_dist_mm:7.3f} mm "
            f"{100 * score.deciding_match:6.1f} %{took}")


def evaluate(folder: Path, work: Path) -> None:
    from analysis.pipeline import STEPS
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import read_truth
    from analysis.visemes.evaluation import score_targets
    from analysis.visemes.targets import find_targets

    truth = read_truth(folder)
    seg = truth.segmentation
    print(f"{folder}: {len(truth.realisations)} planted realisations, "
          f"{truth.n_frames} frames at {truth.fps:g} fps")
    print(f"  {'source':9s} {'matched':>9s} {'<=1 fr':>8s} {'<=2 fr':>8s} {'med |dt|':>10s} "
          f"{'med dist':>10s} {'deciding':>8s}")
    t0 = time.perf_counter()
    ref = find_targets(truth.head, truth.markers, truth.fps, seg["phones"], seg["words"])
    took = time.perf_counter() - t0
    score = score_targets(ref.records(), truth.realisations, truth.fps,
                          truth_deciding=planted_moves(truth.realisations))
    print(row("truth", score, took) + f"  {len(ref.targets) - sum(t.stationary for t in ref.targets)}"
          " without a stationary point")
    by_start = {round(t.start_s, 4): (t.marker, t.axis) for t in ref.targets}
    deciding = [by_start.get(round(r["start_s"], 4)) for r in truth.realisations]

    copy = work / folder.name
    if copy.exists():
        shutil.rmtree(copy)
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("project.sqlite*", "export"))
    session = load_session(copy)
    t0 = time.perf_counter()
    with open_store(session) as store:
        for step in STEPS:
            if step.name in ("track", "calibrate", "reconstruct"):
                step.run(session, store, None)
        head = store.get_arrays("trajectories")[0]["head"]
        markers = store.get_arrays("trajectories")[1]["markers"]
        took = time.perf_counter() - t0
        tracked = find_targets(head, markers, session.fps, seg["phones"], seg["words"])
        print(row("tracked", score_targets(tracked.records(), truth.realisations, truth.fps,
                                           truth_deciding=deciding), took)
              + (f"  {len(tracked.unresolved)} phones without a target"
                 if tracked.unresolved else ""))
        t0 = time.perf_counter()
        for step in STEPS:
            if step.name in ("segment", "targets"):
                step.run(session, store, None)
        found = store.get_targets()
        took = time.perf_counter() - t0
    print(row("pipeline", score_targets(found, truth.realisations, truth.fps,
                                        truth_deciding=deciding), took)
          + "  (automatic segmentation; matched by phone and nearest start within 0.1 s)")


def main() -> None:
    from analysis.simulate import simulate_session

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default="demo,full",
                    help="corpora to simulate, comma-separated (default demo,full)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--session", action="append", default=[],
                    help="a simulated session folder to score instead of simulating (repeatable)")
    ap.add_argument("--keep", default=None,
                    help="folder for the simulated sessions and pipeline copies (default: temporary)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        folders = [Path(s) for s in args.session]
        if not folders:
            for corpus in args.corpus.split(","):
                t0 = time.perf_counter()
                folder = simulate_session(work / f"sim-{corpus}", corpus=corpus, seed=args.seed,
                                          overwrite=True)
                print(f"simulated {corpus} in {time.perf_counter() - t0:.0f} s")
                folders.append(Path(folder))
        for folder in folders:
            evaluate(folder, work / "pipeline")


if __name__ == "__main__":
    main()
