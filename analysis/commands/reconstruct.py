"""``visemes reconstruct SESSION``: 3D trajectories in the head frame from both views."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from analysis.commands import open_session
from analysis.errors import WorkbenchError
from analysis.markers import FIDUCIALS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reconstruct", help="triangulate the tracked markers and remove head motion",
        description="Triangulate every tracked marker in every frame from the two calibrated "
                    "views (linear DLT refined on reprojection error), fit the head pose per "
                    "frame from R1..R15 (rigid least squares with an outlier check) and store "
                    "every marker in the head frame. Needs `visemes calibrate` and tracks.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--csv", metavar="OUT", default=None,
                   help="also write trajectories.csv (frame, time_s, marker, x, y, z, "
                        "residual_mm) to OUT")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.capture.reconstruct import reconstruct_session, write_trajectories_csv

    with open_session(args.session, writes={"trajectories.csv": args.csv}) as (session, store):
        rec = reconstruct_session(session, store)
    n_frames, n_markers = rec.residual_px.shape
    print(f"reconstructed {n_markers} markers over {n_frames} frames "
          f"(world frame: {rec.meta['world_frame']})")
    print(f"{'marker':<7}{'frames':>8}{'median px':>11}{'median mm':>11}{'max mm':>9}")
    for j, name in enumerate(rec.markers):
        ok = np.isfinite(rec.head[:, j, 0])
        if not ok.any():
            print(f"{name:<7}{0:>8}{'-':>11}{'-':>11}{'-':>9}")
            continue
        px, mm = rec.residual_px[ok, j], rec.residual_mm[ok, j]
        print(f"{name:<7}{int(ok.sum()):>8}{np.median(px):>11.3f}{np.median(mm):>11.3f}"
              f"{np.max(mm):>9.3f}")
    print(f"head pose: {int(np.isfinite(rec.head_t[:, 0]).sum())} of {n_frames} frames; "
          f"{int(rec.rejected.sum())} helmet point observations rejected as outliers")
    if args.csv:
        out = write_trajectories_csv(Path(args.csv), rec.head, rec.residual_mm, rec.markers,
                                     session.fps)
        print(f"wrote {out}")
    face = [j for j, m in enumerate(rec.markers) if m in FIDUCIALS]
    if face and not np.isfinite(rec.head[:, face, 0]).any():
        raise WorkbenchError(
            f"none of {', '.join(rec.markers[j] for j in face)} has a 3D position in any frame: "
            f"each must be tracked in both views (`visemes track` lists the markers it never "
            f"found; label them in the window or in labels.json, then track again)",
            path=session.folder)
    return 0
