"""The tracking panel's "Propose from labels": detection settings proposed from the labelled
dots in the background, what they would change shown first, applied as one undoable change;
a clear message without labels, or when the proposal fails; the preview saying why it finds
nothing."""

from __future__ import annotations

import pytest

from _gui_helpers import make_window
from analysis.capture.detect import DetectionSettings
from analysis.session.store import ProjectStore
from test_propose_settings import dim_session

pytestmark = pytest.mark.gui


def _saved_threshold(folder) -> float | None:
    with ProjectStore(folder / "project.sqlite", readonly=True) as store:
        doc = store.get_document("settings", "tracking")
    return None if doc is None else doc["detection"]["threshold"]


def _propose(qtbot, panel) -> None:
    """Press the button and wait for its job to end (its result shown before that)."""
    panel.propose_button.click()
    assert panel._proposing is not None
    qtbot.waitUntil(lambda: panel._proposing is None, timeout=60000)


def test_proposed_settings_are_shown_then_applied_as_one_undoable_change(qtbot, tmp_path):
    folder = dim_session(tmp_path / "dim", n=6)
    win = make_window(qtbot, tmp_path, folder)
    panel, model = win.panels["tracking"], win.ctx.detection
    assert model.settings == DetectionSettings()
    # the defaults find nothing here, and the preview says why
    panel.update_preview()
    assert "0 dots: no region above the threshold 60; the image spans" in panel.info.text()
    assert not panel.proposal.isVisible()
    _propose(qtbot, panel)
    text = panel.proposal_text.text()
    assert panel.proposal.isVisible() and panel.apply_proposal.isVisible()
    assert text.startswith("Proposed from the labelled dots of left frame 0, right frame 0:")
    for view in ("left", "right"):
        assert (f"{view}: 6 of 6 labelled dots found, 0 other dots near them "
                f"(before: 0 found, 0 other)") in text
    assert "threshold (grey levels): 60 -> " in text and "min contrast (grey levels): 80 -> " in text
    assert model.settings == DetectionSettings()          # nothing applied before Apply
    before = win.undo.count()
    panel.apply_proposal.click()
    assert not panel.proposal.isVisible()
    proposed = model.settings
    assert proposed.threshold < 60 and proposed.min_contrast < 80
    assert win.undo.count() == before + 1                 # one change, however many fields
    assert _saved_threshold(folder) == proposed.threshold  # saved in the project
    panel.update_preview()
    assert panel.info.text().startswith("left frame 0:") and "6 dots" in panel.info.text()
    win.undo.undo()
    assert model.settings == DetectionSettings() and _saved_threshold(folder) == 60
    win.undo.redo()
    assert model.settings == proposed and _saved_threshold(folder) == proposed.threshold
    # proposed again from the proposed settings: nothing left to change
    _propose(qtbot, panel)
    assert "nothing to change" in panel.proposal_text.text()
    assert not panel.apply_proposal.isVisible() and panel.discard_proposal.text() == "Close"
    panel.discard_proposal.click()
    assert not panel.proposal.isVisible()


def test_an_edit_made_while_the_proposal_is_shown_is_kept(qtbot, tmp_path):
    folder = dim_session(tmp_path / "dim", n=6)
    win = make_window(qtbot, tmp_path, folder)
    panel, model = win.panels["tracking"], win.ctx.detection
    _propose(qtbot, panel)
    model.set_value("reject_border", False)               # not a setting the proposal changes
    panel.apply_proposal.click()
    assert model.settings.threshold < 60 and model.settings.reject_border is False


def test_without_labels_the_panel_says_what_to_do(qtbot, tmp_path):
    folder = dim_session(tmp_path / "dim", n=6)
    (folder / "labels.json").unlink()
    win = make_window(qtbot, tmp_path, folder)
    panel = win.panels["tracking"]
    panel.propose_button.click()
    assert panel._proposing is None                        # no job started
    assert panel.proposal.isVisible() and not panel.apply_proposal.isVisible()
    assert panel.proposal_text.text().startswith("No labelled dots to propose detection "
                                                 "settings from: place the markers in one frame")
    assert "'Label by clicking'" in panel.proposal_text.text()
    assert win.messages.messages[-1].level == "warning"
    assert win.ctx.detection.settings == DetectionSettings()


def test_a_proposal_that_fails_says_why_in_the_panel(qtbot, tmp_path):
    # labelled in session frame 0, which the right camera (from session frame 2) did not record
    folder = dim_session(tmp_path / "dim", n=6, start_frames=(0, 2))
    win = make_window(qtbot, tmp_path, folder)
    panel = win.panels["tracking"]
    _propose(qtbot, panel)
    text = panel.proposal_text.text()
    assert text.startswith("Not proposed: ") and str(folder / "labels.json") in text
    assert "labelled frame 0 was not recorded by camera 'right'" in text
    assert not panel.apply_proposal.isVisible()
    assert win.ctx.detection.settings == DetectionSettings()
