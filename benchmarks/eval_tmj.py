"""Accuracy of the TMJ centre estimate (Section 4.1) against the simulator's planted centre.

    .venv/bin/python benchmarks/eval_tmj.py [--corpus demo,full] [--seeds 0,1,2]

For each corpus and seed, plans a simulated session (truth only, no video),
estimates the TMJ centre from the truth head-frame trajectories and prints its
distance from the planted ``FaceModel.tmj_centre``, the error the estimate
claims, and the direction error. The simulator plants one face (the centre at
(0, -4, 10) mm, 103.3 mm from P4), so the seeds vary the speech, the motion and
the noise, not the anatomy: the radius prior (100 mm) is 3 mm from the truth
here, which flatters the estimate; ``--radius`` shows what a wrong prior costs.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    from analysis.simulate import plan_session
    from analysis.visemes.tmj_centre import RADIUS_PRIOR_MM, estimate_tmj_centre

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default="demo,full")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--radius", type=float, default=RADIUS_PRIOR_MM,
                    help=f"the radius prior, mm (default {RADIUS_PRIOR_MM:g})")
    args = ap.parse_args()
    print(f"{'corpus':6s} {'seed':>4s} {'error':>8s} {'claimed':>8s} {'direction':>10s}  "
          "P3 check")
    for corpus in args.corpus.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            truth = plan_session(corpus=corpus, seed=seed).truth()
            markers = list(truth["markers"])
            head = np.array([truth["head"][m] for m in markers], dtype=float).transpose(1, 0, 2)
            planted = np.array(truth["tmj"]["centre_rest"])
            est = estimate_tmj_centre(head, markers, float(truth["fps"]), radius_mm=args.radius)
            p4 = head[est.frame, markers.index("P4")]
            to_c = (planted - p4)[1:]
            to_e = (np.array(est.point) - p4)[1:]
            ang = np.degrees(np.arccos(np.clip(to_c @ to_e / np.linalg.norm(to_c)
                                               / np.linalg.norm(to_e), -1, 1)))
            err = np.linalg.norm(np.subtract(est.point, planted))
            check = est.note.split("; ")[-1] if "P3" in est.note else ""
            print(f"{corpus:6s} {seed:4d} {err:6.1f} mm {est.error_mm:5.1f} mm {ang:8.2f} deg  "
                  f"{check.split(' (')[0]}")


if __name__ == "__main__":
    main()
