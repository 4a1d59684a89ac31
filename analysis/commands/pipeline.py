"""``visemes pipeline SESSION``: every measuring step in order, then the exports."""

from __future__ import annotations

import argparse
import sys
import time

from analysis.commands import open_session
from analysis.errors import WorkbenchError
from analysis.exports import export_results
from analysis.pipeline import STEPS


def register(sub: argparse._SubParsersAction) -> None:
    steps = ", ".join(s.name for s in STEPS)
    p = sub.add_parser("pipeline", help="run every step on a session and export the results",
                       description=f"Run the steps ({steps}) in order on a session, storing each "
                                   "result in its project.sqlite, then write the exports.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--steps", default=",".join(s.name for s in STEPS),
                   help="comma-separated steps to run (default: all)")
    p.add_argument("--export", metavar="DIR", default=None,
                   help="export folder (default: SESSION/export)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    wanted = [s.strip() for s in args.steps.split(",") if s.strip()]
    known = {s.name: s for s in STEPS}
    for name in wanted:
        if name not in known:
            raise WorkbenchError(f"unknown step '{name}' (steps: {', '.join(known)})")
    with open_session(args.session) as (session, store):
        for step in STEPS:
            if step.name not in wanted:
                continue
            if not session.cameras and step.name in ("track", "calibrate", "reconstruct"):
                print(f"[{step.name}] skipped: no video (trajectories imported)", file=sys.stderr)
                continue
            if step.name == "segment" and session.audio is None and not session.cameras:
                if store.get_segmentation() is None:
                    raise WorkbenchError(
                        "the session has no audio to segment: import its segmentation "
                        "(`visemes segment SESSION --from-textgrid FILE`), then run the pipeline "
                        "again", path=session.folder)
                print("[segment] skipped: no audio (the imported segmentation is kept)",
                      file=sys.stderr)
                continue
            t0 = time.perf_counter()
            print(f"[{step.name}] {step.help} ...", file=sys.stderr, flush=True)
            step.run(session, store, None)
            store.log(step.name, "done by 'visemes pipeline'")
            print(f"[{step.name}] done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        out = args.export or str(session.folder / "export")
        report = export_results(session, store, out)
    for path in report.written:
        print(path)
    for line in report.skipped_lines():
        print(line, file=sys.stderr)
    return 0
