"""Accuracy of the viseme clustering and timing (Sections 3.5-3.6) against the planted visemes.

    .venv/bin/python benchmarks/eval_visemes.py [--seeds 0,1] [--session DIR ...]
                                                [--runs 40] [--tables]

For each simulator seed, plans the full corpus (102 stimuli, no video), finds the
targets on the truth trajectories with the truth segmentation, clusters them
(:func:`analysis.visemes.clustering.cluster_realisations`, default settings) and
scores the result. Each ``--session`` is a simulated session folder already run
through ``visemes pipeline`` (video, tracking, automatic segmentation): its stored
visemes are scored the same way. Seed 0 is the one the k = 1 rule's factor was chosen
on; seed 1 is held out.

Figures:

- ARI: adjusted Rand index of each phoneme's recovered partition against the planted
  visemes (realisations matched by word index, phone and nearest start);
- k: phonemes whose number of visemes is the planted one; what the Davies-Bouldin index
  alone would choose (no k = 1 rule);
- rule: the noise, the largest centroid separation of a split of a one-viseme phoneme
  and the smallest of a true split (the margin the rule works in);
- centroid error: 12-D distance between a viseme's centroid and the planted viseme's
  noise-free target, mm (median, max), and against the mean of the planted targets of
  the same members;
- timing error: |found - planted| mean relative instant of each viseme, in frames of its
  members' mean phone duration (median, max);
- agreement with the paper's Tables 1 and 2: share of realisations whose recovered
  viseme is the one the tables give their context, after naming;
- time: the corpus's clustering over one scikit-learn KMeans fit of the same targets.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np


def planted_ids(realisations: list[dict]) -> list[str]:
    """``word_index.phone_index`` of each truth realisation (its place in its word)."""
    count: Counter = Counter()
    out = []
    for r in realisations:
        out.append(f"{r['word_index']}.{count[r['word_index']]}")
        count[r["word_index"]] += 1
    return out


def match(found, planted: list[dict], max_start_s: float = 0.1) -> dict[str, int]:
    """Found realisation id -> index of the planted realisation of its word with the same
    phone and nearest start (within `max_start_s`)."""
    by_word = defaultdict(list)
    for i, p in enumerate(planted):
        by_word[p["word_index"]].append(i)
    out = {}
    for r in found:
        cands = [i for i in by_word.get(r.word_index, []) if planted[i]["phone"] == r.phone
                 and abs(planted[i]["start_s"] - r.start_s) <= max_start_s]
        if cands:
            out[r.id] = min(cands, key=lambda i: abs(planted[i]["start_s"] - r.start_s))
    return out


def viseme_targets() -> dict[str, np.ndarray]:
    """The planted visemes' noise-free 12-D targets."""
    from analysis.simulate import articulation, geometry

    face = geometry.default_face()
    names = list(articulation.VISEME_PARAMS)
    x = articulation.target_vector(np.array([articulation.VISEME_PARAMS[n] for n in names]), face)
    return dict(zip(names, x))


