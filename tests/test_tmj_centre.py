"""The TMJ centre at rest (Section 4.1): marked, entered, estimated; stored; the command."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.headframe import to_world_frame
from analysis.cli import main
from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.store import open_store
from analysis.simulate.geometry import default_face, rotation_matrix
from analysis.visemes.tmj_centre import (TMJCentre, estimate_tmj_centre, load_tmj_centre,
                                         mark_tmj_centre, store_tmj_centre,
                                         tmj_centre_for, tmj_centre_from_clicks)


def _rig() -> CameraGroup:
    """Two cameras 90 degrees apart, 1 m from the head, looking at the origin."""
    K = [[1800.0, 0, 360], [0, 1800.0, 288], [0, 0, 1]]
    cams = []
    for name, yaw in (("left", -45.0), ("right", 45.0)):
        R = rotation_matrix(np.radians([0.0, yaw, 0.0])).T
        cams.append(Camera(name, K, dist=[-0.1, 0, 0, 0, 0], R=R, t=[0.0, 0.0, 1000.0]))
    return CameraGroup(cams)


def _pose():
    R = rotation_matrix(np.radians([3.0, -5.0, 2.0]))
    return R, np.array([4.0, -7.0, 12.0])


def test_clicks_in_both_views_triangulate_into_the_head_frame():
    group = _rig()
    R, t = _pose()
    truth = np.array([62.0, -4.0, 10.0])                # in front of the left ear
    world = to_world_frame(truth[None, None], R[None], t[None])[0, 0]
    uv = group.project(world)                           # (2, 2) distorted pixels
    got = tmj_centre_from_clicks({"left": uv[0], "right": uv[1]}, group, R, t, frame=7)
    assert got.source == "marked" and got.frame == 7
    np.testing.assert_allclose(got.point, truth, atol=1e-6)
    assert got.error_mm < 1e-6
    # a click 2 px off the epipolar line in one view: the point moves, the rays no longer meet
    off = tmj_centre_from_clicks([uv[0] + [0.0, 2.0], uv[1]], group, R, t)
    assert 0.1 < np.linalg.norm(np.subtract(off.point, truth)) < 3.0
    assert off.error_mm > 0.05
    with pytest.raises(WorkbenchError, match="right"):
        tmj_centre_from_clicks({"left": uv[0]}, group, R, t)
    with pytest.raises(WorkbenchError, match="head pose is unknown at frame 3"):
        tmj_centre_from_clicks(uv, group, np.full((3, 3), np.nan), t, frame=3)


def _planted(seed: int):
    from analysis.simulate import plan_session

    truth = plan_session(corpus="demo", seed=seed).truth()
    markers = list(truth["markers"])
    head = np.array([truth["head"][m] for m in markers], dtype=float).transpose(1, 0, 2)
    return head, markers, float(truth["fps"]), np.array(truth["tmj"]["centre_rest"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_estimate_against_the_planted_centre(seed):
    head, markers, fps, planted = _planted(seed)
    np.testing.assert_allclose(planted, default_face().tmj_centre)
    est = estimate_tmj_centre(head, markers, fps)
    err = float(np.linalg.norm(np.subtract(est.point, planted)))
    # measured 4.7-6.3 mm on demo seeds 0-3 (the prior radius, 100 mm, is near the planted 103);
    # the estimate claims about 15 mm and must not claim less than it misses by
    assert err < 8.0, est
    assert 14.0 < est.error_mm < 20.0 and err < est.error_mm
    assert est.source == "estimated" and "assumed" in est.note and "P3" in est.note
    assert abs(est.point[0]) < 0.5                      # midsagittal
    # the radius is a prior: a wrong one moves the estimate by as much
    far = estimate_tmj_centre(head, markers, fps, radius_mm=130.0)
    assert np.linalg.norm(np.subtract(far.point, planted)) > 20.0


def test_estimate_refuses_what_it_cannot_use():
    head = np.zeros((100, 2, 3))
    with pytest.raises(WorkbenchError, match="P4"):
        estimate_tmj_centre(head, ["P1", "P3"], 50.0)
    with pytest.raises(WorkbenchError, match="moves only"):
        estimate_tmj_centre(head, ["P1", "P4"], 50.0)
    head[5:, 1] = np.nan
    with pytest.raises(WorkbenchError, match="only 5 frames"):
        estimate_tmj_centre(head, ["P1", "P4"], 50.0)


def test_record_round_trip_and_validation():
    c = TMJCentre((1.0, -4.0, 10.0), "entered", None, None, "from a cephalogram")
    assert TMJCentre.from_dict(c.to_dict()) == c
    with pytest.raises(WorkbenchError, match="source"):
        TMJCentre((0, 0, 0), "guessed", None, None)
    with pytest.raises(WorkbenchError, match="3 finite"):
        TMJCentre((0, float("nan"), 0), "entered", None, None)
    with pytest.raises(WorkbenchError, match="malformed"):
        TMJCentre.from_dict({"source": "entered"})


def _with_trajectories(folder, seed=0):
    """The minimal session with the simulator's head trajectories, a calibration and poses."""
    head, markers, fps, planted = _planted(seed)
    session = load_session(folder)
    group = _rig()
    R, t = _pose()
    n = len(head)
    with open_store(session) as store:
        for cam in group.cameras:
            store.put_calibration(cam.name, cam.to_dict())
        store.put_arrays("trajectories", {"head": head, "head_R": np.repeat(R[None], n, 0),
                                          "head_t": np.repeat(t[None], n, 0)},
                         {"markers": markers, "fps": fps})
    return session, group, R, t, planted


