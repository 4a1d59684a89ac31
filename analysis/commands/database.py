"""``visemes database SESSION... -o visemes.json``: the viseme database of one or more sessions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from analysis.commands.cluster import add_settings, settings_from
from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "database", help="write the viseme database (visemes.json) of one or more sessions",
        description="One session: its stored clustering with a person's decisions applied "
                    "(run `visemes cluster` first). Several sessions of one speaker (the same "
                    "helmet): their targets clustered together, realisations named by session; "
                    "each session's exclusions apply, its other decisions are listed as not "
                    "applying. The file is validated against resources/visemes.schema.json.")
    p.add_argument("sessions", nargs="+", help="session folders (holding session.json)")
    p.add_argument("-o", "--output", required=True, help="the visemes.json to write")
    p.add_argument("--speaker", default=None,
                   help="the speaker's name (default: the sessions' 'speaker')")
    p.add_argument("--csv", metavar="OUT", default=None,
                   help="also write the table (viseme, contexts, timing) as CSV")
    add_settings(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.visemes.build import session_database, sessions_database
    from analysis.visemes.database import format_table, write_database, write_table_csv

    out = Path(args.output)
    if not out.parent.is_dir():
        raise WorkbenchError("the folder to write the database in does not exist", path=out.parent)
    sessions = [load_session(s) for s in args.sessions]
    if len(sessions) == 1:
        with open_store(sessions[0], readonly=True) as store:
            db = session_database(sessions[0], store, speaker=args.speaker)
    else:
        db = sessions_database(sessions, speaker=args.speaker, settings=settings_from(args))
    print(f"wrote {write_database(out, db)}: {len(db['visemes'])} visemes from "
          f"{len(db['sessions'])} session(s)")
    if args.csv:
        print(f"wrote {write_table_csv(args.csv, db)}")
    print(format_table(db))
    for s in db["edits"]["skipped"]:
        where = f" in {s['session']}" if s.get("session") else ""
        print(f"warning: a decision{where} not applied ({s['edit'].get('op')}): {s['reason']}",
              file=sys.stderr)
    return 0
