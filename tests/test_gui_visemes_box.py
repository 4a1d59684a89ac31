"""Box selection in the viseme panel's scatter: a drag selects the realisations inside the
box (Ctrl adds), and a move or an exclusion of them all is one undoable edit that the
project's decisions and the window's stack agree on; a group with one refused decision
records none."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPointF, QRectF

from _gui_helpers import drag, wait_settled
from test_gui_visemes import _cluster, planned, win  # noqa: F401  (fixtures)

pytestmark = pytest.mark.gui


def _positions(panel) -> dict[str, tuple[float, float]]:
    d = panel.scatter.data
    return {str(r): (float(x), float(y)) for r, x, y in zip(d["data"], d["x"], d["y"])}


def _box(points, margin=1e-6) -> QRectF:
    xy = np.array(points)
    (x0, y0), (x1, y1) = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return QRectF(QPointF(x0, y0), QPointF(x1, y1))


def test_a_box_selects_a_viseme_and_moves_it_in_one_undoable_edit(qtbot, win):  # noqa: F811
    panel, store = win.panels["visemes"], win.session.store
    _cluster(qtbot, panel)
    panel.phoneme.setCurrentText("t")
    vs = panel.state["visemes"]
    t1, t2 = set(vs.visemes["t1"]["members"]), set(vs.visemes["t2"]["members"])
    pos = _positions(panel)
    assert set(pos) == t1 | t2 and len(t1) >= 3
    box = _box([pos[r] for r in t1])
    # the planted visemes lie apart in the plane: t1's box holds t1's realisations only
    assert not any(box.contains(QPointF(*pos[r])) for r in t2)
    # a drag of the mouse over that box (a few pixels wider) selects them
    win.docks["visemes"].show()
    win.docks["visemes"].raise_()
    qtbot.waitExposed(panel.graphics)
    panel.scatter_plot.setXRange(box.left() - 0.1 * box.width(),
                                 box.right() + 2.0 * box.width(), padding=0)
    graphics, vb = panel.graphics, panel.scatter_box
    # the dock in its place, the plot laid out: where the points are on the widget stays put
    wait_settled(qtbot, lambda: (graphics.viewport().size().toTuple(),
                                 vb.viewRect().getRect(), vb.sceneBoundingRect().getRect()))

    def at(x, y):
        return graphics.mapFromScene(vb.mapViewToScene(QPointF(x, y)))

    grow = 0.03
    a = at(box.left() - grow * box.width(), box.bottom() + grow * box.height())
    b = at(box.right() + grow * box.width(), box.top() - grow * box.height())
    inside_px = [r for r, p in pos.items()
                 if min(a.x(), b.x()) <= at(*p).x() <= max(a.x(), b.x())
                 and min(a.y(), b.y()) <= at(*p).y() <= max(a.y(), b.y())]
    assert set(inside_px) == t1
    drag(graphics, a, b)
    assert panel.selected == t1
    assert f"{len(t1)} realisations: {len(t1)} in ⟨t1⟩" in panel.selection_info.text()
    # all of them moved to t2: one step of the undo stack, one decision per realisation
    count = win.undo.count()
    panel.move_to.setCurrentText("t2")
    panel.move_button.click()
    assert win.undo.count() == count + 1
    assert win.undo.undoText() == f"move {len(t1)} realisations to ⟨t2⟩"
    assert sorted(e["realisation"] for e in store.viseme_edits()) == sorted(t1)
    now = panel.state["visemes"]
    assert all(now.viseme_of(r) == "t2" for r in t1 | t2) and panel.selected == set()
    win.undo_edit()
    assert store.viseme_edits() == []
    assert all(panel.state["visemes"].viseme_of(r) == "t1" for r in t1)
    win.redo_edit()
    assert len(store.viseme_edits()) == len(t1)
    assert all(panel.state["visemes"].viseme_of(r) == "t2" for r in t1)
    win.undo_edit()


def test_ctrl_box_adds_exclusion_is_one_edit_and_a_refusal_records_none(qtbot, win):  # noqa: F811
    from capture_app.models.visemes import VisemeDecisions

    panel, store = win.panels["visemes"], win.session.store
    _cluster(qtbot, panel)
    panel.phoneme.setCurrentText("t")
    vs = panel.state["visemes"]
    t1, t2 = sorted(vs.visemes["t1"]["members"]), sorted(vs.visemes["t2"]["members"])
    pos = _positions(panel)
    assert panel.select_box(_box([pos[t1[0]]])) == [t1[0]]
    assert panel.select_box(_box([pos[t2[0]]]), add=True) == [t2[0]]
    assert panel.selected == {t1[0], t2[0]}
    count = win.undo.count()
    panel.exclude_button.click()
    assert win.undo.count() == count + 1 and win.undo.undoText() == "exclude 2 realisations"
    assert set(panel.state["visemes"].excluded) == {t1[0], t2[0]}
    win.undo_edit()
    assert store.viseme_edits() == [] and not panel.state["visemes"].excluded
    # one refused decision (a viseme of another phoneme): none of the group is recorded
    group = VisemeDecisions(panel.model, "move two", [("move", (t1[0], "t2"), {}),
                                                      ("move", (t1[1], "p1"), {})])
    assert not panel.push_decision(group)
    assert store.viseme_edits() == []
    assert "move two" not in [win.undo.text(i) for i in range(win.undo.count())]
    assert "of [p]" in win.messages.messages[-1].text
    # a click on empty ground clears the selection
    panel.select([t1[0]])
    panel.scatter_box.sigEmptyClicked.emit(False)
    assert panel.selected == set()
