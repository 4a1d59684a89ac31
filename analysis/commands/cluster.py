"""``visemes cluster SESSION``: the targets of every phoneme clustered into visemes (Section 3.5)."""

from __future__ import annotations

import argparse
import sys

from analysis.commands import project_removed_if_unused
from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.store import open_store


def add_settings(p: argparse.ArgumentParser) -> None:
    """The clustering options, shared by ``visemes cluster`` and ``visemes database``."""
    p.add_argument("--k-range", default="1-6", metavar="LO-HI",
                   help="numbers of visemes tried per phoneme (default 1-6; capped at n-1 "
                        "realisations); 1 lets a phoneme keep a single viseme")
    p.add_argument("--runs", type=int, default=40,
                   help="K-means runs per k, each from its own seed (default 40, the paper's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    sep = p.add_mutually_exclusive_group()
    sep.add_argument("--separation-factor", type=float, default=None, metavar="F",
                     help="a split is kept only when its centroids are more than F times the "
                          "measured within-context noise apart (default 3.5)")
    sep.add_argument("--min-separation", type=float, default=None, metavar="MM",
                     help="a fixed minimum centroid separation instead, mm")
    p.add_argument("--assign", default=None, metavar="PHONES",
                   help="vowels seen in few contexts, assigned to the nearest vocalic viseme "
                        "instead of clustered, comma-separated (default e,ɛ,ɔ,o; '' for none)")
    p.add_argument("--assign-to", default=None, metavar="PHONE=VISEME,...",
                   help="fixed assignments instead of the nearest, e.g. 'e=ɐ,o=u'")


def settings_from(args: argparse.Namespace):
    """The :class:`ClusteringSettings` of the parsed options."""
    from analysis.visemes.clustering import ClusteringSettings, SEPARATION_FACTOR

    try:
        lo, _, hi = args.k_range.partition("-")
        k_min, k_max = int(lo), int(hi or lo)
    except ValueError:
        raise WorkbenchError(f"--k-range must be LO-HI such as 1-6, got {args.k_range!r}") from None
    extra = {}
    if args.assign is not None:
        extra["assign"] = tuple(p.strip() for p in args.assign.split(",") if p.strip())
    if args.assign_to:
        pairs = [item.partition("=") for item in args.assign_to.split(",") if item.strip()]
        if any(not a.strip() or not b.strip() or not eq for a, eq, b in pairs):
            raise WorkbenchError(f"--assign-to must be PHONE=VISEME,..., got {args.assign_to!r}")
        extra["fixed_assignments"] = {a.strip(): b.strip() for a, _, b in pairs}
    return ClusteringSettings(
        **extra,
        k_min=k_min, k_max=k_max, runs=args.runs, seed=args.seed,
        separation_factor=(SEPARATION_FACTOR if args.separation_factor is None
                           else args.separation_factor),
        min_separation_mm=args.min_separation).validate()


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "cluster", help="cluster the targets into context-dependent visemes (Section 3.5)",
        description="Per phoneme, K-means over the 12-D targets of its realisations, RUNS runs "
                    "per number of visemes k, keeping the run of smallest Davies-Bouldin index; "
                    "k by that index too, among the k whose visemes are farther apart than "
                    "the separation (a multiple of the noise measured between realisations of "
                    "the same context), else one viseme. [e ɛ ɔ o] go to the nearest vocalic "
                    "viseme. Stores the clustering (a person's decisions are kept and applied "
                    "over it) and the database; prints the paper's Tables 1 and 2.")
    p.add_argument("session", help="session folder (holding session.json)")
    add_settings(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.visemes.build import visemes_session
    from analysis.visemes.database import format_table

    settings = settings_from(args)
    session = load_session(args.session)
    with project_removed_if_unused(session), open_store(session) as store:
        db = visemes_session(session, store, settings=settings, recluster=True)
    c = db["clustering"]
    noise = "not measured (no repeated context)" if c["noise_mm"] is None else f"{c['noise_mm']:.2f} mm"
    print(f"{sum(len(v['members']) for v in db['visemes'])} realisations in "
          f"{len(db['visemes'])} visemes; noise {noise}, split when centroids are more than "
          f"{c['min_separation_mm']:.2f} mm apart; stored in {session.project_path.name}")
    print(format_table(db))
    for s in db["edits"]["skipped"]:
        print(f"warning: a decision no longer applies ({s['edit'].get('op')}): {s['reason']}",
              file=sys.stderr)
    return 0
