"""``visemes targets SESSION``: the articulatory target of every phone (Section 3.4)."""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from analysis.commands import open_session
from analysis.errors import WorkbenchError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "targets", help="find the articulatory target of every phone (Section 3.4)",
        description="For every phone of the segmentation, its interval extended by the two "
                    "previous frames, take the coordinate (x, y or z of P1..P4 in the head "
                    "frame) of greatest displacement and its first stationary point: the "
                    "articulatory target, with the 12 coordinates at that instant. Pauses are "
                    "skipped. Needs `visemes reconstruct` and `visemes segment`; the targets "
                    "go into the project (replacing earlier ones).")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--csv", metavar="OUT", default=None,
                   help="also write targets.csv (word, phone, left, right, start_s, end_s, "
                        "target_s, marker, axis, P1_x .. P4_z, viseme, filled) to OUT")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.visemes.targets import targets_session, viseme_names, write_targets_csv

    with open_session(args.session, writes={"targets.csv": args.csv}) as (session, store):
        search = targets_session(session, store)
        records = search.records()
        if args.csv:   # the visemes too, where a clustering of these very targets exists
            records = [{**r, "viseme": v} for r, v in zip(records, viseme_names(store, records))]
    found = search.targets
    turning = sum(t.stationary for t in found)
    print(f"{len(found)} targets ({turning} at a stationary point, {len(found) - turning} "
          f"where the deciding coordinate only slows down); {search.n_silence} pauses skipped; "
          f"stored in {session.project_path.name}")
    deciding = Counter(f"{t.marker} {t.axis}" for t in found)
    if deciding:
        print("decided by: " + ", ".join(f"{k} {v}" for k, v in deciding.most_common()))
    near_filled = [t for t in found if t.filled]
    if near_filled:
        print(f"{len(near_filled)} targets near positions not measured (a bridged gap, or "
              f"filled or uncertain in the tracks): "
              + ", ".join(f"[{t.phone}] of '{t.word}' ({' '.join(t.filled)})"
                          for t in near_filled[:6]) + (" ..." if len(near_filled) > 6 else ""))
    for u in search.unresolved if found else ():      # none found: the error says why
        where = f"'{u.word}'" if u.word else "outside the words"
        print(f"warning: no target for [{u.phone}] of {where} at {u.start_s:.3f}-{u.end_s:.3f} "
              f"s: {u.reason}", file=sys.stderr)
    if args.csv:
        print(f"wrote {write_targets_csv(args.csv, records)}")
    if not found and search.unresolved:
        first = search.unresolved[0]
        raise WorkbenchError(
            f"no articulatory target was found for any of the {len(search.unresolved)} "
            f"phones (the first, [{first.phone}] at {first.start_s:.3f} s: {first.reason}); "
            f"targets need P1..P4 in 3D, each tracked in both views: see what `visemes info` "
            f"and `visemes reconstruct` say of them", path=session.folder)
    return 0
