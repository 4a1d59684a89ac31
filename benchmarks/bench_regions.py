"""Detection limited to windows that follow the dots, against the full-frame pass: an
experiment (issue 14), not used by the tracker.

    .venv/bin/python benchmarks/bench_regions.py [SESSION] [--window 10] [--full-every 25]
                                                [--synthetic WxH]

For each view, detects every frame twice, with the full-frame pass
(:func:`~analysis.capture.detect.detect_batch`, 16 frames at a time, as the tracker) and
with :class:`DotFinder`, and prints the CPU per frame of each, the share of frames the
finder searched whole, and how the dots compare (found by both with the same centroid,
moved, missed by the windows, found only by them). Without SESSION the tracking
benchmark's simulated session is written; ``--synthetic WxH`` writes its plain moving dots
at that frame size instead (e.g. 1920x1080).

:class:`DotFinder`: after a full-frame pass, the frames are searched only in square windows
around where each dot of the last frame is predicted to be (its position plus its last
frame-to-frame motion); a dot that is not found is still searched for around where it was
last seen. A frame's windows are cut out into one stack, the image steps run once on it,
the trusted inside of each window's mask is written back into a mask of the whole region,
and the blobs are measured on that mask and the frame's own grey levels, many frames at
once. With the windows' corners on the box mean's grid, a dot well inside a window comes
out as the full-frame pass finds it, to the last bit. The full-frame pass runs on the first
frame, every ``full_every`` frames, and on the frame after a followed dot was lost. Only
local image steps can be windowed (no contrast stretch, CLAHE or automatic threshold).

What it found (load 36-40 on 2 CPUs, window 10, tiles of 76 px, with the compiled blob
and centroid steps): on the tracking benchmark's 720x576 simulated session the windowed
pass took 2.2-2.4 times the CPU of the full one (2.15 against 0.91 and 3.06 against 1.37
ms a frame), every dot it kept with the full pass's centroid to the last bit, 2-3 of
2,550-3,335 dots missed, 7 frames of 170 searched whole; on 1920x1080 plain dots about
the same CPU as the full pass (2.5 against 2.1-2.9 ms). The box background's context (19
px around every window at radius 10) makes 20 windows cover about half the region, and
the windows' own work (the stack, the follower, the smaller blob batches) costs more than
the image steps saved: a frame's detection is dominated by per-dot and per-call work, not
by its pixels.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from analysis.capture import detect as D

def windowed(settings: D.DetectionSettings, window: float) -> bool:
    """Whether `settings` allow windowed detection (local image steps, ``window > 0``)."""
    s = settings
    return window > 0 and s.enhance == "none" and s.threshold_mode in ("fixed", "local")


def _context(s: D.DetectionSettings) -> tuple[int, int]:
    """The box grid step (the reduction of :func:`~analysis.capture.detect.box_mean`, 1
    without it) and the pixels of image around a pixel that its mask depends on."""
    grid, around = 1, 0
    if s.background == "box" and s.background_radius > 0:
        f, k = D._reduction(int(s.background_radius))
        grid = f
        around = f * (k // 2 + 2) if f > 1 else int(s.background_radius) + 1
    elif s.background == "tophat":
        around = int(s.background_radius) + 1
    if s.threshold_mode == "local":
        around += int(s.local_block) // 2 + 1
    return grid, around + int(s.dilate) + int(s.erode) + 1


def tile_size(s: D.DetectionSettings, window: float) -> tuple[int, int, int]:
    """Side of a window's tile, the margin of it whose mask is not trusted, and the grid
    step its corners keep to: ``(side, margin, grid)``.

    The tile holds a core of ``2 * window`` pixels (where the dot is looked for), a dot
    radius (``sqrt(max_area / pi)``, capped at 12) on each side so that a dot centred in
    the core lies whole in the trusted part, and the image steps' context beyond that.
    """
    grid, margin = _context(s)
    radius = min(int(np.ceil(np.sqrt(s.max_area / np.pi))), 6)
    side = 2 * (int(np.ceil(window)) + radius + margin) + grid
    side = -(-side // grid) * grid
    return side, margin, grid


def window_origins(points: np.ndarray, side: int, shape: tuple[int, int], grid: int
                   ) -> np.ndarray:
    """Top-left corners ``(x, y)`` of the tiles centred on `points` (the "where to look").

    Parameters
    ----------
    points : (n, 2) ndarray
        Predicted (u, v) in the region's pixels.
    side : int
        Tile side (pixels).
    shape : (h, w)
        Of the region of interest; tiles are kept inside it.
    grid : int
        Corners are multiples of this (the box mean's blocks), so that a tile's box means
        are the full image's.

    Returns
    -------
    (n, 2) int ndarray
    """
    h, w = shape
    p = np.asarray(points, float).reshape(-1, 2)
    corner = np.floor((p - side / 2) / grid).astype(np.int64) * grid
    top = np.array([(w - side) // grid * grid, (h - side) // grid * grid])
    return np.clip(corner, 0, np.maximum(top, 0))


class DotFinder:
    """The dots of a view's frames in order, full-frame or in windows that follow the dots.

    Parameters
    ----------
    settings : DetectionSettings
    view : str, optional
        Selects the region of interest.
    window : float
        Half the side of the square a dot is looked for in, around its prediction (0:
        every frame a full pass).
    full_every : int
        The whole region is searched at least every this many frames.

    Attributes
    ----------
    full_frames, frames : int
        Full-frame passes and frames detected so far.
    """

    def __init__(self, settings: D.DetectionSettings, view: str | None = None, *,
                 window: float = 10.0, full_every: int = 25) -> None:
        self.s, self.view = settings, view
        self.full_every = max(1, int(full_every))
        self.on = windowed(settings, window)
        self.side, self.margin, self.grid = tile_size(settings, window) if self.on else (0, 0, 1)
        self.core = float(window)
        self.radius = min(float(np.sqrt(settings.max_area / np.pi)), 6.0)
        self.hold = 2 * self.full_every
        self.points = np.zeros((0, 2))       # followed dots (region pixels)
        self.vel = np.zeros((0, 2))
        self.miss = np.zeros(0, np.int64)
        self.since_full = 0
        self.want_full = True
        self.full_frames = 0
        self.frames = 0
        self._plain = settings.updated(rois={})

    def detect(self, frames: Sequence[np.ndarray], full: Iterable[int] = ()) -> list[D.Dots]:
        """The dots of the next frames (as :func:`~analysis.capture.detect.detect_batch`).

        Parameters
        ----------
        frames : sequence of (h, w) ndarray
            The frames following those of earlier calls.
        full : iterable of int
            Indices into `frames` that must be full-frame passes.
        """
        grays = [D.to_gray(f) for f in frames]
        if not grays:
            return []
        if not self.on:
            self.frames += len(grays)
            self.full_frames += len(grays)
            return D.detect_batch(grays, self.s, view=self.view)
        crop0 = D._crop(grays[0], self.s, self.view)[0]
        if crop0.shape[0] < self.side or crop0.shape[1] < self.side:
            self.on = False
            return self.detect(grays)
        full = set(int(i) for i in full)
        out: list[D.Dots] = []
        shape = crop0.shape
        t1, t2, masks = D._buffers(shape, len(grays))
        steps: list[dict] = []
        cores: list[tuple[np.ndarray, np.ndarray]] = []
        for k, gray in enumerate(grays):
            is_full = (self.want_full or k in full or self.since_full >= self.full_every
                       or gray.shape != grays[0].shape)
            if is_full:
                if steps:                       # the windowed frames before it first
                    out += self._measure(steps, cores)
                    steps, cores = [], []
                st = (D._steps(gray, self.s, self.view, (masks[0], t1, t2))
                      if gray.shape == grays[0].shape else D._steps(gray, self.s, self.view))
                got = D._measure([st], self.s)[0][0]
                out.append(got)
                self._reseed(got.centroids - np.asarray(st["offset"], float))
                self.full_frames += 1
                self.since_full = 1
                self.want_full = False
            else:
                st, core = self._windowed(gray, masks[len(steps)])
                steps.append(st)
                cores.append(core)
                self.since_full += 1
            self.frames += 1
        if steps:
            out += self._measure(steps, cores)
        return out

    # -- windows ---------------------------------------------------------------------------

    def _windowed(self, gray: np.ndarray, canvas: np.ndarray
                  ) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
        """The steps of one frame in the windows around the predicted dots; the
        predictions and the tiles' corners."""
        crop, offset = D._crop(gray, self.s, self.view)
        pred = self.points + self.vel
        side, margin = self.side, self.margin
        corners = window_origins(pred, side, crop.shape, self.grid)
        n = corners.shape[0]
        canvas[:] = 0
        base = D.cv2.bitwise_not(crop) if self.s.invert else crop
        if n:
            mosaic = np.empty((n * side, side), np.uint8)
            for i, (x, y) in enumerate(corners.tolist()):
                mosaic[i * side:(i + 1) * side] = crop[y:y + side, x:x + side]
            eroded = D._steps(mosaic, self._plain, None)["eroded"]
            inner = slice(margin, side - margin)
            for i, (x, y) in enumerate(corners.tolist()):
                canvas[y + margin:y + side - margin, x + margin:x + side - margin] = \
                    eroded[i * side:(i + 1) * side][inner, inner]
            self._follow(eroded.reshape(n, side, side), corners, pred)
        else:
            self.want_full = True
        return dict(eroded=canvas, base=base, offset=offset), (pred.copy(), corners)

    def _follow(self, masks: np.ndarray, corners: np.ndarray, pred: np.ndarray) -> None:
        """Move each followed dot to the foreground near its prediction (in place)."""
        n, side, _ = masks.shape
        pts = D.cv2.findNonZero(masks.reshape(n * side, side))
        new = np.full((n, 2), np.nan)
        if pts is not None:
            p = pts.reshape(-1, 2).astype(np.float64)
            tile = (p[:, 1] // side).astype(np.int64)
            p[:, 1] -= tile * side
            p += corners[tile]
            centre = pred[tile]
            # the foreground near the prediction, then nearer and nearer its middle
            for reach in (self.core, 0.6 * self.core, self.radius + 2.0):
                near = np.abs(p - centre).max(axis=1) <= reach
                count = np.bincount(tile[near], minlength=n)
                sums = np.stack([np.bincount(tile[near], p[near, c], n) for c in (0, 1)], 1)
                found = count > 0
                new[:] = np.nan
                new[found] = sums[found] / count[found, None]
                centre = np.where(found[:, None], new, pred)[tile]
        found = np.isfinite(new[:, 0])
        lost = ~found & (self.miss == 0)
        self.vel = np.where((found & (self.miss == 0))[:, None], new - self.points, 0.0)
        self.points = np.where(found[:, None], new, self.points)
        self.miss = np.where(found, 0, self.miss + 1)
        if lost.any():
            self.want_full = True
        keep = self.miss <= self.hold
        self.points, self.vel, self.miss = self.points[keep], self.vel[keep], self.miss[keep]

    def _reseed(self, dots: np.ndarray) -> None:
        """Follow the dots of a full pass, and still the lost ones no dot stands for."""
        dots = np.asarray(dots, float).reshape(-1, 2)
        vel = np.zeros_like(dots)
        if self.points.shape[0] and dots.shape[0]:
            d = np.abs(dots[:, None] - (self.points + self.vel)[None]).max(axis=2)
            near = d.argmin(axis=1)
            ok = (d[np.arange(dots.shape[0]), near] <= self.core) & (self.miss[near] == 0)
            vel[ok] = dots[ok] - self.points[near[ok]]
            covered = (np.abs(self.points[:, None] - dots[None]).max(axis=2) <= self.core
                       ).any(axis=1)
        else:
            covered = np.zeros(self.points.shape[0], bool)
        lost = ~covered & (self.miss > 0)
        self.points = np.vstack([dots, self.points[lost]])
        self.vel = np.vstack([vel, np.zeros((int(lost.sum()), 2))])
        self.miss = np.concatenate([np.zeros(dots.shape[0], np.int64), self.miss[lost]])

    def _measure(self, steps: list[dict], cores: list[tuple[np.ndarray, np.ndarray]]
                 ) -> list[D.Dots]:
        """The blobs of windowed frames (the latest frames), keeping the dots inside a
        window's core and its trusted part; the followed dots then sit on the last frame's."""
        got = D._measure(steps, self.s)[0]
        out = []
        edge = self.margin + self.radius
        for dots, st, (pred, corners) in zip(got, steps, cores):
            c = dots.centroids - np.asarray(st["offset"], float)
            if pred.shape[0]:
                rel = c[:, None] - corners[None]
                inside = ((np.abs(c[:, None] - pred[None]).max(axis=2) <= self.core)
                          & (rel.min(axis=2) >= edge) & (rel.max(axis=2) <= self.side - edge)
                          ).any(axis=1)
            else:
                inside = np.zeros(c.shape[0], bool)
            out.append(dots if inside.all() else dots.subset(inside))
        last = out[-1].centroids - np.asarray(steps[-1]["offset"], float)
        if last.shape[0] and self.points.shape[0]:
            d = np.linalg.norm(self.points[:, None] - last[None], axis=2)
            k = d.argmin(axis=1)
            snap = (d[np.arange(k.size), k] <= self.radius) & (self.miss == 0)
            self.points[snap] = last[k[snap]]
        return out


def main() -> None:
    import argparse
    import os
    import sys
    import tempfile
    import time
    from pathlib import Path

    import cv2

    from analysis.capture.session_tracking import load_tracking_settings
    from analysis.capture.tracking import detection_region
    from analysis.session.labels import load_labels
    from analysis.session.manifest import load_session
    from analysis.session.stereo import StereoMedia
    from analysis.session.store import open_store

    ap = argparse.ArgumentParser()
    ap.add_argument("session", nargs="?")
    ap.add_argument("--window", type=float, default=10.0)
    ap.add_argument("--full-every", type=int, default=25)
    ap.add_argument("--synthetic", default=None, metavar="WxH")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    tmp = tempfile.TemporaryDirectory()
    if args.session:
        folder = Path(args.session)
    elif args.synthetic:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_tracking import synthetic_session
        w, h = (int(x) for x in args.synthetic.lower().split("x"))
        folder = synthetic_session(Path(tmp.name), 100, size=(w, h))
    else:
        from analysis.simulate import simulate_session
        folder = simulate_session(Path(tmp.name) / "session", corpus="papa,tite,lhalhe", seed=0)
    session = load_session(folder)
    with open_store(session) as store:
        settings = load_tracking_settings(store)
        labels = load_labels(session, store)
    print(f"{folder.name}: window {args.window:g} px, full pass every {args.full_every} "
          f"frames; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    with StereoMedia(session) as media:
        for view in media.views:
            det, key = detection_region(settings, labels.array(view, tuple(session.markers)),
                                        {}, view)
            frames = [g for _, g in media.iter_gray(view)]
            finder = DotFinder(det, key, window=args.window, full_every=args.full_every)
            finder.detect(frames[:2])                    # compiled and warm, not timed
            finder = DotFinder(det, key, window=args.window, full_every=args.full_every)
            c0 = time.process_time()
            full = [d.centroids for i in range(0, len(frames), 16)
                    for d in D.detect_batch(frames[i:i + 16], det, view=key)]
            c1 = time.process_time()
            win = [d.centroids for i in range(0, len(frames), 16)
                   for d in finder.detect(frames[i:i + 16])]
            c2 = time.process_time()
            same = moved = missed = only = 0
            for a, b in zip(full, win):
                d = (np.linalg.norm(a[:, None] - b[None], axis=2).min(axis=1) if len(b)
                     else np.full(len(a), np.inf))
                same += int((d == 0).sum())
                moved += int(((d > 0) & (d <= 0.5)).sum())
                missed += int((d > 0.5).sum())
                only += len(b) - int((d <= 0.5).sum())
            n = len(frames)
            print(f"{view}: {n} frames, tiles of {finder.side} px; CPU full "
                  f"{1000 * (c1 - c0) / n:.2f} ms/frame, windowed {1000 * (c2 - c1) / n:.2f} "
                  f"ms/frame ({finder.full_frames} of {finder.frames} frames searched whole); "
                  f"dots: {same} the same, {moved} moved, {missed} missed by the windows, "
                  f"{only} found only by them")
    tmp.cleanup()


if __name__ == "__main__":
    main()
