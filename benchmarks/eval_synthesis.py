"""Synthesis against the simulator's truth, leaving one word out; text to animation speed.

    .venv/bin/python benchmarks/eval_synthesis.py [--seed N] [--words N] [--fps F]

On the full simulated corpus (``plan_session(corpus="full")``: truth without rendering),
for each word: the database is built without it (its realisations left out; the visemes
are the truth realisations grouped by their planted viseme, not clustered), the word is
synthesized from its truth segmentation, and the result compared with its truth
trajectories of P1..P4 over the word's acoustic span widened by 0.1 s on each side
(which holds the bilabial closures before the onset). The paper's method (context-dependent
visemes, Hermite) and the Cohen-Massaro baseline are scored in the same run. The
baseline's dominance parameters are fitted once on all words, then refined by a short
search without the word, its targets re-solved without it (the head start can only help
the baseline).

Figures: RMSE in mm per word (mean, median, 90th percentile, max over the words), per
marker, the paper's method against the baseline (target: at least 20 % lower); the
correlation of each of the 12 channels (x, y, z of P1..P4) pooled over the words; how the
held-out words' visemes were chosen (exact context, nearest, largest) and how often the
chosen viseme is the planted one. Then a text of about 10 s of speech to an animation
end to end (eSpeak NG, viseme choice, trajectories, TMJ and lips, CSV written), as a
ratio to eSpeak NG synthesizing the same text (median of 5).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.markers import FIDUCIALS as MARKERS
MARGIN_S = 0.1      # evaluation window: the word's span widened by this
TRAIN_GAP_S = 0.35  # baseline training leaves out the held-out word's span widened by this
TEXT = ("O menino comprou pão na padaria da esquina e voltou para casa correndo, "
        "porque a chuva já começava a cair sobre a cidade.")


def _timeline_of(line, keep):
    """The timeline's phones with those not in `keep` (a set of word indices) made pauses."""
    from analysis.animation.timeline import TimedPhone

    out = []
    for p in line.phones:
        if p.is_pause or p.word in keep:
            out.append(p)
        elif out and out[-1].is_pause:
            out[-1] = TimedPhone("", out[-1].start_s, p.end_s)
        else:
            out.append(TimedPhone("", p.start_s, p.end_s))
    return line.with_phones(out)