def test_stored_wins_over_the_estimate_and_marking_uses_the_stored_pose(minimal_session):
    session, group, R, t, planted = _with_trajectories(minimal_session)
    with open_store(session) as store:
        assert load_tmj_centre(store) is None
        est = tmj_centre_for(session, store)
        assert est.source == "estimated"
        truth = np.array([-60.0, -4.0, 10.0])
        uv = group.project(to_world_frame(truth[None, None], R[None], t[None])[0, 0])
        marked = mark_tmj_centre(session, store, 12, {"left": uv[0], "right": uv[1]})
        np.testing.assert_allclose(marked.point, truth, atol=1e-6)
        store_tmj_centre(store, marked)
        assert tmj_centre_for(session, store) == marked
        with pytest.raises(WorkbenchError, match="outside the trajectories"):
            mark_tmj_centre(session, store, 10 ** 6, {"left": uv[0], "right": uv[1]})


def test_command_enters_shows_marks_and_clears(minimal_session, capsys):
    session, group, R, t, planted = _with_trajectories(minimal_session)
    folder = str(minimal_session)
    assert main(["tmj", folder]) == 0
    out = capsys.readouterr().out
    assert "estimated" in out and "not marked" in out
    assert main(["info", folder]) == 0
    assert "TMJ centre not marked, estimated" in capsys.readouterr().out
    assert main(["tmj", folder, "--head", "0", "-4", "10", "--note", "cephalogram"]) == 0
    assert "entered" in capsys.readouterr().out
    assert main(["info", folder]) == 0
    assert "TMJ centre (0.0, -4.0, 10.0) mm, entered" in capsys.readouterr().out
    truth = np.array([60.0, -5.0, 12.0])
    uv = group.project(to_world_frame(truth[None, None], R[None], t[None])[0, 0])
    args = ["tmj", folder, "--mark", "3", "--left", *map(str, uv[0]), "--right", *map(str, uv[1])]
    assert main(args) == 0
    assert "marked at frame 3" in capsys.readouterr().out
    with open_store(session) as store:
        np.testing.assert_allclose(load_tmj_centre(store).point, truth, atol=1e-4)
    assert main(["tmj", folder, "--mark", "3", "--left", "1", "2"]) == 2
    assert "--right U V" in capsys.readouterr().err
    assert main(["tmj", folder, "--clear"]) == 0
    capsys.readouterr()
    assert main(["tmj", folder]) == 0
    assert "estimated" in capsys.readouterr().out


def test_estimate_holds_when_the_lower_lip_is_missing_at_rest():
    head, markers, fps, planted = _planted(0)
    ref = estimate_tmj_centre(head, markers, fps)
    gappy = head.copy()
    gappy[: len(head) // 3, markers.index("P3")] = np.nan  # P3 lost over the first third
    est = estimate_tmj_centre(gappy, markers, fps)
    np.testing.assert_allclose(est.point, ref.point)        # P4 alone decides it
    assert "P3" in est.note
