"""The viseme panel on a small planned session (targets stored, no video): the clustering run
from the panel and read from its table, a decision and its undo in the window's one stack
(the project's decisions and the stack agree), the database and the tables exported."""

from __future__ import annotations

import json
import shutil

import pytest

from _gui_helpers import make_window
from conftest import write_minimal_session

pytestmark = pytest.mark.gui

WORDS = ["papa", "pupa", "pipe", "pupo", "tata", "tite", "tuto", "tate", "lulo", "lile", "lala",
         "áe", "êe", "êa"]


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A session whose project holds planted trajectories, the segmentation and targets."""
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import plan_session
    from analysis.visemes.targets import targets_session

    folder = write_minimal_session(tmp_path_factory.mktemp("gv") / "s")
    manifest = json.loads((folder / "session.json").read_text(encoding="utf-8"))
    (folder / "session.json").write_text(json.dumps({**manifest, "prompts": WORDS}),
                                         encoding="utf-8")
    plan = plan_session(corpus=WORDS, seed=2)
    truth = plan.truth()
    session = load_session(folder)
    with open_store(session) as store:
        store.put_arrays("trajectories", {"head": plan.head},
                         {"markers": list(truth["markers"]), "fps": truth["fps"]})
        store.put_segmentation(truth["segmentation"])
        targets_session(session, store)
    return folder, truth


@pytest.fixture
def win(qtbot, tmp_path, planned):
    folder = tmp_path / "s"
    shutil.copytree(planned[0], folder)
    return make_window(qtbot, tmp_path, folder)


def _cluster(qtbot, panel, runs=8):
    panel.runs.setValue(runs)
    panel.cluster_button.click()
    assert panel.worker is not None
    qtbot.waitUntil(lambda: panel.worker is None, timeout=60000)


def _planted(truth, phoneme):
    """The planted viseme of each realisation of `phoneme`, as sets of (left, right)."""
    groups: dict[str, set] = {}
    for r in truth["realisations"]:
        if r["phone"] == phoneme:
            groups.setdefault(r["viseme"], set()).add((r["left"], r["right"]))
    return sorted(groups.values(), key=lambda g: sorted(map(str, g)))


def test_cluster_from_the_panel_and_read_the_table(qtbot, win, planned):
    panel = win.panels["visemes"]
    assert "Cluster" in panel.status.text()       # no clustering yet: the window's button named
    _cluster(qtbot, panel)
    panel.phoneme.setCurrentText("t")
    rows = panel.table_text()
    # the planted [t] visemes come back: two, as the contexts of the simulation's plan
    assert len(rows) == len(_planted(planned[1], "t")) == 2
    assert [r[0] for r in rows] == ["t1", "t2"]
    assert all(r[1].startswith("[") for r in rows)
    assert len(panel._points) == sum(1 for r in planned[1]["realisations"] if r["phone"] == "t")
    from capture_app import backend
    k, index, chosen = backend.davies_bouldin_curve(win.session.store.get_clustering(), "t")
    assert chosen == 2 and k[0] == 2 and index.size == k.size and (index > 0).all()
    # other settings: k fixed at 1 gives one viseme per phoneme, named by the phoneme
    panel.k_max.setValue(1)
    _cluster(qtbot, panel)
    panel.phoneme.setCurrentText("t")
    assert [r[0] for r in panel.table_text()] == ["t"]
    assert panel.table_text()[0][1] == "all"


def test_a_decision_and_its_undo_agree_with_the_project(qtbot, win, tmp_path):
    panel, store = win.panels["visemes"], win.session.store
    _cluster(qtbot, panel)
    panel.phoneme.setCurrentText("t")
    vs = panel.state["visemes"]
    rid = vs.visemes["t1"]["members"][0]
    panel.select([rid])
    panel.move_to.setCurrentText("t2")
    panel.move_button.click()
    assert [e["op"] for e in store.viseme_edits()] == ["move"]
    assert panel.state["visemes"].viseme_of(rid) == "t2"
    assert win.undo.count() == 1 and win.act_undo.isEnabled()
    win.undo_edit()
    assert store.viseme_edits() == [] and panel.state["visemes"].viseme_of(rid) == "t1"
    win.redo_edit()
    assert [e["realisation"] for e in store.viseme_edits()] == [rid]
    assert panel.state["visemes"].viseme_of(rid) == "t2"
    # a refused decision (a viseme of another phoneme) changes neither the project nor the stack
    assert not panel.decide("move", "move to p1", rid, "p1")
    assert len(store.viseme_edits()) == 1 and win.undo.count() == 1
    assert "of [p]" in win.messages.messages[-1].text
    # exclude, then the database and its tables exported
    panel.select([rid])
    panel.exclude_button.click()
    assert store.viseme_edits()[-1]["op"] == "exclude"
    panel.database_button.click()
    qtbot.waitUntil(lambda: panel.worker is None, timeout=60000)
    db = store.get_visemes()
    assert db["excluded"] == [rid]
    written = panel.export(tmp_path / "out.json") + panel.export_tables(tmp_path / "out.csv")
    assert [p.name for p in written] == ["out.json", "out.csv"]
    assert json.loads((tmp_path / "out.json").read_text(encoding="utf-8"))["excluded"] == [rid]
    assert (tmp_path / "out.csv").read_text(encoding="utf-8").startswith("table,viseme")


def test_out_of_date_clustering_is_said(qtbot, win):
    panel, store = win.panels["visemes"], win.session.store
    _cluster(qtbot, panel)
    records = store.get_targets()
    records[0]["target"] = [v + 1.0 for v in records[0]["target"]]
    store.put_targets(records)
    win.session.results_changed("targets")
    assert "OUT OF DATE" in panel.status.text() and "Cluster" in panel.status.text()


def test_the_plots_share_a_wide_short_place_side_by_side(win):
    """In a dock under the views (wide, short) the Davies-Bouldin curve goes beside the
    scatter; in a tall narrow one under it, neither flattened below a readable height."""
    from PySide6.QtCore import QSize
    from PySide6.QtWidgets import QBoxLayout

    panel = win.panels["visemes"]
    panel._arrange_plots(QSize(440, 330))
    assert panel.plots.direction() == QBoxLayout.Direction.LeftToRight
    assert panel.graphics.minimumHeight() == 0
    panel._arrange_plots(QSize(300, 700))
    assert panel.plots.direction() == QBoxLayout.Direction.TopToBottom
    assert panel.graphics.minimumHeight() >= 150 and panel.db_graphics.minimumHeight() >= 100
