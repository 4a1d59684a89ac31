"""``visemes decide SESSION ACTION ...``: a person's decisions about the visemes."""

from __future__ import annotations

import argparse

from analysis.commands import project_removed_if_unused
from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "decide", help="move, exclude, merge, split or rename visemes; undo; list",
        description="A person's decisions, stored as edits over the automatic clustering: "
                    "never overwritten by `visemes cluster` or a new run of the targets, "
                    "applied every time the visemes are read, the last one undone by `undo`. "
                    "Realisations are named WORD.PHONE (indices from 0, e.g. 12.3: the fourth "
                    "phone of the thirteenth word); `list` shows them.")
    p.add_argument("session", help="session folder (holding session.json)")
    acts = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    a = acts.add_parser("move", help="move a realisation into another viseme (a new name: new viseme)")
    a.add_argument("realisation")
    a.add_argument("viseme")
    a = acts.add_parser("exclude", help="take a realisation (an outlier) out of every viseme")
    a.add_argument("realisation")
    a = acts.add_parser("merge", help="merge viseme OTHER into VISEME")
    a.add_argument("viseme")
    a.add_argument("other")
    a.add_argument("--name", default=None, help="name of the merged viseme (default VISEME)")
    a = acts.add_parser("split", help="split a viseme in K by K-means on its members")
    a.add_argument("viseme")
    a.add_argument("-k", type=int, default=2, help="parts (default 2)")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--runs", type=int, default=40)
    a = acts.add_parser("rename", help="rename a viseme")
    a.add_argument("viseme")
    a.add_argument("to")
    acts.add_parser("undo", help="remove the last decision")
    acts.add_parser("list", help="the visemes with their realisations, and the decisions")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.visemes import decisions as d
    from analysis.visemes.build import session_realisations, visemes_session

    session = load_session(args.session)
    with project_removed_if_unused(session), open_store(session) as store:
        if args.action == "list":
            vs = d.current_visemes(store)
            reals = {r.id: r for r in session_realisations(store)}
            for name, v in vs.visemes.items():
                who = ", ".join(f"{m} {reals[m].word}" if m in reals else m for m in v["members"])
                print(f"{name:6s} [{v['phoneme']}] {len(v['members'])}: {who}")
            for a in vs.assignments:
                print(f"[{a['phone']}] -> {a['viseme']}: {', '.join(a['members'])}")
            if vs.excluded:
                print(f"excluded: {', '.join(vs.excluded)}")
            for i, e in enumerate(vs.applied):
                print(f"decision {i + 1}: " + " ".join(f"{k}={v}" for k, v in e.items() if k != "time"))
            for e, why in vs.skipped:
                print(f"not applied ({e.get('op')}): {why}")
            return 0
        if args.action == "undo":
            edit = d.undo(store)
            print("nothing to undo" if edit is None else f"undone: {edit['op']}")
        elif args.action == "move":
            d.move(store, args.realisation, args.viseme)
        elif args.action == "exclude":
            d.exclude(store, args.realisation)
        elif args.action == "merge":
            d.merge(store, args.viseme, args.other, name=args.name)
        elif args.action == "split":
            d.split(store, args.viseme, args.k, seed=args.seed, runs=args.runs)
        elif args.action == "rename":
            d.rename(store, args.viseme, args.to)
        if store.get_clustering() is not None:
            db = visemes_session(session, store)
            print(f"{len(db['visemes'])} visemes, {len(db['edits']['applied'])} decisions; "
                  f"database updated in {session.project_path.name}")
    return 0
