"""``visemes batch CORPUS``: the pipeline over a corpus of sessions, then one database per
speaker and the corpus report."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from analysis.errors import WorkbenchError
from analysis.pipeline import STEPS


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    from analysis.commands.cluster import add_settings

    steps = ", ".join(s.name for s in STEPS)
    p = sub.add_parser(
        "batch", help="run the pipeline on every session of a corpus, one database per speaker",
        description=f"Run the steps ({steps}) on every session of the corpus that needs them "
                    "(a step already done is skipped, so a rerun after Ctrl-C or a crash "
                    "resumes), export each session, build one viseme database per speaker "
                    "and write the corpus report (sessions.csv, speakers.csv). CORPUS is a "
                    "folder of session folders or a corpus.json / corpus.csv "
                    "(docs/formats.md, 'Corpus manifest'), or the URL of one (file://, "
                    "memory://, s3://... through fsspec; the sessions are copied to a local "
                    "cache while they run and their results put back). A session another "
                    "run is writing is skipped (one writer per session). Exit status 3 when a "
                    "session or a database failed or was skipped (the others are done).")
    p.add_argument("corpus", help="folder of session folders, corpus.json or corpus.csv")
    p.add_argument("--steps", default=",".join(s.name for s in STEPS),
                   help="comma-separated steps to run (default: all)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the number of cores; 0: one "
                        "session after another in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster instead (tcp://host:8786); the "
                        "workers must see the session folders at the same paths")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="where the speakers' databases and the report go (default: "
                        "CORPUS/batch, or beside the manifest file)")
    p.add_argument("--force", action="store_true", help="run the steps even when done")
    p.add_argument("--wait", type=float, default=0.0, metavar="SECONDS",
                   help="wait this long for a session another run is writing (default: skip "
                        "it, saying so)")
    p.add_argument("--cache", default=None, metavar="DIR",
                   help="where sessions given by URL are copied to while they run (default: "
                        "TMPDIR/visemes-sessions)")
    p.add_argument("--no-databases", action="store_true", help="no per-speaker databases")
    add_settings(p)
    p.set_defaults(func=run)


def _printer(stream):
    t0 = time.perf_counter()
    shown: dict[str, tuple[str, int]] = {}

    def on_event(kind: str, s: dict, done: int, total: int) -> None:
        head = f"[{done}/{total} {time.perf_counter() - t0:6.1f} s]"
        if kind == "progress":  # a line when a step starts and at 25, 50 and 75 % of it
            quarter = 4 * s["done"] // max(1, s["total"])
            if quarter >= 4 or shown.get(s["name"]) == (s["step"], quarter):
                return
            shown[s["name"]] = (s["step"], quarter)
            state = "started" if s["done"] == 0 else f"{25 * quarter} %"
            print(f"{head} session {s['name']}: step {s['index']}/{s['steps']} {s['step']} "
                  f"{state}", file=stream, flush=True)
            return
        if kind == "session":
            what = f"session {s['name']} ({s.get('speaker', '')})"
            if s["status"] == "busy":
                print(f"{head} BUSY {what}: {s['error']}", file=stream, flush=True)
                return
            if s["status"] != "ok":
                print(f"{head} FAILED {what}: {s['error']}", file=stream, flush=True)
                return
            ran = ", ".join(f"{k} {v:.1f} s" for k, v in s["seconds"].items()) or "up to date"
            print(f"{head} {what}: {ran}", file=stream, flush=True)
        elif s["status"] != "ok":
            print(f"{head} FAILED database of {s['speaker']}: {s['error']}", file=stream,
                  flush=True)
        else:
            state = "built" if s.get("rebuilt") else "up to date"
            print(f"{head} database of {s['speaker']} {state}: {len(s['visemes'])} visemes "
                  f"from {len(s['sessions'])} session(s)", file=stream, flush=True)
    return on_event


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.batch.engines import run_dask, run_pool, run_serial, start_pool_server

    if not args.scheduler and args.workers != 0:
        start_pool_server()  # its warm-up runs while the corpus is read
    from analysis.batch.corpus import load_corpus
    from analysis.batch.report import (SESSION_COLUMNS, SPEAKER_COLUMNS, format_rows,
                                       session_rows, speaker_rows, write_csv)
    from analysis.commands.cluster import settings_from

    wanted = [s.strip() for s in args.steps.split(",") if s.strip()]
    known = [s.name for s in STEPS]
    for name in wanted:
        if name not in known:
            raise WorkbenchError(f"unknown step '{name}' (steps: {', '.join(known)})")
    corpus = load_corpus(args.corpus)
    out = Path(args.out) if args.out else corpus.root / "batch"  # a URL corpus: ./batch
    out.mkdir(parents=True, exist_ok=True)
    common = dict(settings=settings_from(args), force=args.force,
                  on_event=_printer(sys.stderr), databases=not args.no_databases,
                  cache=args.cache, wait=args.wait)
    steps = [n for n in known if n in wanted]
    n = len(corpus.entries)
    where = (f"the Dask cluster at {args.scheduler}" if args.scheduler else
             "this process" if args.workers == 0 else
             f"{args.workers or os.cpu_count() or 1} local workers")
    print(f"{n} session(s) of {len(corpus.speakers())} speaker(s) on {where}", file=sys.stderr)
    try:
        if args.scheduler:
            result = run_dask(corpus, steps, str(out / "speakers"), scheduler=args.scheduler,
                              **common)
        elif args.workers == 0:
            result = run_serial(corpus, steps, str(out / "speakers"), **common)
        else:
            result = run_pool(corpus, steps, str(out / "speakers"),
                              workers=args.workers or os.cpu_count() or 1, **common)
    except KeyboardInterrupt:
        print("interrupted: the steps that ended are stored; run the same command to resume",
              file=sys.stderr)
        return 130
    for note in result.notes:
        print(note, file=sys.stderr)
    srows, prows = session_rows(result.sessions), speaker_rows(result.speakers)
    print(format_rows(srows, SESSION_COLUMNS))
    if prows:
        print()
        print(format_rows(prows, SPEAKER_COLUMNS))
    print(f"wrote {write_csv(out / 'sessions.csv', srows, SESSION_COLUMNS)}", file=sys.stderr)
    print(f"wrote {write_csv(out / 'speakers.csv', prows, SPEAKER_COLUMNS)}", file=sys.stderr)
    failed = [s["name"] for s in result.sessions if s["status"] == "failed"]
    if failed:
        print(f"{len(failed)} session(s) failed: {', '.join(failed)}", file=sys.stderr)
    busy = [s["name"] for s in result.sessions if s["status"] == "busy"]
    if busy:
        print(f"{len(busy)} session(s) skipped, another run is writing them: "
              f"{', '.join(busy)} (run again when it has ended, or give --wait)",
              file=sys.stderr)
    return 3 if result.failed else 0
