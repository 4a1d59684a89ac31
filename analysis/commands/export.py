"""``visemes export SESSION OUT``: the public files (calibration.json, markers2d.csv, ...)."""

from __future__ import annotations

import argparse

from analysis.pipeline import export_session
from analysis.session.manifest import load_session
from analysis.session.store import open_store


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write the session's results as files other tools read",
                       description="Write calibration.json, markers2d.csv, trajectories.csv, "
                                   "segmentation.TextGrid, targets.csv (and, once computed, "
                                   "visemes.json) into OUT.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("out", help="output folder (created if needed)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    session = load_session(args.session)
    with open_store(session) as store:
        for path in export_session(session, store, args.out):
            print(path)
    return 0