def clustered_db(reals: list[dict], *, rest, centre, runs: int, source: str):
    """A database from truth realisations clustered by :mod:`analysis.visemes.clustering`
    (Section 3.5; the vowels [e ɛ ɔ o] assigned to the nearest vocalic viseme)."""
    from analysis.animation.visemedb import Viseme, VisemeSet, from_realisations
    from analysis.visemes.clustering import ClusteringSettings, cluster_realisations
    from analysis.visemes.realisations import Realisation, realisation_id

    objs, by_id, k_in_word = [], {}, {}
    for r in reals:
        k = k_in_word.get(r["word_index"], 0)
        k_in_word[r["word_index"]] = k + 1
        rid = realisation_id(r["word_index"], k)
        objs.append(Realisation(rid, None, r["word_index"], k, r["word"], r["phone"], r["left"],
                                r["right"], r["start_s"], r["end_s"], r["target_s"],
                                np.asarray(r["target"], float)))
        by_id[rid] = r
    rec = cluster_realisations(objs, ClusteringSettings(runs=runs))
    labelled = [dict(by_id[m], viseme=v["name"]) for v in rec["visemes"] for m in v["members"]]
    db = from_realisations(labelled, rest=rest, tmj_centre=centre, source=source)
    visemes = dict(db.visemes)
    for a in rec["assignments"]:
        own = from_realisations([dict(by_id[m], viseme="x") for m in a["members"]], rest=rest,
                                tmj_centre=centre).visemes["x"]
        name = f"{a['viseme']}/{a['phone']}"
        visemes[name] = Viseme(name, a["phone"], visemes[a["viseme"]].target, own.timing,
                               own.contexts, own.members, (a["phone"],))
    return VisemeSet(visemes, db.rest, db.tmj_centre, source=source)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--words", type=int, default=None, help="only the first N words")
    ap.add_argument("--clustered", type=int, default=0, metavar="RUNS",
                    help="build each database by clustering (K-means with RUNS runs per k) "
                         "instead of grouping by the planted viseme")
    ap.add_argument("--cm-nfev", type=int, default=2,
                    help="search steps of the baseline's refit per held-out word (default 2)")
    args = ap.parse_args(argv)

    from analysis.animation.choice import choose_visemes
    from analysis.animation.coarticulation import (cm_segments, cm_trajectory, fit_cohen_massaro,
                                                   paper_trajectory)
    from analysis.animation.timeline import TimedPhone, from_segmentation
    from analysis.animation.visemedb import from_realisations
    from analysis.simulate import plan_session

    t0 = time.perf_counter()
    truth = plan_session(corpus="full", seed=args.seed).truth()
    fps = truth["fps"]
    head = np.stack([np.asarray(truth["head"][m], float) for m in MARKERS], axis=1)
    n_frames = len(head)
    times_all = np.arange(n_frames) / fps
    y_all = head.reshape(n_frames, 12)
    reals = truth["realisations"]
    rest = np.array([truth["face_rest"][m] for m in MARKERS])
    centre = truth["tmj"]["centre_rest"]
    line = from_segmentation(truth["segmentation"])
    words = [w for w in truth["segmentation"]["words"] if w[2]]
    n_words = len(words) if args.words is None else min(args.words, len(words))
    print(f"full corpus, seed {args.seed}: {len(words)} words, {len(reals)} realisations, "
          f"{n_frames} frames at {fps:g} fps (planned in {time.perf_counter() - t0:.1f} s); "
          + (f"databases clustered ({args.clustered} runs per k)" if args.clustered
             else "databases grouped by the planted viseme"))

    db_all = from_realisations(reals, rest=rest, tmj_centre=centre)
    chosen_all, _ = choose_visemes(line, db_all)
    t1 = time.perf_counter()
    cm_all = fit_cohen_massaro([(cm_segments(chosen_all, db_all), times_all, y_all)], db_all,
                               max_nfev=20)
    print(f"Cohen-Massaro fitted on all words: {cm_all.rms_mm:.3f} mm RMS, power "
          f"{cm_all.power:.2f} ({time.perf_counter() - t1:.1f} s)")

    rmse = {"paper": [], "cohen-massaro": []}
    per_marker = {"paper": [], "cohen-massaro": []}
    pooled_pred = {"paper": [], "cohen-massaro": []}
    pooled_true = []
    how, planted_hit, n_phones = {}, 0, 0
    t2 = time.perf_counter()
    for w in range(n_words):
        ws, we = words[w][0], words[w][1]
        others = [r for r in reals if r["word_index"] != w]
        if args.clustered:
            db_w = clustered_db(others, rest=rest, centre=centre, runs=args.clustered,
                                source=f"clustered without word {w}")
        else:
            db_w = from_realisations(others, rest=rest, tmj_centre=centre,
                                     source=f"without word {w}")
        own = [p for p in line.phones if p.word == w]
        single = line.with_phones([TimedPhone("", max(0.0, ws - 1.0), ws)] + own
                                  + [TimedPhone("", we, we + 1.0)])
        chosen_w, _ = choose_visemes(single, db_w)
        planted = [r["viseme"] for r in reals if r["word_index"] == w]
        speech = [p for p in chosen_w if not p.is_pause]
        for p, v in zip(speech, planted):
            how[p.how] = how.get(p.how, 0) + 1
            planted_hit += p.viseme == v
            n_phones += 1
        k = np.arange(int(np.ceil((ws - MARGIN_S) * fps)), int(np.floor((we + MARGIN_S) * fps)) + 1)
        k = k[(k >= 0) & (k < n_frames)]
        t = k / fps
        y = y_all[k]
        pred = {"paper": paper_trajectory(chosen_w, db_w, t).reshape(-1, 12)}

        train_line = _timeline_of(line, set(range(len(words))) - {w})
        chosen_train, _ = choose_visemes(train_line, db_w)
        keep = (times_all < ws - TRAIN_GAP_S) | (times_all > we + TRAIN_GAP_S)
        cm_w = fit_cohen_massaro([(cm_segments(chosen_train, db_w), times_all[keep], y_all[keep])],
                                 db_w, start=cm_all, max_nfev=args.cm_nfev)
        pred["cohen-massaro"] = cm_trajectory(cm_w, cm_segments(chosen_w, db_w), t).reshape(-1, 12)
        pooled_true.append(y)
        for name, p in pred.items():
            err = p - y
            rmse[name].append(float(np.sqrt(np.mean(err ** 2))))
            per_marker[name].append(np.sqrt(np.mean(err.reshape(-1, 4, 3) ** 2, axis=(0, 2))))
            pooled_pred[name].append(p)
        if (w + 1) % 20 == 0:
            print(f"  {w + 1}/{n_words} words ({time.perf_counter() - t2:.0f} s)", flush=True)

    yt = np.concatenate(pooled_true)
    print(f"\nleave one word out over {n_words} words ({time.perf_counter() - t2:.0f} s); "
          f"RMSE per word, mm (P1..P4, x y z)")
    print(f"  {'model':14s} {'mean':>6s} {'median':>6s} {'p90':>6s} {'max':>6s}   "
          + "  ".join(f"{m:>5s}" for m in MARKERS))
    for name in rmse:
        r = np.array(rmse[name])
        pm = np.mean(per_marker[name], axis=0)
        print(f"  {name:14s} {r.mean():6.3f} {np.median(r):6.3f} {np.percentile(r, 90):6.3f} "
              f"{r.max():6.3f}   " + "  ".join(f"{v:5.3f}" for v in pm))
    gain = 1.0 - np.mean(rmse["paper"]) / np.mean(rmse["cohen-massaro"])
    wins = np.mean(np.array(rmse["paper"]) < np.array(rmse["cohen-massaro"]))
    print(f"  paper's method: {100 * gain:.1f} % lower mean RMSE than Cohen-Massaro "
          f"(target >= 20 %); lower on {100 * wins:.0f} % of the words")
    labels = [f"{m}{a}" for m in MARKERS for a in "xyz"]
    print("\ncorrelation per channel (pooled over the held-out words; '-' where the channel "
          "does not move)")
    print("  " + " ".join(f"{lab:>6s}" for lab in labels))
    for name in rmse:
        yp = np.concatenate(pooled_pred[name])
        cs = []
        for c in range(12):
            if np.std(yt[:, c]) < 1e-6:
                cs.append("     -")
            else:
                cs.append(f"{np.corrcoef(yp[:, c], yt[:, c])[0, 1]:6.3f}")
        print("  " + " ".join(cs) + f"  {name}")
    print(f"\nviseme choice for the held-out words' {n_phones} phones: "
          + ", ".join(f"{k} {v} ({100 * v / n_phones:.0f} %)" for k, v in sorted(how.items()))
          + f"; the planted viseme (by name) chosen for {100 * planted_hit / n_phones:.1f} %")

    _text_speed(db_all)


def _text_speed(db) -> None:
    from analysis.animation.export_formats import write_animation
    from analysis.animation.synthesis import synthesize
    from analysis.animation.timeline import from_text
    from analysis.speech.espeak import synthesize as espeak

    words = (TEXT + " " + TEXT).split()
    n = 4
    syn = espeak(" ".join(words[:n]))
    while syn.duration < 10.0 and n < len(words):       # the first words that last 10 s
        n += 1
        syn = espeak(" ".join(words[:n]))
    text = " ".join(words[:n])
    base, full = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(5):
            t = time.perf_counter()
            espeak(text)
            base.append(time.perf_counter() - t)
            t = time.perf_counter()
            anim = synthesize(from_text(text), db, fps=50.0)
            write_animation(anim, Path(tmp) / "a.csv")
            full.append(time.perf_counter() - t)
    b, f = np.median(base), np.median(full)
    print(f"\ntext to animation: {syn.duration:.1f} s of speech ({len(text)} characters), "
          f"{anim.n_frames} frames: {1000 * f:.0f} ms end to end (CSV written), eSpeak NG alone "
          f"{1000 * b:.0f} ms: ratio {f / b:.2f}")


if __name__ == "__main__":
    main()
