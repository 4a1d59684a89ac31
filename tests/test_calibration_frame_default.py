"""The calibration frame defaults to one every camera recorded (issue 15), not frame 0."""

from __future__ import annotations

from analysis.session.manifest import load_session
from analysis.session.store import open_store


def test_first_common_frame_is_the_latest_start(minimal_session):
    session = load_session(minimal_session)        # right starts at session frame 2
    assert session.start_frames == {"left": 0, "right": 2}
    assert session.first_common_frame == 2


def test_calibrate_without_labels_looks_in_a_frame_every_camera_recorded(minimal_session,
                                                                         monkeypatch):
    from analysis.capture import session_calibration as sc
    from analysis.errors import WorkbenchError

    asked = []

    def identify(session, frame, **kw):
        asked.append(frame)
        raise WorkbenchError("stop here")

    monkeypatch.setattr(sc, "identify_in_video", identify)
    session = load_session(minimal_session)
    with open_store(session) as store:
        try:
            sc.reference_observations(session, store)
        except WorkbenchError:
            pass
    assert asked == [2]


def test_calibration_panel_defaults_to_a_frame_every_camera_recorded(qtbot, tmp_path,
                                                                     minimal_session):
    from tests._gui_helpers import make_window

    win = make_window(qtbot, tmp_path, minimal_session, frame=None)
    assert win.panels["calibration"].frame_spin.value() == 2