def score(clustering: dict, reals: list, planted: list[dict], fps: float,
          exact: dict[str, np.ndarray], *, label: str, tables: bool) -> dict:
    from sklearn.metrics import adjusted_rand_score

    from analysis.visemes.tables import paper_viseme_of
    from analysis.visemes.timing import relative_instants

    by_id = {r.id: r for r in reals}
    m = match(reals, planted)
    found = {mid: v["name"] for v in clustering["visemes"] for mid in v["members"]}
    for a in clustering["assignments"]:
        for mid in a["members"]:
            found[mid] = a["viseme"]
    aris, k_ok, k_db_ok, rows = {}, 0, 0, []
    for ph, info in clustering["phonemes"].items():
        ids = [i for v in clustering["visemes"] if v["phoneme"] == ph for i in v["members"]
               if i in m]
        truth = [planted[m[i]]["viseme"] for i in ids]
        got = [found[i] for i in ids]
        aris[ph] = adjusted_rand_score(truth, got) if len(ids) > 1 else 1.0
        k_true = len(set(truth))
        k_ok += info["k"] == k_true
        db = {int(k): v for k, v in info["db_index"].items()}
        k_db = min(db, key=db.get) if db else 1
        k_db_ok += k_db == k_true
        rows.append((ph, len(ids), k_true, info["k"], k_db, aris[ph]))
    # the k = 1 rule's margin
    null_sep, true_sep = [], []
    for ph, info in clustering["phonemes"].items():
        ids = [i for v in clustering["visemes"] if v["phoneme"] == ph for i in v["members"] if i in m]
        k_true = len({planted[m[i]]["viseme"] for i in ids})
        seps = {int(k): v for k, v in info["separation_mm"].items()}
        if k_true == 1 and seps:
            null_sep.append(max(seps.values()))
        elif k_true in seps:
            true_sep.append(seps[k_true])
    # centroids and timing against the planted viseme each recovered one mostly holds
    cerr, cerr_members, terr = [], [], []
    for v in clustering["visemes"]:
        ids = [i for i in v["members"] if i in m]
        if not ids:
            continue
        planted_name = Counter(planted[m[i]]["viseme"] for i in ids).most_common(1)[0][0]
        x = np.array([by_id[i].target for i in v["members"]]).mean(axis=0)
        cerr.append(float(np.linalg.norm(x - exact[planted_name])))
        cerr_members.append(float(np.linalg.norm(
            x[None] - np.array([planted[m[i]]["target"] for i in ids]).mean(axis=0))))
        found_rel = relative_instants([by_id[i].target_s for i in ids],
                                      [by_id[i].start_s for i in ids],
                                      [by_id[i].end_s for i in ids]).mean()
        pl = [planted[m[i]] for i in ids]
        planted_rel = relative_instants([p["target_s"] for p in pl], [p["start_s"] for p in pl],
                                        [p["end_s"] for p in pl]).mean()
        dur = np.mean([p["end_s"] - p["start_s"] for p in pl])
        terr.append(abs(found_rel - planted_rel) * dur * fps)
    # agreement with the paper's tables
    agree = total = 0
    for i, name in found.items():
        r = by_id[i]
        want = paper_viseme_of(r.phone, r.left, r.right)
        if want is not None:
            total += 1
            agree += want == name
    print(f"{label}: {len(reals)} realisations ({len(m)} matched to planted ones), "
          f"noise {clustering['noise_mm']} mm, split threshold {clustering['min_separation_mm']} mm")
    print(f"  ARI per phoneme: min {min(aris.values()):.3f}, mean {np.mean(list(aris.values())):.3f}"
          f"; {sum(a >= 0.95 for a in aris.values())}/{len(aris)} >= 0.95")
    print("   " + "  ".join(f"{ph} {a:.2f}" for ph, a in aris.items()))
    print(f"  k right: {k_ok}/{len(rows)} (Davies-Bouldin alone, no k = 1 rule: "
          f"{k_db_ok}/{len(rows)})")
    wrong = [f"{ph} planted {kt} found {k} (index alone {kd})" for ph, _, kt, k, kd, _ in rows
             if k != kt or kd != kt]
    if wrong:
        print("   " + "; ".join(wrong))
    if null_sep and true_sep:
        noise = clustering["noise_mm"] or 1.0
        print(f"  rule margin: one-viseme phonemes split at most {max(null_sep):.2f} mm "
              f"({max(null_sep) / noise:.1f} x noise), true splits at least {min(true_sep):.2f} mm "
              f"({min(true_sep) / noise:.1f} x noise); threshold {clustering['min_separation_mm']:.2f}")
    print(f"  centroid error vs the planted viseme: median {np.median(cerr):.3f} mm, max "
          f"{max(cerr):.3f} mm; vs its members' planted targets: median "
          f"{np.median(cerr_members):.3f}, max {max(cerr_members):.3f} mm")
    print(f"  timing error: median {np.median(terr):.3f} frames, max {max(terr):.3f} frames")
    print(f"  agreement with the paper's tables: {agree}/{total} = {100 * agree / max(total, 1):.1f} %")
    assigned = ", ".join(f"[{a['phone']}]→{a['viseme']}" for a in clustering["assignments"])
    print(f"  few-context vowels: {assigned} (paper: [e]→ɐ, [ɛ]→a, [ɔ]→ɐ, [o]→u)")
    if tables:
        print_tables(clustering, reals)
    return {"ari": aris, "cerr": cerr, "terr": terr}


