"""The face preview: typed text spoken by eSpeak NG gives a face animation of the right length
(frames = duration x fps) drawn by the software rasteriser (no OpenGL context offscreen);
stepping, the overlays, the session's animation following the window's timeline, an export."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from _gui_helpers import make_window, needs_espeak

pytestmark = pytest.mark.gui


@pytest.fixture
def win(qtbot, tmp_path, minimal_session):
    return make_window(qtbot, tmp_path, minimal_session)


@needs_espeak
def test_typed_text_gives_an_animation_of_the_right_length(qtbot, win, tmp_path):
    panel = win.panels["face"]
    panel.text.setText("papa tite")
    panel.text_button.click()
    qtbot.waitUntil(lambda: panel.worker is None, timeout=60000)
    anim = panel.animation
    assert anim is not None, win.messages.messages[-1].text
    seconds = len(anim.audio) / anim.sample_rate
    assert anim.n_frames == math.ceil(seconds * anim.fps - 1e-9)
    assert panel.slider.maximum() == anim.n_frames - 1
    # the face moves: the mouth of a frame inside [a] differs from the rest pose
    a = next(p for p in anim.phones if p.phone == "a")
    k = int((a.start_s + a.end_s) / 2 * anim.fps)
    panel.step_to(0)
    first = np.array(panel.picture.vertices(0))
    moved = np.array(panel.picture.vertices(k))
    assert np.abs(moved - first).max() > 1.0          # mm
    panel.step_to(k)
    assert panel.info.text().startswith(f"frame {k + 1}/{anim.n_frames}")
    plain = panel.image()
    panel.show_regions.setChecked(True)
    panel.show_markers.setChecked(True)
    tinted = panel.image()
    assert plain.size() == tinted.size() and plain != tinted
    # an export off the GUI thread (Rhubarb cues, JSON)
    out = tmp_path / "cues.json"
    panel.export(out, ".json")
    qtbot.waitUntil(lambda: panel.worker is None, timeout=60000)
    assert json.loads(out.read_text(encoding="utf-8"))


def test_session_animation_follows_the_timeline(qtbot, win):
    store = win.session.store
    store.put_segmentation({"words": [[0.0, 0.1, "papa"]],
                            "phones": [[0.0, 0.02, "p"], [0.02, 0.05, "a"], [0.05, 0.07, "p"],
                                       [0.07, 0.1, "ɐ"]]})
    win.session.results_changed("segmentation")
    panel = win.panels["face"]
    panel.session_button.click()
    qtbot.waitUntil(lambda: panel.worker is None, timeout=60000)
    assert panel.animation is not None, win.messages.messages[-1].text
    assert panel.follows_session and panel.animation.n_frames == 5     # 0.1 s at 50 frames/s
    win.frames.set_frame(3)
    assert panel.frame == 3


def test_without_a_segmentation_the_window_button_is_named(qtbot, win):
    panel = win.panels["face"]
    panel.session_button.click()
    qtbot.waitUntil(lambda: panel.worker is None, timeout=60000)
    assert panel.animation is None
    assert "'Align all' (Segmentation panel)" in win.messages.messages[-1].text


def test_the_empty_preview_says_what_to_do(win):
    panel = win.panels["face"]
    assert panel.animation is None
    assert "Animate text" in panel.view.text() and "Animate the session" in panel.view.text()
