"""The trajectory plots' one item per plot (capture_app.widgets.time_series): what it paints
and when (issue 15: a page turn of the plots re-plotted every curve)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
import pytest

from capture_app.widgets.time_series import SeriesItem, peak_decimate, set_axis_ticks, tick_levels


def test_peak_decimation_keeps_every_peak_and_the_gaps():
    y = np.array([0.0, 3.0, 1.0, -2.0, np.nan, np.nan, 5.0])
    index, values = peak_decimate(y, 2)
    # runs [0, 3], [1, -2], [nan, nan], [5]: min and max of each, NaN where none is finite
    assert values[:4].tolist() == [0.0, 3.0, -2.0, 1.0]
    assert np.isnan(values[4:6]).all()
    assert values[6:].tolist() == [5.0, 5.0]
    assert index.tolist() == [0.5, 0.5, 2.5, 2.5, 4.5, 4.5, 6.5, 6.5]
    same_index, same = peak_decimate(y, 1)
    assert np.array_equal(same, y, equal_nan=True) and same_index.tolist() == list(range(7))


@pytest.mark.parametrize("span", [(0.0, 2.0), (13.37, 15.37), (0.0, 97.6), (41.0, 41.3)])
def test_tick_levels_are_the_axis_own_ticks(qtbot, span):
    axis = pg.AxisItem("bottom")
    levels = tick_levels(axis, *span, 850.0)
    expected = axis.tickValues(*span, 850.0)
    assert [s for s, _ in levels] == pytest.approx([s for s, _ in expected])
    for (_, got), (_, want) in zip(levels, expected):
        assert got == pytest.approx(list(want))
    set_axis_ticks(axis, levels)
    assert [len(level) for level in axis._tickLevels] == [len(v) for _, v in levels]
    set_axis_ticks(axis, levels, show_values=False)
    assert axis._tickLevels == [[], []]


def _plot(qtbot, item, width=400):
    plot = pg.PlotWidget()
    qtbot.addWidget(plot)
    plot.resize(width, 200)
    plot.addItem(item, ignoreBounds=True)
    plot.setYRange(-1, 1, padding=0)
    return plot


def test_a_series_paints_what_is_in_view_at_most_two_points_a_pixel(qtbot):
    t = np.arange(10_000) / 100.0  # 100 s at 100 samples a second
    item = SeriesItem()
    item.set_curves(t, [(np.sin(t), pg.mkPen("r")), (np.cos(t), pg.mkPen("b"))])
    plot = _plot(qtbot, item)
    plot.setXRange(10.0, 12.0, padding=0)
    plot.show()
    qtbot.waitExposed(plot)
    qtbot.waitUntil(lambda: len(item.drawn_points) == 2, timeout=2000)
    # 2 s in view: its 200 samples (and the one each side), not the 10,000
    assert item.drawn_points == [pytest.approx(202, abs=5)] * 2
    plot.setXRange(0.0, 100.0, padding=0)
    width = plot.getViewBox().width()
    qtbot.waitUntil(lambda: item.painted_span[1] - item.painted_span[0] > 90, timeout=2000)
    # the whole session: decimated to its peaks, about two points a pixel column
    assert all(n <= 2.1 * width for n in item.drawn_points), (item.drawn_points, width)
    assert all(n >= width / 2 for n in item.drawn_points)


def test_a_page_turn_paints_only_what_it_exposes_and_a_cursor_nothing(qtbot):
    t = np.arange(5_000) / 50.0
    item = SeriesItem()
    item.set_curves(t, [(np.sin(t), pg.mkPen("r"))])
    item.set_marks(np.arange(0, 100, 0.25), pg.mkPen("k"))
    item.set_spans(np.array([[20.3, 20.9]]), pg.mkBrush(200, 100, 0, 60))
    item.set_extent(-1, 1)
    plot = _plot(qtbot, item)
    cursor = pg.InfiniteLine(pos=20.5, angle=90)
    plot.addItem(cursor)
    plot.setXRange(20.0, 22.0, padding=0)
    plot.show()
    qtbot.waitExposed(plot)
    qtbot.waitUntil(lambda: item.painted_span[1] > 21.5, timeout=2000)
    painted = []
    paint = item.paint
    item.paint = lambda *a: (painted.append(1), paint(*a))[1]
    cursor.setValue(20.7)  # the cursor moves over the cached picture of the series
    qtbot.waitUntil(lambda: cursor.getViewBox() is not None, timeout=1000)
    plot.grab()
    assert not painted
    plot.setXRange(21.6, 23.6, padding=0)  # a page turn: 80 % of the span is new
    plot.grab()
    assert painted
    lo, hi = item.painted_span
    assert lo >= 21.9 and hi <= 23.7  # the part already painted was moved, not painted
