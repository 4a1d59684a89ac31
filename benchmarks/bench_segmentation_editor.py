"""Dropping a dragged boundary in the segmentation editor on a 10-minute recording, as a
ratio to computing one spectrogram of the visible span.

Run: ``.venv/bin/python benchmarks/bench_segmentation_editor.py [--minutes 10] [--span 5]
[--drops 20] [--rounds 3]``

A session whose audio is eSpeak saying "papa" and "tite" again and again for `minutes`
minutes, with its segmentation (words and phones, about 3,500 intervals for 10 minutes)
stored in the project, is opened in the window with the editor showing `span` seconds in
the middle. Then, interleaved over rounds:

- baseline: one spectrogram of the visible span, as the editor draws it (the backend's
  ``spectrogram_image`` at the plot's width), the work that bounds a redraw;
- drop: what follows the release of a dragged boundary, as the editor does it: the edit
  (the segmentation changed by the model, one QUndoCommand pushed on the window's stack,
  the store form encoded, only its changed rows, and saved to the project in one
  transaction), every view told (the segmentation editor redraws
  the moved boundary and the two labels beside it only: the waveform and the spectrogram
  are the audio's and are not computed again; the trajectory plots, the workflow checklist
  and the other listeners of the session's signals do what they do) and the window
  repainted as Qt does after an event (the regions whose items changed, not the whole view).
  The boundary goes back and forth by 5 ms.

For each, the median over the drops; the ratio drop / baseline of the same round; the
rounds' median with their spread, in wall and CPU time (``time.process_time``). The mean
and the longest drop are printed too, with the full garbage collections the drops caused
(a drop that made thousands of new rows set one off every few drops: a pause a median
does not show). Also
printed: the parts of a drop in wall and CPU time (the store form, its encoding, the save,
the editor's tiers, the workflow checklist; the rest is the other listeners and the
repaint), how many checklist refreshes a drop made (one) and how many spectrograms and
whole tier redraws the drops made (none is the point).
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]


def prepare(folder: Path, minutes: float) -> Path:
    """The session: tiny videos, `minutes` of speech, its segmentation stored."""
    import numpy as np
    import soundfile as sf

    from analysis.session.store import ProjectStore
    from conftest import write_minimal_session
    from test_speech_align import synthetic_recording

    x, sr, truth = synthetic_recording(["papa", "tite"])
    piece = len(x) / sr
    n = int(np.ceil(minutes * 60 / piece))
    write_minimal_session(folder, n_frames=5)
    sf.write(folder / "audio.wav", np.tile(x, n), sr)
    words, phones = [], []
    for k in range(n):
        t0 = k * piece
        for word, ph in zip(("papa", "tite"), truth):
            words.append([t0 + ph[0][0], t0 + ph[-1][1], word])
            phones += [[t0 + a, t0 + b, p] for a, b, p in ph]
    store = ProjectStore(folder / "project.sqlite")
    store.put_segmentation({"words": words, "phones": phones})
    store.close()
    return folder


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--span", type=float, default=5.0, help="visible seconds")
    p.add_argument("--drops", type=int, default=20)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)

    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from capture_app import backend
    from capture_app.main_window import MainWindow

    app = QApplication.instance() or QApplication([])
    with tempfile.TemporaryDirectory() as tmp:
        folder = prepare(Path(tmp) / "long", args.minutes)
        win = MainWindow(settings=QSettings(str(Path(tmp) / "s.ini"), QSettings.Format.IniFormat))
        win.resize(1500, 950)
        win.show()
        assert win.open_session(folder)
        panel = win.panels["segmentation"]
        win.docks["segmentation"].show()
        win.docks["segmentation"].raise_()
        app.processEvents()
        seg = panel.doc.segmentation
        mid = seg.duration / 2
        panel.set_view_range(mid - args.span / 2, mid + args.span / 2)
        app.processEvents()
        x0, x1 = panel.view_range()
        times = seg.boundaries("phones")
        inside = [k for k in range(1, len(times) - 1) if x0 < times[k] < x1
                  and times[k + 1] - times[k] > 0.012 and times[k] - times[k - 1] > 0.012]
        k = inside[len(inside) // 2]
        t_k = float(times[k])
        width = max(int(panel.spectrogram.vb.width()), 100)
        print(f"{seg.duration / 60:.1f} min of audio at {panel.doc.sample_rate} Hz, "
              f"{len(seg.labels('words'))} word and {len(seg.labels('phones'))} phone "
              f"intervals; {x1 - x0:.1f} s visible on {width} px; boundary {k} at {t_k:.3f} s")

        def baseline() -> tuple[float, float]:
            a, c = time.perf_counter(), time.process_time()
            backend.spectrogram_image(panel.doc.samples, panel.doc.sample_rate, x0, x1,
                                      narrow=False, dynamic_range_db=50.0, max_freq=5000.0,
                                      max_frames=width)
            return time.perf_counter() - a, time.process_time() - c

        parts: dict[str, list[tuple[float, float]]] = {}   # name: (wall, CPU) per call

        def timing(name, f):
            parts[name] = []

            def timed(*a, **kw):
                t, c = time.perf_counter(), time.process_time()
                try:
                    return f(*a, **kw)
                finally:
                    parts[name].append((time.perf_counter() - t, time.process_time() - c))
            return timed

        from capture_app.models import segmentation as doc_module
        for name, fn in (("store form", "segmentation_dict"), ("save", "save_segmentation"),
                         ("checklist", "workflow_state")):
            setattr(doc_module.backend, fn, timing(name, getattr(doc_module.backend, fn)))
        if hasattr(doc_module, "store_form"):   # the editor's own, reusing unchanged rows
            doc_module.store_form = timing("store form", doc_module.store_form)
        if hasattr(panel.doc, "_encoder"):   # (an older editor, to compare, encodes in the save)
            panel.doc._encoder.encode = timing("encode", panel.doc._encoder.encode)
        collections = []
        gc.callbacks.append(lambda phase, info: collections.append(info["generation"])
                            if phase == "start" else None)
        panel.tiers.boundary_moved = timing("tiers", panel.tiers.boundary_moved)
        def drop(i: int) -> tuple[float, float]:
            t = t_k + (0.005 if i % 2 == 0 else 0.0)
            a, c = time.perf_counter(), time.process_time()
            assert panel.move_boundary("phones", k, t)
            app.processEvents()      # Qt repaints what the drop changed (not the whole view)
            return time.perf_counter() - a, time.process_time() - c

        spectrograms, redraws = panel.spectrogram.computed, panel.tiers.redraws
        ratios, cpu_ratios, drops, bases = [], [], [], []
        every: list[tuple[float, float]] = []    # every drop's (wall, CPU)
        full_collections = 0
        for _ in range(args.rounds):
            base = [baseline() for _ in range(args.drops)]
            collections.clear()
            got = [drop(i) for i in range(args.drops)]
            full_collections += collections.count(2)
            every += got
            b = statistics.median(x[0] for x in base)
            d = statistics.median(g[0] for g in got)
            bases.append(b)
            drops.append(d)
            ratios.append(d / b)
            cpu_ratios.append(statistics.median(g[1] for g in got)
                              / statistics.median(x[1] for x in base))
        spectrograms = panel.spectrogram.computed - spectrograms
        redraws = panel.tiers.redraws - redraws
        n = args.rounds * args.drops
        win.close()
        ms = lambda v, j=0: 1000 * statistics.median(x[j] for x in v)  # noqa: E731
        print(f"load average {os.getloadavg()[0]:.1f}")
        print(f"baseline, one spectrogram of the visible span: {1000 * statistics.median(bases):.1f} ms")
        print(f"drop of a boundary (edit, save, every view told, repaint): "
              f"{1000 * statistics.median(drops):.1f} ms; of it (wall / CPU, ms): "
              + ", ".join(f"{name} {ms(v):.2f} / {ms(v, 1):.2f}" for name, v in parts.items() if v)
              + " (the rest: the undo stack and the other views told, the repaint)")
        print(f"checklist refreshes per drop: {len(parts['checklist']) / n:g}")
        print(f"every drop: mean {1000 * statistics.mean(w for w, _ in every):.1f} ms wall, "
              f"{1000 * statistics.mean(c for _, c in every):.1f} ms CPU; the longest "
              f"{1000 * max(w for w, _ in every):.0f} ms wall, "
              f"{1000 * max(c for _, c in every):.0f} ms CPU; {full_collections} full garbage "
              f"collections in {n} drops")
        print(f"in {n} drops: {spectrograms} spectrograms computed, {redraws} whole tier redraws")
        print(f"ratio drop / baseline: {statistics.median(ratios):.2f} "
              f"(rounds {min(ratios):.2f}-{max(ratios):.2f}); in CPU time "
              f"{statistics.median(cpu_ratios):.2f} ({min(cpu_ratios):.2f}-{max(cpu_ratios):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
