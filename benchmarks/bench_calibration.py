"""Calibration, triangulation and head-motion removal: accuracy and speed.

Run as ``.venv/bin/python benchmarks/bench_calibration.py [--quick]``.

1. Ideal reference: the synthetic rig of the tests (15 helmet points, two
   distortion-free cameras 1 m away, f = 1800 px, 90 degrees apart), linear
   15-point DLT, Gaussian noise of sigma px per coordinate on every 2D
   observation.
2. Simulated sessions (``analysis.simulate``, the word "papa", seed 1;
   lens distortion k1 ~ -0.12; the left camera sees 10 of the 15 helmet
   points): reference observations = the true image positions in the
   labelled frame plus noise of sigma px; 2D tracks = the true image
   positions in every frame plus the same noise. Methods: linear DLT,
   DLT + refinement (K, R, t, k1), and that + bundle adjustment over the
   tracked frames. Reported: reprojection RMS per camera (fitted and
   leave-one-point-out), 3D RMS error of P1..P4 in the head frame against
   truth, and the same for an ideal linear DLT on the distortion-free
   version of the same session.
3. Head-motion removal: head-frame P1..P4 of the session with head motion
   against the same session (same seed) without it.
4. Speed: triangulation (linear + 2 Gauss-Newton steps) of 10^6 stereo
   point pairs, as a ratio to one ``(10^6, 4) @ (4, 4)`` float64 matrix
   product measured in the same run.
5. Bundle adjustment improvement on held-out frames.
7. Real data: OpenCV's stereo chessboard pairs (``../shared/data``),
   calibrated with OpenCV, every corner triangulated by our code; error of
   neighbouring-corner distances from one square, off-plane RMS.
6. The whole pipeline as a user runs it: the rendered videos, detection and
   tracking (``analysis.capture.tracking``), ``labels.json`` (hand placement
   off by up to 1.5 px) sharpened by the tracks, ``calibrate_session``
   (single frame, and with ``bundle=True``), ``reconstruct_session``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from analysis.capture.bundle import bundle_adjust, heldout_frame_errors  # noqa: E402
from analysis.capture.calibration import LensModel, calibrate_camera  # noqa: E402
from analysis.capture.cameras import CameraGroup  # noqa: E402
from analysis.capture.headframe import fit_head_poses, to_head_frame  # noqa: E402
from analysis.capture.triangulation import triangulate  # noqa: E402
from analysis.markers import FIDUCIALS, REFERENCE_POINTS  # noqa: E402
from analysis.session.manifest import load_session  # noqa: E402

NOISES = (0.1, 0.2, 0.5)


def rms(x, axis=None):
    """Root mean square over the finite values (a float, or an array with `axis`)."""
    out = np.sqrt(np.nanmean(np.square(np.asarray(x, dtype=float)), axis=axis))
    return float(out) if axis is None else out


def rms3(err: np.ndarray) -> float:
    """RMS of 3D error vectors (..., 3), over the finite ones."""
    return float(np.sqrt(np.nanmean(np.sum(err**2, axis=-1))))


# -- 1. the ideal synthetic rig ---------------------------------------------------------------

def ideal_rig(sigma: float, seeds: int) -> dict[str, float]:
    from _calibration_helpers import fiducial_points, helmet_points, make_cameras, observe

    H, F = helmet_points(), fiducial_points()[:4]
    cams = make_cameras()
    fit, held, e3 = [], [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        uv = observe(cams, H, sigma, rng)
        fid = observe(cams, F, sigma, rng)
        cals = [calibrate_camera(H, uv[v], refine=False, check_outliers=False) for v in range(2)]
        fit += [c.rms for c in cals]
        held += [c.heldout_rms for c in cals]
        X = CameraGroup([c.camera for c in cals]).triangulate(fid)
        e3.append(X - F)
    return {"fit": rms(fit), "held": rms(held), "3d": rms3(np.array(e3))}


# -- 2. simulated sessions -------------------------------------------------------------------

def simulate(folder: Path, *, head_motion: bool, distortion: float | None = None,
             corpus: str = "papa") -> Path:
    from analysis.simulate import SimulationOptions, simulate_session

    kw = {"head_motion": head_motion}
    if distortion is not None:
        kw["distortion"] = distortion
    return simulate_session(folder, corpus=corpus, seed=1, options=SimulationOptions(**kw),
                            overwrite=True)


class Sim:
    """A simulated session's truth, arranged for the evaluation."""

    def __init__(self, folder: Path):
        from analysis.simulate import read_truth

        self.session = load_session(folder)
        self.truth = read_truth(folder)
        self.views = list(self.session.views)
        self.H = self.session.helmet_array()
        m = list(self.truth.markers)
        self.rcols = [m.index(r) for r in REFERENCE_POINTS]
        self.fcols = [m.index(p) for p in FIDUCIALS]
        img = np.stack([self.truth.image[v] for v in self.views])          # (V, F, M, 2)
        self.image = img
        both = np.all(np.isfinite(img[..., 0]), axis=0)
        self.frame = int(np.argmax(both[:, self.rcols].sum(axis=1)))       # labelled frame

    def run(self, sigma: float, seed: int, method: str) -> dict[str, object]:
        rng = np.random.default_rng(seed)
        obs = self.image + rng.normal(0.0, sigma, self.image.shape)
        ref = obs[:, self.frame][:, self.rcols]
        refine = method != "dlt"
        model = LensModel(radial=1) if method == "k1" else "auto"
        cals = [calibrate_camera(self.H, ref[v], refine=refine, model=model, check_outliers=False)
                for v in range(len(self.views))]
        cams = [c.camera for c in cals]
        if method == "bundle":
            n_frames = obs.shape[1]
            ok = np.all(np.isfinite(obs[..., 0]), axis=0)[:, self.rcols].sum(axis=1) >= 8
            frames = [self.frame] + [f for f in np.flatnonzero(ok)[::2] if f != self.frame]
            stack = obs[:, frames][:, :, self.rcols]                      # (V, F, 15, 2)
            cams = bundle_adjust(cams, self.H, stack, model=LensModel(radial=1, fix_aspect=True)).cameras
            assert n_frames > 0
        group = CameraGroup(list(cams))
        world = group.triangulate(obs)                                     # (F, M, 3)
        poses = fit_head_poses(self.H, world[:, self.rcols])
        head = to_head_frame(world, poses.R, poses.t)
        err = head[:, self.fcols] - self.truth.head[:, self.fcols]
        return {"fit": [c.rms for c in cals], "held": [c.heldout_rms for c in cals],
                "3d": err, "head": head[:, self.fcols], "methods": [c.method for c in cals]}


