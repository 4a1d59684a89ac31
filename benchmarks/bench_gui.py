"""Frame-step latency of the workbench window, as a ratio to decoding the two frames.

Run: ``.venv/bin/python benchmarks/bench_gui.py [--words papa,tite] [--steps 60]``

A small simulated session is tracked, calibrated and triangulated (so the
views draw every overlay: tracked markers with names, hand labels, the
reprojected 3D points with residual lines and values). Then, in the same run:

- baseline: decoding both views' pictures of the next session frame
  (``StereoMedia.frames``, stepping forward through the session, cold cache);
- views: a Right key press on the window until both views are repainted with
  their overlays (the side panels closed), presses back to back (the
  decode-ahead of the next frame runs while the window paints);
- paced: the same, waiting (untimed) for the decode-ahead to finish before
  each press, as when a person steps through the frames;
- for both, also the time from the press until the views' paint ended (the
  frame is drawn; the timed call returns later, once every other event is
  handled and the decode-ahead threads have let go of the interpreter lock);
- window: the same with every panel open (trajectory cursor, live detection
  preview of the tracking panel);
- scrub: the timeline slider moved to frames in random order, against
  decoding the same frames in that order (seek + decode).

Each is the median over the steps; the ratio to the baseline is printed
(target for "views": at most 1.5), by wall time, by the process's CPU time
(steadier when the machine is shared; it counts the decode-ahead threads
too), by the 10th percentiles of the step and decode times (the cost
when other processes leave the cores free), and by the CPU time of the GUI
thread alone (the window's own work per step, whatever the other processes
and the decode-ahead threads do; against the wall-time decode baseline).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def prepare(folder: Path, words: list[str]) -> Path:
    from analysis.capture.reconstruct import calibrate_session, reconstruct_session
    from analysis.capture.tracking import track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate.session import simulate_session

    path = simulate_session(folder / "bench", corpus=words, seed=0)
    session = load_session(path)
    with open_store(session) as store:
        track_session(session, store)
        try:
            calibrate_session(session, store)
            reconstruct_session(session, store)
        except ValueError as exc:
            print(f"WARNING: no 3D overlays (reprojection, helmet) in this run: {exc}")
    return path


def bench_decode(path: Path, frames) -> list[float]:
    """Seconds to decode both views' pictures of each session frame in `frames`, in order."""
    from analysis.session.manifest import load_session
    from analysis.session.media import StereoMedia

    frames = list(frames)
    times = []
    with StereoMedia(load_session(path), cache_size=0) as media:
        media.frames(frames[0] - 1)
        for k in frames:
            t0, c0 = time.perf_counter(), time.process_time()
            media.frames(k)
            times.append(time.perf_counter() - t0)
            bench_decode.cpu.append(time.process_time() - c0)
    return times


bench_decode.cpu = []


