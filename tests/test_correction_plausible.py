"""The plausibility check of a person's correction (issue 15: P1 300 px off the lips)."""

from __future__ import annotations

import re

import numpy as np

from analysis.capture.plausible import DOUBT_PX, correction_doubt

MARKERS = ("P1", "P2", "P3", "P4")


def _tracks(n=40):
    t = np.arange(n)
    uv = np.zeros((n, 4, 2))
    base = np.array([[320, 300], [280, 320], [320, 340], [320, 400]], float)
    uv[:] = base
    uv[:, 2, 1] += 10 * np.sin(t / 5)           # the lower lip moves up to 2 px a frame
    return uv


def test_a_correction_near_the_track_is_plausible():
    uv = _tracks()
    assert correction_doubt(uv, MARKERS, 10, "P1", (324, 297)) is None
    assert correction_doubt(uv, MARKERS, 10, "P1", (320 + DOUBT_PX - 1, 300)) is None


def test_a_correction_300_px_off_is_doubted_with_the_distance():
    uv = _tracks()
    why = correction_doubt(uv, MARKERS, 10, "P1", (320, 600))
    assert why is not None and "300 px" in why and "frame 10" in why


def test_a_gap_is_bridged_by_the_line_between_its_ends():
    uv = _tracks()
    uv[8:15, 0] = np.nan                       # P1 lost for 7 frames
    uv[8:15, 0, 0] = np.nan
    assert correction_doubt(uv, MARKERS, 11, "P1", (322, 301)) is None
    why = correction_doubt(uv, MARKERS, 11, "P1", (320, 380))
    assert why and "frames 7 and 15" in why


def test_the_allowance_grows_with_the_markers_own_motion():
    uv = _tracks()
    uv[:, 0, 0] = 320 + 20 * np.arange(40)      # P1 moving 20 px a frame
    uv[10, 0] = np.nan
    assert correction_doubt(uv, MARKERS, 10, "P1", (320 + 200 + 70, 300)) is None


def test_with_no_track_near_it_is_compared_with_the_other_markers():
    uv = _tracks()
    uv[:, 0] = np.nan
    assert correction_doubt(uv, MARKERS, 10, "P1", (320, 300)) is None
    assert "nearest other marker" in correction_doubt(uv, MARKERS, 10, "P1", (700, 50))


def test_marked_absent_and_unknown_markers_are_never_doubted():
    uv = _tracks()
    assert correction_doubt(uv, MARKERS, 10, "P1", (np.nan, np.nan)) is None
    assert correction_doubt(uv, MARKERS, 10, "R1", (0, 0)) is None


def test_the_window_asks_before_saving_a_far_correction(qtbot, tmp_path, minimal_session,
                                                        monkeypatch):
    from analysis.session.store import ProjectStore
    from tests._gui_helpers import make_window, wait_drawn
    from tests.test_gui import _put_tracks

    _put_tracks(minimal_session)                 # P2 tracked at (40, 12) in frame 1
    win = make_window(qtbot, tmp_path, minimal_session)
    win.frames.set_frame(1)
    wait_drawn(qtbot, win)
    panel = win.panels["tracking"]
    panel.marker_combo.setCurrentText("P2")
    panel.correct_button.setChecked(True)
    asked = []
    monkeypatch.setattr(win, "ask_confirm_correction", lambda text: asked.append(text) or False)
    win._clicked("left", 42.0, 13.0)              # near: saved without a question
    assert asked == []
    win._clicked("left", 5.0, 45.0)               # 48 px off: asked, refused
    assert len(asked) == 1 and re.search(r"P2 placed 4\d px from where it was tracked", asked[0])
    assert "(not saved)" in win.messages.messages[-1].text
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert [(c.frame, c.marker, round(c.u)) for c in store.corrections("left")] == \
            [(1, "P2", 42)]
    monkeypatch.setattr(win, "ask_confirm_correction", lambda text: True)
    win._clicked("left", 5.0, 45.0)               # confirmed: saved as placed
    with ProjectStore(minimal_session / "project.sqlite", readonly=True) as store:
        assert round(store.corrections("left")[0].u) == 5
