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
- drop: what follows the release of a dragged boundary: the edit (a copy of the
  segmentation changed by the model, one QUndoCommand pushed on the window's stack, saved to
  the project, read back), the waveform, the spectrogram computed again (not taken from the
  editor's cache) and the tiers rebuilt for the visible span, and the plots repainted.
  The boundary goes back and forth by 5 ms.

For each, the median over the drops; the ratio drop / baseline of the same round; the
rounds' median with their spread. Also printed: the parts of a drop (edit and save; redraw).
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

        def baseline() -> float:
            a = time.perf_counter()
            backend.spectrogram_image(panel.doc.samples, panel.doc.sample_rate, x0, x1,
                                      narrow=False, dynamic_range_db=50.0, max_freq=5000.0,
                                      max_frames=width)
            return time.perf_counter() - a

        def drop(i: int) -> tuple[float, float]:
            t = t_k + (0.005 if i % 2 == 0 else 0.0)
            a = time.perf_counter()
            assert panel.move_boundary("phones", k, t)
            b = time.perf_counter()
            panel.spectrogram.redraw(x0, x1, force=True)  # the tiers are redrawn by the edit
            panel.waveform.redraw(x0, x1)
            panel.graphics.viewport().repaint()
            c = time.perf_counter()
            return c - a, c - b

        ratios, drops, bases, edits = [], [], [], []
        for _ in range(args.rounds):
            base = [baseline() for _ in range(args.drops)]
            got = [drop(i) for i in range(args.drops)]
            app.processEvents()
            b = statistics.median(base)
            d = statistics.median(g[0] for g in got)
            r = statistics.median(g[1] for g in got)
            bases.append(b)
            drops.append(d)
            edits.append(d - r)
            ratios.append(d / b)
        win.close()
        print(f"baseline, one spectrogram of the visible span: {1000 * statistics.median(bases):.1f} ms")
        print(f"drop of a boundary (edit, save, redraw): {1000 * statistics.median(drops):.1f} ms "
              f"(edit, save and tiers {1000 * statistics.median(edits):.1f} ms)")
        print(f"ratio drop / baseline: {statistics.median(ratios):.2f} "
              f"(rounds {min(ratios):.2f}-{max(ratios):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
