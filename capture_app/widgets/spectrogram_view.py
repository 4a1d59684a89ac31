"""Waveform and spectrogram plots of the segmentation editor, drawn for the visible span only.

A 10-minute recording stays responsive because nothing is computed for what is not on the
screen: the waveform is a min/max envelope of the visible samples (at most two points per
pixel) and the spectrogram is computed for the visible span, with a frame step no finer than
the plot has pixels, and only up to :data:`MAX_SPECTROGRAM_S` seconds (as Praat's "longest
analysis"). The last image is kept, so a redraw of the same span computes nothing.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt, Signal

from capture_app import backend

MAX_SPECTROGRAM_S = 30.0
"""Longest span whose spectrogram is drawn (zoom in to see it)."""


class SelectViewBox(pg.ViewBox):
    """A view box whose left drag selects a time span (instead of panning) and whose
    left click and double click say where; the wheel zooms the time axis."""

    sigClicked = Signal(float, float)          # x, y (view coordinates)
    sigDoubleClicked = Signal(float, float)
    sigSelecting = Signal(float, float, bool)  # start, end, finished

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.setMouseEnabled(x=True, y=False)
        self.setMenuEnabled(False)

    def mouseClickEvent(self, ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            ev.ignore()
            return
        ev.accept()
        p = self.mapSceneToView(ev.scenePos())
        if ev.double():
            self.sigDoubleClicked.emit(p.x(), p.y())
        else:
            self.sigClicked.emit(p.x(), p.y())

    def mouseDragEvent(self, ev, axis=None) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            super().mouseDragEvent(ev, axis)
            return
        ev.accept()
        a = self.mapSceneToView(ev.buttonDownScenePos()).x()
        b = self.mapSceneToView(ev.scenePos()).x()
        self.sigSelecting.emit(min(a, b), max(a, b), bool(ev.isFinish()))


def envelope(samples: np.ndarray, sample_rate: int, t0: float, t1: float,
             n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """Waveform of ``samples`` between `t0` and `t1` s as at most ``2 n_columns`` points:
    the samples themselves when few, else each column's minimum and maximum.

    Returns
    -------
    t, y : (m,) ndarray
    """
    n = len(samples)
    a = max(int(np.floor(t0 * sample_rate)), 0)
    b = min(int(np.ceil(t1 * sample_rate)) + 1, n)
    if b - a < 2:
        return np.zeros(0), np.zeros(0)
    x = samples[a:b]
    n_columns = max(int(n_columns), 1)
    if len(x) <= 2 * n_columns:
        return (a + np.arange(len(x))) / sample_rate, np.asarray(x, float)
    per = len(x) // n_columns
    cols = x[:per * n_columns].reshape(n_columns, per)
    lo, hi = cols.min(axis=1), cols.max(axis=1)
    t = (a + np.arange(n_columns) * per + per / 2) / sample_rate
    return np.repeat(t, 2), np.column_stack([lo, hi]).ravel().astype(float)


class WaveformPlot(pg.PlotItem):
    """The visible samples as a waveform."""

    def __init__(self, **kwargs):
        super().__init__(viewBox=SelectViewBox(), **kwargs)
        self.curve = pg.PlotDataItem(pen=pg.mkPen("#202020", width=1))
        self.addItem(self.curve)
        self.setYRange(-1, 1, padding=0.05)
        self.hideAxis("bottom")
        self.getAxis("left").setWidth(56)
        self.setLabel("left", "")
        self.samples = np.zeros(0, np.float32)
        self.sample_rate = 16000

    def set_audio(self, samples: np.ndarray, sample_rate: int) -> None:
        self.samples, self.sample_rate = samples, int(sample_rate)
        peak = float(max(samples.max(), -samples.min())) if len(samples) else 1.0
        self.setYRange(-max(peak, 1e-4), max(peak, 1e-4), padding=0.05)

    def redraw(self, t0: float, t1: float) -> None:
        width = max(int(self.vb.width()), 100)
        t, y = envelope(self.samples, self.sample_rate, t0, t1, width)
        self.curve.setData(t, y)


class SpectrogramPlot(pg.PlotItem):
    """The spectrogram of the visible span (grey, Praat's look), 0..`max_freq` Hz."""

    def __init__(self, **kwargs):
        super().__init__(viewBox=SelectViewBox(), **kwargs)
        self.image = pg.ImageItem(axisOrder="col-major")
        self.image.setLookupTable(_grey_lut())
        self.addItem(self.image)
        self.hideAxis("bottom")
        self.getAxis("left").setWidth(56)
        self.setLabel("left", "Hz")
        self.note = pg.TextItem("", color="#606060", anchor=(0.5, 0.5))
        self.addItem(self.note, ignoreBounds=True)
        self.samples = np.zeros(0, np.float32)
        self.sample_rate = 16000
        self.narrow = False
        self.dynamic_range_db = 50.0
        self.max_freq = 5000.0
        self._key = None
        self.computed = 0  # spectrograms computed so far (for the benchmark and tests)

    def set_audio(self, samples: np.ndarray, sample_rate: int) -> None:
        self.samples, self.sample_rate = samples, int(sample_rate)
        self._key = None

    def set_view(self, *, narrow: bool, dynamic_range_db: float, max_freq: float) -> None:
        self.narrow, self.dynamic_range_db = bool(narrow), float(dynamic_range_db)
        self.max_freq = min(float(max_freq), self.sample_rate / 2)
        self.setYRange(0, self.max_freq, padding=0)
        self._key = None

    def redraw(self, t0: float, t1: float, *, force: bool = False) -> None:
        """Compute and show the spectrogram of `t0`..`t1` s (unless it is shown already)."""
        width = max(int(self.vb.width()), 100)
        key = (round(t0, 6), round(t1, 6), width, self.narrow, self.dynamic_range_db,
               self.max_freq, len(self.samples))
        if key == self._key and not force:
            return
        self._key = key
        self.setYRange(0, self.max_freq, padding=0)
        if len(self.samples) == 0 or t1 - t0 > MAX_SPECTROGRAM_S:
            self.image.clear()
            self.note.setText("" if len(self.samples) == 0 else
                              f"zoom in to {MAX_SPECTROGRAM_S:g} s or less to see the "
                              "spectrogram")
            self.note.setPos((t0 + t1) / 2, self.max_freq / 2)
            return
        self.note.setText("")
        img, first, last, top = backend.spectrogram_image(
            self.samples, self.sample_rate, t0, t1, narrow=self.narrow,
            dynamic_range_db=self.dynamic_range_db, max_freq=self.max_freq, max_frames=width)
        self.computed += 1
        if img.size == 0:
            self.image.clear()
            return
        n_frames, n_freqs = img.shape
        step_t = (last - first) / max(n_frames - 1, 1) if n_frames > 1 else (t1 - t0)
        step_f = top / max(n_freqs - 1, 1)
        self.image.setImage(1.0 - img, levels=(0.0, 1.0), autoLevels=False)
        self.image.setRect(QRectF(first - step_t / 2, -step_f / 2, step_t * n_frames,
                                  step_f * n_freqs))


def _grey_lut() -> np.ndarray:
    g = np.linspace(0, 255, 256).astype(np.uint8)
    return np.column_stack([g, g, g])
