"""``visemes export SESSION OUT``: the public files (calibration.json, markers2d.csv, ...)."""

from __future__ import annotations

import argparse
import os
import sys

from analysis.exports import EXPORTS, export_results
from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    files = ", ".join(f for e in EXPORTS for f in e.files)
    p = sub.add_parser("export", help="write the session's results as files other tools read",
                       description=f"Write every file whose result exists ({files}) into OUT, "
                                   "and say which were skipped and why (docs/formats.md). "
                                   "Exit code 2 when nothing could be written.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("out", help="output folder (created if needed)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.errors import WorkbenchError

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise WorkbenchError("is a file, not a folder: OUT is the folder the exports go in "
                             "(give a folder's name)", path=out)
    here = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    if not os.access(here, os.W_OK | os.X_OK):
        raise WorkbenchError("no write access to " + ("this folder" if here == out.absolute()
                                                      else f"{here}, where it would be made")
                             + ": give a folder of yours for the exports", path=out)
    session = load_session(args.session)
    # exporting only reads (a session of another user can be exported)
    with open_store(session, readonly=session.project_path.exists()) as store:
        report = export_results(session, store, args.out)
    for path in report.written:
        print(path)
    for line in report.skipped_lines():
        print(line, file=sys.stderr)
    return 0
