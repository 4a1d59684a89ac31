"""``visemes tmj SESSION``: the TMJ centre at rest (Section 4.1): show, enter, mark or forget it."""

from __future__ import annotations

import argparse

from analysis.commands import project_removed_if_unused
from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "tmj", help="show, enter or mark the TMJ centre at rest (Section 4.1)",
        description="The centre of the temporomandibular joint at rest, C(t0) of Eqs. 2-7, in "
                    "the head frame (mm). With no option: the stored one, or else an estimate "
                    "from the chin's motion (its direction is measured, its distance from the "
                    "chin assumed: about 15 mm uncertain; mark or enter it when the synthesis "
                    "matters). --head enters it; --mark triangulates it from its position in "
                    "both views at a frame of closed mouth (needs calibrate and reconstruct).")
    p.add_argument("session", help="session folder (holding session.json)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--head", nargs=3, type=float, metavar=("X", "Y", "Z"),
                     help="enter it in the head frame, mm")
    how.add_argument("--mark", type=int, metavar="FRAME",
                     help="triangulate it at session FRAME from --left and --right")
    how.add_argument("--clear", action="store_true",
                     help="forget the stored one (an estimate is offered again)")
    p.add_argument("--left", nargs=2, type=float, metavar=("U", "V"),
                   help="its pixel position in the left view (with --mark)")
    p.add_argument("--right", nargs=2, type=float, metavar=("U", "V"),
                   help="its pixel position in the right view (with --mark)")
    p.add_argument("--note", default="", help="a note stored with an entered centre")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.errors import WorkbenchError
    from analysis.visemes.tmj_centre import (TMJCentre, mark_tmj_centre, store_tmj_centre,
                                             tmj_centre_for)

    if (args.left or args.right) and args.mark is None:
        raise WorkbenchError("--left and --right go with --mark FRAME")
    session = load_session(args.session)
    with project_removed_if_unused(session), open_store(session) as store:
        if args.head:
            centre = TMJCentre(point=tuple(args.head), source="entered", error_mm=None,
                               frame=None, note=args.note)
            store_tmj_centre(store, centre)
            print(f"stored TMJ centre {centre.describe()}")
            return 0
        if args.mark is not None:
            uv = {}
            for view, pos in (("left", args.left), ("right", args.right)):
                if pos is not None:
                    uv[view] = pos
            missing = [v for v in session.views if v not in uv]
            if missing:
                raise WorkbenchError(f"--mark needs its position in every view: give "
                                     f"{' '.join('--' + v + ' U V' for v in missing)}")
            centre = mark_tmj_centre(session, store, args.mark, uv)
            store_tmj_centre(store, centre)
            print(f"stored TMJ centre {centre.describe()}")
            if centre.note:
                print(f"  {centre.note}")
            return 0
        if args.clear:
            store.delete_document("tmj", "centre")
            store.log("tmj", "TMJ centre cleared")
            print("TMJ centre cleared")
            return 0
        centre = tmj_centre_for(session, store)
    print(f"TMJ centre {centre.describe()}")
    if centre.note:
        print(f"  {centre.note}")
    if centre.source == "estimated":
        print("  not marked: `visemes tmj SESSION --mark FRAME --left U V --right U V` or "
              "`--head X Y Z` sets it")
    return 0
