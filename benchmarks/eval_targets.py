"""Accuracy of the articulatory targets (Section 3.4) against the simulator's planted ones.

    .venv/bin/python benchmarks/eval_targets.py [--corpus demo,full] [--seed N]
                                                [--session DIR ...] [--keep DIR] [--reuse]
                                                [--truth-only] [--seeds 0,1,2]
                                                [--before OLD_targets.py]

For each corpus, simulates a session (or takes ``--session`` folders already
simulated), then finds the targets three ways and scores them against
truth.json "realisations":

- truth: the truth head-frame trajectories and the truth segmentation;
- tracked: the pipeline's trajectories (track, calibrate, reconstruct) with the
  truth segmentation;
- pipeline: the pipeline's trajectories and its automatic segmentation.

``--truth-only`` plans the sessions without video (``plan_session``: seconds)
and scores the truth row only, over ``--seeds``. ``--before FILE`` also scores
another version of ``analysis/visemes/targets.py`` (e.g. ``git show
HEAD~1:analysis/visemes/targets.py > old.py``) on the very same inputs, so a
change to the search is measured before and after in one run. ``--reuse`` keeps
the tracked copy of a session from an earlier run with ``--keep`` (no re-tracking).

Figures: share of realisations whose found instant is within 1 and 2 frames of the
planted one, median |dt|, the mean signed dt of word-final vowels (the lopsided
turn before the rest posture), median 12-D distance between found and planted
targets, the share whose deciding marker and axis match a reference (for the truth
row, the coordinate that moves most between the previous planted target of the
word and this one, "planted move"; for the others, the truth row's choice), and
the phones left without a target and the targets near filled positions.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.markers import target_component

VOWELS = set("iaueɛɔoɪɐʊ")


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


def final_vowel_dt(found: list[dict], planted: list[dict]) -> float:
    """Mean signed found - planted instant of word-final vowels, s (matched by start)."""
    by_start = {}
    for r in found:
        by_start.setdefault(r["phone"], []).append(r)
    dts = []
    for p in planted:
        if p.get("right") is not None or p["phone"] not in VOWELS:
            continue
        cands = by_start.get(p["phone"], [])
        if not cands:
            continue
        gap = np.abs(np.array([c["start_s"] for c in cands]) - p["start_s"])
        j = int(np.argmin(gap))
        if gap[j] <= 0.1:
            dts.append(cands[j]["target_s"] - p["target_s"])
    return float(np.mean(dts)) if dts else float("nan")


HEADER = (f"  {'source':16s} {'matched':>9s} {'<=1 fr':>8s} {'<=2 fr':>8s} {'med |dt|':>10s} "
          f"{'final V':>9s} {'med dist':>10s} {'deciding':>8s}  unresolved, filled")


def row(label: str, search, planted: list[dict], fps: float, deciding) -> str:
    from analysis.visemes.evaluation import score_targets

    found = search.records()
    score = score_targets(found, planted, fps, truth_deciding=deciding)
    filled = sum(bool(r.get("filled")) for r in found)
    return (f"  {label:16s} {score.n_matched:4d}/{score.n_planted:<4d} "
            f"{100 * score.within_1:6.1f} % {100 * score.within_2:6.1f} % "
            f"{1000 * score.median_dt_s:7.1f} ms {1000 * final_vowel_dt(found, planted):+6.1f} ms "
            f"{score.median_dist_mm:7.3f} mm {100 * score.deciding_match:6.1f} %  "
            f"{len(search.unresolved)}, {filled}")


def searches(before: Path | None) -> list[tuple[str, object]]:
    """(label, find_targets) of the current search and, with --before, the other version."""
    from analysis.visemes.targets import find_targets

    out = [("", find_targets)]
    if before is not None:
        spec = importlib.util.spec_from_file_location("targets_before", before)
        module = importlib.util.module_from_spec(spec)
        sys.modules["targets_before"] = module          # dataclasses look their module up
        spec.loader.exec_module(module)
        out.insert(0, (" before", module.find_targets))
        out[1] = (" after", find_targets)
    return out


def run_search(find, head, markers, fps, seg, flags=None):
    kwargs = {"flags": flags} if "flags" in inspect.signature(find).parameters else {}
    return find(head, markers, fps, seg["phones"], seg["words"], **kwargs)


def evaluate_truth(truth_head, markers, fps, seg, realisations, impls) -> list[str]:
    deciding = planted_moves(realisations)
    lines = []
    for label, find in impls:
        found = run_search(find, truth_head, markers, fps, seg)
        lines.append(row("truth" + label, found, realisations, fps, deciding))
    return lines


def evaluate(folder: Path, work: Path, impls, *, reuse: bool) -> None:
    from analysis.pipeline import STEPS
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import read_truth

    truth = read_truth(folder)
    seg = truth.segmentation
    print(f"{folder}: {len(truth.realisations)} planted realisations, "
          f"{truth.n_frames} frames at {truth.fps:g} fps")
    print(HEADER)
    for line in evaluate_truth(truth.head, truth.markers, truth.fps, seg, truth.realisations,
                               impls):
        print(line, flush=True)
    ref = run_search(impls[-1][1], truth.head, truth.markers, truth.fps, seg)
    by_start = {round(t.start_s, 4): (t.marker, t.axis) for t in ref.targets}
    deciding = [by_start.get(round(r["start_s"], 4)) for r in truth.realisations]

    copy = work / folder.name
    session = None
    if reuse and (copy / "project.sqlite").exists():
        session = load_session(copy)
        with open_store(session) as store:
            if store.get_arrays("trajectories") is None:
                session = None
    if session is None:
        if copy.exists():
            shutil.rmtree(copy)
        shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("project.sqlite*", "export"))
        session = load_session(copy)
        t0 = time.perf_counter()
        with open_store(session) as store:
            for step in STEPS:
                if step.name in ("track", "calibrate", "reconstruct"):
                    step.run(session, store, None)
        print(f"  (tracked in {time.perf_counter() - t0:.0f} s)")
    with open_store(session) as store:
        arrays, meta = store.get_arrays("trajectories")
        auto = store.get_segmentation()
        if auto is None or not reuse:
            try:
                for step in STEPS:
                    if step.name == "segment":
                        step.run(session, store, None)
                auto = store.get_segmentation()
            except Exception as exc:          # report the row as missing, keep the others
                print(f"  (automatic segmentation failed: {type(exc).__name__}: {exc})")
                auto = None
    for label, find in impls:
        found = run_search(find, arrays["head"], meta["markers"], session.fps, seg,
                           arrays.get("flags"))
        print(row("tracked" + label, found, truth.realisations, truth.fps, deciding), flush=True)
    if auto is not None:
        for label, find in impls:
            found = run_search(find, arrays["head"], meta["markers"], session.fps, auto,
                               arrays.get("flags"))
            print(row("pipeline" + label, found, truth.realisations, truth.fps, deciding),
                  flush=True)
        print("  (pipeline: automatic segmentation; matched by phone and nearest start "
              "within 0.1 s)")


def main() -> None:
    from analysis.simulate import plan_session, simulate_session

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default="demo,full",
                    help="corpora to simulate, comma-separated (default demo,full)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", default=None,
                    help="with --truth-only: seeds to plan, comma-separated (default --seed)")
    ap.add_argument("--session", action="append", default=[],
                    help="a simulated session folder to score instead of simulating (repeatable)")
    ap.add_argument("--keep", default=None,
                    help="folder for the simulated sessions and pipeline copies (default: temporary)")
    ap.add_argument("--reuse", action="store_true",
                    help="reuse the tracked copies and segmentation left in --keep by a run before")
    ap.add_argument("--truth-only", action="store_true",
                    help="plan sessions without video and score the truth trajectories only")
    ap.add_argument("--before", type=Path, default=None,
                    help="another version of analysis/visemes/targets.py to score alongside")
    args = ap.parse_args()
    impls = searches(args.before)
    if args.truth_only:
        seeds = [int(s) for s in (args.seeds or str(args.seed)).split(",")]
        for corpus in args.corpus.split(","):
            print(f"{corpus}, truth trajectories, seeds {seeds}")
            print(HEADER)
            for seed in seeds:
                truth = plan_session(corpus=corpus, seed=seed).truth()
                markers = list(truth["markers"])
                head = np.array([truth["head"][m] for m in markers], dtype=float)
                for line in evaluate_truth(head.transpose(1, 0, 2), markers, truth["fps"],
                                           truth["segmentation"], truth["realisations"], impls):
                    print(line + f"  seed {seed}", flush=True)
        return
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        folders = [Path(s) for s in args.session]
        if not folders:
            for corpus in args.corpus.split(","):
                folder = work / f"sim-{corpus}"
                if args.reuse and (folder / "truth.json").exists():
                    folders.append(folder)
                    continue
                t0 = time.perf_counter()
                folder = simulate_session(folder, corpus=corpus, seed=args.seed, overwrite=True)
                print(f"simulated {corpus} in {time.perf_counter() - t0:.0f} s")
                folders.append(Path(folder))
        for folder in folders:
            evaluate(folder, work / "pipeline", impls, reuse=args.reuse)


if __name__ == "__main__":
    main()
