"""``visemes table DB_OR_SESSION``: the visemes in the form of the paper's Tables 1 and 2."""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "table", help="print the visemes as the paper's Tables 1 and 2 (viseme, contexts)",
        description="Each viseme with the contexts of its realisations, as the paper's tables "
                    "write them ([pi] is word-initial p before tonic i, [ipe] p between tonic "
                    "i and post-tonic e), its member count and relative instant (Section 3.6). "
                    "From a visemes.json or a session's clustering with its decisions.")
    p.add_argument("source", help="a visemes.json, or a session folder")
    p.add_argument("--csv", metavar="OUT", default=None, help="also write the table as CSV")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.visemes.build import session_database
    from analysis.visemes.database import format_table, read_database, write_table_csv

    src = Path(args.source)
    if src.is_dir():
        session = load_session(src)
        with open_store(session, readonly=True) as store:
            db = session_database(session, store)
    else:
        db = read_database(src)
    print(format_table(db))
    if args.csv:
        print(f"wrote {write_table_csv(args.csv, db)}")
    return 0