def sim_table(sim: Sim, sigma: float, seeds: int, method: str) -> dict[str, object]:
    runs = [sim.run(sigma, s, method) for s in range(seeds)]
    fit = np.array([r["fit"] for r in runs])
    held = np.array([r["held"] for r in runs])
    return {"fit": [rms(fit[:, v]) for v in range(fit.shape[1])],
            "held": [rms(held[:, v]) for v in range(held.shape[1])],
            "3d": rms3(np.array([r["3d"] for r in runs])),
            "heads": [r["head"] for r in runs],
            "methods": sorted({m for r in runs for m in r["methods"]})}


def pipeline(sim: Sim, *, bundle: bool) -> tuple[np.ndarray, np.ndarray, str]:
    from analysis.capture.reconstruct import reconstruct_session
    from analysis.capture.session_calibration import calibrate_session
    from analysis.capture.session_tracking import track_session
    from analysis.session.store import open_store

    session = sim.session
    with open_store(session) as store:
        if store.get_tracks(sim.views[0]) is None:
            track_session(session, store, opencv_threads=1)
        cal = calibrate_session(session, store, bundle=bundle)
        rec = reconstruct_session(session, store)
    cols = [rec.markers.index(m) for m in FIDUCIALS]
    err = rec.head[:, cols] - sim.truth.head[:, sim.fcols]
    info = ", ".join(f"{v} {c.method} RMS {c.rms:.3f} px held-out {c.heldout_rms:.3f} px"
                     for v, c in cal.calibrations.items())
    if cal.bundle:
        info += "; held-out frames " + ", ".join(
            f"{v} {cal.bundle['heldout_single_px'][v]:.3f} -> {cal.bundle['heldout_bundle_px'][v]:.3f} px"
            for v in sim.views)
    return err, rec.head[:, cols], info


