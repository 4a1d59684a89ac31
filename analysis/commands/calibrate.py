"""``visemes calibrate SESSION``: both cameras from the helmet's reference points."""

from __future__ import annotations

import argparse
import math

import numpy as np

from analysis.commands import open_session
from analysis.errors import WorkbenchError
from analysis.markers import REFERENCE_POINTS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate", help="calibrate both cameras from the helmet reference points R1..R15",
        description="Calibrate each camera from R1..R15 in one session frame (from labels.json "
                    "or the project's labels, else the 2D tracks, else detected and identified "
                    "automatically): normalised 11-parameter DLT, then least-squares refinement "
                    "of K, R, t and radial distortion. Prints each point's residual, fitted and "
                    "held out (predicted by a calibration without that point).")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--frame", type=int, default=None, metavar="N",
                   help="session frame of the reference observations (default: the labels' "
                        "frame, else the best-tracked frame)")
    p.add_argument("--bundle", action="store_true",
                   help="then refine both cameras jointly over many tracked frames "
                        "(bundle adjustment; needs 2D tracks of R1..R15)")
    p.add_argument("--radial", type=int, default=None, choices=(0, 1, 2, 3),
                   help="radial distortion terms to fit from the single frame (default: "
                        "none; the linear DLT or a pinhole refinement, whichever predicts "
                        "held-out points better; --bundle fits k1 over many frames)")
    p.add_argument("--import-dlt", metavar="FILE", default=None,
                   help="take the cameras from 11 DLT coefficients per view (CSV, 11 rows, one "
                        "column per view) instead of calibrating")
    p.add_argument("--export-dlt", metavar="FILE", default=None,
                   help="write the 11 DLT coefficients of each camera to FILE (CSV); "
                        "lens distortion is not part of them")
    p.set_defaults(func=run)


def _fmt(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3f}"


def print_table(cals: dict) -> None:
    """Print the per-point residual table of calibrations ``{view: CameraCalibration}``."""
    views = list(cals)
    head = f"{'point':<6}" + "".join(f"{v + ' px':>12}{v + ' held-out':>16}" for v in views)
    print(head)
    for name in REFERENCE_POINTS:
        row = f"{name:<6}"
        for v in views:
            c = cals[v]
            if name in c.names:
                i = c.names.index(name)
                row += f"{_fmt(c.residuals[i]):>12}{_fmt(c.heldout[i]):>16}"
            else:
                row += f"{'not used':>12}{'':>16}"
        print(row)
    print(f"{'RMS':<6}" + "".join(f"{_fmt(cals[v].rms):>12}{_fmt(cals[v].heldout_rms):>16}"
                                  for v in views))


def run(args: argparse.Namespace) -> int:
    from analysis.capture.calibration import (CameraCalibration, LensModel, dlt_coefficients,
                                              projection_from_dlt, camera_from_projection,
                                              read_dlt_file, write_dlt_file)

    with open_session(args.session, writes={"the DLT coefficients": args.export_dlt}
                      ) as (session, store):
        if args.import_dlt:
            coeffs = read_dlt_file(args.import_dlt, session.views)
            missing = [v for v in session.views if v not in coeffs]
            if missing:
                raise WorkbenchError(f"{args.import_dlt}: no coefficients for camera '{missing[0]}'")
            from analysis.capture.session_calibration import reference_observations
            try:
                ref = reference_observations(session, store, frame=args.frame)
            except ValueError:
                ref = None
            helmet = session.helmet_array()
            cals = {}
            for view in session.views:
                cam = camera_from_projection(projection_from_dlt(coeffs[view]), name=view)
                names, res = [], []
                if ref is not None:
                    m = np.all(np.isfinite(ref.points[view]), axis=1)
                    names = [n for n, k in zip(REFERENCE_POINTS, m) if k]
                    res = np.linalg.norm(cam.project(helmet[m]) - ref.points[view][m], axis=1)
                cals[view] = CameraCalibration(
                    camera=cam, names=names, residuals=np.asarray(res, float),
                    heldout=np.full(len(names), np.nan), dlt=np.asarray(coeffs[view]),
                    frame=ref.frame if ref else None, method="imported-dlt")
                store.put_calibration(view, cals[view].to_dict())
            store.log("calibrate", f"imported DLT coefficients from {args.import_dlt}")
            print(f"imported the DLT coefficients of {', '.join(session.views)} "
                  f"from {args.import_dlt}")
            if ref is not None:
                print(f"residuals against the reference points of frame {ref.frame} "
                      f"({ref.source}):")
                print_table(cals)
        else:
            from analysis.capture.session_calibration import calibrate_session
            result = calibrate_session(session, store, frame=args.frame, bundle=args.bundle,
                                       model="auto" if args.radial is None
                                       else LensModel(radial=args.radial))
            cals = result.calibrations
            ref = result.observations
            print(f"calibrated {', '.join(cals)} from the reference points of session frame "
                  f"{ref.frame} ({ref.source})")
            print_table(cals)
            for v, c in cals.items():
                K, d = c.camera.K, c.camera.dist
                print(f"{v} ({c.method}): f = {K[0, 0]:.1f}, {K[1, 1]:.1f} px, principal point "
                      f"({K[0, 2]:.1f}, {K[1, 2]:.1f}), k1 = {d[0]:.4f}, "
                      f"distance {np.linalg.norm(c.camera.center):.0f} mm")
            held = {v: c.extra.get("heldout_frames_px") for v, c in cals.items()}
            if not result.bundle and all(h is not None for h in held.values()):
                n = len(next(iter(cals.values())).extra["heldout_frames"])
                print(f"held-out frames ({n} tracked frames, pose fitted, cameras fixed): "
                      + ", ".join(f"{v} {h:.3f} px" for v, h in held.items()))
            if result.bundle:
                b = result.bundle
                print(f"bundle adjustment over {b['frames']} frames: RMS "
                      + ", ".join(f"{v} {r:.3f} px" for v, r in b["rms_px"].items()))
                print("held-out frames (pose fitted, cameras fixed): single-frame "
                      + ", ".join(f"{v} {r:.3f}" for v, r in b["heldout_single_px"].items())
                      + " px; bundle "
                      + ", ".join(f"{v} {r:.3f}" for v, r in b["heldout_bundle_px"].items())
                      + " px")
        if args.export_dlt:
            write_dlt_file(args.export_dlt, {v: dlt_coefficients(c.camera.P)
                                             for v, c in cals.items()})
            note = "" if all(not np.any(c.camera.dist) for c in cals.values()) else \
                " (lens distortion is not part of the 11 coefficients)"
            print(f"wrote DLT coefficients to {args.export_dlt}{note}")
    return 0
