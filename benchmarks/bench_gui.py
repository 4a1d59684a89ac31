"""Frame-step latency of the workbench window, as a ratio to decoding the two frames.

Run: ``.venv/bin/python benchmarks/bench_gui.py [--words papa,tite] [--steps 60] [--rounds 3]``
or, for what a person feels on a session of their own (every panel open: the longest
event-loop pause opening and stepping, playback frames drawn / the session's rate),
``.venv/bin/python benchmarks/bench_gui.py --feel SESSION [--play 6] [--rounds 3]``
(e.g. a session made by ``visemes simulate out/x --corpus demo``); ``--passes N`` also
describes the N pauses of the opening with the most GUI-thread CPU, pass by pass of the
event loop (which GUI-queue pieces, paints, layouts and other events took the CPU).

A small simulated session is tracked, calibrated and triangulated (so the
views draw every overlay: tracked markers with names, hand labels, the
reprojected 3D points with residual lines and values, the helmet model).
Then, in the same run, interleaved over rounds:

- baselines: decoding both views' pictures of the next session frame
  (``StereoMedia.frames``, stepping forward through the session, no cache),
  back to back, and paced as the paced presses (after a 40 ms pause each: a
  machine that has been idle for 40 ms runs the next few milliseconds of any
  work slower, decoding as well as drawing);
- paced: a Right key press on the window (side panels closed) every 40 ms,
  the auto-repeat rate of a held key (25/s; a person pressing the key
  steps slower), timed from the press until both views' new pictures with
  their overlays are on the screen: the end of the window repaint that drew
  them (with their captions) and flushed them to the screen. The timeline's
  slider and counters follow in the next pass of the event loop. The key
  release comes later, untimed, as from a hand;
- back-to-back: presses as fast as the window takes them (each as soon as
  the previous step's events are handled): a throughput test; the next
  frame is then only decoded ahead, not composed ahead;
- no decode-ahead: paced, every step decoding and drawing its frame while
  the person waits;
- whole window: paced, with every panel open (trajectory cursor, live
  detection preview);
- scrub: in a window just opened (nothing decoded by stepping), the timeline
  slider moved to the same frames in random order, against decoding them in
  that order without a cache (seek + decode). The window's readers keep the
  last 32 frames they decoded, those on the way to a seek target too, so
  later targets are often found decoded already: a user's gain, shown as it is.

For each, the median over the steps; the ratio to the baseline of the same
round (the paced one for the paced modes); the rounds' median is printed with the spread over rounds. Also
printed: until the views' own paint ended, until the event loop was idle
again (the next frame's decode and composition start after the picture is
on the screen), and the GUI thread's CPU time per step.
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

#: Untimed pause between paced presses: a held key's auto-repeat (25 presses a second).
PACE_S = 0.040


def prepare(folder: Path, words: list[str]) -> Path:
    from analysis.capture.reconstruct import reconstruct_session
    from analysis.capture.session_calibration import calibrate_session
    from analysis.capture.session_tracking import track_session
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


def pause(seconds: float, app=None) -> None:
    """Wait as between key presses (the event loop running, if there is one)."""
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        if app is not None:
            app.processEvents()
        time.sleep(0.001)


def bench_decode(path: Path, frames, pace: float | None = None,
                 cache_size: int = 0) -> list[float]:
    """Seconds to decode both views' pictures of each session frame in `frames`, in order
    (with `pace`, after that long a pause each, as the paced key presses; `cache_size`
    frames kept by each reader, 0: none, the window's readers keep 32)."""
    from analysis.session.manifest import load_session
    from analysis.session.stereo import StereoMedia

    frames = list(frames)
    times = []
    with StereoMedia(load_session(path), cache_size=cache_size) as media:
        media.frames(frames[0] - 1)
        for k in frames:
            if pace:
                pause(pace)
            t0 = time.perf_counter()
            media.frames(k)
            times.append(time.perf_counter() - t0)
    return times


def scrub_order(frames: range, seed: int = 0) -> list[int]:
    """The frames of `frames` in a random order, as when dragging the timeline slider."""
    import numpy as np

    return [int(k) for k in np.random.default_rng(seed).permutation(np.asarray(frames))]


def describe(receiver) -> str:
    """A receiver of events, for a person: its class, and the dock (panel) it is in."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QDockWidget, QWidget

    name = type(receiver).__name__
    if isinstance(receiver, QTimer):  # whose timer
        owner = receiver.parent()
        return f"QTimer {receiver.interval()} ms of " + (describe(owner) if owner else "none")
    if isinstance(receiver, QWidget):
        if receiver.objectName() == "qt_scrollarea_viewport" and receiver.parentWidget():
            name = f"{type(receiver.parentWidget()).__name__}.viewport"
        w = receiver
        while w is not None and not isinstance(w, QDockWidget):
            w = w.parentWidget()
        if w is not None:
            return f"{w.objectName().removeprefix('dock_')}: {name}"
    return name


def task_name(task) -> str:
    """The name of a task or piece of the window's GUI queue."""
    code = getattr(task, "gi_code", None) or getattr(task, "__code__", None)
    if code is None:
        return repr(task)[:60]
    return f"{code.co_qualname.replace('.<locals>', '')} ({Path(code.co_filename).name}:" \
           f"{code.co_firstlineno})"


class PassTrace:
    """What the GUI thread did in each pass of the event loop (each top-level event it
    dispatched: a timer, a queued signal, a window repaint, ...): wall and GUI-thread CPU
    time, the window's GUI-queue pieces run in it, and the CPU of every event dispatched
    within it (paints, layout requests, resizes, ...) by event type and receiver, each
    without the events nested in it. Recorded while `on`."""

    def __init__(self):
        from collections import Counter

        self.on = False
        self.passes: list[dict] = []
        self._depth = 0
        self._children: list[float] = []  # CPU of the events nested in each open dispatch
        self._parts: Counter = Counter()
        self._counts: Counter = Counter()
        self._pieces: list[tuple[str, float]] = []
        self._labels: dict = {}  # (event type, receiver id): label, in the current pass
        self._counter = Counter

    def dispatch(self, notify, receiver, event):
        kind = event.type()
        top = self._depth == 0
        if top:
            self._parts, self._counts, self._pieces = self._counter(), self._counter(), []
            self._labels: dict = {}
        self._depth += 1
        self._children.append(0.0)
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return notify(receiver, event)
        finally:
            t1, c1 = time.perf_counter(), time.thread_time()
            self._depth -= 1
            nested = self._children.pop()
            label = self._label(kind, receiver)
            self._parts[label] += (c1 - c0) - nested
            self._counts[label] += 1
            # this bookkeeping's own time is not counted in the event that dispatched this one
            tracing = time.thread_time() - c1
            self._parts["(the tracing itself)"] += tracing
            if self._children:
                self._children[-1] += c1 - c0 + tracing
            if top and self.on:
                self.passes.append({"t0": t0, "t1": t1, "cpu": c1 - c0, "what": label,
                                    "parts": self._parts, "counts": self._counts,
                                    "pieces": self._pieces})

    def _label(self, kind, receiver) -> str:
        key = (int(kind), id(receiver))
        label = self._labels.get(key)
        if label is None:
            try:
                kind_name = kind.name
            except (AttributeError, ValueError):
                kind_name = str(int(kind))
            try:
                label = f"{kind_name} {describe(receiver)}"
            except RuntimeError:  # deleted meanwhile
                label = kind_name
            self._labels[key] = label
        return label

    def piece(self, name: str, cpu: float) -> None:
        self._pieces.append((name, cpu))

    def within(self, t0: float, t1: float) -> list[dict]:
        """The passes that ran between wall times `t0` and `t1`."""
        return [p for p in self.passes if p["t0"] >= t0 - 1e-4 and p["t1"] <= t1 + 1e-4]

    def install_queue(self) -> None:
        """Note each piece the window's GUI queue runs (its name and CPU time)."""
        from capture_app.workers import GuiQueue

        if getattr(GuiQueue._piece, "traced", False):
            return
        plain, trace = GuiQueue._piece, self

        def traced(queue):
            name = task_name(queue._tasks[0][1]) if queue._tasks else "?"
            c0 = time.thread_time()
            try:
                return plain(queue)
            finally:
                if trace.on:
                    trace.piece(name, time.thread_time() - c0)

        traced.traced = True
        GuiQueue._piece = traced


def make_app(trace: PassTrace | None = None):
    """A QApplication that notes when each repaint of a top-level window (its paint of
    every changed widget and the flush to the screen) ended: ``app.flushed[window]``,
    a list of ``time.perf_counter()`` values; with `trace`, each pass of the event loop
    (:class:`PassTrace`)."""
    from PySide6.QtCore import QEvent
    from PySide6.QtWidgets import QApplication, QWidget

    class App(QApplication):
        flushed: dict = {}
        tracer: PassTrace | None = None

        def notify(self, receiver, event):
            kind = event.type()
            if self.tracer is not None and self.tracer.on:
                handled = self.tracer.dispatch(super().notify, receiver, event)
            else:
                handled = super().notify(receiver, event)
            if kind == QEvent.Type.UpdateRequest and isinstance(receiver, QWidget):
                self.flushed.setdefault(receiver, []).append(time.perf_counter())
            return handled

    app = QApplication.instance() or App([])
    if trace is not None:
        app.tracer = trace
        trace.install_queue()
    return app


def bench_window(app, path: Path, frames: range, panels: bool = False, prefetch: bool = True,
                 pace: float | None = PACE_S, scrub: list[int] | None = None) -> dict:
    """Step through `frames` with the Right key; per-step seconds by measure."""
    from PySide6.QtCore import QSettings, Qt
    from PySide6.QtTest import QTest

    from capture_app.main_window import MainWindow

    out = {"screen": [], "views": [], "idle": [], "gui_cpu": [], "scrub": [], "direct": 0}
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
        direct0 = sum(getattr(p.image, "painted_direct", 0) for p in win.view.panes.values())
        for k in frames:
            if pace:
                pause(pace, app)
            app.flushed.pop(win, None)
            t0, g0 = time.perf_counter(), time.thread_time()
            QTest.keyPress(win, Qt.Key.Key_Right)
            app.processEvents()
            t1, g1 = time.perf_counter(), time.thread_time()
            QTest.keyRelease(win, Qt.Key.Key_Right)
            assert win.frames.frame == k
            painted = win.view.graphics.painted_at
            flushed = [t for t in app.flushed.get(win, ()) if t >= painted]
            assert painted > t0 and flushed, "the views were not repainted"
            out["screen"].append(flushed[0] - t0)
            out["views"].append(win.view.graphics.painted_at - t0)
            out["idle"].append(t1 - t0)
            out["gui_cpu"].append(g1 - g0)
        out["direct"] = sum(getattr(p.image, "painted_direct", 0) for p in win.view.panes.values()) - direct0
        for k in scrub or ():
            t0 = time.perf_counter()
            win.timeline.slider.setValue(k)
            app.processEvents()
            out["scrub"].append(time.perf_counter() - t0)
            assert win.frames.frame == k
        win.close()
    return out


def bench_feel(app, path: Path, play_s: float = 6.0, steps: int = 30,
               trace: PassTrace | None = None, show: int = 0) -> dict:
    """What a person feels, with every panel open: the longest pause of the event loop
    while the session opens and while stepping (a Right press every 40 ms), and the frames
    the views draw in `play_s` seconds of playback as a ratio to the session's frame rate.

    The pauses are the longest gap between two beats of a 1 ms timer (the event loop
    could not run for that long), with the GUI thread's CPU time in that gap (the wall
    time stretches with the machine's load); the frames drawn are the distinct session
    frames the views drew (their ``repainted`` signal).

    With `trace` (the :class:`PassTrace` the application was made with), the `show`
    longest pauses while opening are described pass by pass (``"open_passes"``, lines of
    text).
    """
    from PySide6.QtCore import QSettings, Qt, QTimer
    from PySide6.QtTest import QTest

    from capture_app.main_window import MainWindow

    beats: list[tuple[float, float]] = []  # (wall, GUI-thread CPU) at each beat
    heart = QTimer()
    heart.setTimerType(Qt.TimerType.PreciseTimer)
    heart.setInterval(1)
    heart.timeout.connect(lambda: beats.append((time.perf_counter(), time.thread_time())))
    cpu_of_longest: dict[str, float] = {}

    def gaps(since: float, until: float = float("inf")) -> list[tuple[float, float, float, float]]:
        """``(wall, cpu, start, end)`` of each gap between beats in [since, until], longest
        first."""
        b = [t for t in beats if since <= t[0] <= until]
        return sorted(((y[0] - x[0], y[1] - x[1], x[0], y[0]) for x, y in zip(b, b[1:])),
                      reverse=True)

    def longest(since: float, name: str = "") -> float:
        """The longest wall gap between beats since `since` (its GUI-thread CPU time noted
        under `name`, and the longest CPU time between two beats under name + "_max")."""
        b = [t for t in beats if t[0] >= since]
        gaps = [(y[0] - x[0], y[1] - x[1]) for x, y in zip(b, b[1:])]
        wall, cpu = max(gaps, default=(0.0, 0.0))
        cpu_of_longest[name] = cpu
        cpu_of_longest[name + "_max"] = max((c for _, c in gaps), default=0.0)
        return wall

    with tempfile.TemporaryDirectory() as tmp:
        settings = QSettings(str(Path(tmp) / "s.ini"), QSettings.Format.IniFormat)
        win = MainWindow(settings=settings)
        win.resize(1600, 1000)
        win.show()
        for dock in win.docks.values():
            dock.show()
        pause(0.5, app)
        heart.start()
        pause(0.2, app)
        t0, c0 = time.perf_counter(), time.thread_time()
        if trace is not None:
            trace.passes.clear()
            trace.on = True
        done: list[bool] = []
        if hasattr(win, "openFinished"):
            # as the menus and recent sessions open one: in the background, the window usable
            win.openFinished.connect(done.append)
            started = win.open_session(path, background=True)
        else:  # an older window (to compare): it opens on the GUI thread
            started = win.open_session(path)
            done.append(started)
        blocked, blocked_cpu = time.perf_counter() - t0, time.thread_time() - c0
        while started and not done and time.perf_counter() - t0 < 120:
            pause(0.005, app)
        open_s = time.perf_counter() - t0
        if not (started and done and done[0]):
            raise SystemExit(f"the session did not open: {win.messages.messages[-1].text}")
        pause(1.5, app)
        open_passes = []
        if trace is not None:
            trace.on = False
            # the gaps with the most GUI-thread CPU: the longest ones on a quiet machine
            heavy = sorted(gaps(t0, time.perf_counter()), key=lambda g: -g[1])[:show]
            open_passes = describe_gaps(heavy, trace)
        open_pause = max(blocked, longest(t0, "open"))
        for key in ("open", "open_max"):  # the call itself, when it blocks (no beats in it)
            cpu_of_longest[key] = max(cpu_of_longest[key], blocked_cpu)
        drawn: list[int] = []
        # the frames the views drew (playback does not wait for a frame still being decoded:
        # a frame the timeline passed before it was decoded may never be drawn)
        win.view.repainted.connect(drawn.append)
        win.frames.set_frame(int(getattr(win.session.session, "first_common_frame", 0)))
        pause(0.3, app)
        t1 = time.perf_counter()
        for _ in range(steps):
            QTest.keyClick(win.view, Qt.Key.Key_Right)
            pause(PACE_S, app)
        step_pause = longest(t1, "step")
        drawn.clear()
        strides: list[int] = []
        win.frames.strideChanged.connect(strides.append)
        t2, p2, g2, f2 = time.perf_counter(), time.process_time(), time.thread_time(), \
            win.frames.frame
        win.frames.set_playing(True)
        pause(play_s, app)
        win.frames.set_playing(False)
        elapsed = time.perf_counter() - t2
        proc_cpu, gui_cpu = time.process_time() - p2, time.thread_time() - g2
        passed = max(1, win.frames.frame - f2)
        play_pause = longest(t2, "play")
        heart.stop()
        fps = win.frames.fps
        ratio = len(set(drawn)) / (elapsed * fps)
        win.close()
        app.processEvents()
    # what the CPU times say an idle machine of this one's cores would do: the GUI thread
    # draws at most 1 / (its CPU per frame drawn) frames a second; the decoders decode
    # every frame passed (the codec needs each), the GUI draws each at full rate (the
    # GUI thread's time includes this benchmark's 1 ms heartbeat and pauses)
    n_drawn = max(1, len(set(drawn)))
    gui_per_frame = gui_cpu / n_drawn
    other_per_frame = max(0.0, proc_cpu - gui_cpu) / passed
    cores = os.cpu_count() or 1
    capacity = min(1.0, 1.0 / (fps * gui_per_frame),
                   cores / (fps * (gui_per_frame + other_per_frame)))
    return {"open_pause": open_pause, "open_s": open_s, "step_pause": step_pause,
            "gui_ms_per_frame": 1000 * gui_per_frame, "other_ms_per_frame": 1000 * other_per_frame,
            "capacity": capacity,
            **{f"{k}_cpu": v for k, v in cpu_of_longest.items()}, "play_pause": play_pause,
            "stride": max(strides, default=1),
            "play_ratio": ratio, "fps": fps, "drawn": len(set(drawn)), "elapsed": elapsed,
            "open_passes": open_passes, "blocked": blocked, "blocked_cpu": blocked_cpu}


def describe_gaps(gaps, trace: PassTrace, parts: int = 6) -> list[str]:
    """Lines saying, for each pause ``(wall, cpu, start, end)``, the passes of the event
    loop in it: what each was, its GUI-thread CPU, the GUI-queue pieces it ran, and the
    events within it that took the most CPU."""
    lines = []
    for wall, cpu, start, end in gaps:
        lines.append(f"pause {1000 * wall:.1f} ms wall, {1000 * cpu:.1f} ms GUI-thread CPU:")
        for p in sorted(trace.within(start, end), key=lambda p: -p["cpu"]):
            if p["cpu"] < 0.0005:
                continue
            lines.append(f"  pass {1000 * p['cpu']:5.1f} ms CPU  {p['what']}")
            for name, c in p["pieces"]:
                lines.append(f"      piece {1000 * c:5.1f} ms  {name}")
            for label, c in p["parts"].most_common(parts):
                if c >= 0.0005:
                    lines.append(f"      event {1000 * c:5.1f} ms x{p['counts'][label]:<3d} {label}")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--words", default="papa,tite")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--rounds", type=int, default=3,
                   help="repeat every measurement this many times, interleaved; the round "
                        "medians are reported (the machine may be shared)")
    p.add_argument("--feel", metavar="SESSION", default=None,
                   help="only measure what a person feels on SESSION (e.g. one made by "
                        "'visemes simulate out/x --corpus demo'): the longest event-loop pause "
                        "opening and stepping, and playback frames drawn / the session's rate, "
                        "with every panel open")
    p.add_argument("--play", type=float, default=6.0, help="seconds of playback (--feel)")
    p.add_argument("--passes", type=int, default=0, metavar="N",
                   help="with --feel: describe the N pauses while opening with the most "
                        "GUI-thread CPU (the longest on a quiet machine), pass by pass of the "
                        "event loop (each pass's GUI-thread CPU, the GUI-queue "
                        "pieces it ran, the paints, layouts and other events in it that took "
                        "the most CPU); the tracing adds a little to every event's time")
    args = p.parse_args(argv)
    trace = PassTrace() if args.feel and args.passes else None
    app = make_app(trace)
    if args.feel:
        rows = [bench_feel(app, Path(args.feel), play_s=args.play, trace=trace,
                           show=args.passes) for _ in range(args.rounds)]
        for k, r in enumerate(rows):
            if r["open_passes"]:
                print(f"round {k + 1}: the {args.passes} pauses while opening with the most "
                      "GUI-thread CPU")
                print("\n".join(r["open_passes"]))
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0] if k != "open_passes"}
        print(f"session {args.feel}: {med['fps']:g} fps, every panel open, window 1600x1000, "
              f"{args.rounds} rounds (medians)")
        print(f"playback: {med['drawn']:.0f} frames drawn in {med['elapsed']:.1f} s, ratio to "
              f"the session's rate {med['play_ratio']:.2f} (target >= 0.95; rounds "
              f"{min(r['play_ratio'] for r in rows):.2f}-{max(r['play_ratio'] for r in rows):.2f}); "
              f"longest pause {1000 * med['play_pause']:.0f} ms; dropping evenly: every "
              f"{med['stride']:.0f} frame(s) at most")
        print(f"  CPU: GUI thread {med['gui_ms_per_frame']:.1f} ms per frame drawn, the other "
              f"threads (decoding) {med['other_ms_per_frame']:.1f} ms per session frame passed: "
              f"on an idle machine with these {os.cpu_count()} cores, about "
              f"{med['capacity']:.2f} of the rate (an estimate from CPU times)")
        print(f"opening took {med['open_s']:.2f} s (in the background, the window usable)")
        print(f"longest event-loop pause while opening: {1000 * med['open_pause']:.0f} ms; "
              f"while stepping (a press every {1000 * PACE_S:.0f} ms): "
              f"{1000 * med['step_pause']:.0f} ms (target < 50 ms)")
        print("  GUI-thread CPU in those pauses (load-independent): opening "
              f"{1000 * med['open_cpu']:.0f} ms, stepping {1000 * med['step_cpu']:.0f} ms, "
              f"playback {1000 * med['play_cpu']:.0f} ms; the most CPU between two beats: "
              f"opening {1000 * med['open_max_cpu']:.0f} ms, stepping "
              f"{1000 * med['step_max_cpu']:.0f} ms, playback {1000 * med['play_max_cpu']:.0f} ms")
        print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} "
              f"({os.cpu_count()} cores here: wall times stretch with it)")

        def verdict(ok: bool) -> str:
            return "met" if ok else "NOT met"

        print("TARGETS (issue 15), medians of the rounds (wall; GUI-thread CPU in that pause):")
        print(f"  playback frames drawn / session rate, every panel open: "
              f"{med['play_ratio']:.2f} (target >= 0.95: {verdict(med['play_ratio'] >= 0.95)})")
        print(f"  longest event-loop pause while opening: {1000 * med['open_pause']:.0f} ms "
              f"(GUI CPU {1000 * med['open_cpu']:.0f} ms; target < 50 ms: "
              f"{verdict(med['open_pause'] < 0.050)})")
        print(f"  longest event-loop pause while stepping: {1000 * med['step_pause']:.0f} ms "
              f"(GUI CPU {1000 * med['step_cpu']:.0f} ms; target < 50 ms: "
              f"{verdict(med['step_pause'] < 0.050)})")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = prepare(Path(tmp), args.words.split(","))
        from analysis.session.manifest import load_session
        from analysis.session.stereo import StereoMedia
        with StereoMedia(load_session(path)) as media:
            lo = max(r[0] for r in (media.frame_range(v) for v in media.views)) + 1
            hi = min(r[1] for r in (media.frame_range(v) for v in media.views))
        frames = range(lo, min(hi, lo + args.steps))
        n = len(frames)
        print(f"session: {len(args.words.split(','))} words, 720x576 H.264, prepared in "
              f"{time.perf_counter() - t0:.1f} s; stepping frames {frames.start}..{frames.stop - 1}, "
              f"{args.rounds} rounds; window 1600x1000 (views 1600x860)")
        modes = {"paced": dict(), "back-to-back": dict(pace=None),
                 "no decode-ahead": dict(prefetch=False), "whole window": dict(panels=True)}
        decode, decode_paced, seek = [], [], []
        results: dict[str, list[dict]] = {m: [] for m in modes}
        order = scrub_order(frames)
        scrub = []
        for _ in range(args.rounds):
            decode.append(statistics.median(bench_decode(path, frames)))
            decode_paced.append(statistics.median(bench_decode(path, frames, PACE_S)))
            seek.append(statistics.median(bench_decode(path, order)))
            for mode, kw in modes.items():
                got = bench_window(app, path, frames, **kw)
                results[mode].append({k: statistics.median(v) if isinstance(v, list) and v else v
                                      for k, v in got.items()})
            # in a window of its own: no frame decoded yet by stepping
            scrub.append(statistics.median(bench_window(app, path, range(0), scrub=order)["scrub"]))

        def ratio_line(label, values, baseline, note=""):
            ratios = [v / b for v, b in zip(values, baseline)]
            print(f"{label:<34} {1000 * statistics.median(values):6.2f} ms  ratio "
                  f"{statistics.median(ratios):5.2f} (rounds {min(ratios):.2f}-{max(ratios):.2f})"
                  f"  {note}")

        print(f"{'decode both frames':<34} {1000 * statistics.median(decode):6.2f} ms  "
              f"(baseline: StereoMedia.frames, stepping forward, back to back; rounds "
              f"{1000 * min(decode):.2f}-{1000 * max(decode):.2f})")
        print(f"{'  the same, paced':<34} {1000 * statistics.median(decode_paced):6.2f} ms  "
              f"(baseline of the paced modes: one frame every {1000 * PACE_S:.0f} ms, after "
              f"a pause, as the presses; rounds {1000 * min(decode_paced):.2f}-"
              f"{1000 * max(decode_paced):.2f})")
        for mode in modes:
            rows = results[mode]
            base = decode if mode == "back-to-back" else decode_paced
            direct = statistics.median(r["direct"] for r in rows)
            note = {"paced": f"target <= 1.5; a press every {1000 * PACE_S:.0f} ms",
                    "back-to-back": "presses as fast as they are taken (throughput)",
                    "no decode-ahead": "decoded and drawn while the person waits, a press every 40 ms",
                    "whole window": "every panel open, a press every 40 ms"}[mode]
            ratio_line(f"{mode}: press -> on screen", [r["screen"] for r in rows], base,
                       f"{note}; {direct:.0f} of {2 * n} view paints drawn without a composite")
            if base is decode_paced:
                ratio_line("    the same against the back-to-back decode", [r["screen"] for r in rows],
                           decode, "(a stricter ratio: the decode there runs warm)")
            ratio_line("    until the views' paint ended", [r["views"] for r in rows], base)
            ratio_line("    until the event loop was idle", [r["idle"] for r in rows], base,
                       "(then the next frame's decode-ahead has started)")
            ratio_line("    GUI-thread CPU per step", [r["gui_cpu"] for r in rows], base)
        print(f"{'decode, random order':<34} {1000 * statistics.median(seek):6.2f} ms  "
              f"(baseline for scrubbing: seek + decode both views, no cache)")
        ratio_line("scrub (slider) -> repainted", scrub, seek,
                   "ratio to the uncached decode (the window's readers keep the frames decoded "
                   "on the way to a seek target: later targets are often found there)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
