"""Defects a new user met on a recording the tests had not seen (issue 14's trial): each
command's answer on a session simulated with a new seed, another frame rate and no labels."""

from __future__ import annotations

import argparse

from analysis.simulate.options import SimulationOptions
from analysis.simulate.scenes import draw_scene


def _simulate_args(*argv: str) -> SimulationOptions:
    from analysis.commands import simulate

    p = argparse.ArgumentParser()
    simulate.register(p.add_subparsers())
    return simulate.options_from_args(p.parse_args(["simulate", "out", *argv]))


def test_options_given_beside_a_scene_win_over_its_draw():
    """`--scene 4242 --fps 30` wrote a 50 fields/s session (the scene's draw), saying nothing."""
    drawn = draw_scene(4242)
    assert drawn["fps"] == 50.0 and drawn["interlaced"]        # what the scene alone gives
    opts = _simulate_args("--scene", "4242", "--fps", "30", "--no-labels")
    assert opts.fps == 30.0 and not opts.interlaced and not opts.labels
    assert opts.scene is None and opts.camera_angle_deg == drawn["camera_angle_deg"]
    assert opts.focal_px == drawn["focal_px"]
    # the scene alone is the scene's draw, as SimulationOptions(scene=N) makes it
    alone = _simulate_args("--scene", "4242")
    assert (alone.fps, alone.interlaced, alone.camera_angle_deg) == (
        50.0, True, drawn["camera_angle_deg"])
    assert _simulate_args("--scene", "4242", "--fps", "60").interlaced   # fields kept at 60


def test_info_does_not_call_identified_labels_hand_placed(minimal_session, capsys):
    """`visemes info` said "35 hand-placed points" of the labels tracking identified."""
    from analysis.cli import main
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    with open_store(load_session(minimal_session)) as store:
        store.put_labels("left", 0, {"R1": (1.0, 2.0), "R2": (3.0, 4.0)}, source="automatic")
        store.put_labels("right", 0, {"R1": (1.0, 2.0)})
    assert main(["info", str(minimal_session)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("labels")
                and "identified" in x)
    assert line.split(None, 1)[1] == "1 hand-placed points, 2 identified automatically"


def test_calibrate_first_on_a_session_without_labels_then_track(tmp_path, capsys):
    """On issue 14's trial rig (scene 4242) at 30 frames/s without labels, `visemes
    calibrate` before `visemes track` stored the identified R1..R15 as the labels and
    no fiducial: tracking then found none of P1..P4 and exited 0."""
    import numpy as np

    from analysis.capture.evaluation import score_tracks
    from analysis.cli import main
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import read_truth, simulate_session
    from analysis.simulate.scenes import scene_options

    folder = simulate_session(tmp_path / "s", corpus=["papa"], seed=4243,
                              options=scene_options(4242, fps=30.0, interlaced=False,
                                                    labels=False))
    assert main(["calibrate", str(folder)]) == 0
    session = load_session(folder)
    with open_store(session, readonly=True) as store:
        for view in session.views:
            _, placed = store.labels(view)
            assert {"P1", "P3", "P4"} <= set(placed), (view, sorted(placed))
    assert main(["track", str(folder), "--quiet"]) == 0
    truth = read_truth(folder)
    with open_store(session, readonly=True) as store:
        for view in session.views:
            uv, flags, meta = store.get_tracks(view)
            s = score_tracks(uv, flags, truth.image[view], truth.markers, meta["markers"])
            assert s["swaps"] == 0 and s["wrong"] == 0, (view, s)
            assert s["tracked_share"] >= 0.995, (view, s)
            assert np.isfinite(uv[:, meta["markers"].index("P1"), 0]).any()


def test_track_without_any_face_marker_fails_saying_what_to_label(tmp_path, capsys):
    import json

    from _media_helpers import moving_markers, write_dot_session
    from analysis.cli import main

    paths = {"left": moving_markers(8, seed=1), "right": moving_markers(8, seed=2)}
    folder = write_dot_session(tmp_path / "s", paths, start_frames=(0, 0),
                               markers=["R1", "R2", "R3", "R4", "R5", "P1"])
    labels = json.loads((folder / "labels.json").read_text())
    for view in ("left", "right"):
        del labels[view]["P1"]                 # the helmet points labelled, the face not
    (folder / "labels.json").write_text(json.dumps(labels))
    assert main(["track", str(folder), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "no face marker (P1) was found in any view" in err
    assert "'Label by clicking', in frame 0" in err


def test_export_where_the_user_may_not_write_says_so(minimal_session, tmp_path, capsys,
                                                     monkeypatch):
    """`visemes export S /root/x` as another user: "[Errno 13] Permission denied: '/root/x'"."""
    import os

    from analysis.cli import main

    denied = tmp_path / "theirs"
    denied.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if str(p) == str(denied)
                        else real(p, mode, **kw))        # (the tests may run as root)
    assert main(["export", str(minimal_session), str(denied / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"visemes export: error: {denied / 'x'}: no write access to {denied}, "
                   "where it would be made: give a folder of yours for the exports")
    assert not (denied / "x").exists()