def _low(times: list[float]) -> float:
    """The 10th percentile: what a step costs when the (shared) machine leaves us alone."""
    return float(sorted(times)[len(times) // 10])


def scrub_order(frames: range, seed: int = 0) -> list[int]:
    """The frames of `frames` in a random order, as when dragging the timeline slider."""
    import numpy as np

    return [int(k) for k in np.random.default_rng(seed).permutation(np.asarray(frames))]


class PaintCounter:
    """Counts paint events of a widget (to check that every step was repainted)."""

    def __init__(self, widget):
        from PySide6.QtCore import QEvent, QObject

        class Filter(QObject):
            count = 0

            def eventFilter(self, obj, event):
                if event.type() == QEvent.Type.Paint:
                    Filter.count += 1
                return False

        self.filter = Filter()
        widget.installEventFilter(self.filter)

    @property
    def count(self) -> int:
        return type(self.filter).count


def bench_window(path: Path, frames: range, panels: bool, prefetch: bool = True,
                 scrub: list[int] | None = None, settle: bool = False) -> tuple[list[float], int]:
    from PySide6.QtCore import QSettings, Qt
    from PySide6.QtTest import QTest
    from PySide6.QtWidgets import QApplication

    from capture_app.main_window import MainWindow

    app = QApplication.instance() or QApplication([])
    with tempfile.TemporaryDirectory() as tmp:
        settings = QSettings(str(Path(tmp) / "s.ini"), QSettings.Format.IniFormat)
        win = MainWindow(settings=settings)
        win.resize(1600, 1000)
        if not panels:
            for name, dock in win.docks.items():
                if name != "timeline":
                    dock.hide()
        win.view.prefetch = prefetch
        win.show()
        win.activateWindow()
        assert win.open_session(path)
        win.frames.set_frame(frames.start - 1)
        win.view.setFocus()
        for _ in range(5):
            app.processEvents()
        counter = PaintCounter(win.view.graphics.viewport())
        times = []
        cpu = []
        gui = []
        painted = []
        for k in frames:
            if settle:  # a person's pace: the decode-ahead has finished before the next press
                win.session.wait_prefetch()
            t0, c0, g0 = time.perf_counter(), time.process_time(), time.thread_time()
            QTest.keyClick(win, Qt.Key.Key_Right)
            app.processEvents()
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            gui.append(time.thread_time() - g0)
            painted.append(win.view.graphics.painted_at - t0)
            assert win.frames.frame == k
        bench_window.last_cpu = statistics.median(cpu)
        bench_window.last_gui = statistics.median(gui)
        bench_window.last_painted = statistics.median(painted)
        painted = counter.count
        bench_window.last_scrub = []
        for k in scrub or ():
            t0 = time.perf_counter()
            win.timeline.slider.setValue(k)
            app.processEvents()
            bench_window.last_scrub.append(time.perf_counter() - t0)
            assert win.frames.frame == k
        viewport = win.view.graphics.viewport()
        repaint = []
        for _ in range(20):
            t0 = time.perf_counter()
            viewport.repaint()
            repaint.append(time.perf_counter() - t0)
        bench_window.last_repaint = statistics.median(repaint)
        win.close()
    return times, painted


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--words", default="papa,tite")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--rounds", type=int, default=3,
                   help="repeat every measurement this many times, interleaved; the round "
                        "medians are reported (the machine may be shared)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = prepare(Path(tmp), args.words.split(","))
        from analysis.session.manifest import load_session
        from analysis.session.media import StereoMedia
        with StereoMedia(load_session(path)) as media:
            lo = max(r[0] for r in (media.frame_range(v) for v in media.views)) + 1
            hi = min(r[1] for r in (media.frame_range(v) for v in media.views))
        frames = range(lo, min(hi, lo + args.steps))
        n = len(frames)
        print(f"session: {len(args.words.split(','))} words, 720x576 H.264, prepared in "
              f"{time.perf_counter() - t0:.1f} s; stepping frames {frames.start}..{frames.stop - 1}, "
              f"{args.rounds} rounds")
        rows = {"decode": [], "views": [], "paced": [], "cold": [], "window": [], "repaint": [],
                "seek": [], "scrub": [], "views_painted": [], "paced_painted": []}
        best = {"decode": [], "views": [], "paced": [], "cold": [], "window": []}
        cpu = {"decode": [], "views": [], "paced": [], "cold": [], "window": []}
        gui = {"views": [], "paced": [], "cold": [], "window": []}
        order = scrub_order(frames)
        paints = {}
        for _ in range(args.rounds):
            bench_decode.cpu = []
            decode_times = bench_decode(path, frames)
            rows["decode"].append(statistics.median(decode_times))
            best["decode"].append(_low(decode_times))
            cpu["decode"].append(statistics.median(bench_decode.cpu))
            rows["seek"].append(statistics.median(bench_decode(path, order)))
            for key, kw in (("views", dict(panels=False, scrub=order)),
                            ("paced", dict(panels=False, settle=True)),
                            ("cold", dict(panels=False, prefetch=False)),
                            ("window", dict(panels=True))):
                times, paints[key] = bench_window(path, frames, **kw)
                rows[key].append(statistics.median(times))
                best[key].append(_low(times))
                cpu[key].append(bench_window.last_cpu)
                gui[key].append(bench_window.last_gui)
                if key in ("views", "paced"):
                    rows[key + "_painted"].append(bench_window.last_painted)
                if key == "views":
                    rows["repaint"].append(bench_window.last_repaint)
                    rows["scrub"].append(statistics.median(bench_window.last_scrub))
        ratios = {k: [v / d for v, d in zip(rows[k], rows["decode"])] for k in rows}
        ratios["scrub"] = [v / d for v, d in zip(rows["scrub"], rows["seek"])]

        cpu_ratio = {k: statistics.median([v / d for v, d in zip(cpu[k], cpu["decode"])])
                     for k in cpu}
        low_ratio = {k: min(v / d for v, d in zip(best[k], best["decode"])) for k in best}
        gui_ratio = {k: statistics.median([v / d for v, d in zip(gui[k], rows["decode"])])
                     for k in gui}

        def line(label, key, note):
            ms = statistics.median(rows[key])
            r = statistics.median(ratios[key])
            spread = f"{min(ratios[key]):.2f}-{max(ratios[key]):.2f}"
            by_cpu = (f"  cpu ratio {cpu_ratio[key]:5.2f}  10th-percentile ratio "
                      f"{low_ratio[key]:5.2f}") if key in cpu_ratio else ""
            if key in gui_ratio:
                by_cpu += (f"  GUI-thread cpu {1000 * statistics.median(gui[key]):5.2f} ms "
                           f"(ratio {gui_ratio[key]:4.2f})")
            print(f"{label:<28} {1000 * ms:7.2f} ms  ratio {r:5.2f} (rounds {spread}){by_cpu}  "
                  f"{note}")

        print(f"{'decode both frames':<28} {1000 * statistics.median(rows['decode']):7.2f} ms  "
              f"(baseline: StereoMedia.frames, stepping forward)")
        line("step -> views repainted", "views",
             f"target <= 1.5; next frame decoded ahead; {paints['views']} paints / {n} steps")
        line("    until the views' paint ended", "views_painted",
             "(the rest: the other widgets, the flush, the decode-ahead starting)")
        line("  at a person's pace", "paced",
             "the decode-ahead done before each press (as when keys are not held down)")
        line("    until the views' paint ended", "paced_painted", "")
        line("  same, no decode-ahead", "cold", f"{paints['cold']} paints / {n} steps")
        line("  of which a bare repaint", "repaint",
             "both views with overlays, nothing changed (viewport.repaint)")
        line("step -> whole window idle", "window",
             f"all panels open (cursor, live preview); {paints['window']} paints / {n} steps")
        print(f"{'decode, random order':<28} {1000 * statistics.median(rows['seek']):7.2f} ms  "
              f"(baseline for scrubbing: seek + decode both views)")
        line("scrub (slider) -> repainted", "scrub", "ratio to the random-order decode")
    return 0


if __name__ == "__main__":
    sys.exit(main())