# -- 4. speed ----------------------------------------------------------------------------------

def speed(n: int = 1_000_000, repeats: int = 5) -> tuple[float, float]:
    from _calibration_helpers import make_cameras

    rng = np.random.default_rng(0)
    P = CameraGroup(make_cameras()).P
    X = rng.uniform(-100, 100, (n, 3))
    h = np.einsum("vij,nj->vni", P[:, :, :3], X) + P[:, None, :, 3]
    uv = h[..., :2] / h[..., 2:] + rng.normal(0, 0.2, (2, n, 2))
    A = rng.normal(size=(n, 4))
    B = rng.normal(size=(4, 4))
    t_mm = min(_time(lambda: A @ B) for _ in range(4 * repeats))
    t_tri = min(_time(lambda: triangulate(uv, P)) for _ in range(repeats))
    return t_tri, t_mm


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer noise seeds")
    args = ap.parse_args()
    seeds = 3 if args.quick else 10

    print("== 1. ideal linear 15-point DLT, synthetic rig (1 m, f = 1800 px, 90 deg) ==")
    ideal = {}
    for s in NOISES:
        ideal[s] = ideal_rig(s, 4 * seeds)
        print(f"sigma {s:.1f} px: fitted RMS {ideal[s]['fit']:.3f} px, held-out {ideal[s]['held']:.3f}"
              f" px, P1..P4 3D RMS {ideal[s]['3d']:.3f} mm")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        moving = Sim(simulate(tmp / "moving", head_motion=True))
        still = Sim(simulate(tmp / "still", head_motion=False))
        flat = Sim(simulate(tmp / "nodist", head_motion=True, distortion=0.0))
        print(f"\n(simulated 3 sessions of {moving.truth.n_frames} frames in "
              f"{time.perf_counter() - t:.1f} s; reference frame {moving.frame}; helmet points "
              "seen: " + ", ".join(f"{v} {int(np.isfinite(moving.image[k, moving.frame][moving.rcols, 0]).sum())}"
                                   for k, v in enumerate(moving.views)) + ")")
        print("\n== 2. simulated session (head motion, distortion k1 ~ -0.12) ==")
        print(f"{'sigma':>5} {'method':<8} " + "".join(f"{v + ' fit':>10}{v + ' held':>11}"
                                                         for v in moving.views)
              + f"{'P1..P4 3D':>11}{'ideal DLT*':>12}{'ratio':>7}")
        results = {}
        for s in NOISES:
            base = sim_table(flat, s, seeds, "dlt")
            for method in ("dlt", "k1", "auto", "bundle"):
                r = sim_table(moving, s, seeds, method)
                results[(s, method)] = r
                print(f"{s:>5.1f} {method:<8} " + "".join(
                    f"{r['fit'][v]:>10.3f}{r['held'][v]:>11.3f}" for v in range(2))
                    + f"{r['3d']:>9.3f}mm{base['3d']:>10.3f}mm{r['3d'] / base['3d']:>7.2f}"
                    + (f"  chosen: {', '.join(r['methods'])}" if method == "auto" else ""))
        print("* ideal DLT: linear DLT on the distortion-free version of the same session, "
              "same noise.\n  dlt: linear DLT; k1: DLT + refinement of f, c, R, t, k1 (single frame); auto: model "
              "chosen per camera by held-out error (DLT, f+c, fx+fy+c; no distortion); bundle: auto, then bundle adjustment over "
              "every other tracked frame (f, c, k1 model). 'held' is the leave-one-point-out error of "
              "the single-frame fit.")

        print("\n== 3. head-motion removal: head-frame P1..P4, with vs without head motion ==")
        for s in NOISES:
            for method in ("auto", "bundle"):
                a = results[(s, method)]
                b = sim_table(still, s, seeds, method)
                diff = rms3(np.array(a["heads"]) - np.array(b["heads"]))
                print(f"sigma {s:.1f} {method:<7}: RMS difference {diff:.3f} mm; 3D error with "
                      f"motion {a['3d']:.3f} mm, without {b['3d']:.3f} mm")

        print("\n== 5. bundle adjustment vs single frame, held-out frames (pose refitted, "
              "cameras fixed) ==")
        for s in NOISES:
            rng = np.random.default_rng(99)
            obs = moving.image + rng.normal(0.0, s, moving.image.shape)
            ok = np.all(np.isfinite(obs[..., 0]), axis=0)[:, moving.rcols].sum(axis=1) >= 8
            frames = [moving.frame] + [int(f) for f in np.flatnonzero(ok) if f != moving.frame]
            stack = obs[:, frames][:, :, moving.rcols]                     # (V, F, 15, 2)
            single = [calibrate_camera(moving.H, stack[v, 0], check_outliers=False,
                                       heldout=False).camera for v in range(2)]
            fit, held = [0] + list(range(2, len(frames), 2)), list(range(1, len(frames), 2))
            b = bundle_adjust(single, moving.H, stack[:, fit], model=LensModel(radial=1, fix_aspect=True))
            e = [rms(heldout_frame_errors(c, moving.H, stack[:, held]), axis=(1, 2))
                 for c in (single, b.cameras)]
            print(f"sigma {s:.1f}: {len(fit)} frames fitted, {len(held)} held out; held-out RMS "
                  + "; ".join(f"{v} {e[0][k]:.3f} -> {e[1][k]:.3f} px"
                              for k, v in enumerate(moving.views)))

        print("\n== 6. whole pipeline: video -> tracking -> calibrate_session -> "
              "reconstruct_session ==")
        heads = {}
        for label, sim in (("head motion", moving), ("no head motion", still)):
            for bundle in (False, True):
                err, head, info = pipeline(sim, bundle=bundle)
                heads[(label, bundle)] = (head, err)
                print(f"{label:<15} {'bundle' if bundle else 'single':<7}: P1..P4 3D RMS "
                      f"{rms3(err):.3f} mm; {info}")
        for bundle in (False, True):
            (ha, ea), (hb, eb) = heads[("head motion", bundle)], heads[("no head motion", bundle)]
            print(f"head-motion removal ({'bundle' if bundle else 'single'}): RMS difference of "
                  f"head-frame P1..P4 {rms3(ha - hb):.3f} mm (3D errors {rms3(ea):.3f} / "
                  f"{rms3(eb):.3f} mm)")

    board = REPO.parent / "shared" / "data" / "stereo-chessboard"
    if board.is_dir():
        from _calibration_helpers import board_errors, chessboard_rig

        rig = chessboard_rig(board)
        X = rig["group"].triangulate(rig["obs"])
        err, off = board_errors(X)
        print("\n== 7. real stereo chessboard (13 pairs, 9x6 corners, OpenCV calibration) ==")
        print(f"OpenCV RMS: left alone {rig['rms_left']:.4f} px (published 0.1963), stereo "
              f"{rig['rms_stereo']:.4f} px, baseline {np.linalg.norm(rig['T']):.3f} squares")
        print(f"our triangulation: neighbouring corners off one square by mean {err.mean():.4f}, "
              f"max {err.max():.4f} squares; off-plane RMS per pair mean {off.mean():.4f}, "
              f"max {off.max():.4f} squares")

    print("\n== 4. speed ==")
    t_tri, t_mm = speed()
    print(f"triangulate 10^6 stereo pairs (linear + 2 Gauss-Newton steps): {t_tri * 1e3:.0f} ms; "
          f"(10^6, 4) @ (4, 4) float64 matmul: {t_mm * 1e3:.1f} ms; ratio {t_tri / t_mm:.0f}x")


if __name__ == "__main__":
    main()