def print_tables(clustering: dict, reals: list) -> None:
    """The paper's Tables 1 and 2 beside the clustering's (contexts as the tables write them)."""
    from analysis.visemes.clustering import context_key
    from analysis.visemes.tables import ALL, PAPER_VISEMES, VOWEL_ASSIGNMENT, context_label

    by_id = {r.id: r for r in reals}
    ours = defaultdict(list)
    for v in clustering["visemes"]:
        ctx = {context_label(by_id[i].phone, by_id[i].left, by_id[i].right):
               context_key(by_id[i].left, by_id[i].right) for i in v["members"]}
        labels = sorted(ctx, key=lambda c: (ctx[c], c))
        ours[v["phoneme"]].append((v["name"], labels))
    print("  paper | pipeline")
    for ph, visemes in PAPER_VISEMES.items():
        mine = ours.get(ph, [])
        n = max(len(visemes), len(mine))
        paper_rows = list(visemes.items())
        for j in range(n):
            left = ""
            if j < len(paper_rows):
                name, ctx = paper_rows[j]
                left = f"{name}: " + ("all" if ctx == (ALL,) else " ".join(ctx))
            right = ""
            if j < len(mine):
                name, labels = mine[j]
                right = f"{name}: " + ("all" if len(mine) == 1 else " ".join(labels))
            print(f"    {left:<52s} | {right}")
    for a in clustering["assignments"]:
        print(f"    [{a['phone']}]→{VOWEL_ASSIGNMENT.get(a['phone'], '?'):<48s} | "
              f"[{a['phone']}]→{a['viseme']} ({a['distance_mm']:.2f} mm)")


def kmeans_baseline(x: np.ndarray, repeats: int = 7) -> float:
    """Median time of one scikit-learn KMeans fit (k = 6, one initialisation) of `x`."""
    import warnings

    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    times = []
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i in range(repeats):
            t0 = time.perf_counter()
            KMeans(n_clusters=6, n_init=1, random_state=i).fit(x)
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def from_truth(seed: int, runs: int, exact, tables: bool) -> None:
    from analysis.simulate import plan_session
    from analysis.visemes.clustering import ClusteringSettings, cluster_realisations
    from analysis.visemes.realisations import realisations_from_targets
    from analysis.visemes.targets import find_targets

    plan = plan_session(corpus="full", seed=seed)
    truth = plan.truth()
    seg = truth["segmentation"]
    found = find_targets(plan.head, truth["markers"], truth["fps"], seg["phones"], seg["words"])
    reals = realisations_from_targets(found.records(), seg)
    t0 = time.perf_counter()
    clustering = cluster_realisations(reals, ClusteringSettings(runs=runs))
    took = time.perf_counter() - t0
    one = kmeans_baseline(np.array([r.target for r in reals]))
    held = "held out of the rule's tuning" if seed != 0 else "the rule's factor chosen on it"
    score(clustering, reals, truth["realisations"], truth["fps"], exact,
          label=f"seed {seed} from truth trajectories ({held})", tables=tables)
    print(f"  clustering time {took:.2f} s = {took / one:.0f} x one KMeans fit of the corpus's "
          f"{len(reals)} targets ({1000 * one:.2f} ms)")


def from_session(folder: Path, exact, tables: bool) -> None:
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import read_truth
    from analysis.visemes.build import clustering_out_of_date, session_realisations

    session = load_session(folder)
    truth = read_truth(folder)
    with open_store(session, readonly=True) as store:
        clustering = store.get_clustering()
        if clustering is None:
            raise SystemExit(f"{folder}: no clustering (run `visemes pipeline {folder}`)")
        if clustering_out_of_date(store):
            raise SystemExit(f"{folder}: the clustering is out of date")
        reals = session_realisations(store)
    score(clustering, reals, truth.realisations, truth.fps, exact,
          label=f"{folder} through the whole pipeline from video", tables=tables)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1", help="simulator seeds to plan (default 0,1)")
    ap.add_argument("--session", action="append", default=[],
                    help="a simulated session already run through `visemes pipeline` (repeatable)")
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--tables", action="store_true", help="print the tables side by side")
    args = ap.parse_args()
    exact = viseme_targets()
    for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
        from_truth(seed, args.runs, exact, args.tables)
    for folder in args.session:
        from_session(Path(folder), exact, args.tables)


if __name__ == "__main__":
    main()
